r"""What projected constraints guarantee (paper section 4), decided by LP.

A wrench ``w`` inside the image ``A P`` has *some* preimage in ``P``; the question is whether *every*
physically possible preimage satisfies the constraints. Theorem 3's corollary: a preimage of a
wrench that satisfies a projected facet cannot violate *all* k constraints whose tuple produced
it. Theorem 4: it can violate up to k - 1 of them. :func:`find_violating_preimage` searches for a
preimage violating a chosen set of constraints, or proves by LP duality that none exists;
:func:`check_guarantee` runs that search for each constraint in turn and says whether the wrench is
*guaranteed* or only *necessary*.

The LP, for violated rows V, kept rows K and extra physical constraints ``G f <= h``:

.. math::

    \max_{f, t}\ t \quad \text{s.t.}\quad A f = w,\quad N_V f - t \ge d_V,\quad
    N_K f \le d_K,\quad G f \le h,\quad t \le 1 .

A positive optimum gives forces that violate every row of V by at least ``t``; an optimum of at most
zero (or an infeasible program) proves that no preimage violates them all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .lp import solve_lp
from .polyhedron import Polyhedron, check_matrix, check_vector
from .tolerances import DEFAULT, Tolerances

__all__ = ["Preimage", "GuaranteeReport", "find_violating_preimage", "check_guarantee"]


@dataclass(frozen=True)
class Preimage:
    """Outcome of :func:`find_violating_preimage`.

    Attributes
    ----------
    found : bool
        True when forces producing the wrench violate every requested constraint.
    forces : ndarray, shape (n1,) or None
        The witness (for contacts: ``[f_1, ..., f_n]`` stacked, in the insertor frame).
    violation : float
        The smallest violation among the requested rows (``N_i f - d_i``), positive when found;
        the LP optimum (at most 0) otherwise, or ``-inf`` when no preimage exists at all.
    violated : tuple of int
        The rows that were to be violated.
    """

    found: bool
    forces: np.ndarray | None
    violation: float
    violated: tuple


@dataclass(frozen=True)
class GuaranteeReport:
    """Outcome of :func:`check_guarantee`.

    Attributes
    ----------
    guaranteed : bool
        True when no admissible preimage of the wrench violates any constraint.
    realisable : bool
        True when the wrench has at least one admissible preimage at all.
    witnesses : dict
        Row index -> :class:`Preimage` for every constraint that some preimage violates.
    """

    guaranteed: bool
    realisable: bool
    witnesses: dict

    @property
    def verdict(self) -> str:
        """``"guaranteed"``, ``"necessary only"`` or ``"unrealisable"``."""
        if not self.realisable:
            return "unrealisable"
        return "guaranteed" if self.guaranteed else "necessary only"


def _check(P, A, wrench, physical):
    if not isinstance(P, Polyhedron):
        raise InputError(f"P must be a Polyhedron; got {type(P).__name__}")
    A = check_matrix(A, "A", cols=P.dim)
    w = check_vector(wrench, "wrench", size=A.shape[0])
    if physical is not None:
        if not isinstance(physical, Polyhedron) or physical.dim != P.dim:
            raise InputError(f"physical must be a Polyhedron in R^{P.dim}")
    return A, w


def find_violating_preimage(P: Polyhedron, A, wrench, violate, *, keep=None, physical: Polyhedron | None = None,
                            tol: Tolerances = DEFAULT) -> Preimage:
    """Search for ``f`` with ``A f = wrench`` that violates every constraint in ``violate``.

    Parameters
    ----------
    P : Polyhedron
        The constraints ``N f <= d`` (inequalities only are searched over; its equalities are kept).
    A : array-like, shape (n2, n1)
    wrench : array-like, shape (n2,)
    violate : int or sequence of int
        Rows of ``P.normals`` to violate.
    keep : sequence of int, optional
        Rows that must still hold (default: none; the others are free).
    physical : Polyhedron, optional
        Constraints every real preimage obeys, e.g. friction cones and pressing contacts.
    """
    A, w = _check(P, A, wrench, physical)
    idx = np.atleast_1d(np.asarray(violate, dtype=int))
    m = P.normals.shape[0]
    if idx.size == 0 or np.any((idx < 0) | (idx >= m)):
        raise InputError(f"violate must name rows 0..{m - 1} of the constraints; got {violate!r}")
    keep_idx = np.asarray([] if keep is None else keep, dtype=int)
    scale = np.linalg.norm(P.normals, axis=1)
    N, d = P.normals / scale[:, None], P.offsets / scale
    n1 = P.dim
    rows = [np.hstack([-N[idx], np.ones((idx.size, 1))])]
    rhs = [-d[idx]]
    if keep_idx.size:
        rows.append(np.hstack([N[keep_idx], np.zeros((keep_idx.size, 1))]))
        rhs.append(d[keep_idx])
    eq_rows = [np.hstack([A, np.zeros((A.shape[0], 1))])]
    eq_rhs = [w]
    if P.eq_normals.shape[0]:
        eq_rows.append(np.hstack([P.eq_normals, np.zeros((P.eq_normals.shape[0], 1))]))
        eq_rhs.append(P.eq_offsets)
    if physical is not None:
        if physical.normals.shape[0]:
            rows.append(np.hstack([physical.normals, np.zeros((physical.normals.shape[0], 1))]))
            rhs.append(physical.offsets)
        if physical.eq_normals.shape[0]:
            eq_rows.append(np.hstack([physical.eq_normals, np.zeros((physical.eq_normals.shape[0], 1))]))
            eq_rhs.append(physical.eq_offsets)
    c = np.zeros(n1 + 1)
    c[-1] = -1.0
    res = solve_lp(c, np.vstack(rows), np.concatenate(rhs), np.vstack(eq_rows), np.concatenate(eq_rhs),
                   [(None, None)] * n1 + [(None, 1.0)])
    if not res.optimal:
        return Preimage(False, None, -np.inf, tuple(int(i) for i in idx))
    t = -res.value
    f = res.x[:n1]
    if t > tol.feasibility:
        violation = float(np.min(N[idx] @ f - d[idx]) * 1.0)
        return Preimage(True, f, violation, tuple(int(i) for i in idx))
    return Preimage(False, None, float(t), tuple(int(i) for i in idx))


def check_guarantee(P: Polyhedron, A, wrench, *, physical: Polyhedron | None = None,
                    tol: Tolerances = DEFAULT) -> GuaranteeReport:
    """Decide whether every admissible preimage of ``wrench`` satisfies every constraint of ``P``.

    One LP per constraint (:func:`find_violating_preimage` with that row alone), plus one
    feasibility LP for realisability (``A f = wrench`` with ``f`` obeying ``physical``).

    Returns
    -------
    GuaranteeReport
    """
    A, w = _check(P, A, wrench, physical)
    n1 = P.dim
    G = physical.normals if physical is not None else np.zeros((0, n1))
    h = physical.offsets if physical is not None else np.zeros(0)
    E = [A] + ([physical.eq_normals] if physical is not None and physical.eq_normals.shape[0] else [])
    e = [w] + ([physical.eq_offsets] if physical is not None and physical.eq_normals.shape[0] else [])
    feas = solve_lp(np.zeros(n1), G if G.shape[0] else None, h if G.shape[0] else None, np.vstack(E), np.concatenate(e))
    if not feas.optimal:
        return GuaranteeReport(False, False, {})
    witnesses = {}
    for i in range(P.normals.shape[0]):
        pre = find_violating_preimage(P, A, w, i, physical=physical, tol=tol)
        if pre.found:
            witnesses[i] = pre
    return GuaranteeReport(not witnesses, True, witnesses)
