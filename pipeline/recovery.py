r"""Recoveries of blocked states: the second command of a critical point's command sequence.

A *blocked* state (:func:`pipeline.schedule.blocked_states`) rests on something ahead of the
insertor short of the goal (a corner of a square peg on the hole's top face, a round peg's end
face on the face beside the opening, an edge on the rim with a vertex on the wall): the point's
command holds it there, and no push along the insertion brings the part in, since the error
that put it there is lateral. Its recovery is
what an engineer does by hand: keep pressing lightly on the face and slide across it (and turn)
back towards the nominal pose, until the contacts leave the face and the insertor drops in;
then the point's command again. So a critical point with blocked states has
a command *sequence*: the command; on a blocked state, that state's recovery wrench until the
reaction leaves the state's signature (its contacts have left their faces); the command.

Frames and units as in :mod:`pipeline.motion`: insertor frame, wrenches ``[F (N), M (N m)]``
about the schedule's reference point.

The slide (:class:`Recovery`). The configuration error that put the state there is what the
recovery undoes: the twist from the state's witness pose back to the nominal pose (the reference
point's displacement and the rotation vector, insertor frame), projected, in the schedule's
wrench metric, onto the twists that keep the state's contacts closed
(:func:`pipeline.motion.compatible_twist`): the insertor slides on the face it rests on, and
turns, towards where the trajectory meant it, until its contacts leave the face. Its *size* is
the projected twist's ``|v| + l |w|`` (metres, ``l`` the schedule's ``torque_scale``); a state
whose size is below the point's resolution has no slide (nothing to undo): its recovery is the
level and the centring alone (below), which search for the opening from wherever the real error
left the insertor (its ``wrench`` is None).

The wrench. The sum of a *press* and a *drive*. The press is the wrench that balances the state's
contact forces when each contact presses with ``p / K`` newtons and slides under the twist
(friction ``mu p / K`` against its sliding direction): with it alone the insertor rests; the
drive ``b C t`` (``C = diag(I, l^2 I)``, ``t`` the unit twist, ``b`` newtons) then moves it along
the twist under the admittance. Candidates: ``p`` = 2, 5, 10, 20 N (at most ``f_max`` per contact
and within the bound) and ``b = r max(mu, 0.1) p`` for ``r`` = 1.5, 2, 3, 4 (frictionless
contacts still need a drive to move). Each is judged by the
admittance model with the twist as the nominal motion (:class:`pipeline.motion.StatePredictor`):
the contacts stay closed, slide forward within the slip angle, within ``f_max``. The chosen one:
predicted to slide, the largest margin up to the schedule's robustness, then the smallest (in
the schedule's wrench metric).

The level. The slide undoes the error's rotation only as far as it has gone when the contacts
leave the face: the insertor drops into the opening still tilted, hanging on the rim, and a plain
push then turns it further about the rim and wedges it (Whitney's wedging: two-point contact at a
tilt above ``c / (mu a)``, ``c`` the lateral clearance, ``a`` the insertor's radius about the
insertion axis). So the sequence levels it first: the robot holds the nominal orientation
with a rotational stiffness ``k`` (Cartesian impedance about the reference point, compliant in
translation) while pressing with the slide's press ``p`` along the insertion; the press's moment
about a contact at the rim, at most ``p a``, then tilts it by at most ``p a / k``, which
``k = LEVEL_SAFETY p a / theta_w`` keeps at ``1 / LEVEL_SAFETY`` of the wedging tilt
``theta_w = c / (max(mu, 0.1) a)``. The level ends when the orientation is within
``LEVEL_FRACTION theta_w`` of the nominal and the insertor has advanced; then the command. It
needs the clearance (:attr:`pipeline.schedule.ScheduleOptions.clearance`, which the CLI sets);
without it there is no level step. Measured on the paper's square peg (1 um clearance, MuJoCo,
at the 40 N command's admittance): stiffnesses from about 20 to 400 N m / rad level
the hanging peg and let it in at presses of 2 to 40 N (at 20 it stays tilted by 2 mrad under 40
N and wedges, as ``p a / k`` says); the rule gives 50 there (40 with mu = 0.1). Stiffer holds
failed only when the rotation's time constant fell below about 7 ms, which is the simulation's
soft contacts, not the rule (the sequence trials run the level slower, docs/simulation.md).

The centring. The slide aims at the nominal pose from the state's witness; a real error of the
same state differs from the witness (any error of the box that puts the insertor on that face),
and the model places the slide's end within its resolution, not within the clearance: on a tight
fit the levelled insertor can be left resting on the face beside the opening, anywhere within
the box's lateral reach of it, and the level ends without advancing (or it advances, tipping
part way into the opening, and the command after it stalls). Then the sequence searches
for the opening with the wrist sensor: holding the nominal orientation and the level's press, it
reads where the insertor rests (the centre of pressure of the reaction in the plane across the
insertion: with the orientation held stiffly, the centroid of the support) and drives across
the insertion away from it, along each of two lateral axes by that axis's step, then reads
again; an axis whose direction reverses (the insertor has passed over the opening along it)
halves its step, and an axis whose reading is within ``CENTRE_BAND`` of the insertor's radius
of the reference point keeps its direction (the reading says nothing about it). A bisection per
axis: it ends when the insertor advances along the insertion (it has dropped in), when every
step is below ``CENTRE_FLOOR`` times the clearance (converged without finding the opening), or
after a lateral travel of ``limit``. The drive is ``b = CENTRE_RATIO max(mu, 0.1) p`` (twice the
friction the press holds back); the first step is the box's lateral reach over
``CENTRE_STEPS``, the limit ``CENTRE_TRAVEL`` reaches plus the clearance; the reach is the
largest lateral displacement of the reference point over the box's errors. A search that ends
by tipping the insertor part way into the opening can leave it beside it, so the command after
it stalls: the search then runs again from there, at most ``CENTRE_SEARCHES`` times in all
(the one Factory rectangular miss of 200 random errors with a single search got in with two).
What shaped it, in
MuJoCo (20 random errors of the paper's square peg, 1 um clearance; 20 of the AGH square pair):

- The sensor is read with the drive off (the press alone, for a moment before each reading):
  the lateral drive, applied at the reference point above the insertor's end, leans it onto its
  leading edge, so a reading under the drive says where the insertor is going, not where it
  rests, and a drive away from it reverses every step (square: 11 of 20 in with the per-axis
  search read under the drive, 20 of 20 with it off).
- Per axis, not along the one direction away from the reading: on a corner of the face (an
  error off the opening on two sides) the insertor rests on an L whose ends are opposite
  corners of its end face and the press's line passes between them; a single step halved at
  each reversal stopped short (7 of 10 at the first entry point; one traced 137 um off).
- Where it rests, not the force-weighted centre of a compliantly held insertor: under a press
  through the reference, statics put the reaction's centre near the reference whatever the
  support, and on an L it rocks between the ends; the simulation's reading is the centroid of
  the support's contact points (docs/simulation.md), and the band keeps an axis going through
  the readings near the reference (AGH square: 3 of 3 such failures in).

Why the reaction and not the model: every error that leaves the insertor on that face is the same
state to the model (the same contacts), so it cannot say which way the opening is; the reaction
can.

The signature. What a wrist force/torque sensor reads in the state, per newton of contact
force: the unit wrench of the contacts' normal forces on the insertor (their mean row
``[n, (x - c) x n]``, scaled to unit norm in the schedule's metric). Blocked states beside an
opening differ in where they touch, so a robot that stalls (no progress under the command) tells
them apart by the torque of the reaction, and applies that state's recovery.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Recovery", "recovery", "recoveries", "sequenced", "level_parameters", "centre_parameters", "PRESSES", "RATIOS",
           "LEVEL_SAFETY", "LEVEL_FRACTION", "CENTRE_RATIO", "CENTRE_STEPS",
           "CENTRE_TRAVEL", "CENTRE_FLOOR", "CENTRE_BAND", "CENTRE_SEARCHES", "lateral_reach", "lateral_axes"]

PRESSES = (2.0, 5.0, 10.0, 20.0)
"""Newtons: the candidate presses of a recovery, shared among its contacts (those within
``f_max`` per contact and the bound)."""
RATIOS = (1.5, 2.0, 3.0, 4.0)
"""The candidate slides' drives, in multiples of the friction ``mu p`` the press holds back (of
``0.1 p`` when ``mu`` is below 0.1)."""
LEVEL_SAFETY = 20.0
"""The level's stiffness keeps the tilt its press can cause at this fraction's inverse of the
wedging tilt (module docstring)."""
LEVEL_FRACTION = 0.25
"""The level ends within this fraction of the wedging tilt of the nominal orientation."""
CENTRE_RATIO = 2.0
"""The centring's lateral drive, in multiples of the friction ``max(mu, 0.1) p`` its press holds
back."""
CENTRE_STEPS = 5.0
"""The centring's first step along each lateral axis is the box's lateral reach over this."""
CENTRE_TRAVEL = 3.0
"""The centring travels at most this many of the box's lateral reaches, plus the clearance (the
bisection's overshoots included)."""
CENTRE_FLOOR = 0.1
"""The centring has converged when every axis's step is below this fraction of the clearance."""
CENTRE_BAND = 0.05
"""A centring reading within this fraction of the insertor's radius of the reference point, along
an axis, says nothing about that axis (its direction is kept)."""
CENTRE_SEARCHES = 2
"""The search runs at most this many times in a sequence: again from where the command after it
stalls (a search that tipped the insertor part way into the opening and left it beside it)."""


@dataclass(frozen=True, eq=False)
class Recovery:
    """The recovery of one blocked state.

    Attributes
    ----------
    combination : int
        The state's combination index at its critical point.
    twist : ndarray, shape (6,)
        The slide ``[v, w]`` of the reference point, insertor frame, unit size (``|v| + l |w| = 1``).
    distance : float
        Metres: the slide's size (the configuration error it undoes, in ``|v| + l |w|``).
    wrench : ndarray, shape (6,) or None
        The slide's wrench, insertor frame, about the reference point; None when there is no
        slide (``note`` says why): no candidate is predicted to slide, or the error is within the
        resolution, when the recovery is its ``level`` and ``centre`` alone (if it has them).
    signature : ndarray, shape (6,)
        Unit reaction wrench of the state's contacts on the insertor (module docstring).
    outcome : pipeline.motion.Outcome or None
        The admittance model's prediction under ``wrench`` with the slide as the nominal motion.
    note : str or None
    drive : float
        Newtons: the drive's ``b`` in ``wrench`` (0 without one).
    level : dict or None
        The levelling step after the slide (module docstring; :func:`level_parameters`):
        ``wrench`` (6,) the press along the insertion (insertor frame, about the reference
        point), ``stiffness`` (N m / rad) with which the nominal orientation is held,
        ``wedging_tilt`` and ``tilt`` (radians: the level ends within ``tilt`` of the nominal
        orientation); None without the clearance or without a recovery wrench.
    centre : dict or None
        The centring step after a level that ends without advancing, or whose command then
        stalls (module docstring;
        :func:`centre_parameters`): ``wrench`` (the level's press), ``drive`` (N), ``stiffness``
        (the level's), ``axes``, ``step``, ``floor``, ``band``, ``limit`` (m); None without a level.
    """

    combination: int
    twist: np.ndarray
    distance: float
    wrench: np.ndarray | None
    signature: np.ndarray
    outcome: object = None
    note: str | None = None
    drive: float = 0.0
    level: dict | None = None
    centre: dict | None = None

    def to_dict(self) -> dict:
        return {"combination": int(self.combination), "twist": self.twist.tolist(),
                "distance": float(self.distance),
                "wrench": None if self.wrench is None else np.asarray(self.wrench, dtype=float).tolist(),
                "signature": self.signature.tolist(),
                "outcome": None if self.outcome is None else self.outcome.to_dict(), "note": self.note,
                "drive": float(self.drive), "level": self.level, "centre": self.centre}


def _slide(states, combo, reference, length: float):
    """(unit twist (6,) or None, size (m), points (K, 3), normals (K, 3)) of a combination's slide,
    insertor frame (module docstring)."""
    from scipy.spatial.transform import Rotation

    from .contacts.states import perturbed_pose
    from .motion import compatible_twist

    cs = states.contacts_of(combo)
    x = states.points_of(combo)
    n = np.array([c.normal_insertor for c in cs], dtype=float).reshape(-1, 3)
    nominal = states.pose
    witness = perturbed_pose(nominal, np.asarray(combo.witness, dtype=float))
    Rw = witness.rotation
    back = np.r_[Rw.T @ (nominal.apply(reference) - witness.apply(reference)),
                 Rotation.from_matrix(Rw.T @ nominal.rotation).as_rotvec()]
    t = compatible_twist(x, n, back, reference, length)
    size = float(np.linalg.norm(t[:3]) + length * np.linalg.norm(t[3:]))
    return (t / size if size > 0 else None), size, x, n


def _signature(x, n, reference, scaling) -> np.ndarray:
    from .motion import _rows

    w = _rows(x, n, reference).mean(axis=0)
    size = float(np.linalg.norm(scaling * w))
    return w / size if size > 0 else w


def _press(x, n, t, reference, force: float, mu: float) -> np.ndarray:
    """The wrench that balances the contacts' forces (``force`` shared, friction against each
    contact's sliding direction under the twist ``t``), insertor frame about the reference."""
    from .motion import _rows

    f = []
    for r, nn in zip(x, n):
        v = t[:3] + np.cross(t[3:], r - reference)
        m = v - (v @ nn) * nn
        norm = float(np.linalg.norm(m))
        f.append((force / x.shape[0]) * (nn - (mu * m / norm if norm > 1e-12 * (1.0 + float(np.linalg.norm(v))) else 0.0)))
    return -_rows(x, f, reference).sum(axis=0)


def level_parameters(press: float, axis, options) -> dict | None:
    """The levelling step of a recovery whose slide presses with ``press`` newtons (module
    docstring), or None when the schedule's options lack the clearance or the insertor's radius.

    Parameters
    ----------
    press : float
        Newtons along the insertion.
    axis : array-like, shape (3,)
        The insertion direction, insertor frame.
    options : pipeline.schedule.ScheduleOptions

    Returns
    -------
    dict or None
        ``wrench`` (list of 6), ``stiffness`` (N m / rad), ``wedging_tilt``, ``tilt`` (radians).
    """
    c, a = options.clearance, options.insertor_radius
    if not c or not a:
        return None
    u = np.asarray(axis, dtype=float)
    u = u / max(float(np.linalg.norm(u)), 1e-300)
    wedging = float(c) / (max(options.forces.mu, 0.1) * float(a))
    return {"wrench": np.r_[press * u, np.zeros(3)].tolist(), "stiffness": LEVEL_SAFETY * press * float(a) / wedging,
            "wedging_tilt": wedging, "tilt": LEVEL_FRACTION * wedging}


def lateral_axes(axis) -> np.ndarray:
    """Two orthonormal axes across ``axis`` (shape (2, 3)): the frame's axis least along it,
    made square to it, and ``axis`` cross that one."""
    u = np.asarray(axis, dtype=float)
    u = u / max(float(np.linalg.norm(u)), 1e-300)
    e1 = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = e1 - (e1 @ u) * u
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(u, e1)]) + 0.0  # no negative zeros


def lateral_reach(perturbation, pose, reference, axis) -> float:
    """Metres: the largest displacement across ``axis`` of the reference point over the errors
    of ``perturbation``'s box (container frame, about the insertor frame origin; its vertices:
    the displacement is linear in the error). ``reference``: insertor frame; ``axis``: container
    frame."""
    from itertools import product

    lo, hi = np.asarray(perturbation.lower, dtype=float), np.asarray(perturbation.upper, dtype=float)
    u = np.asarray(axis, dtype=float)
    u = u / max(float(np.linalg.norm(u)), 1e-300)
    r = pose.rotation @ np.asarray(reference, dtype=float)
    best = 0.0
    for corner in product(*zip(lo, hi)):
        q = np.asarray(corner)
        d = q[:3] + np.cross(q[3:], r)
        best = max(best, float(np.linalg.norm(d - (d @ u) * u)))
    return best


def centre_parameters(level: dict | None, options, reach: float, axis) -> dict | None:
    """The centring step after ``level`` (module docstring), or None without a level.

    Parameters
    ----------
    level : dict or None
        :func:`level_parameters`' step.
    options : pipeline.schedule.ScheduleOptions
    reach : float
        Metres: the box's lateral reach (:func:`lateral_reach`).
    axis : array-like, shape (3,)
        The insertion direction, insertor frame.

    Returns
    -------
    dict or None
        ``wrench`` (list of 6: the level's press, insertor frame, about the reference point),
        ``drive`` (N, lateral, on top of it), ``stiffness`` (N m / rad, the nominal orientation
        held), ``axes`` (2 x 3: the lateral axes of the search, insertor frame), ``step`` (m: the
        first step along each), ``floor`` (m: converged below it), ``band`` (m: a reading within
        it of the reference along an axis says nothing about that axis), ``limit`` (m of
        lateral travel) and ``searches`` (how many times it may run: again after a command that
        stalls, :data:`CENTRE_SEARCHES`).
    """
    if level is None:
        return None
    press = float(np.linalg.norm(np.asarray(level["wrench"][:3], dtype=float)))
    c = float(options.clearance or 0.0)
    return {"wrench": list(level["wrench"]), "drive": CENTRE_RATIO * max(options.forces.mu, 0.1) * press,
            "stiffness": float(level["stiffness"]), "axes": lateral_axes(axis).tolist(),
            "step": float(reach) / CENTRE_STEPS, "floor": CENTRE_FLOOR * c,
            "band": CENTRE_BAND * float(options.insertor_radius or 0.0),
            "limit": CENTRE_TRAVEL * float(reach) + c, "searches": CENTRE_SEARCHES}


def recovery(states, index: int, options, resolution: float = 0.0) -> Recovery:
    """The recovery of combination ``index`` of ``states`` (a blocked state; module docstring).

    Parameters
    ----------
    states : pipeline.contacts.ContactStates
    index : int
    options : pipeline.schedule.ScheduleOptions
    resolution : float
        Metres: an error below it is not one to undo.

    Returns
    -------
    Recovery
    """
    from .motion import StatePredictor
    from .schedule import wrench_scaling

    combo = states.combinations[index]
    ref = np.asarray(options.reference, dtype=float)
    length = float(options.torque_scale)
    scale = wrench_scaling(options)
    t, size, x, n = _slide(states, combo, ref, length)
    signature = _signature(x, n, ref, scale)
    f = options.forces
    k = x.shape[0]
    cap = min(options.force_bound, (f.f_max or np.inf) * k)
    if t is None or size <= resolution:
        # Nothing to slide back: the state's witness is within the resolution of the nominal
        # pose (the square peg's edge on the 1 um strip of the top face beside the opening). The
        # error that put a real insertor there is not the witness's, so the search for the
        # opening does the work: the level (at the smallest press) and the centring.
        note = (f"its configuration error ({size:.3g} m) is within the resolution ({resolution:.3g} m): "
                f"nothing to slide back")
        level, centre = _level_and_centre(states, options, ref, min(PRESSES[0], cap))
        if centre is not None:
            note += "; the level and the search for the opening, then the command"
        return Recovery(index, np.zeros(6) if t is None else t, size, None, signature, None, note,
                        level=level, centre=centre)
    mu = f.mu
    predictor = StatePredictor(t, ref, length, mu=mu, f_min=f.f_min, f_max=f.f_max, slip_angle=options.slip_angle)
    keys = list(range(k))
    metric = np.r_[np.ones(3), np.full(3, length ** 2)]
    drive = metric * t / float(np.linalg.norm(np.r_[t[:3], length * t[3:]]))  # unit force-equivalent along t
    bound = np.r_[[options.force_bound] * 3, [options.torque_bound] * 3]
    want = options.robustness
    best = None
    for p in [q for q in PRESSES if q <= cap] or [min(PRESSES[0], cap)]:
        press = _press(x, n, t, ref, p, mu)
        for r in RATIOS:
            b = r * max(mu, 0.1) * p
            w = press + b * drive
            if np.any(np.abs(w) > bound * (1.0 + 1e-12)):
                continue
            o = predictor.outcome(keys, x, n, w)
            key = (not o.ok, -min(o.margin, want) if o.ok else 0.0, float(np.linalg.norm(scale * w)))
            if best is None or key < best[0]:
                best = (key, w, o, b, p)
    if best is None or not best[2].ok:
        why = "no candidate within the bound" if best is None else best[2].reason
        return Recovery(index, t, size, None, signature, None if best is None else best[2],
                        f"no candidate recovery wrench is predicted to slide it: {why}")
    level, centre = _level_and_centre(states, options, ref, best[4])
    return Recovery(index, t, size, best[1], signature, best[2], drive=best[3], level=level, centre=centre)


def _level_and_centre(states, options, reference, press: float):
    """The level and centring steps (:func:`level_parameters`, :func:`centre_parameters`) at a
    press of ``press`` newtons along the point's insertion, or ``(None, None)`` without one."""
    twist = getattr(states, "twist", None)
    if twist is None or not np.linalg.norm(twist[:3]) > 0:
        return None, None
    axis = states.pose.rotation.T @ np.asarray(twist[:3], dtype=float)
    level = level_parameters(press, axis, options)
    return level, centre_parameters(level, options, lateral_reach(states.perturbation, states.pose, reference,
                                                                  twist[:3]), axis)


def sequenced(recovery) -> bool:
    """Whether a recovery (a :class:`Recovery` or its schedule.json dict) has steps for the
    command sequence: a slide, or the level and the centring without one."""
    get = recovery.get if isinstance(recovery, dict) else lambda key: getattr(recovery, key)
    return get("wrench") is not None or get("centre") is not None


def recoveries(states, blocked, options, resolution: float = 0.0) -> tuple:
    """:func:`recovery` of every blocked combination index in ``blocked``."""
    return tuple(recovery(states, int(i), options, resolution) for i in blocked)
