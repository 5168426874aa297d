"""Linear programs through scipy's HiGHS interface, with the project's status handling.

All variables are free unless ``bounds`` says otherwise (scipy's default of ``x >= 0`` is not
used anywhere in the project). Infeasible and unbounded programs are ordinary outcomes, reported
in :class:`LPResult.status`; only a solver failure raises, as :class:`~pipeline.errors.BackendError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import BackendError

__all__ = ["LPResult", "solve_lp"]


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


def solve_lp(c, A_ub=None, b_ub=None, A_eq=None, b_eq=None, bounds=None) -> LPResult:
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

    Returns
    -------
    LPResult
    """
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
    for method in ("highs", "highs-ipm", "highs-ds"):  # retry with the other HiGHS solvers
        try:
            res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method=method)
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
