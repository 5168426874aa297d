"""Linear programs through HiGHS, with the project's status handling.

Two interfaces to the same solver: HiGHS's own Python package ``highspy`` (the default), which
skips scipy's input processing (most of the time of a small program), and scipy's
``linprog(method="highs")`` (``backend="scipy"``, the referee in tests, and the fallback when
highspy ends with an unusual status). By default highspy runs with the options scipy uses
(presolve on, HiGHS's 1e-7 tolerances), so both give the same answers; ``precise=True`` turns
presolve off and tightens the tolerances to 1e-10 for the contact-state programs, which are
scaled to order one and decide margins down to 1e-8 of that scale. (Plain feasibility programs
on nearly empty wrench cones can return "solutions" near 1e13, feasible only by cancellation,
through either interface: :meth:`pipeline.polyhedron.Polyhedron.is_empty` bounds its program.)

All variables are free unless ``bounds`` says otherwise (scipy's default of ``x >= 0`` is not
used anywhere in the project). Infeasible and unbounded programs are ordinary outcomes, reported
in :class:`LPResult.status`; only a solver failure raises, as :class:`~pipeline.errors.BackendError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import os
from contextlib import contextmanager

import numpy as np

from .errors import BackendError, InputError

__all__ = ["LPResult", "solve_lp", "solve_qp"]


@dataclass(frozen=True)
class LPResult:
    """Outcome of :func:`solve_lp`.

    Attributes
    ----------
    status : {"optimal", "infeasible", "unbounded"}
    x : ndarray, shape (n,) or None
        A minimiser when ``status == "optimal"``.
    value : float
        The minimum (``+inf`` when infeasible, ``-inf`` when unbounded).
    ineq_duals : ndarray, shape (m_ub,) or None
        Lagrange multipliers of the inequality rows, nonnegative (``y >= 0`` with
        ``c + A_ub^T y + A_eq^T z = 0`` at the optimum).
    """

    status: str
    x: np.ndarray | None
    value: float
    ineq_duals: np.ndarray | None = None

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"


FALLBACK_TIME_LIMIT = 2.0
"""Seconds per attempt of the scipy fallback (programs here are solved in milliseconds; an
attempt that takes longer is stuck, and the next method is tried)."""


def solve_lp(c, A_ub=None, b_ub=None, A_eq=None, b_eq=None, bounds=None, backend: str = "highspy",
             precise: bool = False) -> LPResult:
    """Minimise ``c @ x`` subject to ``A_ub @ x <= b_ub`` and ``A_eq @ x == b_eq``.

    Parameters
    ----------
    c : array-like, shape (n,)
    A_ub : array-like, shape (m, n), optional
    b_ub : array-like, shape (m,), optional
    A_eq : array-like, shape (p, n), optional
    b_eq : array-like, shape (p,), optional
    bounds : sequence of (low, high), optional
        Per-variable bounds; ``None`` (the default) makes every variable free.
    backend : {"highspy", "scipy"}
        Which interface to HiGHS. With ``highspy``, ``ineq_duals`` are the multipliers' magnitudes.
    precise : bool
        highspy only: presolve off and 1e-10 tolerances (see the module docstring).

    Returns
    -------
    LPResult
    """
    if backend == "highspy":
        return _solve_highspy(c, A_ub, b_ub, A_eq, b_eq, bounds, precise)
    if backend != "scipy":
        raise InputError(f"backend must be 'scipy' or 'highspy', got {backend!r}")
    from scipy.optimize import linprog

    c = np.asarray(c, dtype=float)
    n = c.shape[0]
    if A_ub is not None and np.size(A_ub) == 0:
        A_ub = b_ub = None
    if A_eq is not None and np.size(A_eq) == 0:
        A_eq = b_eq = None
    if bounds is None:
        bounds = [(None, None)] * n
    # Round-off in a computed objective (e.g. a^T A for a direction orthogonal to range(A)) can
    # leave entries of 1e-17; HiGHS then sometimes stops with status "Not Set".
    c = np.where(np.abs(c) < 1e-13, 0.0, c)
    # Retry with HiGHS's other solvers, then without presolve: on a region with two rows 1e-7
    # from parallel and the objective along one of them, every solver with presolve stopped with
    # "Not Set" while the interior point method without presolve solved it.
    # Each attempt is limited in time: on a 17 x 7 program of the AGH square peg's contact states
    # (entries from 1e-19 to 14, nearly infeasible) the interior point method with presolve ran
    # for minutes while the simplex stopped at once with "unknown" and the interior point method
    # without presolve proved it infeasible in 5 ms.
    attempts = [("highs", {}), ("highs-ds", {}), ("highs-ipm", {"presolve": False}),
                ("highs-ds", {"presolve": False}), ("highs-ipm", {})]
    for method, options in attempts:
        try:
            res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method=method,
                          options=dict(options, time_limit=FALLBACK_TIME_LIMIT))
        except ValueError as exc:  # scipy's shape and value checks
            raise BackendError(f"HiGHS rejected the linear program: {exc}") from exc
        if res.status in (0, 2, 3):
            break
    if res.status == 0:
        duals = None
        if A_ub is not None and getattr(res, "ineqlin", None) is not None:
            duals = -np.asarray(res.ineqlin.marginals, dtype=float)
        return LPResult("optimal", np.asarray(res.x, dtype=float), float(res.fun), duals)
    if res.status == 2:
        return LPResult("infeasible", None, np.inf)
    if res.status == 3:
        return LPResult("unbounded", None, -np.inf)
    raise BackendError(f"HiGHS failed (scipy status {res.status}): {res.message}")


@contextmanager
def _quiet_stdout():
    """Silence file descriptor 1: highspy prints its banner when a solver object is created."""
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


_HIGHS = {}


def new_highs(precise: bool = True):
    """``(highspy, solver)``: a silent HiGHS solver; ``precise``: presolve off and tolerances
    1e-10 (see the module docstring), else HiGHS's defaults, as scipy uses them."""
    try:
        import highspy
    except ImportError as exc:  # a declared dependency; say how to get it
        raise BackendError("backend='highspy' needs the highspy package (pip install highspy)") from exc
    with _quiet_stdout():
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    # One thread: the programs are small, and HiGHS's task scheduler costs about 70 us per run
    # (118 us against 49 us for a re-solve of a 60-row program), more than the solve itself.
    h.setOptionValue("threads", 1)
    if precise:
        # Tighter than HiGHS's defaults (1e-7): callers scale their programs to order one and
        # decide on margins down to 1e-8 of that scale.
        h.setOptionValue("primal_feasibility_tolerance", 1e-10)
        h.setOptionValue("dual_feasibility_tolerance", 1e-10)
        h.setOptionValue("presolve", "off")  # tiny, well-scaled programs: presolve costs more than it saves
    return highspy, h


def _highs(precise: bool):
    """The solvers shared by :func:`solve_lp` calls (each passes a new model), one per setting."""
    if precise not in _HIGHS:
        _HIGHS[precise] = new_highs(precise)
    return _HIGHS[precise]


def _solve_highspy(c, A_ub, b_ub, A_eq, b_eq, bounds, precise: bool) -> LPResult:
    highspy, h = _highs(precise)
    inf = highspy.kHighsInf
    c = np.asarray(c, dtype=float)
    n = c.shape[0]
    blocks, lo, hi = [], [], []
    if A_ub is not None and np.size(A_ub):
        blocks.append(np.asarray(A_ub, dtype=float).reshape(-1, n))
        hi.append(np.asarray(b_ub, dtype=float).ravel())
        lo.append(np.full(hi[-1].shape, -inf))
    if A_eq is not None and np.size(A_eq):
        blocks.append(np.asarray(A_eq, dtype=float).reshape(-1, n))
        hi.append(np.asarray(b_eq, dtype=float).ravel())
        lo.append(hi[-1])
    A = np.vstack(blocks) if blocks else np.zeros((0, n))
    if bounds is None:
        cl, cu = np.full(n, -inf), np.full(n, inf)
    else:
        b = np.array([(-inf if l is None else l, inf if u is None else u) for l, u in bounds], dtype=float)
        cl, cu = b[:, 0], b[:, 1]
    m = A.shape[0]
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = n, m
    lp.col_cost_ = np.where(np.abs(c) < 1e-13, 0.0, c)
    lp.col_lower_, lp.col_upper_ = cl, cu
    lp.row_lower_ = np.concatenate(lo) if lo else np.zeros(0)
    lp.row_upper_ = np.concatenate(hi) if hi else np.zeros(0)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = np.arange(0, m * n + 1, n, dtype=np.int32)
    lp.a_matrix_.index_ = np.tile(np.arange(n, dtype=np.int32), m)
    lp.a_matrix_.value_ = A.ravel()
    h.clearSolver()
    h.passModel(lp)
    h.run()
    status = h.getModelStatus()
    S = highspy.HighsModelStatus
    if status == S.kOptimal:
        sol = h.getSolution()
        x = np.asarray(sol.col_value, dtype=float)
        m_ub = blocks[0].shape[0] if (A_ub is not None and np.size(A_ub)) else 0
        duals = np.abs(np.asarray(sol.row_dual, dtype=float)[:m_ub]) if sol.dual_valid else None
        return LPResult("optimal", x, float(c @ x), duals)
    if status == S.kInfeasible:
        return LPResult("infeasible", None, np.inf)
    if status in (S.kUnbounded, S.kUnboundedOrInfeasible):
        # Decide which, as scipy does: the feasibility problem has a zero objective.
        if status == S.kUnboundedOrInfeasible:
            probe = _solve_highspy(np.zeros(n), A_ub, b_ub, A_eq, b_eq, bounds, precise)
            if probe.status == "infeasible":
                return probe
        return LPResult("unbounded", None, -np.inf)
    # Fall back on scipy's interface, which retries with HiGHS's other solvers.
    return solve_lp(c, A_ub, b_ub, A_eq, b_eq, bounds, backend="scipy")


def solve_qp(hessian_diagonal, c, A_ub, b_ub, bounds=None) -> LPResult:
    """Minimise ``0.5 x^T diag(hessian_diagonal) x + c @ x`` subject to ``A_ub @ x <= b_ub``
    (HiGHS's QP solver; the diagonal nonnegative, so the program is convex).

    Parameters
    ----------
    hessian_diagonal, c : array-like, shape (n,)
    A_ub : array-like, shape (m, n)
    b_ub : array-like, shape (m,)
    bounds : sequence of (low, high), optional
        Free variables by default.

    Returns
    -------
    LPResult
        ``value`` is the objective at the optimum.
    """
    highspy, h = new_highs(precise=False)
    q = np.asarray(hessian_diagonal, dtype=float)
    c = np.asarray(c, dtype=float)
    A = np.atleast_2d(np.asarray(A_ub, dtype=float))
    b = np.asarray(b_ub, dtype=float)
    n = c.size
    if q.shape != (n,) or np.any(q < 0) or A.shape[1] != n or b.shape != (A.shape[0],):
        raise InputError(f"solve_qp: inconsistent shapes or a negative Hessian entry (n={n}, A {A.shape}, b {b.shape})")
    inf = highspy.kHighsInf
    lo = np.full(n, -inf) if bounds is None else np.array([-inf if a is None else a for a, _ in bounds], dtype=float)
    hi = np.full(n, inf) if bounds is None else np.array([inf if z is None else z for _, z in bounds], dtype=float)
    h.addVars(n, lo, hi)
    h.changeColsCost(n, np.arange(n, dtype=np.int32), c)
    m = A.shape[0]
    if m:
        starts = np.arange(0, n * m, n, dtype=np.int32)
        index = np.tile(np.arange(n, dtype=np.int32), m)
        h.addRows(m, np.full(m, -inf), b, n * m, starts, index, A.ravel())
    nz = np.flatnonzero(q)
    start = np.searchsorted(nz, np.arange(n + 1)).astype(np.int32)
    h.passHessian(n, int(nz.size), highspy.HessianFormat.kTriangular, start, nz.astype(np.int32), q[nz])
    h.run()
    status = h.getModelStatus()
    if status == highspy.HighsModelStatus.kInfeasible:
        return LPResult("infeasible", None, np.inf)
    if status == highspy.HighsModelStatus.kUnbounded:
        return LPResult("unbounded", None, -np.inf)
    if status != highspy.HighsModelStatus.kOptimal:
        raise BackendError(f"HiGHS QP ended with status {status}")
    x = np.asarray(h.getSolution().col_value, dtype=float)
    return LPResult("optimal", x, float(0.5 * x @ (q * x) + c @ x))
