r"""Facets of a Minkowski sum from its summands' edges, without forming the sum's points.

The block projection's image is a Minkowski sum ``S = S_1 + ... + S_b`` of small polyhedra
``S_i = conv(V_i) + cone(R_i)`` (one per contact, at most 3-dimensional in wrench space). For a
direction ``u`` the face of ``S`` it selects is the sum of the faces it selects on the summands,

.. math::

    F_S(u) = F_1(u) + \dots + F_b(u), \qquad F_i(u) = \arg\max_{x \in S_i} u \cdot x ,

so ``u`` is the normal of a facet of an ``r``-dimensional ``S`` exactly when ``u . rho <= 0`` on
every ray and the edges of the faces ``F_i(u)`` span ``r - 1`` dimensions. Every facet is therefore
a hyperplane spanned by ``r - 1`` independent *edge directions* of the summands (their edges and
rays), each lying in the face of its summand that the hyperplane's normal selects. This module
enumerates those hyperplanes, by a vectorised depth-first construction of the orthogonal
complements of growing direction subsets (one Householder reflection per added direction), tests
the ray and face conditions for all of them at once, and gives each facet its exact offset, the
support function ``h(u) = sum_i max_{v in V_i} u . v``. The sum's points (up to the product of the
summands' vertex counts) are never formed, and no convex hull is computed.

The cost is the number of ``(r - 1)``-subsets of the direction pool (36 directions and 376,992
subsets for twelve contacts of four constraints in 6-D), so :func:`minkowski_halfspaces` declines
(returns None) above a limit and the caller uses the hull-based conversion instead.
"""

from __future__ import annotations

import math

import numpy as np

from .doubledescription import Generators, _complement, _orth, polyhedron_from_reduced, recession_basis
from .polyhedron import merge_duplicates
from .tolerances import DEFAULT, Tolerances

__all__ = ["polyhedron_edges", "edges_span", "minkowski_halfspaces", "MINKOWSKI_SUBSET_LIMIT"]

#: Largest number of direction subsets :func:`minkowski_halfspaces` enumerates before declining.
MINKOWSKI_SUBSET_LIMIT = 30_000_000

#: Two unit directions of one summand whose cosine exceeds 1 minus this are one direction.
_PARALLEL = 1e-12

#: A direction whose sine to the span of those already chosen is at most this is dependent on them.
_INDEPENDENT = 1e-7

#: A support value within this of the maximum (coordinates scaled into the unit ball) is attained.
_ATTAINED = 1e-9

#: Parent subsets expanded at once on the last level: bounds the memory of one batch, and
#: keeps its arrays near cache size (2,048 ran the square peg's seat projections 1.5x faster than
#: 65,536).
_BATCH = 2_048

#: Rows of candidate normals tested against the summands' points at once (cache-sized).
_FACE_CHUNK = 2_048

#: Rounding error of a normal built through directions of sine s is about this over s.
_ROUNDING = 1e-14

#: Projected rays shorter than this are left out of the arc prefilter (a relaxation).
_SIGNIFICANT = 1e-3

#: The arc prefilter drops a plane only when its rays' largest angular gap is below pi by this
#: much, and lets a normal through when it is within this of the arc: far above the tolerances of
#: the exact test, which follows (u . rho <= eps with eps < 1e-6 means y . rho_hat <= 1e-3 for
#: rays of projected length above _SIGNIFICANT).
_ARC_MARGIN = 1e-2
_ARC_SLACK = 1e-2


def polyhedron_edges(N, d, E, e, gen: Generators, tol: Tolerances = DEFAULT) -> np.ndarray:
    """Pairs of the generator points of ``{x : N x <= d, E x = e}`` that span an edge.

    Two points span an edge (a face of dimension one more than the minimal faces) when the rows
    tight at both, with the equalities, have rank ``n - l - 1`` (``l``: number of lines).

    Parameters
    ----------
    N : ndarray, shape (m, n)
    d : ndarray, shape (m,)
    E : ndarray, shape (p, n)
    e : ndarray, shape (p,)
    gen : Generators
        The polyhedron's minimal generators (:func:`~pipeline.doubledescription.generators_from_halfspaces`).

    Returns
    -------
    ndarray of int, shape (k, 2)
        Indices into ``gen.points``.
    """
    pts = gen.points
    k, n = pts.shape
    if k < 2:
        return np.zeros((0, 2), dtype=int)
    norm = np.linalg.norm(N, axis=1)
    keep = norm > tol.zero
    Nn, dn = N[keep] / norm[keep, None], d[keep] / norm[keep]
    tight = np.abs(pts @ Nn.T - dn) <= tol.feasibility * np.maximum(1.0, np.abs(dn))
    target = n - (np.linalg.matrix_rank(gen.lines, tol.rank) if gen.lines.shape[0] else 0) - 1
    edges = []
    for a in range(k):
        for b in range(a + 1, k):
            rows = np.vstack([Nn[tight[a] & tight[b]], E])
            if (np.linalg.matrix_rank(rows, tol.rank) if rows.shape[0] else 0) == target:
                edges.append((a, b))
    return np.array(edges, dtype=int).reshape(-1, 2)


def edges_span(points: np.ndarray, edges: np.ndarray) -> bool:
    """Whether the edge directions span the differences of the points (a check on the edges found:
    a linear map preserves it, so it holds for the summand's image when it holds for the block).

    Parameters
    ----------
    points : ndarray, shape (k, n)
    edges : ndarray of int, shape (e, 2)
    """
    if points.shape[0] <= 1:
        return True
    if edges.shape[0] == 0:
        return False
    scale = max(1.0, float(np.abs(points).max()))
    return bool(np.linalg.matrix_rank((points[edges[:, 1]] - points[edges[:, 0]]) / scale, _INDEPENDENT)
                == np.linalg.matrix_rank((points - points[0]) / scale, _INDEPENDENT))


def _householder_complement(Q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Orthonormal bases of the parts of span(Q_k) orthogonal to ``sum_i w_ik Q_ik``.

    Arrays keep the K bases on their last axis, so that every operation runs over long
    contiguous rows.

    Parameters
    ----------
    Q : ndarray, shape (c, r, K)
        ``Q[:, :, k]``: orthonormal rows of basis k.
    w : ndarray, shape (c, K)
        Unit vectors in the bases' coordinates.

    Returns
    -------
    ndarray, shape (c - 1, r, K)
    """
    c = Q.shape[0]
    v = w.copy()
    v[0] += np.where(w[0] >= 0, 1.0, -1.0)
    # H Q with H = I - 2 v v^T / (v . v), which maps w to a multiple of e_1; its other rows.
    coef = v * (2.0 / (v * v).sum(axis=0))
    Qv = Q[0] * coef[0]
    for i in range(1, c):
        Qv += Q[i] * coef[i]
    out = np.empty((c - 1,) + Q.shape[1:])
    for i in range(1, c):
        np.subtract(Q[i], Qv * v[i], out=out[i - 1])
    return out


def _polar_arcs(Q: np.ndarray, rays: np.ndarray):
    """Where a plane meets the polar of the rays' cone, as a prefilter for its normals.

    For planes ``span(Q)`` the projected rays ``rho' = Q rho`` constrain the plane's normals
    ``u = Q^T y`` by ``y . rho' <= 0``. Angles are measured from the sum of the significant
    projected rays (length at least ``_SIGNIFICANT``). When they spread over more than ``pi`` by
    ``_ARC_MARGIN``, they surround the origin and no ``y`` passes; otherwise every passing ``y`` has
    ``y . a <= 0`` and ``y . b <= 0`` for the two extreme rays ``a``, ``b`` (unit). The test is a
    relaxation (a plane whose sum is near zero is let through without constraint): survivors
    still face the exact test.

    Parameters
    ----------
    Q : ndarray, shape (2, r, K)
        Orthonormal rows of K planes.
    rays : ndarray, shape (q, r)

    Returns
    -------
    alive : ndarray of bool, shape (K,)
    a, b : ndarray, shape (2, K)
        Extreme projected rays (zero where unconstrained).
    """
    K = Q.shape[2]
    a = np.zeros((2, K))
    b = np.zeros((2, K))
    if rays.shape[0] == 0 or K == 0:
        return np.ones(K, dtype=bool), a, b
    # Single precision suffices: the test only has to be right to within its margins (1e-2).
    # Layout (q, K): the rays along the first axis, every array contiguous.
    R32 = rays.astype(np.float32)
    px = R32 @ Q[0].astype(np.float32)
    py = R32 @ Q[1].astype(np.float32)
    sig = px * px
    sig += py * py
    sig = sig >= _SIGNIFICANT ** 2
    px *= sig
    py *= sig
    # Any positive combination of a pointed cone's rays lies inside it: the plain sum will do.
    mx, my = px.sum(axis=0), py.sum(axis=0)
    constrained = mx * mx + my * my >= _SIGNIFICANT ** 2
    cos = px * mx
    cos += py * my
    sin = py * mx
    sin -= px * my
    # A pseudo-angle, monotone in the angle from the sum over (-pi, pi] (signed zeros as in
    # arctan2), for argmin and argmax; left-out rays (zero here) get 0, the sum's own angle,
    # which changes neither extreme. In place: these arrays are the prefilter's whole cost.
    pseudo = np.abs(sin)
    pseudo += np.abs(cos)
    pseudo += 1e-30
    np.divide(cos, pseudo, out=pseudo)
    np.subtract(1.0, pseudo, out=pseudo)
    np.copysign(pseudo, sin, out=pseudo)
    pseudo *= sig
    # Back from the extreme pseudo-angles to angles and unit vectors, on K values only.
    lo, hi = _angle(pseudo.min(axis=0)), _angle(pseudo.max(axis=0))
    alive = ~constrained | (hi - lo <= np.pi + _ARC_MARGIN)
    mnorm = np.sqrt(mx * mx + my * my).astype(float)
    ux, uy = np.where(constrained, mx / np.maximum(mnorm, 1e-300), 0.0), np.where(constrained, my / np.maximum(mnorm, 1e-300), 0.0)
    for out, angle in ((a, lo), (b, hi)):
        c, s = np.cos(angle), np.sin(angle)
        out[0], out[1] = c * ux - s * uy, s * ux + c * uy
    return alive, a, b


def _angle(pseudo: np.ndarray) -> np.ndarray:
    """The angle in (-pi, pi] of :func:`_polar_arcs`'s pseudo-angle ``sign(s) (1 - c / (|s| + |c|))``."""
    p = pseudo.astype(float)
    c = 1.0 - np.abs(p)
    return np.copysign(np.arctan2(1.0 - np.abs(c), c), p)


def _hyperplanes(D: np.ndarray, rays: np.ndarray):
    """Normals of the hyperplanes spanned by ``r - 1`` independent rows of ``D``, polar to the rays.

    Subsets grow one direction at a time in increasing index order, each carrying an orthonormal
    basis of the complement of its span (one Householder reflection per added direction);
    dependent ones are dropped on the way. At ``r - 2`` directions the complement is a plane,
    whose normals are tested against the rays by :func:`_polar_arcs` before the last direction is
    added.

    Parameters
    ----------
    D : ndarray, shape (P, r)
        Unit directions.
    rays : ndarray, shape (q, r)
        Unit rays; a normal is kept with the sign that makes ``u . rho <= 0`` on all of them (both
        signs when it is orthogonal to all), and dropped when no sign does.

    Yields
    ------
    U : ndarray, shape (K, r)
        Unit normals.
    subsets : ndarray of int, shape (K, r - 1)
        The rows of ``D`` that span each.
    eps : ndarray, shape (K,)
        The tolerance of each normal's tests: ``_ATTAINED`` plus its rounding error, which grows
        as the smallest sine met while adding its directions shrinks.
    """
    P, r = D.shape
    subsets = np.zeros((1, 0), dtype=int)
    Q = np.eye(r)[:, :, None]  # (c, r, K): orthonormal rows spanning each subset's complement
    sine = np.ones(1)
    for level in range(r - 2):
        remaining = r - 1 - level
        last = subsets[:, -1] if level else np.full(subsets.shape[0], -1)
        parent, j = _children(last, np.maximum(P - remaining - last, 0))
        w = _coordinates(D, Q, parent, j)
        s = np.sqrt((w * w).sum(axis=0))
        ok = s > _INDEPENDENT
        parent, j, w, s = parent[ok], j[ok], w[:, ok] / s[ok], s[ok]
        Q = _householder_complement(np.take(Q, parent, axis=2), w)
        subsets = np.hstack([subsets[parent], j[:, None]])
        sine = np.minimum(sine[parent], s)
    alive, ea, eb = _polar_arcs(Q, rays)
    subsets, Q, sine, ea, eb = subsets[alive], Q[:, :, alive], sine[alive], ea[:, alive], eb[:, alive]
    last = subsets[:, -1] if r > 2 else np.full(subsets.shape[0], -1)
    counts = np.maximum(P - 1 - last, 0)
    for lo in range(0, subsets.shape[0], _BATCH):
        hi = min(lo + _BATCH, subsets.shape[0])
        parent, j = _children(last[lo:hi], counts[lo:hi])
        w = _coordinates(D, Q[:, :, lo:hi], parent, j)
        parent += lo
        s = np.sqrt((w * w).sum(axis=0))
        ok = s > _INDEPENDENT
        parent, j, s = parent[ok], j[ok], s[ok]
        y = np.stack([-w[1, ok], w[0, ok]]) / s  # (2, K): the plane's normals in its coordinates
        # The relaxed arc test on the plane's coordinates, then the exact test in R^r.
        ya = y[0] * ea[0, parent] + y[1] * ea[1, parent]
        yb = y[0] * eb[0, parent] + y[1] * eb[1, parent]
        plus = (ya <= _ARC_SLACK) & (yb <= _ARC_SLACK)
        minus = (ya >= -_ARC_SLACK) & (yb >= -_ARC_SLACK)
        s = np.concatenate([s[plus], s[minus]])
        y = np.hstack([y[:, plus], -y[:, minus]])
        parent = np.concatenate([parent[plus], parent[minus]])
        j = np.concatenate([j[plus], j[minus]])
        eps = _ATTAINED + _ROUNDING / np.minimum(sine[parent], s)
        U = (np.take(Q[0], parent, axis=1) * y[0] + np.take(Q[1], parent, axis=1) * y[1]).T
        if rays.shape[0]:
            keep = np.all(U @ rays.T <= eps[:, None], axis=1)
            U, parent, j, eps = U[keep], parent[keep], j[keep], eps[keep]
        yield U, np.hstack([subsets[parent], j[:, None]]), eps


def _coordinates(D: np.ndarray, Q: np.ndarray, parent: np.ndarray, j: np.ndarray) -> np.ndarray:
    """``Q_parent d_j``: direction ``j`` in basis ``parent``'s coordinates, for each pair.

    One BLAS product per basis row gives every direction in every basis, then the pairs are
    picked out.

    Parameters
    ----------
    D : ndarray, shape (P, r)
    Q : ndarray, shape (c, r, K)
    parent, j : ndarray of int, shape (n,)

    Returns
    -------
    ndarray, shape (c, n)
    """
    return np.stack([(D @ Q[i])[j, parent] for i in range(Q.shape[0])])


def _children(last: np.ndarray, counts: np.ndarray):
    """Each parent's children: the parent's index repeated, and the direction index after ``last``."""
    parent = np.repeat(np.arange(last.size), counts)
    start = np.cumsum(counts) - counts
    j = last[parent] + 1 + (np.arange(parent.size) - np.repeat(start, counts))
    return parent, j


def minkowski_halfspaces(summands, tol: Tolerances = DEFAULT, limit: int = MINKOWSKI_SUBSET_LIMIT,
                         recession=None):
    """Canonical H-representation of a Minkowski sum, from the summands' edges.

    Parameters
    ----------
    summands : sequence of (Generators, ndarray of int, shape (k, 2) or None)
        Each summand's generators in R^n and the pairs of its points that span its edges
        (:func:`polyhedron_edges`; extra pairs are harmless, missing edges are not: None, for
        edges that fail :func:`edges_span`, makes the function decline).
    tol : Tolerances
    limit : int
        Decline when the direction subsets to enumerate exceed this many.
    recession : (ndarray, ndarray), optional
        The sum's recession cone split by :func:`~pipeline.doubledescription.recession_basis`
        (lineality basis, pointed rays), when the caller has it already.

    Returns
    -------
    Polyhedron or None
        The sum as :func:`~pipeline.doubledescription.halfspaces_from_generators` would give it
        (unit normals, facets only, equalities for the affine hull; on near-degenerate input a
        valid, tight row through a face just short of a facet can remain, as the README's
        projection section says); None when declined (more subsets than ``limit``, or a sum of
        dimension below 2, which the hull-based conversion handles directly).
    """
    n = summands[0][0].points.shape[1]
    if recession is None:
        recession = recession_basis(np.vstack([g.rays for g, _ in summands]),
                                    np.vstack([g.lines for g, _ in summands]), tol)
    L, pointed = recession
    pts = [g.points - (g.points @ L.T) @ L if L.shape[0] else g.points for g, _ in summands]
    x0 = np.sum([p[0] for p in pts], axis=0)
    B = _orth(np.vstack([p - p[0] for p in pts] + [pointed]), tol)
    r = B.shape[0]
    if r < 2:
        return None
    Y = [(p - p[0]) @ B.T for p in pts]
    scale = max(1.0, max(float(np.abs(y).max()) for y in Y))
    Y = [y / scale for y in Y]
    R = pointed @ B.T
    if R.shape[0]:
        R = R / np.linalg.norm(R, axis=1)[:, None]
        R, _ = merge_duplicates(R, np.zeros(R.shape[0]), tol)
    # The direction pool: each summand's edge directions (parallel edges of one summand grouped:
    # the direction is in a face when any of them is) and the rays.
    directions, groups = [], []  # groups: per direction, the (point index a, point index b) pairs
    offset = np.cumsum([0] + [y.shape[0] for y in Y])
    for i, ((_, edges), y) in enumerate(zip(summands, Y)):
        if edges is None:
            return None  # the edges do not span this summand (see edges_span): leave it to the hull
        own = []
        for a, b in edges:
            v = y[b] - y[a]
            length = np.linalg.norm(v)
            if length <= _INDEPENDENT:
                continue
            v = v / length
            for k, u in enumerate(own):
                if abs(u @ v) >= 1.0 - _PARALLEL:
                    groups[len(directions) - len(own) + k].append((offset[i] + a, offset[i] + b))
                    break
            else:
                own.append(v)
                directions.append(v)
                groups.append([(offset[i] + a, offset[i] + b)])
    n_edge_dirs = len(directions)
    D = np.vstack(directions + [R]) if directions or R.shape[0] else np.zeros((0, r))
    if np.linalg.matrix_rank(D, _INDEPENDENT) < r:
        return None  # the edges do not span the sum's directions: leave it to the hull
    if math.comb(D.shape[0], r - 1) > limit:
        return None
    pairs = np.array([p for g in groups for p in g], dtype=int).reshape(-1, 2)
    group_starts = np.cumsum([0] + [len(g) for g in groups])[:-1]
    Yall = np.vstack(Y)
    owner = np.repeat(np.arange(len(Y)), [y.shape[0] for y in Y])
    starts = offset[:-1]
    found = []
    for U_all, sub_all, eps_all in _hyperplanes(D, R):
        # In chunks of rows: the (K, points) arrays of a large batch would not stay in cache.
        for lo in range(0, U_all.shape[0], _FACE_CHUNK):
            U, sub, eps = U_all[lo:lo + _FACE_CHUNK], sub_all[lo:lo + _FACE_CHUNK], eps_all[lo:lo + _FACE_CHUNK]
            vals = U @ Yall.T
            best = np.maximum.reduceat(vals, starts, axis=1)
            attained = vals >= best[:, owner] - eps[:, None]
            in_face = np.ones((U.shape[0], D.shape[0]), dtype=bool)
            if n_edge_dirs:
                both = attained[:, pairs[:, 0]] & attained[:, pairs[:, 1]]
                in_face[:, :n_edge_dirs] = np.logical_or.reduceat(both, group_starts, axis=1)
            found.append(U[np.all(np.take_along_axis(in_face, sub, axis=1), axis=1)])
    G = np.vstack(found) if found else np.zeros((0, r))
    if G.shape[0] == 0:
        return None
    # One hyperplane can be spanned by several subsets; identical ones go first, cheaply. The
    # offsets are the exact support values of the normals kept.
    keys = np.ascontiguousarray(np.round(G, 10) + 0.0).view(np.dtype((np.void, G.itemsize * r)))[:, 0]
    _, first = np.unique(keys, return_index=True)
    first.sort()
    G, _ = merge_duplicates(G[first], np.zeros(first.size), tol)
    b = sum((y @ G.T).max(axis=0) for y in Y) * scale
    return polyhedron_from_reduced(G, b, B, x0, _complement(np.vstack([L, B]), n, tol), tol, merge=False)
