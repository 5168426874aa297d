"""The polyhedron type: ``{x : normals @ x <= offsets, eq_normals @ x == eq_offsets}``.

Polyhedra are always in H-representation, ``A x <= b``, optionally with equalities for sets that
are lower-dimensional; an ``empty`` flag marks a set known to be empty. The *canonical form*
(:meth:`Polyhedron.canonical`) is the one every projection method returns, so that results of
different methods can be compared row by row:

- the equalities describe the affine hull exactly: ``eq_normals`` is an orthonormal basis of the
  hull's normal space, obtained by Gram-Schmidt on the projections of the standard axes
  ``e_1, e_2, ...`` onto that space (so it depends only on the space, not on the input rows);
- every inequality normal is orthogonal to the equality normals and has unit length;
- no two inequalities have the same normal, and (unless asked otherwise) none is redundant;
- inequality rows are sorted lexicographically by normal;
- an empty set has no rows at all and ``empty=True``; the whole space has no rows and
  ``empty=False``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import BackendError, InfeasibleError, InputError, UnboundedError
from .lp import solve_lp
from .tolerances import DEFAULT, Tolerances

__all__ = ["Polyhedron", "check_matrix", "check_vector"]


def check_matrix(value, name: str, *, cols: int | None = None, rows: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array, or raise :class:`InputError` naming ``name``.

    Parameters
    ----------
    value : array-like, shape (rows, cols)
    name : str
        The argument's name, for the message.
    cols, rows : int, optional
        Required number of columns and rows.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a 2-D array of numbers; got {type(value).__name__}") from exc
    if arr.ndim != 2:
        raise InputError(f"{name} must be a 2-D array; got an array of shape {arr.shape}")
    if cols is not None and arr.shape[1] != cols:
        raise InputError(f"{name} must have {cols} columns; got shape {arr.shape}")
    if rows is not None and arr.shape[0] != rows:
        raise InputError(f"{name} must have {rows} rows; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{name} has a non-finite entry {arr[tuple(bad)]} at {tuple(int(i) for i in bad)}")
    return arr


def check_vector(value, name: str, *, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite 1-D float array, or raise :class:`InputError` naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a 1-D array of numbers; got {type(value).__name__}") from exc
    if arr.ndim != 1:
        raise InputError(f"{name} must be a 1-D array; got an array of shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise InputError(f"{name} must have length {size}; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise InputError(f"{name} has a non-finite entry {arr[bad]} at index {bad}")
    return arr


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.ascontiguousarray(arr, dtype=float)
    arr.setflags(write=False)
    return arr


def _rebuild(normals, offsets, eq_normals, eq_offsets, empty) -> "Polyhedron":
    if empty:
        return Polyhedron.empty_set(normals.shape[1])
    return Polyhedron.trusted(normals, offsets, eq_normals, eq_offsets)


#: Emptiness is decided within this many times the largest offset of the origin (see
#: :meth:`Polyhedron.is_empty`).
EMPTINESS_RADIUS = 1e6


@dataclass(frozen=True, eq=False)
class Polyhedron:
    """The set ``{x in R^n : normals @ x <= offsets, eq_normals @ x == eq_offsets}``.

    Parameters
    ----------
    normals : array-like, shape (m, n)
        Inequality normals; no row may be all zeros.
    offsets : array-like, shape (m,)
    eq_normals : array-like, shape (p, n), optional
        Equality normals, for sets that are lower-dimensional; no row may be all zeros.
    eq_offsets : array-like, shape (p,), optional
    empty : bool
        True marks the set as known to be empty (whatever the rows say). A set can be empty without
        the flag; :meth:`is_empty` decides by LP, and :meth:`canonical` sets the flag.

    Notes
    -----
    Arrays are copied and made read-only. Construction validates shapes and finiteness and raises
    :class:`~pipeline.errors.InputError` naming the offending argument.
    """

    normals: np.ndarray
    offsets: np.ndarray
    eq_normals: np.ndarray = field(default=None)
    eq_offsets: np.ndarray = field(default=None)
    empty: bool = False

    def __post_init__(self):
        normals = np.asarray(self.normals, dtype=float) if np.size(self.normals) else None
        if normals is None:
            n = _infer_dim(self)
            normals = np.zeros((0, n))
        normals = check_matrix(normals, "normals")
        n = normals.shape[1]
        offsets = check_vector(np.reshape(self.offsets, -1) if np.size(self.offsets) == 0 else self.offsets,
                               "offsets", size=normals.shape[0])
        if self.eq_normals is None or np.size(self.eq_normals) == 0:
            eq_normals = np.zeros((0, n))
        else:
            eq_normals = check_matrix(self.eq_normals, "eq_normals", cols=n)
        if self.eq_offsets is None or np.size(self.eq_offsets) == 0:
            eq_offsets = np.zeros(0)
        else:
            eq_offsets = check_vector(self.eq_offsets, "eq_offsets")
        if eq_offsets.shape[0] != eq_normals.shape[0]:
            raise InputError(
                f"eq_offsets must have length {eq_normals.shape[0]} (the rows of eq_normals); "
                f"got shape {eq_offsets.shape}"
            )
        for name, arr in (("normals", normals), ("eq_normals", eq_normals)):
            zero = np.flatnonzero(np.all(arr == 0.0, axis=1))
            if zero.size:
                raise InputError(f"{name} row {int(zero[0])} is all zeros")
        object.__setattr__(self, "normals", _frozen(normals))
        object.__setattr__(self, "offsets", _frozen(offsets))
        object.__setattr__(self, "eq_normals", _frozen(eq_normals))
        object.__setattr__(self, "eq_offsets", _frozen(eq_offsets))
        object.__setattr__(self, "empty", bool(self.empty))

    # ------------------------------------------------------------------ construction
    @classmethod
    def whole_space(cls, dim: int) -> "Polyhedron":
        """R^dim."""
        return cls(np.zeros((0, dim)), np.zeros(0))

    def __reduce__(self):
        # Unpickled (from a worker process, say) through the read-only copies again.
        return (_rebuild, (self.normals, self.offsets, self.eq_normals, self.eq_offsets, self.empty))

    @classmethod
    def trusted(cls, normals, offsets, eq_normals, eq_offsets) -> "Polyhedron":
        """A nonempty polyhedron from arrays the project computed itself and knows to be valid
        (finite, shapes that agree, no zero rows), without the checks of the constructor: the
        wrench-schedule stages build thousands. Arrays are copied and made read-only as usual."""
        obj = object.__new__(cls)
        for name, arr in (("normals", normals), ("offsets", offsets), ("eq_normals", eq_normals),
                          ("eq_offsets", eq_offsets)):
            object.__setattr__(obj, name, _frozen(np.array(arr, dtype=float)))
        object.__setattr__(obj, "empty", False)
        return obj

    @classmethod
    def empty_set(cls, dim: int) -> "Polyhedron":
        """The empty subset of R^dim, in canonical form."""
        return cls(np.zeros((0, dim)), np.zeros(0), empty=True)

    @classmethod
    def from_dict(cls, data: dict, name: str = "polyhedron") -> "Polyhedron":
        """Inverse of :meth:`to_dict`; raises :class:`InputError` naming a missing or bad field."""
        if not isinstance(data, dict):
            raise InputError(f"{name} must be a mapping; got {type(data).__name__}")
        for key in ("dim", "normals", "offsets"):
            if key not in data:
                raise InputError(f"{name} has no field {key!r}")
        dim = data["dim"]
        if not isinstance(dim, int) or dim < 0:
            raise InputError(f"{name}.dim must be a nonnegative integer; got {dim!r}")

        def rows(key):
            value = data.get(key, [])
            arr = np.array(value, dtype=float) if len(value) else np.zeros((0, dim))
            return check_matrix(arr, f"{name}.{key}", cols=dim)

        def vec(key):
            value = data.get(key, [])
            return check_vector(np.array(value, dtype=float).reshape(-1), f"{name}.{key}")

        return cls(rows("normals"), vec("offsets"), rows("eq_normals"), vec("eq_offsets"),
                   bool(data.get("empty", False)))

    def to_dict(self) -> dict:
        """Plain lists and numbers, ready for JSON."""
        return {
            "dim": self.dim,
            "normals": self.normals.tolist(),
            "offsets": self.offsets.tolist(),
            "eq_normals": self.eq_normals.tolist(),
            "eq_offsets": self.eq_offsets.tolist(),
            "empty": self.empty,
        }

    # ------------------------------------------------------------------ basic queries
    @property
    def dim(self) -> int:
        """Dimension n of the ambient space."""
        return self.normals.shape[1]

    def __repr__(self) -> str:
        return (f"Polyhedron(dim={self.dim}, inequalities={self.normals.shape[0]}, "
                f"equalities={self.eq_normals.shape[0]}, empty={self.empty})")

    def contains(self, points, tol: Tolerances = DEFAULT):
        """Membership test.

        Parameters
        ----------
        points : array-like, shape (n,) or (k, n)

        Returns
        -------
        bool or ndarray of bool, shape (k,)
            Slack up to ``tol.feasibility`` times the row norm is accepted.
        """
        pts = np.asarray(points, dtype=float)
        single = pts.ndim == 1
        pts = np.atleast_2d(pts)
        if pts.shape[1] != self.dim:
            raise InputError(f"points must have {self.dim} columns; got shape {np.shape(points)}")
        if self.empty:
            out = np.zeros(pts.shape[0], dtype=bool)
        else:
            ok = np.ones(pts.shape[0], dtype=bool)
            if self.normals.shape[0]:
                scale = np.linalg.norm(self.normals, axis=1)
                ok &= np.all(pts @ self.normals.T - self.offsets <= tol.feasibility * scale, axis=1)
            if self.eq_normals.shape[0]:
                scale = np.linalg.norm(self.eq_normals, axis=1)
                ok &= np.all(np.abs(pts @ self.eq_normals.T - self.eq_offsets) <= tol.feasibility * scale, axis=1)
            out = ok
        return bool(out[0]) if single else out

    def intersect(self, other: "Polyhedron") -> "Polyhedron":
        """The intersection, as the union of both row sets (not canonicalised)."""
        if other.dim != self.dim:
            raise InputError(f"cannot intersect polyhedra of dimensions {self.dim} and {other.dim}")
        return Polyhedron(
            np.vstack([self.normals, other.normals]),
            np.concatenate([self.offsets, other.offsets]),
            np.vstack([self.eq_normals, other.eq_normals]),
            np.concatenate([self.eq_offsets, other.eq_offsets]),
            self.empty or other.empty,
        )

    def support(self, direction) -> float:
        """Support function ``max {direction . x : x in P}``; ``+inf`` when unbounded.

        Raises
        ------
        InfeasibleError
            When the set is empty.
        """
        c = check_vector(direction, "direction", size=self.dim)
        if self.empty:
            raise InfeasibleError("the support function of an empty set is undefined")
        res = solve_lp(-c, self.normals, self.offsets, self.eq_normals, self.eq_offsets)
        if res.status == "infeasible":
            raise InfeasibleError("the support function of an empty set is undefined")
        if res.status == "unbounded":
            # HiGHS may report "unbounded" for an infeasible program; tell them apart.
            if self.is_empty():
                raise InfeasibleError("the support function of an empty set is undefined")
            return np.inf
        return -res.value

    # ------------------------------------------------------------------ LP-based structure
    def _unit(self):
        """Rows scaled to unit normals: (N, d, E, e)."""
        s = np.linalg.norm(self.normals, axis=1)
        N, d = self.normals / s[:, None], self.offsets / s
        if self.eq_normals.shape[0]:
            s = np.linalg.norm(self.eq_normals, axis=1)
            E, e = self.eq_normals / s[:, None], self.eq_offsets / s
        else:
            E, e = self.eq_normals, self.eq_offsets
        return N, d, E, e

    def is_empty(self, tol: Tolerances = DEFAULT) -> bool:
        """True when no point within ``EMPTINESS_RADIUS`` times the largest offset (at least 1)
        of the origin satisfies all rows within ``tol.feasibility`` (decided by LP).

        The program maximises the smallest slack ``t <= 1`` of the unit-normal rows inside that
        box rather than asking for any feasible point in all of space: on merged wrench cones
        that are empty by a little, HiGHS (both interfaces) and floating-point cddlib returned
        "feasible" points near 1e13 whose rows held only by cancellation, and on others stopped
        with no status at all. Points that far out are beyond what double precision says about
        such rows; inside the box the program is bounded and well posed.
        """
        return self.witness(tol) is None

    def witness(self, tol: Tolerances = DEFAULT) -> np.ndarray | None:
        """A point that shows the set nonempty in the sense of :meth:`is_empty` (the maximiser of
        the smallest slack, inside the box), or None when it is empty.

        Returns
        -------
        ndarray, shape (dim,), or None
        """
        if self.empty:
            return None
        N, d, E, e = self._unit()
        n = self.dim
        R = EMPTINESS_RADIUS * max(1.0, float(np.abs(np.concatenate([d, e])).max(initial=0.0)))
        box = [(-R, R)] * n
        if N.shape[0] == 0:
            res = solve_lp(np.zeros(n), None, None, E, e, box)
            return res.x if res.optimal else None
        c = np.zeros(n + 1)
        c[-1] = -1.0
        A_eq = np.hstack([E, np.zeros((E.shape[0], 1))]) if E.shape[0] else None
        try:
            res = solve_lp(c, np.hstack([N, np.ones((N.shape[0], 1))]), d + tol.feasibility, A_eq,
                           e if E.shape[0] else None, box + [(None, 1.0)])
        except BackendError:  # the plain feasibility program decides
            res = solve_lp(np.zeros(n), N, d + tol.feasibility, E, e, box)
            return res.x if res.optimal else None
        return res.x[:n] if res.optimal and -res.value >= 0.0 else None

    def holds_at(self, x, tol: Tolerances = DEFAULT) -> bool:
        """Whether ``x`` satisfies every unit-normal row within ``tol.feasibility`` (equalities
        within ``tol.zero`` times the offsets' scale): then :meth:`is_empty` would say False."""
        if self.empty:
            return False
        N, d, E, e = self._unit()
        x = np.asarray(x, dtype=float)
        if N.shape[0] and np.max(N @ x - d) > tol.feasibility:
            return False
        return not E.shape[0] or np.max(np.abs(E @ x - e)) <= tol.zero * max(1.0, float(np.abs(e).max()))

    def with_implicit_equalities(self, tol: Tolerances = DEFAULT) -> "Polyhedron":
        """The same set, with every inequality that holds with equality everywhere moved to the
        equalities (scaled to unit normals). Returns a flagged empty set if the set is empty.

        Each round solves ``max t s.t. N x + t <= d, E x = e, t <= 1``; when the optimum is zero,
        the rows with a positive multiplier are implicit equalities (a nonnegative combination of
        them vanishes identically on the set), and they are moved before the next round.
        """
        if self.empty:
            return Polyhedron.empty_set(self.dim)
        N, d, E, e = self._unit()
        n = self.dim
        eq_rows, eq_offs = [E], [e]
        while N.shape[0]:
            c = np.zeros(n + 1)
            c[-1] = -1.0
            A_ub = np.hstack([N, np.ones((N.shape[0], 1))])
            Eall = np.vstack(eq_rows)
            A_eq = np.hstack([Eall, np.zeros((Eall.shape[0], 1))]) if Eall.shape[0] else None
            b_eq = np.concatenate(eq_offs) if Eall.shape[0] else None
            bounds = [(None, None)] * n + [(None, 1.0)]
            res = solve_lp(c, A_ub, d, A_eq, b_eq, bounds)
            if res.status != "optimal" or -res.value < -tol.feasibility:
                return Polyhedron.empty_set(n)
            if -res.value > tol.interior:
                break
            y = res.ineq_duals
            moved = y > max(tol.zero, 1e-9 * float(np.max(y)))
            if not np.any(moved):  # cannot happen at an optimum with t < 1; guard anyway
                moved = np.abs(N @ res.x[:n] - d) <= tol.feasibility
            eq_rows.append(N[moved])
            eq_offs.append(d[moved])
            N, d = N[~moved], d[~moved]
        E = np.vstack(eq_rows)
        e = np.concatenate(eq_offs)
        return Polyhedron(N, d, E, e)

    def affine_hull(self, tol: Tolerances = DEFAULT) -> "Polyhedron":
        """The affine hull, as a polyhedron with canonical equalities only (or the empty set)."""
        c = self.canonical(tol, irredundant=False)
        if c.empty:
            return c
        return Polyhedron(np.zeros((0, self.dim)), np.zeros(0), c.eq_normals, c.eq_offsets)

    def canonical(self, tol: Tolerances = DEFAULT, irredundant: bool = True) -> "Polyhedron":
        """The canonical form described in the module docstring.

        Parameters
        ----------
        irredundant : bool
            Remove redundant inequalities by LP (one LP per row). Pass False when the rows are
            known to be facets (for example, from a double-description conversion).
        """
        p = self.with_implicit_equalities(tol)
        if p.empty:
            return Polyhedron.empty_set(self.dim)
        return _canonical_rows(p.normals, p.offsets, p.eq_normals, p.eq_offsets, tol, irredundant)

    def remove_redundancy(self, tol: Tolerances = DEFAULT) -> "Polyhedron":
        """The same set without redundant inequalities (alias of :meth:`canonical`)."""
        return self.canonical(tol, irredundant=True)

    def is_bounded(self, tol: Tolerances = DEFAULT) -> bool:
        """True when the set is bounded (the empty set is bounded).

        A nonempty polyhedron is bounded iff, within its affine hull, its inequality normals
        span the hull's direction space and admit a strictly positive combination equal to zero.
        """
        c = self.canonical(tol, irredundant=False)
        if c.empty:
            return True
        Z = _null_space(c.eq_normals, tol, self.dim)
        r = Z.shape[1]
        if r == 0:
            return True
        G = c.normals @ Z  # (m, r)
        if G.shape[0] == 0 or _rank(G, tol) < r:
            return False
        res = solve_lp(np.zeros(G.shape[0]), None, None, G.T, np.zeros(r), [(1.0, None)] * G.shape[0])
        return res.optimal

    def chebyshev_center(self, metric=None, tol: Tolerances = DEFAULT):
        """Centre and radius of the largest ball inside the set, within its affine hull.

        Parameters
        ----------
        metric : array-like, shape (n, n) or (n,), optional
            Symmetric positive definite matrix ``M`` of the norm ``|x|_M = sqrt(x^T M x)``, or its
            diagonal. Default: the Euclidean norm. For wrenches ``[force, torque]`` with torques
            scaled by a characteristic length ``l``: ``diag(1, 1, 1, 1/l^2, 1/l^2, 1/l^2)``.

        Returns
        -------
        center : ndarray, shape (n,)
        radius : float
            In the units of ``|.|_M``; 0 for a single point.

        Raises
        ------
        InfeasibleError
            The set is empty.
        UnboundedError
            The inscribed radius is unbounded (intersect with a bound first).
        """
        n = self.dim
        if metric is None:
            M = np.eye(n)
        else:
            M = np.asarray(metric, dtype=float)
            if M.ndim == 1:
                M = np.diag(check_vector(M, "metric", size=n))
            else:
                M = check_matrix(M, "metric", rows=n, cols=n)
            try:
                np.linalg.cholesky(0.5 * (M + M.T))
            except np.linalg.LinAlgError as exc:
                raise InputError("metric must be symmetric positive definite") from exc
        c = self.canonical(tol, irredundant=False)
        if c.empty:
            raise InfeasibleError("the set is empty: it has no Chebyshev centre")
        Z = _null_space(c.eq_normals, tol, n)
        x0 = _particular_solution(c.eq_normals, c.eq_offsets, n)
        if Z.shape[1] == 0:
            return x0, 0.0
        G = c.normals @ Z  # rows in hull coordinates y, x = x0 + Z y
        h = c.offsets - c.normals @ x0
        Minv = np.linalg.inv(Z.T @ M @ Z)
        scale = np.sqrt(np.einsum("ij,jk,ik->i", G, Minv, G)) if G.shape[0] else np.zeros(0)
        r = Z.shape[1]
        cost = np.zeros(r + 1)
        cost[-1] = -1.0
        A_ub = np.hstack([G, scale[:, None]])
        bounds = [(None, None)] * r + [(0.0, None)]
        res = solve_lp(cost, A_ub, h, bounds=bounds)
        if res.status == "unbounded":
            raise UnboundedError("the inscribed ball is unbounded: intersect the set with a bound first")
        if not res.optimal:
            raise InfeasibleError("the set is empty: it has no Chebyshev centre")
        y, radius = res.x[:r], res.x[-1]
        return x0 + Z @ y, float(radius)


def _infer_dim(p: Polyhedron) -> int:
    shape = np.shape(p.normals)
    if len(shape) == 2:
        return shape[1]
    if p.eq_normals is not None and np.ndim(p.eq_normals) == 2:
        return np.shape(p.eq_normals)[1]
    raise InputError(f"normals must be a 2-D array (use shape (0, n) for no rows); got shape {shape}")


def _rank(M: np.ndarray, tol: Tolerances) -> int:
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > tol.rank * max(1.0, s[0])))


def _null_space(E: np.ndarray, tol: Tolerances, n: int) -> np.ndarray:
    """Orthonormal basis (columns) of ``{x : E x = 0}``; shape (n, n - rank E)."""
    if E.shape[0] == 0:
        return np.eye(n)
    _, s, vt = np.linalg.svd(E)
    rank = int(np.sum(s > tol.rank * max(1.0, s[0])))
    return vt[rank:].T.copy()


def _particular_solution(E: np.ndarray, e: np.ndarray, n: int) -> np.ndarray:
    if E.shape[0] == 0:
        return np.zeros(n)
    return np.linalg.lstsq(E, e, rcond=None)[0]


def canonical_equalities(E: np.ndarray, e: np.ndarray, n: int, tol: Tolerances = DEFAULT):
    """Canonical basis of an affine subspace ``{x : E x = e}`` (assumed consistent).

    Returns
    -------
    E_c : ndarray, shape (r, n)
        Orthonormal rows: Gram-Schmidt applied to the projections of e_1, e_2, ... onto the row
        space of ``E`` (independent of which rows described the space).
    e_c : ndarray, shape (r,)
    """
    if E.shape[0] == 0:
        return np.zeros((0, n)), np.zeros(0)
    _, s, vt = np.linalg.svd(E)
    rank = int(np.sum(s > tol.rank * max(1.0, s[0])))
    if rank == 0:
        return np.zeros((0, n)), np.zeros(0)
    B = vt[:rank]  # orthonormal basis of the row space
    x0 = np.linalg.lstsq(E, e, rcond=None)[0]
    P = B.T @ B  # projector; its columns are the projections of the axes
    basis = []
    for j in range(n):
        w = P[:, j].copy()
        for b in basis:
            w -= (b @ w) * b
        norm = np.linalg.norm(w)
        if norm > 1e-6:  # the projections of the axes have norm <= 1; skip near-dependent ones
            basis.append(w / norm)
        if len(basis) == rank:
            break
    Ec = np.array(basis)
    # Snap signs so the first sizeable entry of each row is positive (uniqueness).
    for i in range(Ec.shape[0]):
        k = np.flatnonzero(np.abs(Ec[i]) > 1e-9)[0]
        if Ec[i, k] < 0:
            Ec[i] = -Ec[i]
    return Ec, Ec @ x0


def _canonical_rows(N, d, E, e, tol: Tolerances, irredundant: bool) -> Polyhedron:
    """Canonicalise a nonempty set whose equalities already describe its affine hull."""
    n = N.shape[1] if N.ndim == 2 else E.shape[1]
    Ec, ec = canonical_equalities(E, e, n, tol)
    if N.shape[0]:
        if Ec.shape[0]:
            coef = N @ Ec.T
            N = N - coef @ Ec
            d = d - coef @ ec
        norm = np.linalg.norm(N, axis=1)
        keep = norm > 1e-9 * np.maximum(1.0, np.abs(d))
        N, d = N[keep] / norm[keep, None], d[keep] / norm[keep]
        N, d = merge_duplicates(N, d, tol)
        if irredundant and N.shape[0]:
            keep = irredundant_rows(N, d, Ec, ec, tol)
            N, d = N[keep], d[keep]
        order = np.lexsort(np.round(N, 9).T[::-1])
        N, d = N[order], d[order]
    return Polyhedron(N, d, Ec, ec)


#: Up to this many rows, :func:`merge_duplicates` compares all pairs directly (no k-d tree).
_SMALL_MERGE = 64


def merge_duplicates(N: np.ndarray, d: np.ndarray, tol: Tolerances = DEFAULT):
    """Merge rows with the same unit normal (max-norm distance ``tol.duplicate``), keeping the
    smallest offset; each group keeps its first normal, in input order.

    Parameters
    ----------
    N : ndarray, shape (m, n)
        Unit normals.
    d : ndarray, shape (m,)

    Returns
    -------
    N : ndarray, shape (m', n)
    d : ndarray, shape (m',)
    """
    m = N.shape[0]
    if m <= 1:
        return N, d
    if m <= _SMALL_MERGE:
        # Small inputs (most calls): all pairwise distances, and the groups by transitive closure.
        near = np.abs(N[:, None, :] - N[None, :, :]).max(axis=2) <= tol.duplicate
        if np.count_nonzero(near) == m:
            return N, d
        reach = near.astype(np.int32)
        while True:
            grown = (reach @ reach > 0).astype(np.int32)
            if np.array_equal(grown, reach):
                break
            reach = grown
        # Each row's smallest-index group member names the group; numbered 0, 1, ... as below.
        _, label = np.unique(reach.argmax(axis=1), return_inverse=True)
    else:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        pairs = cKDTree(N).query_pairs(tol.duplicate, p=np.inf, output_type="ndarray")
        if pairs.shape[0] == 0:
            return N, d
        graph = coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
        _, label = connected_components(graph, directed=False)
    first = np.full(label.max() + 1, m)
    np.minimum.at(first, label, np.arange(m))
    low = np.full(label.max() + 1, np.inf)
    np.minimum.at(low, label, d)
    order = np.argsort(first)
    return N[first[order]], low[order]


def irredundant_rows(N, d, E=None, e=None, tol: Tolerances = DEFAULT) -> np.ndarray:
    """Indices of a minimal subset of rows describing the same set.

    Clarkson's method: row i is tested against the rows already known to be facets only (small
    programs). If it is redundant there, it is redundant; otherwise the program's maximiser lies
    outside the set, and the segment to it from an interior point leaves the set through a facet,
    which joins the known ones; row i is tested again. That is one program per row plus one per
    facet, each with about as many rows as there are facets, instead of one program over all rows
    per row. When the set has no interior point or a segment leaves through several rows at once
    (degenerate input, duplicates), the plain method decides (:func:`_irredundant_rows_plain`).
    Rows must have unit normals and the set must be nonempty, as in :meth:`Polyhedron.canonical`.
    """
    N = np.asarray(N, dtype=float)
    d = np.asarray(d, dtype=float)
    m, n = N.shape
    if m <= 16:
        return _irredundant_rows_plain(N, d, E, e, tol)
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_eq = np.hstack([E, np.zeros((E.shape[0], 1))]) if E is not None and E.shape[0] else None
    inner = solve_lp(c, np.hstack([N, np.ones((m, 1))]), d, A_eq, e if A_eq is not None else None,
                     [(None, None)] * n + [(None, 1.0)])
    if not inner.optimal or inner.x[n] <= 1e3 * tol.redundancy:
        return _irredundant_rows_plain(N, d, E, e, tol)
    x0 = inner.x[:n]
    slack = d - N @ x0
    known = np.zeros(m, dtype=bool)
    for i in range(m):
        while not known[i]:
            S = np.flatnonzero(known)
            res = solve_lp(-N[i], np.vstack([N[S], N[i]]), np.concatenate([d[S], [d[i] + 1.0]]), E, e)
            if not res.optimal:
                return _irredundant_rows_plain(N, d, E, e, tol)
            if -res.value <= d[i] + tol.redundancy:
                break  # redundant among the known facets, so among all rows
            rate = N @ (res.x - x0)
            out = rate > 1e-12 * max(1.0, float(np.abs(rate).max()))
            lam = np.full(m, np.inf)
            lam[out] = slack[out] / rate[out]
            k = int(np.argmin(lam))
            if np.count_nonzero(lam <= lam[k] * (1 + 1e-9) + 1e-15) > 1:
                return _irredundant_rows_plain(N, d, E, e, tol)
            known[k] = True
    return np.flatnonzero(known)


def _irredundant_rows_plain(N, d, E=None, e=None, tol: Tolerances = DEFAULT) -> np.ndarray:
    """:func:`irredundant_rows` by one program over all remaining rows per row.

    Row i is redundant when ``max N_i x`` over the other remaining rows does not exceed ``d_i``.
    Rows are tested in order and removed as soon as found redundant, so duplicates collapse to one.
    """
    m, n = N.shape
    alive = np.ones(m, dtype=bool)
    for i in range(m):
        alive[i] = False
        rows = np.flatnonzero(alive)
        A_ub = np.vstack([N[rows], N[i]])
        b_ub = np.concatenate([d[rows], [d[i] + 1.0]])
        res = solve_lp(-N[i], A_ub, b_ub, E, e)
        if res.optimal and -res.value <= d[i] + tol.redundancy:
            continue  # redundant: leave it removed
        alive[i] = True
    return np.flatnonzero(alive)
