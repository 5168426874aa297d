"""Random problem generators and region comparison, shared by the tests and the benchmarks.

All generators take a ``numpy.random.Generator`` so every case is reproducible from its seed.
"""

from __future__ import annotations

import numpy as np

from .polyhedron import Polyhedron
from .statics import quasi_statics_matrix

__all__ = [
    "contact_constraints",
    "random_contact_problem",
    "random_dense_polytope",
    "assert_same_region",
    "region_difference",
    "containment_gap",
    "prism_part",
    "pair_config",
]


def _unit(v):
    return v / np.linalg.norm(v)


def contact_constraints(normal, sliding, mu, f_min, f_max, m: int, lateral_mu=None):
    """The first ``m`` of five linear constraints on one contact force ``f`` (rows ``G f <= h``).

    1. breaking contact ``n . f >= f_min``; 2. excess force ``n . f <= f_max``;
    3. jamming avoidance, sliding along ``s``: ``(-s cos t - n sin t) . f >= 0``, ``tan t = mu``;
    4. and 5. lateral slip bounds ``|l . f| <= tan(t') n . f`` with ``l = n x s``.

    Parameters
    ----------
    normal, sliding : array-like, shape (3,)
        Unit contact normal (container into insertor) and unit sliding direction, orthogonal.
    mu : float
    f_min, f_max : float
    m : int, 1..5
    lateral_mu : float, optional
        Friction of the lateral bounds; default ``mu``.

    Returns
    -------
    G : ndarray, shape (m, 3)
    h : ndarray, shape (m,)
    """
    n, s = np.asarray(normal, float), np.asarray(sliding, float)
    lat = np.cross(n, s)
    t = np.arctan(mu)
    tl = np.arctan(mu if lateral_mu is None else lateral_mu)
    rows = [
        (-n, -f_min),
        (n, f_max),
        (s * np.cos(t) + n * np.sin(t), 0.0),
        (lat * np.cos(tl) - n * np.sin(tl), 0.0),
        (-lat * np.cos(tl) - n * np.sin(tl), 0.0),
    ][:m]
    return np.array([r for r, _ in rows]), np.array([o for _, o in rows])


def random_contact_problem(rng: np.random.Generator, n_contacts: int, m: int, kind: str = "peg"):
    """A separable contact-force polyhedron in R^(3n) and its quasi-statics matrix.

    Parameters
    ----------
    n_contacts : int
    m : int
        Constraints per contact (see :func:`contact_constraints`).
    kind : {"peg", "random"}
        ``"peg"``: points on the side of a unit-radius peg whose axis is y (insertor frame origin 4
        above the base, as in the paper), normals pointing into the peg (tilted up to 0.3 rad),
        sliding along -y projected on the tangent plane. ``"random"``: points in ``[-2, 2]^3``,
        uniformly random normals and sliding directions.

    Returns
    -------
    P : Polyhedron
        ``n_contacts * m`` inequalities in R^(3 n_contacts), block-diagonal.
    A : ndarray, shape (6, 3 n_contacts)
    """
    N = np.zeros((n_contacts * m, 3 * n_contacts))
    d = np.zeros(n_contacts * m)
    points = []
    for i in range(n_contacts):
        if kind == "peg":
            phi = rng.uniform(0, 2 * np.pi)
            radial = np.array([np.cos(phi), 0.0, np.sin(phi)])
            points.append(radial + np.array([0.0, rng.uniform(-4.0, -2.0), 0.0]))
            normal = _unit(-radial + 0.3 * rng.standard_normal(3))
            sliding = _unit(np.array([0.0, -1.0, 0.0]) - normal * (-normal[1]))
        elif kind == "random":
            points.append(rng.uniform(-2, 2, 3))
            normal = _unit(rng.standard_normal(3))
            sliding = _unit(np.cross(normal, rng.standard_normal(3)))
        else:
            raise ValueError(f"kind must be 'peg' or 'random'; got {kind!r}")
        mu = rng.uniform(0.1, 0.8)
        f_min, f_max = rng.uniform(0.0, 1.0), rng.uniform(2.0, 10.0)
        G, h = contact_constraints(normal, sliding, mu, f_min, f_max, m, lateral_mu=rng.uniform(0.1, 0.8))
        N[i * m:(i + 1) * m, 3 * i:3 * i + 3] = G
        d[i * m:(i + 1) * m] = h
    return Polyhedron(N, d), quasi_statics_matrix(np.array(points))


def random_dense_polytope(rng: np.random.Generator, m: int, n: int, bounded: bool = True):
    """A dense (non-separable) polyhedron ``N x <= d`` in R^n with ``m`` rows, containing 0.

    ``bounded=False`` keeps every normal in the halfspace ``x_0 > 0``, so the set recedes along
    ``-e_0`` and is unbounded.
    """
    N = rng.standard_normal((m, n))
    if not bounded:
        N[:, 0] = np.abs(N[:, 0]) + 0.1
    d = rng.uniform(0.5, 2.0, m)
    return Polyhedron(N, d)


def region_difference(P: Polyhedron, Q: Polyhedron) -> float:
    """A distance between two canonical regions: 0 when they have the same rows.

    Compares emptiness, the equality spaces (projectors and offsets) and matches every inequality
    of one to the nearest of the other; returns ``inf`` when the structure differs.
    """
    if P.dim != Q.dim or P.empty != Q.empty:
        return np.inf
    if P.empty:
        return 0.0
    if P.eq_normals.shape[0] != Q.eq_normals.shape[0] or P.normals.shape[0] != Q.normals.shape[0]:
        return np.inf
    gap = 0.0
    if P.eq_normals.shape[0]:
        gap = max(gap, np.abs(P.eq_normals.T @ P.eq_normals - Q.eq_normals.T @ Q.eq_normals).max())
        x0 = np.linalg.lstsq(P.eq_normals, P.eq_offsets, rcond=None)[0]
        gap = max(gap, np.abs(Q.eq_normals @ x0 - Q.eq_offsets).max())
    used = np.zeros(Q.normals.shape[0], dtype=bool)
    for a, b in zip(P.normals, P.offsets):
        dist = np.abs(Q.normals - a).max(axis=1) + np.abs(Q.offsets - b) / max(1.0, abs(b))
        dist[used] = np.inf
        j = int(np.argmin(dist))
        used[j] = True
        gap = max(gap, dist[j])
    return float(gap)


def assert_same_region(P: Polyhedron, Q: Polyhedron, tol: float = 1e-6, what: str = "regions"):
    """Raise AssertionError when :func:`region_difference` exceeds ``tol``."""
    gap = region_difference(P, Q)
    if not gap <= tol:
        raise AssertionError(
            f"{what} differ (gap {gap:.3g}): {P!r} vs {Q!r}\n"
            f"first:\n{np.round(np.c_[P.normals, P.offsets], 6)}\nsecond:\n{np.round(np.c_[Q.normals, Q.offsets], 6)}"
        )


def containment_gap(P: Polyhedron, Q: Polyhedron) -> float:
    """Largest amount by which either region reaches past a facet of the other (by LP).

    ``max over rows (a, b) of P of  max_{w in Q} a . w - b``, and the same with P and Q swapped.
    Zero (up to round-off) means mutual containment: the same set, even when one description
    keeps a near-duplicate row that the other merged. ``inf`` when either reaches infinitely far.
    """
    if P.empty or Q.empty:
        return 0.0 if P.empty == Q.empty else np.inf
    gap = 0.0
    for X, Y in ((P, Q), (Q, P)):
        for a, b in zip(X.normals, X.offsets):
            gap = max(gap, Y.support(a) - b)
        for a, b in zip(X.eq_normals, X.eq_offsets):
            gap = max(gap, Y.support(a) - b, Y.support(-a) + b)
    return float(gap)


def _ear_clip(poly: np.ndarray) -> list:
    """Triangles (index triples) of a simple counter-clockwise polygon, shape (n, 2)."""
    idx = list(range(len(poly)))
    out = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    while len(idx) > 3:
        for k in range(len(idx)):
            i, j, m = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            if cross(poly[i], poly[j], poly[m]) <= 0:
                continue  # reflex corner
            if any(cross(poly[i], poly[j], poly[q]) >= 0 and cross(poly[j], poly[m], poly[q]) >= 0
                   and cross(poly[m], poly[i], poly[q]) >= 0 for q in idx if q not in (i, j, m)):
                continue  # another vertex inside the ear
            out.append((i, j, m))
            idx.pop(k)
            break
        else:
            raise ValueError("not a simple counter-clockwise polygon")
    out.append(tuple(idx))
    return out


def prism_part(polygon, y0: float, y1: float, name: str = "prism"):
    """A closed prism: a simple polygon in the x-z plane (shape (n, 2), metres, counter-clockwise
    seen from -y) extruded from ``y = y0`` to ``y = y1``, as a :class:`pipeline.parts.Part`
    (planar slots and pegs for Whitney's two-point contact)."""
    from .parts import part_from_arrays

    poly = np.asarray(polygon, dtype=float)
    n = len(poly)
    V = np.vstack([np.c_[poly[:, 0], np.full(n, y0), poly[:, 1]], np.c_[poly[:, 0], np.full(n, y1), poly[:, 1]]])
    F = []
    for a, b, c in _ear_clip(poly):
        F.append((a, b, c))
        F.append((n + c, n + b, n + a))
    for i in range(n):
        j = (i + 1) % n
        F.append((i, n + i, n + j))
        F.append((i, n + j, j))
    return part_from_arrays(V, np.array(F), name=name)


def pair_config(folder, peg, block, name: str, rest: str = "trajectory: {mode: auto}\n"):
    """Write two trimesh meshes (millimetres) as ``folder/peg.stl`` and ``folder/block.stl`` and
    a configuration of them, ``folder/name.yaml``, whose remaining lines are ``rest``; returns
    its path."""
    from pathlib import Path

    folder = Path(folder)
    peg.export(folder / "peg.stl")
    block.export(folder / "block.stl")
    path = folder / f"{name}.yaml"
    path.write_text(f"insertor: {{mesh: {(folder / 'peg.stl').as_posix()}, unit: mm}}\n"
                    f"container: {{mesh: {(folder / 'block.stl').as_posix()}, unit: mm}}\n" + rest)
    return path


def configured_pair(path, clearance: float | None = None):
    """A configuration's parts, features, trajectory, critical points, widened container and
    perturbation, as the stages build them (mesh warnings silenced): the set-up the contact-state
    tests and benchmarks start from.

    Parameters
    ----------
    path : str or Path
        The configuration file.
    clearance : float, optional
        Metres the cavity is widened by (default: the configuration's).

    Returns
    -------
    types.SimpleNamespace
        ``cfg, ins, con, fi, fc, traj, cps, wide, fw, pert``.
    """
    import warnings
    from types import SimpleNamespace

    from .config import build_parts, build_perturbation, build_trajectory, contact_horizon, load_config
    from .contacts import enlarge_cavity
    from .criticalpoints import critical_points
    from .parts import extract_features

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_config(path)
        ins, con = build_parts(cfg)
        fi, fc = extract_features(ins), extract_features(con)
        traj = build_trajectory(cfg, ins, con)
    cps = critical_points(ins, con, traj, contact_horizon(cfg, con, ins, traj), insertor_features=fi, container_features=fc)
    if cfg.contacts.revolution:
        from .contacts.revolution import smooth_critical_points

        cps = smooth_critical_points(ins, con, traj, contact_horizon(cfg, con, ins, traj), cps, fi=fi, fc=fc)
    c = cfg.contacts.clearance if clearance is None else clearance
    wide, fw = enlarge_cavity(con, fc, traj.twist()[:3], c)
    return SimpleNamespace(cfg=cfg, ins=ins, con=con, fi=fi, fc=fc, traj=traj, cps=cps, wide=wide, fw=fw,
                           pert=build_perturbation(cfg, ins, con, traj))
