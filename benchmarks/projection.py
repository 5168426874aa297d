"""Projection benchmark: the paper's cost table, extended, with every method side by side.

For contacts n and constraints per contact m, a seeded peg-like contact problem
(:func:`pipeline.testing.random_contact_problem`, kind "peg") is projected into wrench space by
each method in the same run. Columns: the number of k-tuples the paper's procedure visits, the
times of ktuple (only up to ``--max-tuples``), lifted dd (only up to ``--max-dd-contacts``) and
block, their ratios, the facet count and whether all methods that ran gave the same region.
"plain cdd" is a general-purpose lifted double description (cddlib both ways, as a direct use of
pycddlib would be), timed and checked against the others; it is not one of the library's methods.
"block, hull route" is the block method's previous V-to-H (every sum of the blocks' points,
pruned, then joggled qhull), kept as the fallback when the edge enumeration declines; it too is
checked against block.
A second table times the vectorised k-tuple procedure against a plain per-tuple loop.

Run: ``python benchmarks/projection.py`` (or ``make bench``). Times are the best of ``--repeat``
runs, on one core (BLAS threads are limited to 1).
"""

from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from _timing import best_time  # noqa: E402  (benchmarks/ is on sys.path when run as a script)
from pipeline.doubledescription import generators_from_halfspaces  # noqa: E402
from pipeline.polyhedron import Polyhedron  # noqa: E402
from pipeline.projection import _project_block, ktuple_candidates, project  # noqa: E402
from pipeline.tolerances import DEFAULT  # noqa: E402
from pipeline.testing import random_contact_problem, region_difference  # noqa: E402


def plain_cdd(P, A):
    """General-purpose lifted double description: cddlib H-to-V in R^(3n), map, cddlib V-to-H.

    No reduction, pruning or refitting: what a direct use of pycddlib does. Returns the canonical
    region, or the error message when cddlib fails.
    """
    import cdd

    gen = generators_from_halfspaces(P.normals, P.offsets).mapped(A)
    rows = [np.r_[1.0, p] for p in gen.points] + [np.r_[0.0, r] for r in gen.rays] + [np.r_[0.0, l] for l in gen.lines]
    lin = set(range(len(gen.points) + len(gen.rays), len(rows)))
    try:
        mat = cdd.matrix_from_array(np.array(rows), lin_set=lin, rep_type=cdd.RepType.GENERATOR)
        H = cdd.copy_inequalities(cdd.polyhedron_from_matrix(mat))
    except RuntimeError as exc:
        return str(exc).strip().splitlines()[0]
    arr = np.array(H.array, dtype=float).reshape(-1, A.shape[0] + 1)
    eq = np.zeros(arr.shape[0], dtype=bool)
    eq[list(H.lin_set)] = True
    keep = np.linalg.norm(arr[:, 1:], axis=1) > 1e-12
    N, d = -arr[:, 1:], arr[:, 0]
    region = Polyhedron(N[keep & ~eq], d[keep & ~eq], -N[keep & eq], -d[keep & eq])
    return region.canonical(irredundant=False)


def fmt_t(t):
    if t is None:
        return "-"
    return f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.2f} s"


def fmt_r(a, b):
    return f"{a / b:.1f}x" if a is not None and b else "-"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--contacts", type=int, nargs="+", default=[2, 3, 4, 5, 6, 8, 12])
    ap.add_argument("--per-contact", type=int, nargs="+", default=[3, 4])
    ap.add_argument("--max-tuples", type=int, default=200_000, help="skip ktuple above this many k-tuples")
    ap.add_argument("--max-dd-contacts", type=int, default=8, help="skip lifted dd above this many contacts")
    ap.add_argument("--max-hull-contacts", type=int, default=12,
                    help="skip the block method's hull route above this many contacts")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--kind", choices=["peg", "random"], default="peg",
                    help="peg-like contacts (default) or uniformly random ones (see pipeline.testing)")
    args = ap.parse_args()

    project(*random_contact_problem(np.random.default_rng(0), 2, 3), method="block")  # warm up imports
    header = ("| n | m | k-tuples | ktuple | plain cdd (lifted) | dd (lifted, ours) | block, hull route | block "
              "| plain cdd / block | dd / block | hull route / block | ktuple / block | facets | same "
              "| plain cdd right | hull route right |")
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    for n in args.contacts:
        for m in args.per_contact:
            P, A = random_contact_problem(np.random.default_rng(args.seed * 1000 + 10 * n + m), n, m, args.kind)
            k = 3 * n - 6 + 1
            tuples = math.comb(n * m, k) if 0 < k <= n * m else 0
            t_block, r_block = best_time(lambda: project(P, A, method="block"), args.repeat)
            regions = [r_block.region]
            t_dd = t_kt = t_cdd = t_hull = None
            cdd_ok = hull_ok = "-"
            if n <= args.max_hull_contacts:
                t_hull, (r_hull, _) = best_time(lambda: _project_block(P, A, DEFAULT, facets="hull"),
                                                1 if n >= 8 else args.repeat)
                gap = region_difference(r_hull, r_block.region)
                hull_ok = "yes" if gap <= 1e-6 else f"no ({r_hull.normals.shape[0]} facets)"
            if n <= args.max_dd_contacts:
                t_cdd, r_cdd = best_time(lambda: plain_cdd(P, A), 1 if n >= 6 else args.repeat)
                if isinstance(r_cdd, str):
                    cdd_ok = f"failed: {r_cdd[:40]}"
                else:
                    gap = region_difference(r_cdd, r_block.region)
                    cdd_ok = "yes" if gap <= 1e-6 else f"no ({r_cdd.normals.shape[0]} facets)"
                t_dd, r_dd = best_time(lambda: project(P, A, method="dd"), 1 if n >= 6 else args.repeat)
                regions.append(r_dd.region)
            if 0 < tuples <= args.max_tuples and n >= 2:
                try:
                    t_kt, r_kt = best_time(lambda: project(P, A, method="ktuple"), 1 if tuples > 20_000 else args.repeat)
                    regions.append(r_kt.region)
                except Exception as exc:  # the procedure refuses inputs where it is not exact
                    t_kt = None
                    print(f"<!-- ktuple n={n} m={m}: {exc} -->")
            same = all(region_difference(regions[0], r) <= 1e-6 for r in regions[1:])
            facets = r_block.region.normals.shape[0]
            eqs = r_block.region.eq_normals.shape[0]
            print(f"| {n} | {m} | {tuples:,} | {fmt_t(t_kt)} | {fmt_t(t_cdd)} | {fmt_t(t_dd)} | {fmt_t(t_hull)} | "
                  f"{fmt_t(t_block)} | {fmt_r(t_cdd, t_block)} | {fmt_r(t_dd, t_block)} | {fmt_r(t_hull, t_block)} | "
                  f"{fmt_r(t_kt, t_block)} | {facets}{f' (+{eqs} eq)' if eqs else ''} | "
                  f"{'yes' if same else 'NO'} ({len(regions)} methods) | {cdd_ok} | {hull_ok} |", flush=True)

    print()
    print("| k-tuples | vectorised | per-tuple loop | loop / vectorised | same output |")
    print("|---|---|---|---|---|")
    P, A = random_contact_problem(np.random.default_rng(args.seed), 4, 4, "peg")  # C(16, 7) = 11,440 tuples
    t_vec, (nv, ov, cv) = best_time(lambda: ktuple_candidates(P.normals, P.offsets, A), args.repeat)
    t_loop, (nl, ol, cl) = best_time(lambda: ktuple_candidates(P.normals, P.offsets, A, vectorized=False), 1)
    same = cv == cl and nv.shape == nl.shape
    print(f"| {cv['tuples']:,} | {fmt_t(t_vec)} | {fmt_t(t_loop)} | {t_loop / t_vec:.1f}x | {'yes' if same else 'NO'} |")


if __name__ == "__main__":
    main()
