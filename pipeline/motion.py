r"""The motion a contact state permits, and the wrenches that produce it (the admittance model).

Frames and units. Everything here is in the **insertor frame**, with twists ``t = [v, w]`` of the
schedule's reference point ``c`` (metres per second and radians per second, or per unit s of the
trajectory) and wrenches ``[F, M]`` about ``c`` (newtons, newton metres). A contact ``i`` has a
point ``r_i`` and a unit normal ``n_i`` (container into insertor); its normal velocity under
``t`` is ``J_i t`` with ``J_i = [n_i, (r_i - c) x n_i]``.

The robot. The schedule models a robot that commands a wrench through an *admittance* about the
reference point, ``C = diag(I, l^2 I)`` per unit damping (``l`` the schedule's ``torque_scale``,
the length of its wrench metric): quasi-statically, ``C t = W + sum_i w_i``, the commanded wrench
plus the contact forces' wrenches moving the insertor at ``t``. ``pipeline simulate`` simulates
the same robot.

Compatible motion (:func:`compatible_twist`). The motion the nominal trajectory asks for, kept
as far as every contact of the state allows: the nominal twist projected, in the metric ``C``,
onto the twists that keep every contact closed (``J t = 0``). Each contact then slides along
the tangential velocity of its point (its *sliding direction*), or is *static* when that
velocity vanishes (a pivot). A state in which no translation that keeps its contacts closed
goes on along the insertion (the nominal translation projected onto those translations keeps
less than a thousandth of its speed: a contact ahead of the insertor, as the floor of a blind
hole or the top face beside a hole) is a *seating* state: nothing more can be asked of it than
to hold its contacts, which are all static. (Pivoting about such a contact is a bounded motion,
ended by the next contact, and does not count as progress.)

Command region (:func:`command_region`). The wrenches ``W`` for which, under the admittance, the
state persists as predicted: every contact held with a normal force in ``[f_min, f_max]``,
sliding contacts sliding forward along their sliding direction (friction ``mu`` times the normal
force against it) within ``slip_angle`` of it, static contacts sticking (tangential force inside
the friction cone, an inscribed square pyramid), and the insertor not moving against the
compatible motion. For a given set of sliding and static contacts the motion and the forces are
linear in ``W``:

.. math::

    C t = W + B \phi, \qquad K t = 0, \qquad \phi = S K \delta q,

with ``K`` the contact rows (normal rows of every contact, two tangential rows of each static
one), ``B`` the wrenches of unit multipliers (a sliding contact's force is ``n - mu m``), and,
where the contacts are statically indeterminate, the forces those of an elastic layer whose
stiffness ``S`` is each row's effective mass under the admittance (``1 / (K_i C^-1 K_i^T)``: the
law of MuJoCo's soft contacts). So the region is the polyhedron ``{W : G W <= h}`` of those
conditions, the image of a halfspace intersection in ``(W, t, phi)`` under the projection onto
``W``, with ``t`` and ``phi`` eliminated exactly. It lies inside the paper's (necessary) region of
the same state whenever the sliding contacts' force rows are the paper's, since its forces obey
them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .polyhedron import Polyhedron

__all__ = ["StateMotion", "compatible_twist", "state_motion", "command_rows", "command_region",
           "AdmittanceSolution", "admittance_solution", "Outcome", "StatePredictor", "SEATING_PROGRESS",
           "STATIC_SPEED"]

SEATING_PROGRESS = 1e-3
"""A state whose compatible motion keeps less than this fraction of the nominal insertion speed
of the reference point is a seating state."""
STATIC_SPEED = 1e-6
"""A contact whose point moves tangentially at less than this fraction of the compatible
motion's speed (``|v| + l |w|``) is static."""
SETTLE_ITERATIONS = 12
"""At most this many fixed-point steps find a seating state's sliding directions
(:meth:`StatePredictor._settling`)."""
SETTLE_TURN = 1e-4
"""Radians: the fixed point is reached when no sliding direction turns by more than this in a
step."""


def _cross3(a, b) -> np.ndarray:
    """The cross product of two 3-vectors (``np.cross`` costs 50 us a call in argument handling;
    the predictor makes thousands of them per critical point)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _skew(v):
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _rows(points, directions, reference) -> np.ndarray:
    """``[d, (r - c) x d]`` per contact, shape (k, 6): velocity rows (and unit-force wrenches)."""
    r = np.asarray(points, dtype=float).reshape(-1, 3) - np.asarray(reference, dtype=float)
    d = np.asarray(directions, dtype=float).reshape(-1, 3)
    m = np.empty((d.shape[0], 6))
    m[:, :3] = d
    m[:, 3] = r[:, 1] * d[:, 2] - r[:, 2] * d[:, 1]  # (r - c) x d, without np.cross's argument handling
    m[:, 4] = r[:, 2] * d[:, 0] - r[:, 0] * d[:, 2]
    m[:, 5] = r[:, 0] * d[:, 1] - r[:, 1] * d[:, 0]
    return m


def compatible_twist(points, normals, nominal, reference, length: float) -> np.ndarray:
    """The nominal twist projected, in the metric ``diag(I, length^2 I)``, onto the twists that
    keep every contact closed.

    Parameters
    ----------
    points, normals : array-like, shape (k, 3)
        Insertor frame.
    nominal : array-like, shape (6,)
        ``[v, w]`` of the reference point, insertor frame.
    reference : array-like, shape (3,)
    length : float
        Metres.

    Returns
    -------
    ndarray, shape (6,)
    """
    t0 = np.asarray(nominal, dtype=float).reshape(6)
    J = _rows(points, normals, reference)
    if J.shape[0] == 0:
        return t0
    Ci = np.array([1.0, 1.0, 1.0] + [1.0 / length ** 2] * 3)  # C^-1
    A = (J * Ci) @ J.T
    lam = np.linalg.lstsq(A, J @ t0, rcond=1e-12)[0]
    return t0 - Ci * (J.T @ lam)


@dataclass(frozen=True, eq=False)
class StateMotion:
    """What a state's contacts permit.

    Attributes
    ----------
    twist : ndarray, shape (6,)
        The compatible motion, insertor frame, per unit s.
    progress : float
        Fraction of the nominal insertion speed that the translations keeping every contact
        closed retain.
    mode : {"sliding", "seating"}
    slidings : tuple
        Per contact: its unit sliding direction (insertor frame), or None (static).
    """

    twist: np.ndarray
    progress: float
    mode: str
    slidings: tuple

    def to_dict(self) -> dict:
        return {"twist": self.twist.tolist(), "progress": self.progress, "mode": self.mode}


def state_motion(points, normals, nominal, reference, length: float) -> StateMotion:
    """The compatible motion of a state, its mode and its contacts' sliding directions (module
    docstring). Arguments as for :func:`compatible_twist`."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    t0 = np.asarray(nominal, dtype=float).reshape(6)
    speed0 = float(np.linalg.norm(t0[:3]))
    if speed0 == 0 and np.linalg.norm(t0[3:]) == 0:
        raise InputError("the nominal twist is zero: no insertion motion to project")
    t = compatible_twist(points, normals, t0, reference, length)
    u = t0[:3] / speed0 if speed0 > 0 else t0[:3]
    # Whether the insertion can go on: the nominal translation projected onto the translations
    # that keep every contact closed (a pivot about a contact ahead is bounded: it ends when
    # another contact closes, and does not count).
    if speed0 > 0:
        Nt = normals
        v = t0[:3] - Nt.T @ np.linalg.lstsq(Nt @ Nt.T, Nt @ t0[:3], rcond=1e-12)[0] if Nt.shape[0] else t0[:3]
        progress = float(v @ u / speed0)
    else:
        progress = float(t[3:] @ t0[3:] / (t0[3:] @ t0[3:]))
    scale = float(np.linalg.norm(t[:3]) + length * np.linalg.norm(t[3:]))
    slidings = []
    for r, n in zip(points, normals):
        v = t[:3] + _cross3(t[3:], r - np.asarray(reference, dtype=float))
        tang = v - (v @ n) * n
        norm = float(np.linalg.norm(tang))
        slidings.append(None if scale == 0 or norm <= STATIC_SPEED * scale else tang / norm)
    mode = "seating" if progress < SEATING_PROGRESS else "sliding"
    if mode == "seating":
        slidings = [None] * len(slidings)
    return StateMotion(t, progress, mode, tuple(slidings))


def _tangents(n, m):
    """Two unit tangents of a contact: along its sliding direction and across it, or (static)
    a fixed pair."""
    if m is None:
        a = _cross3(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
    else:
        a = np.asarray(m, dtype=float)
    return a, _cross3(n, a)


@dataclass(frozen=True, eq=False)
class AdmittanceSolution:
    """The linear maps of the admittance model for one state: ``t = T W`` (twist per unit of
    damping), the normal forces ``lam = L W + l0`` and the static contacts' tangential forces
    ``tau = Q W + q0``, with the rows of each (module docstring).

    Attributes
    ----------
    T : ndarray, shape (6, 6)
    L : ndarray, shape (k, 6)
    Q : ndarray, shape (2 s, 6)
        Tangential multipliers of the static contacts, two per static contact, in the order of
        ``static``.
    static : tuple of int
        The static contacts.
    rank : int
        Rank of the contact rows (6 at most; fewer rows than contacts: statically indeterminate).
    stable : bool
        Whether the contacts' own forces push them apart from penetration: the symmetric part of
        ``D = J C^-1 B`` (normal rows against the contacts' force wrenches, friction included) is
        positive semidefinite. When it is not, friction at a contact far from the reference point
        turns the insertor away from that contact faster than its normal force presses it
        (Painlevé's paradox): the held motion is not the one the insertor takes from rest.
    """

    T: np.ndarray
    L: np.ndarray
    Q: np.ndarray
    static: tuple
    rank: int
    stable: bool = True


def _system(points, normals, slidings, reference, length: float, mu: float):
    """The admittance model's matrices (:func:`admittance_solution`): ``K`` (velocity rows),
    ``B`` (wrenches of unit multipliers), ``S`` (stiffness per row), ``Ci``, the static contacts
    and the reduced system ``A``."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    k = points.shape[0]
    Ci = np.array([1.0, 1.0, 1.0] + [1.0 / length ** 2] * 3)
    rows, forces, static = [], [], []
    for n, m in zip(normals, slidings):
        rows.append(n)
        forces.append(n if m is None else n - mu * np.asarray(m, dtype=float))
    for i, (n, m) in enumerate(zip(normals, slidings)):
        if m is None:
            a, b = _tangents(n, None)
            static.append(i)
            rows += [a, b]
            forces += [a, b]
    where = list(range(k)) + [i for i in static for _ in range(2)]
    K = _rows(points[where], rows, reference)        # (q, 6) velocity rows
    B = _rows(points[where], forces, reference).T    # (6, q) wrenches of unit multipliers
    S = 1.0 / np.maximum(np.einsum("ij,ij->i", K * Ci, K), 1e-300)  # elastic stiffness per row
    KC = K * Ci
    return K, B, S, Ci, KC, KC @ B @ (S[:, None] * K), static


def admittance_solution(points, normals, slidings, reference, length: float, mu: float) -> AdmittanceSolution:
    """Solve the admittance model of a state for a unit wrench basis (the maps are linear).

    Parameters
    ----------
    points, normals : array-like, shape (k, 3)
        Insertor frame.
    slidings : sequence of (3,) or None
        Sliding directions; None: static.
    reference : array-like, shape (3,)
    length : float
        Metres (``C = diag(I, length^2 I)``).
    mu : float
    """
    k = np.asarray(points, dtype=float).reshape(-1, 3).shape[0]
    # phi = S K dq;  t = C^-1 (W + B phi);  K t = 0  =>  (K C^-1 B S K) dq = -K C^-1 W.
    K, B, S, Ci, KC, A, static = _system(points, normals, slidings, reference, length, mu)
    P = np.linalg.pinv(A, rcond=1e-10)
    Phi = -(S[:, None] * K) @ P @ KC  # (q, 6): phi = Phi W
    T = Ci[:, None] * (np.eye(6) + B @ Phi)
    rank = int(np.linalg.matrix_rank(K, tol=1e-9 * max(1.0, float(np.abs(K).max()))))
    D = KC[:k] @ B[:, :k]
    sym = 0.5 * (D + D.T)
    stable = bool(np.linalg.eigvalsh(sym).min() >= -1e-9 * max(1.0, float(np.abs(np.diag(D)).max())))
    return AdmittanceSolution(T, Phi[:k], Phi[k:], tuple(static), rank, stable)


def command_rows(points, normals, slidings, reference, length: float, *, mu: float, f_min: float | None,
                 f_max: float | None, slip_angle: float, twist=None):
    """The rows ``G W <= h`` of :func:`command_region` and what each one asks, as ``(contact,
    kind)``: ``"breaking"`` (normal force at least ``f_min``), ``"excess"`` (at most ``f_max``),
    ``"sliding"`` (slides forward), ``"slip"`` (within the slip angle of its sliding direction),
    ``"sticking"`` (a static contact's tangential force inside its cone), and ``(-1,
    "backwards")`` (the insertor not moving against the compatible motion). When the state's
    contacts are not stable under the admittance (:class:`AdmittanceSolution`), one infeasible
    row labelled ``(-1, "unstable")``.

    Returns
    -------
    (ndarray (r, 6), ndarray (r,), list of (int, str))
        Rows not yet normalised; rows that vanish are left in (zero normals).
    """
    sol = admittance_solution(points, normals, slidings, reference, length, mu)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    if not sol.stable:
        # No wrench holds these contacts as predicted: an infeasible row says so.
        return np.zeros((1, 6)), np.array([-1.0]), [(-1, "unstable")]
    G, h, labels = [], [], []
    for i in range(points.shape[0]):
        if f_min is not None:
            G.append(-sol.L[i])
            h.append(-float(f_min))
            labels.append((i, "breaking"))
        if f_max is not None:
            G.append(sol.L[i])
            h.append(float(f_max))
            labels.append((i, "excess"))
    tan_slip = math.tan(slip_angle)
    ca, sa = math.cos(slip_angle), math.sin(slip_angle)
    for i, (r, n, m) in enumerate(zip(points, normals, slidings)):
        if m is None:
            continue
        a, b = _tangents(n, m)
        Va = _rows(r[None], a[None], reference)[0] @ sol.T  # velocity along m per unit W
        G.append(-Va)
        h.append(0.0)
        labels.append((i, "sliding"))
        # On a slip facet the contact slides at the slip angle from m, and its friction opposes
        # that velocity, not m: the facet's row is solved with the friction turned by the
        # angle, so that the facet is where the model's contact really slides at that angle.
        for sign in (1.0, -1.0):
            turned = list(slidings)
            turned[i] = ca * a + sign * sa * b
            T = admittance_solution(points, normals, turned, reference, length, mu).T
            Va_t = _rows(r[None], a[None], reference)[0] @ T
            Vb_t = _rows(r[None], b[None], reference)[0] @ T
            G.append(sign * Vb_t - tan_slip * Va_t)
            h.append(0.0)
            labels.append((i, "slip"))
    cone = mu / math.sqrt(2.0)  # a square pyramid inscribed in the friction cone
    for j, i in enumerate(sol.static):
        for q in (sol.Q[2 * j], sol.Q[2 * j + 1]):
            G += [q - cone * sol.L[i], -q - cone * sol.L[i]]
            h += [0.0, 0.0]
            labels += [(i, "sticking"), (i, "sticking")]
    if twist is not None and np.linalg.norm(twist) > 0:
        Cw = np.array([1.0, 1.0, 1.0] + [length ** 2] * 3)
        G.append(-(np.asarray(twist, dtype=float) * Cw) @ sol.T)
        h.append(0.0)
        labels.append((-1, "backwards"))
    return np.array(G).reshape(-1, 6), np.array(h, dtype=float), labels


def command_region(points, normals, slidings, reference, length: float, *, mu: float, f_min: float | None,
                   f_max: float | None, slip_angle: float, twist=None, scaling=None):
    """The wrenches under which the state persists as predicted (module docstring).

    Parameters
    ----------
    points, normals, slidings, reference, length, mu
        As for :func:`admittance_solution`.
    f_min, f_max : float or None
        Newtons (None: no such bound).
    slip_angle : float
        Radians: how far a sliding contact's velocity may turn from its sliding direction.
    twist : array-like, shape (6,), optional
        The compatible motion: the insertor must not move against it (``t . C t* >= 0``).
    scaling : array-like, shape (6,), optional
        Rows are made unit in the coordinates ``scaling * W`` (the schedule's dimensionless
        ``(F, M / l)``), where a zero row is told apart from a small one.

    Returns
    -------
    (Polyhedron, list of (int, str))
        ``{W : G W <= h}``, 6-D, and each row's label (:func:`command_rows`). Rows that vanish
        are dropped when they hold for every wrench, and make the region empty otherwise.
    """
    G, h, labels = command_rows(points, normals, slidings, reference, length, mu=mu, f_min=f_min, f_max=f_max,
                                slip_angle=slip_angle, twist=twist)
    s = np.ones(6) if scaling is None else np.asarray(scaling, dtype=float)
    Gs = G / s  # rows in u = s * W
    norms = np.linalg.norm(Gs, axis=1)
    big = max(1.0, float(norms.max()) if norms.size else 1.0)
    keep = norms > 1e-12 * big
    if np.any(~keep & (h < -1e-12 * big)):
        return Polyhedron.empty_set(6), []
    Gs, h = Gs[keep], h[keep]
    labels = [lab for lab, k in zip(labels, keep) if k]
    norms = norms[keep]
    from .schedule import unscale_region

    return unscale_region(Polyhedron(Gs / norms[:, None], h / norms), s), labels


@dataclass(frozen=True)
class Outcome:
    """What the admittance model predicts for a state under a wrench.

    Attributes
    ----------
    ok : bool
        Progress (a seating state: held) with every force within ``f_max`` and the friction as
        assumed.
    active : tuple of int
        The contacts that stay closed pressing with at least ``f_min`` (the command's promise);
        the others release, or touch with less force.
    mode : {"sliding", "seating", "free"}
        Of the contacts that stay closed (``free``: none does).
    forces : tuple of float
        Their normal forces, newtons.
    reason : str or None
        Why not ok.
    margin : float
        Newtons (force-equivalent): how far the prediction is from failing, the least of
        ``f_max`` less each closed contact's normal force, each sliding contact's speed along
        its sliding direction (in newtons of unbalanced force under the admittance), each static
        contact's room inside its cone, and the insertor's speed along the insertion when free;
        0 when not ok.
    """

    ok: bool
    active: tuple
    mode: str
    forces: tuple
    reason: str | None = None
    margin: float = 0.0

    def to_dict(self) -> dict:
        return {"ok": self.ok, "active": list(self.active), "mode": self.mode, "forces": list(self.forces),
                "reason": self.reason, "margin": self.margin}


class StatePredictor:
    """The quasi-static outcome of states under wrenches (:meth:`outcome`): which of a state's
    contacts stay closed (the largest subset whose normal forces press while the others
    separate, under the admittance), and whether the insertor then progresses, or is held,
    within ``f_max`` and with its friction as assumed. Subsets' solutions are cached by their
    contact keys, so states that share contacts share the work.

    Parameters
    ----------
    nominal : array-like, shape (6,)
        The nominal twist of the reference point, insertor frame.
    reference, length, mu, f_min, f_max, slip_angle
        As for :func:`command_rows` (``f_min`` is the pressing margin of a closed contact).
    """

    def __init__(self, nominal, reference, length: float, *, mu: float, f_min: float | None, f_max: float | None,
                 slip_angle: float):
        self.nominal = np.asarray(nominal, dtype=float)
        self.reference = np.asarray(reference, dtype=float)
        self.length, self.mu = float(length), float(mu)
        self.f_min, self.f_max = f_min, f_max
        self.tan_slip = math.tan(slip_angle)
        self._cache = {}
        self._turned = {}
        self._subsets = {}  # (keys, wrench direction) -> the closed subset (positively homogeneous in W)
        self._slipped = {}  # the same -> (closed subset, its contacts' slidings) found by :meth:`_settling`
        self._settle_hints = {}  # keys -> (closed subset, sliding contacts, slidings) last found by :meth:`_settling`

    def _mode(self, keys, points, normals):
        key = tuple(keys)
        hit = self._cache.get(key)
        if hit is None:
            motion = state_motion(points, normals, self.nominal, self.reference, self.length)
            sol = admittance_solution(points, normals, motion.slidings, self.reference, self.length, self.mu)
            hit = self._cache[key] = (motion, sol)
        return hit

    def _slips(self, key, A, j, motion, points, normals, W, sign) -> bool:
        """Whether contact ``A[j]`` slides beyond the slip angle on the side ``sign`` of its
        sliding direction, its friction turned to that angle (as the facet of
        :func:`command_rows`). ``key``: the subset's contact keys, for the cache."""
        n, m = normals[A[j]], motion.slidings[j]
        a, b = _tangents(n, m)
        T = self._turned.get((key, j, sign))
        if T is None:
            alpha = math.atan(self.tan_slip)
            turned = list(motion.slidings)
            turned[j] = math.cos(alpha) * a + sign * math.sin(alpha) * b
            T = self._turned[(key, j, sign)] = admittance_solution(points[A], normals[A], turned, self.reference,
                                                                   self.length, self.mu).T
        r = points[A[j]][None]
        t = T @ W
        va = float(_rows(r, a[None], self.reference)[0] @ t)
        vb = float(_rows(r, b[None], self.reference)[0] @ t)
        return sign * vb > self.tan_slip * va + 1e-12 * (abs(va) + abs(vb))

    def outcome(self, keys, points, normals, wrench) -> Outcome:
        """The outcome of the state with contacts ``keys`` (hashable ids, one per contact; the
        same ids mean the same contact in every state), ``points`` and ``normals`` (insertor
        frame), under ``wrench`` (insertor frame, about the reference point)."""
        import itertools

        points = np.asarray(points, dtype=float).reshape(-1, 3)
        normals = np.asarray(normals, dtype=float).reshape(-1, 3)
        W = np.asarray(wrench, dtype=float).reshape(6)
        k = points.shape[0]
        # Which contacts stay closed depends on the wrench's direction only (forces and motion
        # are linear in it, the tests homogeneous): pushes of several sizes share the search.
        size_w = float(np.linalg.norm(W))
        memo = (tuple(keys), tuple(np.round(W / size_w, 12).tolist())) if size_w > 0 else None
        slipped = self._slipped.get(memo) if memo is not None else None
        if slipped is not None:
            return self._settled(slipped[0], slipped[1], points, normals, W, keys)
        A = self._subsets.get(memo) if memo is not None else None
        if A is not None:
            if A:
                motion, sol = self._mode([keys[i] for i in A], points[A], normals[A])
                lam, t = sol.L @ W, sol.T @ W
            else:
                motion, sol, lam = None, None, np.zeros(0)
                t = np.array([1.0, 1.0, 1.0, *[1.0 / self.length ** 2] * 3]) * W
            return self._judge(A, motion, sol, lam, t, points, normals, W, tuple(keys[i] for i in A))
        J = _rows(points, normals, self.reference)
        for size in range(k, -1, -1):
            for A in itertools.combinations(range(k), size):
                A = list(A)
                if A:
                    motion, sol = self._mode([keys[i] for i in A], points[A], normals[A])
                    if not sol.stable:
                        continue  # not a motion the insertor takes from rest
                    lam = sol.L @ W
                    t = sol.T @ W
                else:
                    motion, lam = None, np.zeros(0)
                    t = np.array([1.0, 1.0, 1.0, *[1.0 / self.length ** 2] * 3]) * W
                if lam.size and lam.min() < 0:
                    continue
                rest = [i for i in range(k) if i not in A]
                scale = float(np.linalg.norm(t[:3]) + self.length * np.linalg.norm(t[3:])) or 1.0
                if rest and (J[rest] @ t).min() < -1e-9 * scale:
                    continue  # a released contact would close again: not this subset
                if memo is not None:
                    self._subsets[memo] = A
                return self._judge(A, motion, sol if A else None, lam, t, points, normals, W,
                                   tuple(keys[i] for i in A))
        found = self._settling(points, normals, W, J, list(keys))
        if found is not None:
            if memo is not None:
                self._slipped[memo] = found[:2]
            return self._settled(*found[:2], points, normals, W, keys, sol=found[2])
        return Outcome(False, (), "free", (), "no consistent set of closed contacts")

    def _settled(self, A, slidings, points, normals, W, keys, sol=None) -> Outcome:
        """The outcome of a seating subset ``A`` with some contacts sliding (``slidings``, from
        :meth:`_settling`; ``sol`` its admittance solution when at hand)."""
        motion = self._mode([keys[i] for i in A], points[A], normals[A])[0]
        motion = StateMotion(motion.twist, motion.progress, motion.mode, tuple(slidings))
        if sol is None:
            sol = admittance_solution(points[A], normals[A], slidings, self.reference, self.length, self.mu)
        key = ("settling", tuple(keys[i] for i in A),
               tuple(None if m is None else tuple(np.round(m, 9).tolist()) for m in slidings))
        return self._judge(A, motion, sol, sol.L @ W, sol.T @ W, points, normals, W, key)

    def _settling(self, points, normals, W, J, keys):
        """A seating subset of closed contacts with some of them sliding, consistent under ``W``.

        A seating state's contacts are all static in its mode (:func:`state_motion`: it permits
        no further insertion). With friction that can leave no consistent subset: the contacts
        that stick pull (a negative normal force), and releasing one lets the insertor turn into
        it (the chamfered peg tipping about its rim on the floor, its side against the bore).
        The contact then slides, its friction ``mu`` times its normal force against its motion:
        per seating subset (largest first) and set of sliding contacts (smallest first), the
        sliding directions are found by fixed-point iteration (from the frictionless motion,
        each contact's tangential velocity under the last solution, at most
        :data:`SETTLE_ITERATIONS` times, until they turn by less than :data:`SETTLE_TURN`), and the
        subset is consistent when its normal forces press, the released contacts stay open and
        each sliding contact moves along its direction. Returns ``(subset, slidings, solution)``
        or None.
        The mode found for a state (its ``keys``) is tried first for the next wrench (the
        candidates of a command differ a little).
        """
        import itertools

        k = points.shape[0]

        hint = self._settle_hints.get(tuple(keys))

        def modes():
            if hint is not None:
                yield hint  # (A, S, slidings): the last mode found, from its directions
            for size in range(k, 0, -1):
                for A in itertools.combinations(range(k), size):
                    A = list(A)
                    # The subset's mode, as the search before this one cached it.
                    if self._mode([keys[i] for i in A], points[A], normals[A])[0].mode != "seating":
                        continue
                    for ns in range(1, size + 1):
                        for S in itertools.combinations(range(size), ns):
                            # The hinted mode too: from the frictionless start it may settle
                            # where the warm start did not.
                            yield A, S, None

        for A, S, start in modes():
            rest = [i for i in range(k) if i not in A]
            slidings = self._slide_directions(points[A], normals[A], S, W, start)
            if slidings is None:
                continue
            sol = admittance_solution(points[A], normals[A], slidings, self.reference, self.length, self.mu)
            if not sol.stable:
                continue
            lam, t = sol.L @ W, sol.T @ W
            if lam.min() < 0:
                continue
            scale = float(np.linalg.norm(t[:3]) + self.length * np.linalg.norm(t[3:])) or 1.0
            if rest and (J[rest] @ t).min() < -1e-9 * scale:
                continue
            self._settle_hints[tuple(keys)] = (A, S, slidings)
            return A, slidings, sol
        return None

    def _slide_directions(self, points, normals, S, W, start=None):
        """Fixed-point sliding directions of the contacts ``S`` of a subset (the others static)
        under ``W`` (:meth:`_settling`), from ``start`` (slidings, or None: the frictionless
        motion's), or None when they do not settle or a contact does not move."""
        k = points.shape[0]
        slidings = [None] * k
        for j in S:
            slidings[j] = _tangents(normals[j], None)[0]  # any tangent: without friction it is not used
        # Only the sliding contacts' friction columns of B change from step to step.
        K, B0, Sk, Ci, KC, _, _ = _system(points, normals, slidings, self.reference, self.length, 0.0)
        SK = Sk[:, None] * K
        cols = list(S)

        def solve(dirs, mu):
            B = B0.copy()
            if mu:
                B[:, cols] -= mu * _rows(points[cols], np.array([dirs[j] for j in cols]), self.reference).T
            phi = -SK @ (np.linalg.pinv(KC @ B @ SK, rcond=1e-10) @ (KC @ W))
            t = Ci * (W + B @ phi)
            out = list(dirs)
            scale = float(np.linalg.norm(t[:3]) + self.length * np.linalg.norm(t[3:])) or 1.0
            for j in S:
                v = t[:3] + _cross3(t[3:], points[j] - self.reference)
                tang = v - (v @ normals[j]) * normals[j]
                norm = float(np.linalg.norm(tang))
                if norm <= STATIC_SPEED * scale:
                    return out, False
                out[j] = tang / norm
            return out, True

        if start is not None:
            slidings, moving = list(start), True
        else:
            slidings, moving = solve(slidings, 0.0)
        for _ in range(SETTLE_ITERATIONS):
            if not moving:
                return None
            new, moving = solve(slidings, self.mu)
            turn = max(float(np.linalg.norm(np.asarray(new[j]) - np.asarray(slidings[j]))) for j in S)
            slidings = new
            if turn < SETTLE_TURN and moving:
                return tuple(slidings)
        return None

    def _judge(self, A, motion, sol, lam, t, points, normals, W, key=()) -> Outcome:
        forces = tuple(float(x) for x in lam)
        speed = self.nominal[:3]
        u = speed / np.linalg.norm(speed) if np.linalg.norm(speed) > 0 else speed
        if not A:
            ahead = float(t[:3] @ u)
            ok = ahead > 0
            return Outcome(ok, (), "free", (), None if ok else "the insertor moves away from the insertion, free",
                           max(ahead, 0.0))
        margins = [] if self.f_max is None else [float(self.f_max - lam.max())]
        if self.f_max is not None and lam.max() > self.f_max:
            j = int(np.argmax(lam))
            return Outcome(False, tuple(A), motion.mode, forces,
                           f"contact {A[j]} would press with {lam[j]:.3g} N, more than f_max ({self.f_max:g} N)")
        for j, i in enumerate(A):
            m = motion.slidings[j]
            if m is None:
                continue
            n = normals[i]
            a, b = _tangents(n, m)
            v = t[:3] + _cross3(t[3:], points[i] - self.reference)
            va, vb = float(v @ a), float(v @ b)
            if va < 0:
                return Outcome(False, tuple(A), motion.mode, forces, f"contact {i} would slide backwards (jammed)")
            margins.append(va)
            if abs(vb) > self.tan_slip * va + 1e-12 * (abs(va) + abs(vb)) and \
                    self._slips(key, A, j, motion, points, normals, W, 1.0 if vb > 0 else -1.0):
                return Outcome(False, tuple(A), motion.mode, forces,
                               f"contact {i} would slip sideways, off its sliding direction")
        cone = self.mu / math.sqrt(2.0)
        floor = self.f_min if self.f_min is not None else 0.0
        for j, i in enumerate(sol.static):
            tau = sol.Q[2 * j: 2 * j + 2] @ W
            if lam[i] < floor:
                # Touching with less than the bias force: not promised, and its friction (at most
                # mu f_min) may give way in a micro-slip without moving the insertor.
                continue
            if np.any(np.abs(tau) > cone * lam[i] + 1e-9 * max(1.0, abs(lam[i]))):
                return Outcome(False, tuple(A), motion.mode, forces, f"static contact {A[i]} would slip")
            margins.append(float(cone * lam[i] - np.abs(tau).max()))
        if motion.mode == "sliding" and float(t[:3] @ motion.twist[:3] + self.length ** 2 * (t[3:] @ motion.twist[3:])) <= 0:
            return Outcome(False, tuple(A), motion.mode, forces, "the insertor would not move along the insertion")
        kept = tuple(i for j, i in enumerate(A) if lam[j] >= floor)
        return Outcome(True, kept, motion.mode, forces, None, min(margins) if margins else 0.0)
