"""Contact force constraints (paper, section 5): linear constraints on each contact's reaction force.

Convention. ``f_i`` is the reaction force the container exerts on the insertor at contact i, so the
applied wrench is ``F = A f`` with ``A`` the quasi-statics matrix of equation (4)
(:func:`pipeline.statics.quasi_statics_matrix`): ``F + sum f_i = 0``. Normals point from the
container into the insertor; sliding directions are the insertor's motion at the contact, in the
tangent plane. Everything is in one frame (the insertor frame in the schedule), in newtons.

For each contact, as rows ``G f <= h``:

1. breaking contact: ``n . f >= f_min`` (a bias force ``f_min > 0`` keeps the contact pressed);
2. excess force: ``n . f <= f_max``;
3. jamming avoidance, sliding along ``m``: ``(-m cos t - n sin t) . f >= 0`` with ``tan t = mu``
   (the paper writes ``sin t = mu``; the friction cone's half-angle has ``tan t = mu``: NOTES.md).
   The reaction must lie on (or beyond) the friction cone's edge that opposes the motion, which is
   what sliding, rather than sticking, requires. Without a sliding direction (a static contact)
   there is no jamming row;
4. the rest of the friction cone, with ``lateral_mu`` (by default ``mu``: the full cone): for a
   sliding contact, lateral slip bounds ``|l . f| <= lateral_mu n . f``, ``l = n x m``, so that it
   does not slip sideways; for a static contact, the square pyramid ``|a . f|, |b . f| <=
   lateral_mu n . f`` around its normal (``a, b`` tangent), which contains its friction cone (the
   necessary condition for sticking). ``lateral_mu = None`` leaves these rows out (the behaviour
   before the full cone became the default: the friction across the sliding direction free).

The same rows in the plane (2-D points, normals and sliding directions; wrench ``(Fx, Fy, M)``)
come from :func:`planar_contact_force_constraints`, which reproduces the paper's section 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .polyhedron import Polyhedron, check_vector

__all__ = ["ForceParameters", "contact_force_constraints", "planar_contact_force_constraints",
           "combination_force_constraints", "constraint_labels", "CONSTRAINT_KINDS"]

#: The kinds of contact force constraint.
CONSTRAINT_KINDS = ("breaking", "excess", "jamming", "lateral")


@dataclass(frozen=True)
class ForceParameters:
    """Parameters of the contact force constraints.

    Attributes
    ----------
    mu : float
        Coulomb friction coefficient (default 0.25, the paper's).
    f_min : float
        Bias normal force, newtons (default 1.0). ``None`` drops the breaking-contact row.
    f_max : float
        Largest normal force, newtons (default 50.0). ``None`` drops the excess-force row.
    lateral_mu : float, None or "mu"
        Friction of the lateral slip rows (sliding contacts) and of the cone rows (static ones);
        ``"mu"`` (the default): the same as ``mu``, the full friction cone; None leaves them out.
    """

    mu: float = 0.25
    f_min: float | None = 1.0
    f_max: float | None = 50.0
    lateral_mu: float | None | str = "mu"

    def __post_init__(self):
        if isinstance(self.lateral_mu, str):
            if self.lateral_mu != "mu":
                raise InputError(f"lateral_mu must be a number, None or 'mu'; got {self.lateral_mu!r}")
            object.__setattr__(self, "lateral_mu", self.mu)
        for name in ("mu",) if self.lateral_mu is None else ("mu", "lateral_mu"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be a finite nonnegative number; got {v!r}")
        for name in ("f_min", "f_max"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                      and v >= 0):
                raise InputError(f"{name} must be a nonnegative number of newtons or None; got {v!r}")
        if self.f_min is not None and self.f_max is not None and self.f_min > self.f_max:
            raise InputError(f"f_min ({self.f_min}) must not exceed f_max ({self.f_max})")


def _rows(n, m, lateral, params: ForceParameters):
    t = math.atan(params.mu)
    rows, rhs = [], []
    if params.f_min is not None:
        rows.append(-n)
        rhs.append(-params.f_min)
    if params.f_max is not None:
        rows.append(n)
        rhs.append(params.f_max)
    if m is not None:
        rows.append(m * math.cos(t) + n * math.sin(t))
        rhs.append(0.0)
        if lateral is not None and params.lateral_mu is not None:
            tl = math.atan(params.lateral_mu)
            rows += [lateral * math.cos(tl) - n * math.sin(tl), -lateral * math.cos(tl) - n * math.sin(tl)]
            rhs += [0.0, 0.0]
    elif lateral is not None and params.lateral_mu is not None:
        # A static contact: the square pyramid around the normal that contains its cone.
        tl = math.atan(params.lateral_mu)
        a, b = lateral
        for d in (a, -a, b, -b):
            rows.append(d * math.cos(tl) - n * math.sin(tl))
            rhs.append(0.0)
    dim = n.shape[0]
    return (np.array(rows).reshape(-1, dim), np.array(rhs, dtype=float))


def _kinds(has_sliding: bool, params: ForceParameters, lateral: bool = True) -> list:
    """The kinds of one contact's rows, in the order of :func:`_rows`."""
    out = []
    if params.f_min is not None:
        out.append("breaking")
    if params.f_max is not None:
        out.append("excess")
    if has_sliding:
        out.append("jamming")
        if lateral and params.lateral_mu is not None:
            out += ["lateral", "lateral"]
    elif lateral and params.lateral_mu is not None:
        out += ["lateral"] * 4
    return out


def constraint_labels(slidings, params: ForceParameters = ForceParameters(), planar: bool = False) -> list:
    """What each row of :func:`combination_force_constraints` constrains.

    Parameters
    ----------
    slidings : sequence of array-like or None
        Per contact, as given to :func:`combination_force_constraints`.
    planar : bool
        Planar rows (no lateral rows).

    Returns
    -------
    list of (int, str)
        Per row: the contact and the kind (``"breaking"``, ``"excess"``, ``"jamming"``,
        ``"lateral"``).
    """
    return [(i, kind) for i, m in enumerate(slidings) for kind in _kinds(m is not None, params, not planar)]


def _directions(normal, sliding, dim):
    n = check_vector(normal, "normal", size=dim)
    if abs(np.linalg.norm(n) - 1) > 1e-9:
        raise InputError(f"normal must be a unit vector; got norm {np.linalg.norm(n):.6g}")
    if sliding is None:
        return n, None
    m = check_vector(sliding, "sliding", size=dim)
    if abs(np.linalg.norm(m) - 1) > 1e-9 or abs(n @ m) > 1e-9:
        raise InputError("sliding must be a unit vector orthogonal to the normal; "
                         f"got norm {np.linalg.norm(m):.6g}, normal . sliding = {n @ m:.3g}")
    return n, m


def contact_force_constraints(normal, sliding, params: ForceParameters = ForceParameters()):
    """Rows ``G f <= h`` on one contact's reaction force (3-D).

    Parameters
    ----------
    normal : array-like, shape (3,)
        Unit normal, container into insertor.
    sliding : array-like, shape (3,), or None
        Unit sliding direction, orthogonal to the normal; None: a static contact (no jamming row;
        the cone rows when ``params.lateral_mu`` is set).
    params : ForceParameters

    Returns
    -------
    G : ndarray, shape (k, 3)
    h : ndarray, shape (k,)
    """
    n, m = _directions(normal, sliding, 3)
    if m is None:
        a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        return _rows(n, None, (a, np.cross(n, a)), params)
    return _rows(n, m, np.cross(n, m), params)


def planar_contact_force_constraints(normal, sliding, params: ForceParameters = ForceParameters()):
    """Rows ``G f <= h`` on one planar contact force ``(fx, fy)``; lateral rows do not exist in 2-D."""
    n, m = _directions(normal, sliding, 2)
    return _rows(n, m, None, params)


def combination_force_constraints(normals, slidings, params: ForceParameters = ForceParameters()) -> Polyhedron:
    """The separable polyhedron of a combination's contact forces, ``(f_1, ..., f_n)``.

    Parameters
    ----------
    normals : array-like, shape (n, d)
        d = 3 (or 2 for planar data).
    slidings : sequence of array-like shape (d,) or None
    params : ForceParameters

    Returns
    -------
    Polyhedron
        In R^(d n); each row involves one contact's force (so ``project(..., method="auto")``
        takes the block method).
    """
    normals = np.asarray(normals, dtype=float)
    if normals.ndim != 2 or normals.shape[1] not in (2, 3) or normals.shape[0] == 0:
        raise InputError(f"normals must have shape (n, 2) or (n, 3) with n >= 1; got {normals.shape}")
    if len(slidings) != normals.shape[0]:
        raise InputError(f"slidings must have one entry per contact ({normals.shape[0]}); got {len(slidings)}")
    d = normals.shape[1]
    make = contact_force_constraints if d == 3 else planar_contact_force_constraints
    per_contact = []
    for n, m in zip(normals, slidings):
        key = (d, n.tobytes(), None if m is None else np.asarray(m, dtype=float).tobytes(), params)
        rows = _CONTACT_ROWS.get(key)
        if rows is None:
            if len(_CONTACT_ROWS) > 4096:
                _CONTACT_ROWS.clear()
            rows = _CONTACT_ROWS[key] = make(n, m, params)
        per_contact.append(rows)
    N = np.zeros((sum(G.shape[0] for G, _ in per_contact), d * normals.shape[0]))
    r = 0
    for i, (G, _) in enumerate(per_contact):
        N[r:r + G.shape[0], d * i:d * i + d] = G
        r += G.shape[0]
    # The rows were checked when they were made (unit normals, finite parameters).
    return Polyhedron.trusted(N, np.concatenate([h for _, h in per_contact]), np.zeros((0, N.shape[1])), np.zeros(0))


#: Rows of single contacts, keyed by their data: a contact appears in many combinations.
_CONTACT_ROWS: dict = {}
