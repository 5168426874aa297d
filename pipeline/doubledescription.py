"""Conversions between H- and V-representations through cddlib (pycddlib-standalone, module ``cdd``).

cddlib works in floating point here, with a compiled-in zero tolerance of 1e-7, and has known
failure modes on degenerate input (see ``../shared/reference/NOTES.md``). This module therefore
conditions every call: rows are scaled to unit normals, all-zero rows never reach cdd, and
:func:`halfspaces_from_generators` reduces its input to a full-dimensional, pointed
V-representation first (it quotients out lines, moves rays that positively span a subspace into
the lines, and works in coordinates of the affine hull), so the whole-space and lower-dimensional
cases are handled here and not by cdd. Errors from cdd are re-raised as
:class:`~pipeline.errors.BackendError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import BackendError
from .lp import solve_lp
from .polyhedron import Polyhedron, canonical_equalities, merge_duplicates
from .tolerances import DEFAULT, Tolerances

__all__ = [
    "Generators",
    "generators_from_halfspaces",
    "halfspaces_from_generators",
    "prune_points",
    "ray_lineality",
    "recession_basis",
]


@dataclass(frozen=True)
class Generators:
    """V-representation ``conv(points) + cone(rays) + span(lines)``.

    Attributes
    ----------
    points : ndarray, shape (k, n)
        No points means the empty set.
    rays : ndarray, shape (r, n)
    lines : ndarray, shape (l, n)
    """

    points: np.ndarray
    rays: np.ndarray
    lines: np.ndarray

    @property
    def empty(self) -> bool:
        return self.points.shape[0] == 0

    def mapped(self, A: np.ndarray) -> "Generators":
        """Image under ``x -> A x``."""
        return Generators(self.points @ A.T, self.rays @ A.T, self.lines @ A.T)


def _cdd():
    import cdd

    return cdd


def generators_from_halfspaces(N, d, E=None, e=None, tol: Tolerances = DEFAULT) -> Generators:
    """H-to-V conversion ``{x : N x <= d, E x = e}`` -> generators, by cddlib's double description.

    Parameters
    ----------
    N : ndarray, shape (m, n)
    d : ndarray, shape (m,)
    E : ndarray, shape (p, n), optional
    e : ndarray, shape (p,), optional

    Returns
    -------
    Generators
        Empty ``points`` when the set is empty.
    """
    cdd = _cdd()
    N = np.asarray(N, dtype=float)
    n = N.shape[1]
    E = np.zeros((0, n)) if E is None else np.asarray(E, dtype=float)
    e = np.zeros(0) if e is None else np.asarray(e, dtype=float)
    rows = np.vstack([N, E])
    offs = np.concatenate([d, e])
    norm = np.linalg.norm(rows, axis=1)
    nonzero = norm > tol.zero
    if np.any(~nonzero & (offs < -tol.feasibility)) or np.any(
        ~nonzero[N.shape[0]:] & (np.abs(e) > tol.feasibility)
    ):
        return Generators(np.zeros((0, n)), np.zeros((0, n)), np.zeros((0, n)))
    is_eq = np.arange(rows.shape[0]) >= N.shape[0]
    rows, offs, is_eq, norm = rows[nonzero], offs[nonzero], is_eq[nonzero], norm[nonzero]
    if rows.shape[0] == 0:
        return Generators(np.zeros((1, n)), np.zeros((0, n)), np.eye(n))
    rows, offs = rows / norm[:, None], offs / norm
    array = np.hstack([offs[:, None], -rows])
    try:
        mat = cdd.matrix_from_array(array, lin_set=set(np.flatnonzero(is_eq).tolist()),
                                    rep_type=cdd.RepType.INEQUALITY)
        gen = cdd.copy_generators(cdd.polyhedron_from_matrix(mat))
    except (RuntimeError, ValueError, MemoryError) as exc:
        raise BackendError(f"cddlib failed converting {rows.shape[0]} halfspaces in R^{n} to generators: {exc!r}") from exc
    out = _split_generators(np.array(gen.array, dtype=float).reshape(-1, n + 1), gen.lin_set, n)
    if out.empty:
        # cdd leaves the origin implicit for a homogeneous cone (all offsets zero): its output then
        # has rays or lines but no point. A fully empty output means an empty set, unless an LP
        # finds a point (the cone {0}).
        if out.rays.shape[0] or out.lines.shape[0]:
            return Generators(np.zeros((1, n)), out.rays, out.lines)
        res = solve_lp(np.zeros(n), rows[~is_eq], offs[~is_eq] + tol.feasibility,
                       rows[is_eq] if np.any(is_eq) else None, offs[is_eq] if np.any(is_eq) else None)
        if res.optimal:
            return Generators(res.x[None, :], out.rays, out.lines)
    return out


def _split_generators(arr: np.ndarray, lin_set, n: int) -> Generators:
    lin = np.zeros(arr.shape[0], dtype=bool)
    lin[list(lin_set)] = True
    is_point = arr[:, 0] > 0.5
    points = arr[is_point & ~lin, 1:]
    rays = arr[~is_point & ~lin, 1:]
    lines = arr[lin, 1:]
    if np.any(is_point & lin):
        raise BackendError("cddlib returned a point in the lineality set")
    return Generators(points, rays, lines)


def _orth(M: np.ndarray, tol: Tolerances) -> np.ndarray:
    """Orthonormal basis (rows) of the row space of M."""
    if M.shape[0] == 0:
        return np.zeros((0, M.shape[1]))
    _, s, vt = np.linalg.svd(M, full_matrices=False)
    rank = int(np.sum(s > tol.rank * max(1.0, s[0])))
    return vt[:rank]


def ray_lineality(rays: np.ndarray, tol: Tolerances = DEFAULT) -> np.ndarray:
    """Boolean mask of the rays lying in the lineality space of ``cone(rays)``.

    Those are the rays with a positive weight in some vanishing nonnegative combination; one LP
    (``max sum(lam) s.t. rays^T lam = 0, 0 <= lam <= 1``) finds a combination of maximal support.
    """
    r = rays.shape[0]
    if r == 0:
        return np.zeros(0, dtype=bool)
    R = rays / np.linalg.norm(rays, axis=1)[:, None]
    res = solve_lp(-np.ones(r), None, None, R.T, np.zeros(R.shape[1]), [(0.0, 1.0)] * r)
    if not res.optimal:
        raise BackendError("LP for the lineality of a cone failed")
    return res.x > 1e-7


def prune_points(points: np.ndarray, directions: np.ndarray, tol: Tolerances = DEFAULT) -> np.ndarray:
    """Drop points that are not extreme in ``conv(points) + cone(directions)``.

    Parameters
    ----------
    points : ndarray, shape (k, n)
        Expressed in coordinates where the set is pointed (lines already quotiented out).
    directions : ndarray, shape (r, n)
        Rays of the recession cone.

    Returns
    -------
    ndarray, shape (k', n)
        The extreme points (a superset of them when cdd's tolerance keeps near-duplicates).
    """
    cdd = _cdd()
    k, n = points.shape
    if k <= 1:
        return points
    # Exact duplicates first (cheap); cdd then removes the non-extreme ones.
    points = np.unique(np.round(points, 12), axis=0)
    if points.shape[0] <= 1:
        return points
    scale = max(1.0, float(np.abs(points).max()))
    arr = np.vstack([
        np.hstack([np.ones((points.shape[0], 1)), points / scale]),
        np.hstack([np.zeros((directions.shape[0], 1)), directions]),
    ])
    try:
        mat = cdd.matrix_from_array(arr, rep_type=cdd.RepType.GENERATOR)
        redundant = cdd.redundant_rows(mat)
    except (RuntimeError, ValueError, MemoryError) as exc:
        raise BackendError(f"cddlib failed pruning {points.shape[0]} generators in R^{n}: {exc!r}") from exc
    keep = np.ones(points.shape[0], dtype=bool)
    for i in redundant:
        if i < points.shape[0]:
            keep[i] = False
    return points[keep]


def recession_basis(rays: np.ndarray, lines: np.ndarray, tol: Tolerances = DEFAULT):
    """Split a recession cone ``cone(rays) + span(lines)`` into lineality and a pointed part.

    Returns
    -------
    L : ndarray, shape (l, n)
        Orthonormal basis of the lineality space: the lines plus the rays that lie in it.
    pointed : ndarray, shape (r', n)
        The remaining rays, projected onto the orthogonal complement of ``L``; their cone is pointed.
    """
    n = rays.shape[1]
    norm = np.linalg.norm(rays, axis=1)
    rays = rays[norm > tol.zero] / norm[norm > tol.zero, None]
    L = _orth(lines, tol) if lines.shape[0] else np.zeros((0, n))
    while True:  # each pass may find more lineality once the previous lines are quotiented out
        if rays.shape[0] and L.shape[0]:
            rays = rays - (rays @ L.T) @ L
            rays = rays[np.linalg.norm(rays, axis=1) > 1e-9]
        lin = ray_lineality(rays, tol) if rays.shape[0] else np.zeros(0, dtype=bool)
        if not np.any(lin):
            return L, rays
        L = _orth(np.vstack([L, rays[lin]]), tol)
        rays = rays[~lin]


def halfspaces_from_generators(gen: Generators, tol: Tolerances = DEFAULT) -> Polyhedron:
    """V-to-H conversion, returning a canonical polyhedron (facets only, no LP redundancy pass).

    The input is reduced before cdd sees it: lines and the lineality of the ray cone are
    quotiented out, and the remaining generators are expressed in coordinates of their affine
    hull, so cdd converts a full-dimensional pointed polyhedron (or nothing at all, when the set is
    an affine subspace).
    """
    cdd = _cdd()
    n = gen.points.shape[1]
    if gen.empty:
        return Polyhedron.empty_set(n)
    rays = gen.rays[np.linalg.norm(gen.rays, axis=1) > tol.zero] if gen.rays.shape[0] else gen.rays
    lines = gen.lines[np.linalg.norm(gen.lines, axis=1) > tol.zero] if gen.lines.shape[0] else gen.lines
    L, rays = recession_basis(rays, lines, tol)
    points = gen.points - (gen.points @ L.T) @ L if L.shape[0] else gen.points.copy()
    x0 = points[0]
    # Affine hull of what is left: x0 + span(points - x0, rays), orthogonal to L by construction.
    B = _orth(np.vstack([points - x0, rays]), tol)
    r = B.shape[0]
    eq_space = _complement(np.vstack([L, B]), n, tol)
    if r == 0:
        E, e = canonical_equalities(eq_space, eq_space @ x0, n, tol)
        return Polyhedron(np.zeros((0, n)), np.zeros(0), E, e)
    Y = (points - x0) @ B.T
    R = rays @ B.T
    if R.shape[0]:
        R = R / np.linalg.norm(R, axis=1)[:, None]
    scale = max(1.0, float(np.abs(Y).max()) if Y.size else 1.0)
    arr = np.vstack([np.hstack([np.ones((Y.shape[0], 1)), Y / scale]),
                     np.hstack([np.zeros((R.shape[0], 1)), R])])
    try:
        mat = cdd.matrix_from_array(arr, rep_type=cdd.RepType.GENERATOR)
        ineq = cdd.copy_inequalities(cdd.polyhedron_from_matrix(mat))
    except (RuntimeError, ValueError, MemoryError) as exc:
        raise BackendError(f"cddlib failed converting {arr.shape[0]} generators in R^{r} to halfspaces: {exc!r}") from exc
    H = np.array(ineq.array, dtype=float).reshape(-1, r + 1)
    if ineq.lin_set:
        raise BackendError("cddlib found an equality in a full-dimensional reduced polyhedron")
    b, G = H[:, 0] * scale, -H[:, 1:]  # rows: G y <= b (y unscaled)
    norm = np.linalg.norm(G, axis=1)
    keep = norm > 1e-9
    b, G, norm = b[keep], G[keep], norm[keep]
    G, b = G / norm[:, None], b / norm
    # Back to R^n: G (B (x - x0)) <= b  ->  (G B) x <= b + (G B) x0.
    Nn = G @ B
    dn = b + Nn @ x0
    Nn, dn = merge_duplicates(Nn, dn, tol)
    E, e = canonical_equalities(eq_space, eq_space @ x0, n, tol)
    order = np.lexsort(np.round(Nn, 9).T[::-1]) if Nn.shape[0] else np.zeros(0, dtype=int)
    return Polyhedron(Nn[order] if Nn.shape[0] else np.zeros((0, n)), dn[order] if Nn.shape[0] else np.zeros(0), E, e)


def _complement(M: np.ndarray, n: int, tol: Tolerances) -> np.ndarray:
    """Orthonormal basis (rows) of the orthogonal complement of the row space of M."""
    if M.shape[0] == 0:
        return np.eye(n)
    _, s, vt = np.linalg.svd(M, full_matrices=True)
    rank = int(np.sum(s > tol.rank * max(1.0, s[0]))) if s.size else 0
    return vt[rank:]
