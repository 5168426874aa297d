"""Conversions between H- and V-representations.

H-to-V (:func:`generators_from_halfspaces`) runs cddlib's double description (pycddlib-standalone,
module ``cdd``). cddlib works in floating point here, with a compiled-in zero tolerance of 1e-7,
and has known failure modes on degenerate input (``../shared/reference/NOTES.md``), so every call
is conditioned: rows are scaled to unit normals and all-zero rows never reach cdd.

V-to-H (:func:`halfspaces_from_generators`) and extreme-point pruning (:func:`prune_points`) do
not use cdd: measured on contact problems, float cddlib dropped facets that contain several ray
directions exactly. They reduce the generators to a full-dimensional pointed polyhedron (lines and
the ray cone's lineality quotiented out, coordinates of the affine hull), homogenise it into a
pointed cone, slice the cone into a polytope, take candidate facets from joggled qhull
(scipy.spatial) and rebuild each from the exact generators incident to it. The whole-space and affine-subspace cases never reach a backend. Backend
errors are re-raised as :class:`~pipeline.errors.BackendError`.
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
    "polyhedron_from_reduced",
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
    lin = set(np.flatnonzero(is_eq).tolist())
    try:
        gen = _cdd_generators(cdd, array, lin)
    except RuntimeError as exc:
        if "inconsisten" not in str(exc):
            raise BackendError(f"cddlib failed converting {rows.shape[0]} halfspaces in R^{n} to generators: "
                               f"{exc!r}") from exc
        # cddlib's floating-point run met a numerical inconsistency (nearly coincident input:
        # this build has no exact arithmetic): the same input at 12 significant digits, on which
        # the near-coincidences become exact ones, once.
        try:
            gen = _cdd_generators(cdd, np.array([[float(f"{x:.12g}") for x in r] for r in array]), lin)
        except (RuntimeError, ValueError, MemoryError) as exc2:
            raise BackendError(f"cddlib failed converting {rows.shape[0]} halfspaces in R^{n} to generators: "
                               f"{exc!r} (and at 12 digits: {exc2!r})") from exc2
    except (ValueError, MemoryError) as exc:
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


def _cdd_generators(cdd, array, lin_set):
    mat = cdd.matrix_from_array(array, lin_set=lin_set, rep_type=cdd.RepType.INEQUALITY)
    return cdd.copy_generators(cdd.polyhedron_from_matrix(mat))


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
    # A direction h with h . r > 0 for every ray proves the cone pointed (a vanishing combination
    # lam would give 0 = h . (R^T lam) > 0): the rays' mean direction usually is one.
    h = R.sum(axis=0)
    if (R @ h).min() > 1e-6 * max(np.linalg.norm(h), 1e-300):
        return np.zeros(r, dtype=bool)
    res = solve_lp(-np.ones(r), None, None, R.T, np.zeros(R.shape[1]), [(0.0, 1.0)] * r)
    if not res.optimal:
        raise BackendError("LP for the lineality of a cone failed")
    return res.x > 1e-7


#: Smallest cosine between the slicing direction and a generator accepted without the LP.
_SLICE_ANGLE = 0.2


def _homogenized_slice(Y: np.ndarray, R: np.ndarray, tol: Tolerances):
    """Slice ``cone({(1, y)} u {(0, r)})`` by a hyperplane ``h . z = 1`` into a polytope.

    For a pointed polyhedron ``conv(Y) + cone(R)`` the homogenised cone is pointed, so some ``h``
    has ``h . g > 0`` on every generator ``g``; then ``g / (h . g)`` are points of a polytope ``K``
    whose vertices are the extreme generators and whose facets are the cone's facets.

    Returns
    -------
    K : ndarray, shape (k, r)
        Coordinates of the sliced generators in an orthonormal basis ``W`` of ``h^perp``.
    h : ndarray, shape (r + 1,)
    W : ndarray, shape (r + 1, r)
    """
    r = Y.shape[1]
    G = np.vstack([np.hstack([np.ones((Y.shape[0], 1)), Y]), np.hstack([np.zeros((R.shape[0], 1)), R])])
    Gn = G / np.linalg.norm(G, axis=1)[:, None]
    # The generators' mean direction when every generator is at least _SLICE_ANGLE from its
    # hyperplane; otherwise the best-centred one, by LP: max s  s.t.  Gn h >= s,  -1 <= h <= 1.
    h = Gn.sum(axis=0)
    h = h / max(np.linalg.norm(h), 1e-300)
    if (Gn @ h).min() < _SLICE_ANGLE:
        c = np.zeros(r + 2)
        c[-1] = -1.0
        A_ub = np.hstack([-Gn, np.ones((Gn.shape[0], 1))])
        res = solve_lp(c, A_ub, np.zeros(Gn.shape[0]), bounds=[(-1.0, 1.0)] * (r + 1) + [(None, 1.0)])
        if not res.optimal or res.x[-1] <= tol.zero:
            raise BackendError("the generators do not span a pointed cone (no slicing hyperplane)")
        h = res.x[:-1]
        h = h / np.linalg.norm(h)
    _, _, vt = np.linalg.svd(h[None, :])
    W = vt[1:].T
    K = (G / (G @ h)[:, None]) @ W
    return K, h, W


#: Distance (in the unit-scaled coordinates of :func:`_polished_facets`) within which a generator
#: counts as lying on a facet.
_INCIDENCE = 1e-9


def _slice_facets(K: np.ndarray) -> np.ndarray:
    """Facet equations ``[a, b]`` (``a . k + b <= 0``, unit ``a``) of ``conv(K)``, full-dimensional.

    Joggled qhull (``QJ``: the input randomly perturbed, so no facet merging, which raised topology
    errors on Minkowski sums) triangulates the boundary. Each simplex's hyperplane is recomputed
    through the same vertices in the unperturbed coordinates and kept when those vertices are
    affinely independent and the hyperplane supports every point within ``_INCIDENCE``. A simplex
    that misses by at most 1e-6 (a hyperplane through a small simplex is inaccurate far from it) is
    refitted through every point near it and tested again. Offsets are the exact support values.

    Works best on vertex sets: many interior points close to the boundary (as in a lifted
    double description's mapped points) let qhull's perturbation produce slivers only, and facets
    can be missed; callers prune such input first (:func:`prune_points_lp`).
    """
    from scipy.spatial import ConvexHull, QhullError

    k, r = K.shape
    if r == 1:
        return np.array([[1.0, -K[:, 0].max()], [-1.0, K[:, 0].min()]])
    try:
        hull = ConvexHull(K, qhull_options="QJ")
    except QhullError as exc:
        raise BackendError(f"qhull failed on {k} points in R^{r}: {str(exc).splitlines()[0]}") from exc
    S = K[hull.simplices]  # (F, r, r): r vertices per facet simplex
    D = S[:, 1:, :] - S[:, :1, :]  # (F, r-1, r)
    _, sv, vt = np.linalg.svd(D, full_matrices=True)
    indep = sv[:, -1] > 1e-7 * np.maximum(sv[:, 0], 1e-300)
    a = vt[indep, -1, :]
    b = -np.einsum("fi,fi->f", a, S[indep, 0, :])
    flip = a @ K.mean(axis=0) + b > 0
    a[flip], b[flip] = -a[flip], -b[flip]
    a, b = merge_duplicates(a, b, Tolerances(duplicate=1e-10))
    excess = (K @ a.T + b).max(axis=0)
    valid = excess <= _INCIDENCE
    refit = []
    for j in np.flatnonzero(~valid & (excess <= 1e-6)):
        near = K[np.abs(K @ a[j] + b[j]) <= 1e-6]
        centre = near.mean(axis=0)
        _, svj, vtj = np.linalg.svd(near - centre)
        if near.shape[0] < r or svj[r - 2] <= 1e-7 * max(svj[0], 1e-300):
            continue
        g = vtj[r - 1] if vtj[r - 1] @ a[j] >= 0 else -vtj[r - 1]
        if (K @ g).max() - centre @ g <= _INCIDENCE:
            refit.append(g)
    a = np.vstack([a[valid], np.array(refit).reshape(-1, r)])
    b = -(K @ a.T).max(axis=0)
    return np.hstack([a, b[:, None]])


def _polished_facets(Y: np.ndarray, R: np.ndarray, tol: Tolerances):
    """Facets of ``conv(Y) + cone(R)`` (full-dimensional, pointed, ``|Y| <= 1``).

    Returns
    -------
    G : ndarray, shape (f, r)
        Unit facet normals, ``G y <= b``; ``b`` is recomputed as the exact support over ``Y``.
    b : ndarray, shape (f,)
    """
    K, h, W = _homogenized_slice(Y, R, tol)
    eqs = _slice_facets(K)
    # A facet a . k + b <= 0 of the slice is the cone facet phi . z <= 0 with phi = W a + b h, and
    # with z = (1, y): phi_y . y <= -phi_0. phi_y ~ 0 is the facet t >= 0 at infinity.
    phi = eqs[:, :-1] @ W.T + eqs[:, -1:] * h[None, :]
    G = phi[:, 1:]
    norm = np.linalg.norm(G, axis=1)
    keep = norm > 1e-9 * np.linalg.norm(phi, axis=1)
    G = G[keep] / norm[keep, None]
    if G.shape[0] == 0:
        raise BackendError("no facet found for a full-dimensional pointed polyhedron")
    b = (Y @ G.T).max(axis=0)
    G, b = merge_duplicates(G, b, tol)
    b = (Y @ G.T).max(axis=0)  # merged rows keep the exact support of their normal
    return G, b


def prune_points_lp(points: np.ndarray, directions: np.ndarray, tol: Tolerances = DEFAULT) -> np.ndarray:
    """Drop points that lie in ``conv(other points) + cone(directions)``, one LP per point.

    Slower than :func:`prune_points` but indifferent to degeneracy; used on inputs with many
    interior points (a lifted double description's mapped vertices), where the hull-based test is
    fragile. Points are tested in order and removed as soon as found redundant.

    Parameters
    ----------
    points : ndarray, shape (k, n)
    directions : ndarray, shape (r, n)
        Rays and lines (give a line as two opposite rays).
    """
    points = np.unique(np.round(points, 12), axis=0)
    k = points.shape[0]
    if k <= 1:
        return points
    scale = max(1.0, float(np.abs(points).max()))
    P = points / scale
    Rd = directions / np.maximum(np.linalg.norm(directions, axis=1), 1e-300)[:, None] if directions.shape[0] else directions
    alive = np.ones(k, dtype=bool)
    for i in range(k):
        alive[i] = False
        others = P[alive]
        # p_i = others^T lam + Rd^T mu, lam >= 0, sum lam = 1, mu >= 0
        A_eq = np.vstack([np.hstack([others.T, Rd.T]), np.hstack([np.ones(others.shape[0]), np.zeros(Rd.shape[0])])])
        b_eq = np.concatenate([P[i], [1.0]])
        try:
            res = solve_lp(np.zeros(A_eq.shape[1]), None, None, A_eq, b_eq, [(0.0, None)] * A_eq.shape[1])
            redundant = res.optimal
        except BackendError:
            redundant = False  # keeping a point is never wrong, only slower
        alive[i] = not redundant
    return points[alive]


def prune_points(points: np.ndarray, directions: np.ndarray, tol: Tolerances = DEFAULT) -> np.ndarray:
    """Drop points that are not extreme in ``conv(points) + cone(directions)``.

    Parameters
    ----------
    points : ndarray, shape (k, n)
        Expressed in coordinates where the set is pointed (lines already quotiented out).
    directions : ndarray, shape (r, n)
        Rays of the (pointed) recession cone.

    Returns
    -------
    ndarray, shape (k', n)
        The vertices of joggled qhull on the homogenised slice: a superset of the true vertices
        (points on faces may survive the perturbation, which only costs time later), missing a
        true vertex only when it lies within the perturbation (about 1e-11 of the scaled
        coordinates) of the hull of the others.
    """
    points = np.unique(np.round(points, 12), axis=0)
    if points.shape[0] <= 1:
        return points
    x0 = points[0]
    B = _orth(np.vstack([points - x0, directions]), tol)
    if B.shape[0] == 0:
        return points[:1]
    Y = (points - x0) @ B.T
    scale = max(1.0, float(np.abs(Y).max()))
    R = directions @ B.T
    R = R[np.linalg.norm(R, axis=1) > tol.zero]
    R = R / np.linalg.norm(R, axis=1)[:, None] if R.shape[0] else R
    K, _, _ = _homogenized_slice(Y / scale, R, tol)
    if K.shape[1] == 1:
        keep = np.unique([int(np.argmin(K[:, 0])), int(np.argmax(K[:, 0]))])
    else:
        from scipy.spatial import ConvexHull, QhullError

        try:
            keep = ConvexHull(K, qhull_options="QJ").vertices
        except QhullError as exc:
            raise BackendError(f"qhull failed on {K.shape[0]} points in R^{K.shape[1]}: {str(exc).splitlines()[0]}") from exc
    keep = np.sort(keep[keep < points.shape[0]])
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

    Lines and the lineality of the ray cone are quotiented out and the remaining generators are
    expressed in coordinates of their affine hull; the full-dimensional pointed polyhedron left is
    homogenised, sliced into a polytope (:func:`_homogenized_slice`) and handed to joggled qhull;
    every facet is then rebuilt from the exact generators (:func:`_polished_facets`). An affine
    subspace needs no conversion at all.
    """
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
    G, b = _polished_facets(Y / scale, R, tol)
    return polyhedron_from_reduced(G, b * scale, B, x0, eq_space, tol)


def polyhedron_from_reduced(G: np.ndarray, b: np.ndarray, B: np.ndarray, x0: np.ndarray, eq_space: np.ndarray,
                            tol: Tolerances = DEFAULT, *, merge: bool = True) -> Polyhedron:
    """The canonical polyhedron of facets ``G y <= b`` given in affine-hull coordinates.

    Parameters
    ----------
    G : ndarray, shape (f, r)
        Unit facet normals in the coordinates ``y = B (x - x0)``.
    b : ndarray, shape (f,)
    B : ndarray, shape (r, n)
        Orthonormal rows spanning the directions of the affine hull.
    x0 : ndarray, shape (n,)
        A point of the affine hull.
    eq_space : ndarray, shape (n - r - l, n)
        Orthonormal rows of the directions the set does not extend in (neither ``B`` nor lines).
    merge : bool
        Merge duplicate rows (callers that merged them in the coordinates ``y`` already skip it).
    """
    n = B.shape[1]
    # Back to R^n: G (B (x - x0)) <= b  ->  (G B) x <= b + (G B) x0.
    Nn = G @ B
    dn = b + Nn @ x0
    if merge:
        Nn, dn = merge_duplicates(Nn, dn, tol)
    E, e = canonical_equalities(eq_space, eq_space @ x0, n, tol)
    order = np.lexsort(np.round(Nn, 9).T[::-1]) if Nn.shape[0] else np.zeros(0, dtype=int)
    return Polyhedron.trusted(Nn[order] if Nn.shape[0] else np.zeros((0, n)), dn[order] if Nn.shape[0] else np.zeros(0),
                              E, e)


def _complement(M: np.ndarray, n: int, tol: Tolerances) -> np.ndarray:
    """Orthonormal basis (rows) of the orthogonal complement of the row space of M."""
    if M.shape[0] == 0:
        return np.eye(n)
    _, s, vt = np.linalg.svd(M, full_matrices=True)
    rank = int(np.sum(s > tol.rank * max(1.0, s[0]))) if s.size else 0
    return vt[rank:]
