r"""Images of polyhedra under linear maps (paper section 3), exact in every case.

Given ``P = {x in R^n1 : N x <= d [, E x = e]}`` and ``A`` of shape (n2, n1), :func:`project`
returns the image ``A P`` in the canonical H-representation of :class:`~pipeline.polyhedron.Polyhedron`
(unit normals, no duplicate or redundant rows, equalities for the affine hull of a
lower-dimensional image, ``empty=True`` for an empty input). The methods:

``"ktuple"``
    The paper's halfspace intersection projection procedure, vectorised over all k-tuples
    (``k = n1 - n2 + 1``): independence of the tuple's normals, an orthonormal basis ``u`` of the
    tuple's affine space by Gram-Schmidt completed with the standard axes at the greatest angle
    (the paper's GS), independence of ``A u`` and the normal ``n'`` (the paper's PERP, also by
    Gram-Schmidt), the sample point ``p`` and the theorem 2 side test on the vectors ``v_i``;
    then LP redundancy removal. The procedure is exact only when the input is nonempty and
    full-dimensional, has at least k rows, ``A`` has full row rank and
    the lineality space of ``P`` meets the kernel of ``A`` only at 0 (see :func:`ktuple_exactness`
    for why); otherwise it raises :class:`~pipeline.errors.ProjectionError` saying which
    condition fails, never a wrong answer.
``"dd"``
    Double description in the lifted space: cddlib's H-to-V in R^n1, the generators mapped by
    ``A``, the mapped points pruned to the image's vertices by LP, then the V-to-H of
    :mod:`pipeline.doubledescription` in R^n2. The referee: exact up to floating point for every
    input, but the lifted vertex count grows as the product of the per-contact vertex counts.
``"block"``
    For separable constraints (every row involves the variables of one block only, as contact
    force constraints do), ``A P`` is the Minkowski sum of the blocks' images. Each block is
    converted to generators (and edges) in its own low dimension, and the sum's facets come
    straight from the blocks' edge directions (:mod:`pipeline.minkowski`), with no point of the
    sum formed and no hull. When that enumeration would be too large, the generator sums are
    pruned to extreme points after every block and only the final sum is converted to halfspaces
    in R^n2 (the hull route). Nothing is lifted to R^n1.
``"auto"``
    ``"block"`` when the input splits into two or more blocks, ``"dd"`` otherwise.

The mathematics:

.. math::

    A P = \{ A x : N x \le d,\ E x = e \}, \qquad
    A (P_1 \times \dots \times P_b) = A_1 P_1 \oplus \dots \oplus A_b P_b .
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .doubledescription import (
    Generators,
    generators_from_halfspaces,
    halfspaces_from_generators,
    prune_points,
    prune_points_lp,
    recession_basis,
)
from .errors import InputError, ProjectionError
from .lp import solve_lp
from .minkowski import MINKOWSKI_SUBSET_LIMIT, edges_span, minkowski_halfspaces, polyhedron_edges
from .polyhedron import Polyhedron, check_matrix, check_vector, merge_duplicates
from .tolerances import DEFAULT, Tolerances

__all__ = [
    "ProjectionResult",
    "project",
    "ktuple_candidates",
    "ktuple_exactness",
    "separable_blocks",
    "verify_projection",
    "METHODS",
]

METHODS = ("auto", "ktuple", "dd", "block")


@dataclass(frozen=True)
class ProjectionResult:
    """Image of a polyhedron and how it was computed.

    Attributes
    ----------
    region : Polyhedron
        The image, in canonical form.
    stats : dict
        ``method`` (the one that ran), ``seconds``, and per-method counters: for ``"ktuple"`` the
        paper's ``tuples``, ``independent``, ``boundary``, ``distinct``, plus ``irredundant``; for
        ``"dd"`` the lifted ``points``, ``rays``, ``lines``; for ``"block"`` the ``blocks`` and the
        ``points`` kept after pruning.
    """

    region: Polyhedron
    stats: dict = field(default_factory=dict)


# ---------------------------------------------------------------------- input handling
def _as_polyhedron(N, d) -> Polyhedron:
    if isinstance(N, Polyhedron):
        return N
    N = check_matrix(N, "N")
    d = check_vector(d, "d", size=N.shape[0])
    zero = np.flatnonzero(np.all(N == 0.0, axis=1))
    if zero.size:
        raise InputError(f"N row {int(zero[0])} is all zeros (a constraint 0 <= {d[zero[0]]:g} constrains nothing)")
    return Polyhedron(N, d)


def _check_map(A, n1: int) -> np.ndarray:
    A = check_matrix(A, "A")
    if A.shape[1] != n1:
        raise InputError(f"A must have {n1} columns (the dimension of the polyhedron); got shape {A.shape}")
    if A.shape[0] == 0:
        raise InputError(f"A must have at least one row; got shape {A.shape}")
    return A


def project(N, d=None, A=None, method: str = "auto", tol: Tolerances = DEFAULT) -> ProjectionResult:
    """Image ``{A x : N x <= d}`` of a polyhedron under a linear map.

    Parameters
    ----------
    N : array-like, shape (m, n1), or Polyhedron
        Constraint normals; or a :class:`Polyhedron` (then the second argument is ``A``).
    d : array-like, shape (m,)
        Constraint offsets.
    A : array-like, shape (n2, n1)
        The linear map (for contact forces: the quasi-statics matrix).
    method : {"auto", "ktuple", "dd", "block"}
    tol : Tolerances

    Returns
    -------
    ProjectionResult

    Raises
    ------
    InputError
        Shapes that do not match, non-finite entries, all-zero rows, an unknown method.
    ProjectionError
        ``method="ktuple"`` on an input where the procedure is not exact; ``method="block"`` on an
        input that is not separable.
    """
    if isinstance(N, Polyhedron) and A is None:
        P, A = N, d
    else:
        if d is None:
            raise InputError("d (the constraint offsets) is required when N is an array")
        P = _as_polyhedron(N, d)
    if A is None:
        raise InputError("A (the linear map) is required")
    A = _check_map(A, P.dim)
    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    start = time.perf_counter()
    blocks = None
    if method == "auto":
        blocks = separable_blocks(P, tol)
        method = "block" if len(blocks) >= 2 else "dd"
    if method == "dd":
        region, stats = _project_dd(P, A, tol)
    elif method == "block":
        region, stats = _project_block(P, A, tol, blocks)
    else:
        region, stats = _project_ktuple(P, A, tol)
    stats = {"method": method, **stats, "seconds": time.perf_counter() - start}
    return ProjectionResult(region, stats)


# ---------------------------------------------------------------------- double description
def _project_dd(P: Polyhedron, A: np.ndarray, tol: Tolerances):
    n2 = A.shape[0]
    if P.empty:
        return Polyhedron.empty_set(n2), {"points": 0, "rays": 0, "lines": 0}
    gen = generators_from_halfspaces(P.normals, P.offsets, P.eq_normals, P.eq_offsets, tol)
    stats = {"points": gen.points.shape[0], "rays": gen.rays.shape[0], "lines": gen.lines.shape[0]}
    image = gen.mapped(A)
    # Most mapped vertices are interior to the image; drop them by LP (robust to degeneracy)
    # before the facet computation, which is at its best on vertex sets.
    L, pointed = recession_basis(image.rays, image.lines, tol)
    pts = image.points - (image.points @ L.T) @ L if L.shape[0] else image.points
    pts = prune_points_lp(pts, np.vstack([pointed, L, -L]), tol)
    stats["image_points"] = int(pts.shape[0])
    return halfspaces_from_generators(Generators(pts, pointed, L), tol), stats


# ---------------------------------------------------------------------- block (Minkowski sum)
def separable_blocks(P: Polyhedron, tol: Tolerances = DEFAULT):
    """Split the variables of ``P`` into independent blocks.

    Returns
    -------
    list of (cols, rows, eq_rows)
        ``cols``: variable indices of the block; ``rows`` and ``eq_rows``: the inequality and
        equality rows that involve only those variables. A variable that no row involves forms a
        block of its own with no rows (it is free).
    """
    n = P.dim
    M = np.vstack([P.normals, P.eq_normals])
    m = M.shape[0]
    scale = np.abs(M).max(axis=1, keepdims=True) if m else np.ones((0, 1))
    r, c = np.nonzero(np.abs(M) > tol.zero * scale)
    # Union-find over the variables, joined through the rows they share (the programs are small).
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    first = {}
    for row, col in zip(r.tolist(), c.tolist()):
        if row in first:
            a, b = find(first[row]), find(col)
            if a != b:
                parent[max(a, b)] = min(a, b)
        else:
            first[row] = col
    label = np.array([find(i) for i in range(n)], dtype=int)
    row_label = np.full(m, -1)
    for row, col in first.items():
        row_label[row] = label[col]
    blocks = []
    n_ineq = P.normals.shape[0]
    for lab in np.unique(label):
        cols = np.flatnonzero(label == lab)
        rows = np.flatnonzero(row_label == lab)
        blocks.append((cols, rows[rows < n_ineq], rows[rows >= n_ineq] - n_ineq))
    return blocks


#: H-to-V results of per-contact blocks, keyed by their rows: a contact appears in many of a
#: critical point's combinations.
_BLOCK_GENERATORS: dict = {}


def _block_generators(N, d, E, e, tol: Tolerances):
    """The block's generators and the pairs of its points that span edges (cached)."""
    key = (N.shape, N.tobytes(), d.tobytes(), E.shape, E.tobytes(), e.tobytes(), tol)
    entry = _BLOCK_GENERATORS.get(key)
    if entry is None:
        if len(_BLOCK_GENERATORS) > 4096:
            _BLOCK_GENERATORS.clear()
        gen = generators_from_halfspaces(N, d, E, e, tol)
        edges = polyhedron_edges(N, d, E, e, gen, tol)
        entry = _BLOCK_GENERATORS[key] = (gen, edges if edges_span(gen.points, edges) else None)
    return entry


#: Intermediate Minkowski sums with more points than this are pruned to their extreme points.
_PRUNE_ABOVE = 48

#: The hull route refuses (ProjectionError) a partial sum of more points than this: beyond it
#: the pruning's hulls in wrench space outgrow memory (twelve five-row contacts passed 16 GB).
_HULL_POINT_LIMIT = 2_000_000


def _project_block(P: Polyhedron, A: np.ndarray, tol: Tolerances, blocks=None, facets: str = "auto"):
    """The block method; ``facets`` picks the sum's V-to-H: "edges" (:mod:`pipeline.minkowski`,
    falling back to the hull when it declines), "hull" (point sums and qhull) or "auto" (edges)."""
    n2 = A.shape[0]
    blocks = separable_blocks(P, tol) if blocks is None else blocks
    if P.empty:
        return Polyhedron.empty_set(n2), {"blocks": len(blocks), "points": 0}
    images, summands = [], []
    for cols, rows, eq_rows in blocks:
        if rows.size == 0 and eq_rows.size == 0:
            gen = Generators(np.zeros((1, cols.size)), np.zeros((0, cols.size)), np.eye(cols.size))
            edges = np.zeros((0, 2), dtype=int)
        else:
            gen, edges = _block_generators(
                np.ascontiguousarray(P.normals[np.ix_(rows, cols)]), np.ascontiguousarray(P.offsets[rows]),
                np.ascontiguousarray(P.eq_normals[np.ix_(eq_rows, cols)]), np.ascontiguousarray(P.eq_offsets[eq_rows]),
                tol,
            )
        if gen.empty:
            return Polyhedron.empty_set(n2), {"blocks": len(blocks), "points": 0}
        images.append(gen.mapped(A[:, cols]))
        summands.append((images[-1], edges))
    rays = np.vstack([g.rays for g in images])
    lines = np.vstack([g.lines for g in images])
    L, pointed = recession_basis(rays, lines, tol)
    if facets in ("auto", "edges"):
        region = minkowski_halfspaces(summands, tol, recession=(L, pointed))
        if region is not None:
            return region, {"blocks": len(blocks), "facets": "edges"}
    # Minkowski sum of the point sets, pruned to extreme points of (sum + recession cone) after each
    # block: a point that is not extreme in a partial sum plus the full cone cannot become extreme.
    # Intermediate sums are pruned only when large; the last always is, since qhull's facets are
    # most reliable on vertex sets (see doubledescription._slice_facets).
    images.sort(key=lambda g: g.points.shape[0])
    total = None
    for k, g in enumerate(images):
        pts = g.points - (g.points @ L.T) @ L if L.shape[0] else g.points
        if total is not None and total.shape[0] * pts.shape[0] > _HULL_POINT_LIMIT:
            raise ProjectionError(
                f"the block projection's sum is too large for the hull route: {total.shape[0]} extreme points "
                f"after {k} of {len(images)} contacts, times {pts.shape[0]} (limit {_HULL_POINT_LIMIT:,} points)"
                + ("" if facets == "hull" else
                   f", and the edge enumeration declined (more than {MINKOWSKI_SUBSET_LIMIT:,} direction subsets)")
                + "; split the contacts or use fewer constraints per contact")
        total = pts if total is None else (total[:, None, :] + pts[None, :, :]).reshape(-1, n2)
        if total.shape[0] > 1 and (total.shape[0] > _PRUNE_ABOVE or k == len(images) - 1):
            total = prune_points(total, pointed, tol)
    region = halfspaces_from_generators(Generators(total, pointed, L), tol)
    return region, {"blocks": len(blocks), "facets": "hull", "points": int(total.shape[0])}


# ---------------------------------------------------------------------- the paper's k-tuples
def ktuple_exactness(P: Polyhedron, A: np.ndarray, tol: Tolerances = DEFAULT) -> str | None:
    """Why the k-tuple procedure cannot give the exact image of ``P`` under ``A``, or None.

    The procedure finds every facet of ``A P`` when ``P`` is nonempty and full-dimensional,
    has at least ``k = n1 - n2 + 1`` rows, ``A`` has rank ``n2`` and the lineality space ``L`` of
    ``P`` meets ``ker A`` only at 0. Sketch: a facet ``F'`` of ``A P`` has a preimage face ``F``;
    among the faces ``G`` of ``F`` with ``dim A G = n2 - 1`` take a minimal one. If
    ``dim G > n2 - 1``, each fibre ``G ∩ A^-1(y)`` is a polyhedron of positive dimension whose
    lineality lies in ``L ∩ ker A = {0}``, so it has a vertex on a proper face of ``G``; finitely
    many proper faces would then cover the (n2-1)-dimensional ``A G``, and one of them would
    contradict minimality. So ``dim G = n2 - 1``: ``G`` lies on ``k`` hyperplanes with independent
    normals, ``A u`` is independent, and by Farkas and Caratheodory some ``k`` of the rows active at
    ``G`` pass the theorem 2 side test. Without these conditions facets can be missed (NOTES.md:
    ``x1 <= 0`` in R^3 onto ``x1``).
    """
    n1, n2 = P.dim, A.shape[0]
    k = n1 - n2 + 1
    if n2 > n1:
        return f"the k-tuple procedure needs n2 <= n1 (a projection to a lower dimension); got n1={n1}, n2={n2}"
    if P.empty or P.is_empty(tol):
        return "the input polyhedron is empty"
    if P.normals.shape[0] < k:
        return f"the input has {P.normals.shape[0]} halfspaces, fewer than k = n1 - n2 + 1 = {k}"
    if P.eq_normals.shape[0] or P.with_implicit_equalities(tol).eq_normals.shape[0]:
        return "the input polyhedron is lower-dimensional (it has equalities, stated or implicit)"
    s = np.linalg.svd(A, compute_uv=False)
    if int(np.sum(s > tol.rank * max(1.0, s[0]))) < n2:
        return f"A has rank below {n2}, so the image is lower-dimensional"
    N = P.normals / np.linalg.norm(P.normals, axis=1)[:, None]
    _, sn, vt = np.linalg.svd(N)
    rank = int(np.sum(sn > tol.rank * max(1.0, sn[0])))
    Z = vt[rank:].T  # lineality space of P
    if Z.shape[1]:
        AZ = A @ Z
        sz = np.linalg.svd(AZ, compute_uv=False)
        if int(np.sum(sz > tol.rank * max(1.0, np.abs(A).max()))) < Z.shape[1]:
            return "the lineality space of the input meets the kernel of A, so facets of the image need not be images of (n2-1)-faces"
    return None


def _tuple_chunks(m: int, k: int, chunk: int):
    it = itertools.combinations(range(m), k)
    while True:
        block = np.fromiter(itertools.chain.from_iterable(itertools.islice(it, chunk)), dtype=np.intp)
        if block.size == 0:
            return
        yield block.reshape(-1, k)


def ktuple_candidates(N, d, A, tol: Tolerances = DEFAULT, *, vectorized: bool = True, chunk: int = 8192):
    """Run the paper's halfspace intersection projection procedure and return its raw output.

    Every returned halfspace contains the image (theorem 2); the list may be incomplete and
    redundant where :func:`ktuple_exactness` says the procedure does not apply.

    Parameters
    ----------
    N : ndarray, shape (m1, n1)
    d : ndarray, shape (m1,)
    A : ndarray, shape (n2, n1)
    vectorized : bool
        True: batched numpy linear algebra over chunks of tuples. False: a plain per-tuple Python
        loop over the same steps (the benchmark's baseline).

    Returns
    -------
    normals : ndarray, shape (c, n2)
        Unit normals of the candidate halfspaces ``normals @ w <= offsets``, one per boundary tuple.
    offsets : ndarray, shape (c,)
    counters : dict
        ``tuples`` (all k-tuples), ``independent`` (tuples with independent normals),
        ``image_independent`` (of those, with independent ``A u``), ``boundary`` (passing the side
        test).
    """
    N = np.asarray(N, dtype=float)
    d = np.asarray(d, dtype=float)
    A = np.asarray(A, dtype=float)
    m1, n1 = N.shape
    n2 = A.shape[0]
    k = n1 - n2 + 1
    scale = np.linalg.norm(N, axis=1)
    N, d = N / scale[:, None], d / scale
    counters = {"tuples": math.comb(m1, k) if 0 < k <= m1 else 0, "independent": 0, "image_independent": 0, "boundary": 0}
    if counters["tuples"] == 0:
        return np.zeros((0, n2)), np.zeros(0), counters
    step = _ktuple_batch if vectorized else _ktuple_loop
    normals, offsets = [], []
    for T in _tuple_chunks(m1, k, chunk if vectorized else 1 << 30):
        nn, dd, c = step(N, d, A, T, k, tol)
        normals.append(nn)
        offsets.append(dd)
        for key in ("independent", "image_independent", "boundary"):
            counters[key] += c[key]
    return np.vstack(normals), np.concatenate(offsets), counters


def _gram_schmidt(W: np.ndarray, complete: int, tol: Tolerances):
    """Batched Gram-Schmidt, the paper's GS_n: orthonormalise rows, then complete with axes.

    Parameters
    ----------
    W : ndarray, shape (B, k, n)
        k vectors per batch entry.
    complete : int
        How many more orthonormal vectors to add, each from the standard axis that forms the
        greatest angle with the span so far (the paper's choice, for numerical reasons).

    Returns
    -------
    Q : ndarray, shape (B, k, n)
        Orthonormal rows spanning the rows of W (meaningful where ``independent``).
    C : ndarray, shape (B, complete, n)
        The completion, orthonormal and orthogonal to Q.
    independent : ndarray of bool, shape (B,)
        Whether the k rows were independent (no residual at or below ``tol.rank``).
    """
    B, k, n = W.shape
    Wt = np.ascontiguousarray(W.transpose(1, 0, 2))  # (k, B, n): contiguous per vector
    Qt = np.zeros_like(Wt)
    independent = np.ones(B, dtype=bool)
    for j in range(k):
        w = Wt[j].copy()
        for i in range(j):  # modified Gram-Schmidt
            w -= np.einsum("bn,bn->b", w, Qt[i])[:, None] * Qt[i]
        norm = np.sqrt(np.einsum("bn,bn->b", w, w))
        independent &= norm > tol.rank
        Qt[j] = w / np.maximum(norm, tol.zero)[:, None]
    Q = Qt.transpose(1, 0, 2)
    return Q, _complete(Q, complete, tol), independent


def _complete(Q: np.ndarray, complete: int, tol: Tolerances) -> np.ndarray:
    """Orthonormal completion of the rows of ``Q`` (B, k, n) by ``complete`` standard axes, each the
    axis at the greatest angle to the span so far; returns shape (B, complete, n)."""
    B, k, n = Q.shape
    # The squared residual of axis a against the span so far is 1 - sum_j q_j[a]^2; each new
    # vector u lowers it by u[a]^2. Take the axis with the largest residual each time.
    res2 = 1.0 - (Q**2).sum(axis=1)  # (B, n)
    C = np.zeros((B, complete, n))
    rows = np.arange(B)
    basis = Q
    for c in range(complete):
        axis = np.argmax(res2, axis=1)
        coef = basis[rows, :, axis]  # (B, j): components of e_axis along the basis
        u = -(coef[:, :, None] * basis).sum(axis=1)
        u[rows, axis] += 1.0
        u /= np.maximum(np.linalg.norm(u, axis=1), tol.zero)[:, None]
        C[:, c, :] = u
        res2 -= u**2
        basis = np.concatenate([basis, u[:, None, :]], axis=1)
    return C


def _ktuple_batch(N, d, A, T, k, tol: Tolerances):
    """The paper's procedure on a batch of k-tuples ``T`` (B, k); returns (normals, offsets, counts)."""
    n1 = N.shape[1]
    NT = N[T]  # (B, k, n1)
    # GS_n1: orthonormal Q of the tuple normals, then (for independent tuples only) the tangents
    # u_1..u_{n2-1} of the tuple's space S.
    Q, _, indep = _gram_schmidt(NT, 0, tol)
    counts = {"independent": int(indep.sum())}
    NT, Q, T = NT[indep], Q[indep], T[indep]
    U = _complete(Q, n1 - k, tol)
    # PERP_n2: independence of the projected tangents A u_j, and n' orthogonal to all of them.
    AU = U @ A.T  # (B, n2-1, n2)
    _, nprime, ok = _gram_schmidt(AU, 1, Tolerances(rank=tol.rank * max(1.0, np.abs(A).max()), zero=tol.zero))
    counts["image_independent"] = int(ok.sum())
    NT, Q, T, nprime = NT[ok], Q[ok], T[ok], nprime[ok, 0, :]
    # With NT = L Q (L lower triangular), p = Q^T L^-1 d solves n_i . p = d_i, u_j . p = 0, and
    # v_i = -Q^T L^-1 e_i is orthogonal to the other normals and to S, with v_i . n_i = -1 < 0.
    L = NT @ Q.transpose(0, 2, 1)
    Linv = np.zeros_like(L)
    eye = np.eye(k)
    for j in range(k):  # forward substitution, vectorised over the batch
        Linv[:, j, :] = (eye[j] - (L[:, j, None, :j] @ Linv[:, :j, :])[:, 0, :]) / L[:, j, j, None]
    p = (Q.transpose(0, 2, 1) @ (Linv @ d[T][:, :, None]))[:, :, 0]
    V = -(Q.transpose(0, 2, 1) @ Linv)  # (B, n1, k): columns v_i
    AV = A @ V
    side = (nprime[:, None, :] @ AV)[:, 0, :] / np.maximum(np.linalg.norm(AV, axis=1), tol.zero)
    below = np.all(side <= tol.side, axis=1)
    above = ~below & np.all(side >= -tol.side, axis=1)
    offs = ((p @ A.T) * nprime).sum(axis=1)
    normals = np.vstack([nprime[below], -nprime[above]])
    offsets = np.concatenate([offs[below], -offs[above]])
    counts["boundary"] = int(below.sum() + above.sum())
    return normals, offsets, counts


def _ktuple_loop(N, d, A, T, k, tol: Tolerances):
    """The same steps one tuple at a time, with LAPACK on each small matrix (benchmark baseline).

    Gram-Schmidt is done by Householder QR here (the same subspaces, another basis), which is how
    a straightforward per-tuple implementation would be written.
    """
    n1 = N.shape[1]
    counts = {"independent": 0, "image_independent": 0, "boundary": 0}
    normals, offsets = [], []
    for t in T:
        NT = N[t]
        Q, R = np.linalg.qr(NT.T, mode="complete")
        if np.abs(np.diag(R)).min() <= tol.rank:
            continue
        counts["independent"] += 1
        U = Q[:, k:]
        Us, s, _ = np.linalg.svd(A @ U, full_matrices=True)
        if s[-1] <= tol.rank * max(1.0, np.abs(A).max()):
            continue
        counts["image_independent"] += 1
        nprime = Us[:, -1]
        Minv = np.linalg.inv(np.vstack([NT, U.T]))
        p = Minv @ np.concatenate([d[t], np.zeros(n1 - k)])
        AV = A @ (-Minv[:, :k])
        side = nprime @ AV / np.maximum(np.linalg.norm(AV, axis=0), tol.zero)
        if np.all(side <= tol.side):
            normals.append(nprime)
            offsets.append(nprime @ (A @ p))
        elif np.all(side >= -tol.side):
            normals.append(-nprime)
            offsets.append(-nprime @ (A @ p))
        else:
            continue
        counts["boundary"] += 1
    return np.array(normals).reshape(-1, A.shape[0]), np.array(offsets), counts


def _project_ktuple(P: Polyhedron, A: np.ndarray, tol: Tolerances):
    reason = ktuple_exactness(P, A, tol)
    if reason is not None:
        raise ProjectionError(f"method='ktuple' cannot give the exact image: {reason}; use method='dd' or 'auto'")
    normals, offsets, counters = ktuple_candidates(P.normals, P.offsets, A, tol)
    if normals.shape[0]:
        nd, od = merge_duplicates(normals, offsets, tol)
    else:
        nd, od = normals, offsets
    counters["distinct"] = int(nd.shape[0])
    region = Polyhedron(nd, od).canonical(tol, irredundant=True) if nd.shape[0] else Polyhedron.whole_space(A.shape[0])
    counters["irredundant"] = int(region.normals.shape[0])
    return region, counters


# ---------------------------------------------------------------------- independent LP check
def verify_projection(N, d, A, region: Polyhedron, tol: Tolerances = DEFAULT, *, irredundancy: bool = True,
                      directions=None) -> dict:
    """Check a claimed image against the original system by support-function LPs.

    For each inequality ``a . w <= b`` of ``region``: ``max a . (A x)`` over ``P`` must equal ``b``
    (valid and tight, theorem 2). For each equality: the max and min of ``a . (A x)`` must both
    equal its offset. With ``irredundancy``, removing any one inequality must enlarge the region.
    For each of the extra ``directions`` c (completeness: a missing facet shows as a direction
    where the region reaches further than the image), ``max c . w`` over the region must equal
    ``max c . (A x)`` over ``P``. An empty region must come from an infeasible ``P``.

    Parameters
    ----------
    N, d : array-like or Polyhedron (then pass ``d=None``)
    A : array-like, shape (n2, n1)
    region : Polyhedron
    directions : array-like, shape (q, n2), optional

    Returns
    -------
    dict
        ``ok`` (bool), ``worst_gap`` (largest ``|support - offset|``), ``invalid`` (row indices with
        support above the offset), ``loose`` (below), ``redundant`` (row indices), ``incomplete``
        (indices of ``directions`` where the region overreaches), ``messages``.
    """
    P = N if isinstance(N, Polyhedron) else _as_polyhedron(N, d)
    A = _check_map(A, P.dim)
    Nn, dn = P.normals, P.offsets
    E, e = P.eq_normals, P.eq_offsets
    out = {"invalid": [], "loose": [], "redundant": [], "incomplete": [], "worst_gap": 0.0, "messages": []}
    feasible = solve_lp(np.zeros(P.dim), Nn, dn, E, e).optimal
    if region.empty or not feasible:
        if region.empty != (not feasible):
            out["messages"].append(f"region.empty={region.empty} but the input is {'feasible' if feasible else 'infeasible'}")
        out["ok"] = not out["messages"]
        return out

    def support(c):
        g = c @ A
        if np.abs(g).max() <= tol.zero * max(1.0, np.abs(A).max()):
            return 0.0  # c is orthogonal to range(A): c . A x vanishes identically
        res = solve_lp(-g, Nn, dn, E, e)
        return np.inf if res.status == "unbounded" else -res.value

    for i, (a, b) in enumerate(zip(region.normals, region.offsets)):
        h = support(a)
        gap = h - b
        slack = tol.feasibility * max(1.0, abs(b))
        if gap > slack:
            out["invalid"].append(i)
        elif gap < -slack:
            out["loose"].append(i)
        if np.isfinite(gap):
            out["worst_gap"] = max(out["worst_gap"], abs(gap))
        else:
            out["worst_gap"] = np.inf
    for i, (a, b) in enumerate(zip(region.eq_normals, region.eq_offsets)):
        hi, lo = support(a), -support(-a)
        slack = tol.feasibility * max(1.0, abs(b))
        if not (abs(hi - b) <= slack and abs(lo - b) <= slack):
            out["messages"].append(f"equality {i}: the image spans [{lo}, {hi}], not {b}")
    if irredundancy:
        m = region.normals.shape[0]
        for i in range(m):
            others = np.delete(np.arange(m), i)
            A_ub = np.vstack([region.normals[others], region.normals[i]])
            b_ub = np.concatenate([region.offsets[others], [region.offsets[i] + 1.0]])
            res = solve_lp(-region.normals[i], A_ub, b_ub, region.eq_normals, region.eq_offsets)
            if res.optimal and -res.value <= region.offsets[i] + tol.redundancy * 10:
                out["redundant"].append(i)
    if directions is not None:
        for i, c in enumerate(check_matrix(directions, "directions", cols=A.shape[0])):
            h_image = support(c)
            h_region = region.support(c)
            if h_region > h_image + tol.feasibility * max(1.0, abs(h_image)):
                out["incomplete"].append(i)
        if out["incomplete"]:
            out["messages"].append(f"the region overreaches the image in directions {out['incomplete'][:10]}")
    if out["invalid"]:
        out["messages"].append(f"rows {out['invalid']} do not contain the image")
    if out["loose"]:
        out["messages"].append(f"rows {out['loose']} are not tight")
    if out["redundant"]:
        out["messages"].append(f"rows {out['redundant']} are redundant")
    out["ok"] = not out["messages"]
    return out
