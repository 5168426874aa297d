"""Random configuration errors: a critical point's schedule used as a robot would use it.

The trials of :mod:`.campaign` start at each contact state's witness, the pose the model found
for it. A robot meets other errors: any in the perturbation box, in whatever state they put the
insertor. Here errors ``dq`` are drawn uniformly from a critical point's box, and each is
played out in MuJoCo as a robot following the schedule would:

1. *Approach.* The insertor at the nominal pose perturbed by ``dq``, moved back along the
   insertion until it touches nothing (and :data:`STANDOFF` resolutions further), under the
   point's command wrench for :data:`APPROACH` trial durations, at the admittance that moves
   the free insertor by :data:`TRAVEL` times the box's translational bound (plus the standoff)
   in one (a peg that meets a chamfer halfway slides down it in the second).
2. *In* when it ends past the point: deeper than the nominal pose by the distance to the
   schedule's last critical point (the goal), less the resolution; or moving on along the
   insertion (at least a tenth of its free speed over the second half) with the reaction
   against the insertion (contacts whose normal opposes it by more than 60 degrees from square)
   below half the command's push (sliding down the walls of the opening or a chamfer, whose
   normal is that far against the insertion: a 45 degree chamfer with mu = 0.25 takes a fifth
   of a 5 N push; not resting on something ahead, which takes all of it, nor tipping about it,
   which creeps at a hundredth of the free speed); with no contact force above ``f_max``.
3. *Sequence.* Otherwise, when it has stalled on something ahead and the point has recoveries:
   the robot reads the reaction (the unit wrench of MuJoCo's normal contact forces on the
   insertor, in the schedule's metric), takes the recovery whose signature is nearest (largest
   cosine) among every point's before the goal (an error can carry the insertor past this
   point's states into a later one's: the AGH square's first point has none, its second has the
   face beside the opening; the back-off from an error that overlaps the container can bring it
   back to an earlier one's), and runs that state's sequence, with its point's command, from
   where it stalled
   (:func:`.campaign.sequence_trial`: the slide, the level, the search for the opening where
   the level or the command after it stalls, the command), with the identified state's
   contacts as the ones to leave (the robot's belief; a wrong identification plays out as it
   would). In when the sequence brings it in, or when the command, run on from where the
   sequence ended for :data:`APPROACH` durations at the approach's admittance, gets it in by
   step 2.

Against it, from the same start and for as long as the robot took (the approach, plus the
sequence's phases and the command run on where they ran), judged by step 2: the plain push (``push`` newtons along the
insertion, no torque) at the admittance that gives it the approach's free travel per unit time,
and the command alone (``command_long``: whether the sequence was needed, or time alone would
have done).

The summary per point: how many errors got in under the command alone, with the sequence, and
under the push; how many stalled, how many the sequence was run for, and how many were not
meaningful (MuJoCo could not place the start: a start that overlaps the container after the
back-off). Errors are seeded per point (the same input gives the same trials).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..realisation import ContactSpec
from ..trajectory import Pose
from .trial import run_trial

__all__ = ["error_trials", "error_trial", "summarise_errors", "STANDOFF", "TRAVEL", "APPROACH"]

STANDOFF = 5.0
"""The approach starts this many resolutions (at least 1 um) short of the first touch."""
TRAVEL = 4.0
"""The approach's free travel per trial duration, in multiples of the box's translational bound
along the insertion (plus the standoff)."""
APPROACH = 2
"""Trial durations of the approach."""


def _reaction(obs, reference, scaling) -> np.ndarray | None:
    """The unit wrench of the normal contact forces on the insertor at the end of ``obs``
    (insertor frame, about ``reference``, unit norm in the metric ``scaling``); None without
    force."""
    from ..motion import _rows

    load = [c for c in obs.final_contacts if c["force"] > 1e-4]
    if not load:
        return None
    x = np.array([c["point"] for c in load], dtype=float)
    n = np.array([c["normal"] for c in load], dtype=float) @ obs.end_pose.rotation  # rows: R^T n
    w = np.array([c["force"] for c in load], dtype=float) @ _rows(x, n, reference)
    size = float(np.linalg.norm(scaling * w))
    return w / size if size > 0 else None


def _identify(obs, stages, reference):
    """The recovery whose signature is nearest the stalled insertor's reaction, among the
    recoveries of ``stages`` (``(context, point)`` of this critical point and the others before the
    goal: an error can carry the insertor past this point's states into a later one's, and the
    back-off from an error that overlaps the container bring it back to an earlier one's), as
    ``(context, point, recovery)``; None when there is none or no reaction."""
    options = [(ctx, point, rec) for ctx, point in stages for rec in (ctx.recoveries or {}).values()]
    if not options:
        return None
    w = _reaction(obs, reference, options[0][0].scaling)
    if w is None:
        return None
    return max(options, key=lambda o: float((o[0].scaling * np.asarray(o[2]["signature"], dtype=float))
                                            @ (o[0].scaling * w)))


def _is_in(obs, ctx, goal: float, free_speed: float, force: float) -> bool:
    """Step 2 of the module docstring."""
    if ctx.f_max is not None and obs.settled_force > ctx.f_max * (1.0 + 1e-3):
        return False
    u = ctx.insertion
    depth = float((obs.end_pose.translation - ctx.pose.translation) @ u)
    if depth >= goal - max(ctx.resolution, 1e-6):
        return True
    return obs.speed >= 0.1 * free_speed and obs.blocked < 0.5 * force


def _start(sim, ctx, dq, standoff: float):
    """The start pose of an error: the perturbed nominal pose moved back along the insertion
    until MuJoCo finds no contact deeper than the model's surface error, then ``standoff``."""
    import mujoco

    from ..contacts.states import perturbed_pose
    from .trial import _back_off, _contacts

    P = perturbed_pose(ctx.pose, dq)
    data = mujoco.MjData(sim.model)
    is_insertor = np.zeros(sim.model.ngeom, dtype=bool)
    is_insertor[sim.insertor_geoms] = True
    p = _back_off(sim, data, is_insertor, P.rotation, P.translation, ctx.insertion)
    _, _, _, dist = _contacts(is_insertor, data)
    if dist.size and float(-dist.min()) > max(1e-10, 2.0 * sim.surface_error):
        return None
    return Pose(P.rotation, p - standoff * ctx.insertion)


def error_trials(sim, ctx, point: dict, goal: float, *, errors: int, seed: int = 0, push: float = 10.0,
                 index: int = 0, progress=None, others=()) -> list:
    """The random-error trials of one critical point (module docstring): ``errors`` errors drawn
    uniformly from its box (seeded by ``seed`` and the point's ``index``), each
    :func:`error_trial`.

    Parameters
    ----------
    sim : pipeline.simulation.model.SimulationModel
    ctx : the point's context (:func:`pipeline.simulation.campaign._context`)
    point : dict
        The critical point of schedule.json.
    goal : float
        Metres along the insertion from this point's nominal pose to the schedule's last point's.
    errors : int
        Errors drawn.
    seed, index : int
        The random stream's seed and the point's position in the schedule.
    push : float
        Newtons of the baseline push.
    progress : callable, optional
        Called with no argument after each error.
    others : sequence of (context, dict)
        The schedule's other critical points before the goal, whose recoveries a stall may call
        for.

    Returns
    -------
    list of dict
        :func:`error_trial`'s, one per error.
    """
    if isinstance(errors, bool) or not isinstance(errors, int) or errors < 0:
        raise InputError(f"errors must be a nonnegative integer; got {errors!r}")
    pert = point.get("perturbation")
    if ctx.command is None or errors == 0 or not pert:
        return []
    lo, hi = np.asarray(pert["lower"], dtype=float), np.asarray(pert["upper"], dtype=float)
    rng = np.random.default_rng([seed, index, 7])
    out = []
    for _ in range(int(errors)):
        out.append(error_trial(sim, ctx, point, goal, rng.uniform(lo, hi), push=push, others=others))
        if progress is not None:
            progress()
    return out


def error_trial(sim, ctx, point: dict, goal: float, dq, *, push: float = 10.0, others=()) -> dict:
    """One configuration error ``dq`` (6: ``[dp (m), dw (rad)]`` from the point's nominal pose, as
    :func:`pipeline.contacts.perturbed_pose` takes it) played out (module docstring); ``others``
    as for :func:`error_trials`.

    Returns
    -------
    dict
        ``dq``, ``command`` (in under the command alone), ``sequence`` (None when not run;
        else whether it got in), ``identified`` (the recovery's critical point and combination),
        ``sequence_outcome`` (the sequence trial's ``outcome``), ``centre`` (how its centring
        ended, None when not run), ``in`` (either),
        ``push`` (in under the push for as long), ``command_long`` (in under the command alone
        for as long), ``seconds`` (the robot's time), ``depth`` (m, under the command, from the
        nominal pose along the insertion), ``note`` (why the error is not meaningful, or None).
    """
    from .campaign import RECOVERY_SPAN, first_wrench, sequence_trial

    dq = np.asarray(dq, dtype=float).reshape(6)
    entry = {"dq": dq.tolist(), "command": None, "sequence": None, "identified": None, "sequence_outcome": None,
             "centre": None, "in": None, "push": None, "command_long": None, "seconds": None, "depth": None,
             "note": None}
    u = ctx.insertion
    R0 = ctx.pose.rotation
    force = float((R0 @ ctx.command[:3]) @ u) if ctx.command is not None else 0.0
    if force <= 0:
        entry["note"] = "the point's command does not push along the insertion"
        return entry
    pert = point["perturbation"]
    lo, hi = np.asarray(pert["lower"], dtype=float), np.asarray(pert["upper"], dtype=float)
    standoff = STANDOFF * max(ctx.resolution, 1e-6)
    bound = float(np.abs(R0.T @ u) @ np.maximum(np.abs(lo[:3]), np.abs(hi[:3])))
    travel = TRAVEL * bound + standoff
    T = sim.options.duration
    spn = travel / (force * T)
    start = _start(sim, ctx, dq, standoff)
    if start is None:
        entry["note"] = "the start overlaps the container after the back-off"
        return entry
    entry["seconds"] = APPROACH * T
    obs = run_trial(sim, start, ctx.command, [], u, speed_per_newton=spn, realise_tol=1.0, duration=APPROACH * T)
    entry["depth"] = float((obs.end_pose.translation - ctx.pose.translation) @ u)
    entry["command"] = _is_in(obs, ctx, goal, spn * force, force)
    if not entry["command"] and obs.blocked > 0.5 * force:
        found = _identify(obs, [(ctx, point), *others], sim.reference)
        if found is not None:
            owner, owner_point, rec = found
            combo = next(c for c in owner_point["combinations"] if c["index"] == rec["combination"])
            claimed = [ContactSpec.from_dict(c, owner.pose.rotation) for c in combo["contacts"]]
            entry["identified"] = [int(owner.index), int(rec["combination"])]
            seq = sequence_trial(sim, owner, obs.end_pose, claimed, first_wrench(rec), rec,
                                 realise_tol=1.0, level=rec.get("level"), centre=rec.get("centre"), end_pose=True)
            entry["sequence"] = bool(seq.get("success"))
            o = seq.get("observed") or {}
            entry["sequence_outcome"] = o.get("outcome")
            entry["centre"] = (o.get("centre") or {}).get("ended")
            centred = o.get("centre") or {}
            commands = 1 + int(centred.get("commands", centred.get("after") == "command"))  # spans of the command
            entry["seconds"] = APPROACH * T + commands * RECOVERY_SPAN * T + sum(
                float((o.get(phase) or {}).get("seconds") or 0.0) for phase in ("slide", "level", "centre"))
            end = seq.get("end_pose")
            if not entry["sequence"] and end is not None:
                # Not in by the sequence trial's own test (its state's contacts off their faces
                # and deeper by its depth under the command, at the slide's admittance): the
                # robot goes on under the command, as after the approach, and is judged as there.
                fin = run_trial(sim, end, ctx.command, [], u, speed_per_newton=spn, realise_tol=1.0,
                                duration=APPROACH * T)
                entry["sequence"] = _is_in(fin, ctx, goal, spn * force, force)
                entry["seconds"] += APPROACH * T
    entry["in"] = bool(entry["command"] or entry["sequence"])
    p_obs = run_trial(sim, start, np.r_[push * (R0.T @ u), np.zeros(3)], [], u,
                      speed_per_newton=travel / (push * T), realise_tol=1.0, duration=entry["seconds"])
    entry["push"] = _is_in(p_obs, ctx, goal, travel / T, push)
    if entry["sequence"] is None:
        entry["command_long"] = entry["command"]
    else:
        c_obs = run_trial(sim, start, ctx.command, [], u, speed_per_newton=spn, realise_tol=1.0,
                          duration=entry["seconds"])
        entry["command_long"] = _is_in(c_obs, ctx, goal, spn * force, force)
    return entry


def summarise_errors(trials) -> dict:
    """Counts of :func:`error_trials`' results: ``errors``, ``meaningful``, ``command`` (in under
    the command alone), ``sequence_run``, ``sequence`` (brought in by it), ``in``, ``push`` and
    their rates over the meaningful errors."""
    ok = [t for t in trials if t["note"] is None]
    m = len(ok)

    def rate(k):
        return k / m if m else None

    c = sum(bool(t["command"]) for t in ok)
    c_long = sum(bool(t["command_long"]) for t in ok)
    s_run = sum(t["sequence"] is not None for t in ok)
    s_in = sum(bool(t["sequence"]) for t in ok)
    i = sum(bool(t["in"]) for t in ok)
    p = sum(bool(t["push"]) for t in ok)
    return {"errors": len(trials), "meaningful": m, "command": c, "sequence_run": s_run, "sequence": s_in,
            "in": i, "push": p, "command_long": c_long, "in_rate": rate(i), "push_rate": rate(p),
            "command_rate": rate(c), "command_long_rate": rate(c_long)}
