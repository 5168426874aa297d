"""Simulating a wrench schedule: command trials, a baseline, and region agreement.

For every critical point of a schedule (:func:`pipeline.schedule.schedule_to_dict`) and every
anticipated combination, the combination's witness is realised as a finite pose that closes its
contacts exactly (:func:`pipeline.realisation.realise_witness`), and MuJoCo trials
(:func:`pipeline.simulation.trial.run_trial`) start there:

``command``   the critical point's command wrench, at every combination (``covered`` says which
              ones it is meant for);
``baseline``  a plain push of ``push`` newtons along the insertion direction (no torque about the
              reference point), at every combination: what the command must beat;
``inside``    wrenches sampled inside the combination's region (hit-and-run, at least ``band``
              inside every facet, within the schedule's wrench bound);
``outside``   for sampled facets: the facet's centre within the bound, ``band`` beyond it;
``far``       one facet's centre ``10 band`` beyond it.

All in the dimensionless wrench coordinates ``(F, M / torque_scale)`` of the schedule, where
``band`` (newtons) is a distance. Predictions:

- a sliding state (the default) inside its region: *progress with its contacts held* (and no
  force above ``f_max``); a seating state (``mode: seating``) inside its region: *held* (its
  contacts held, no force above ``f_max``);
- outside a facet: *the crossed facet's constraint violated*. With the command regions (the
  default, ``regions="command"``) each facet's row says what it asks (``command_labels``):
  ``breaking`` -> that contact lost; ``excess`` -> a force above ``f_max``; ``sliding`` -> the
  contact does not slide forward; ``slip`` -> it slides off its direction by more than the slip
  angle; ``sticking`` -> a static contact slips or its friction leaves the inscribed pyramid;
  ``backwards`` -> no progress. With the necessary regions (``regions="necessary"``), the
  contact force constraints whose multipliers are positive on the facet's preimage (the LP that
  attains the facet): breaking -> lost, excess -> above ``f_max``, jamming -> no progress,
  lateral -> any failure.

A trial whose start pose MuJoCo does not realise (a claimed contact open, or the insertor inside
the container elsewhere) is *not meaningful*, counted apart and never as agreement. Inside
samples of a region thinner than ``band`` (no point is that far inside every facet) lie on its
facets, where either outcome is within the model's error: they are run and recorded with
``excluded``, and counted as ``thin`` in the summary, not in the agreement.

Line contacts (the ends of one segment of contact between smooth elements with parallel
meridians, :func:`pipeline.contacts.revolution.line_contacts`) are judged together: MuJoCo loads
a line where the meshes' chords meet, so an unloaded end is held while the line carries force
and the end stays closed within the point's resolution and the start overlap; violation trials
that cross only force bounds of single ends are ``unresolved`` (recorded, not counted).

Success. The baseline's criterion, ``push_success`` of the command and baseline trials alike:
progress, or resting on something ahead (a contact whose normal opposes the insertion carrying
force), with no force above ``f_max``; contacts may be lost (the figure of the issue that set the
baseline). The command's promise, ``success`` of the command trials at the combinations it
covers: progress (a seating state: held) with every claimed contact kept and no force above
``f_max``. The summary has ``command`` (the promise, over the covered combinations),
``command_all`` (the baseline's criterion over every combination) and ``baseline``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..polyhedron import Polyhedron
from ..processes import can_fork, worker_pool
from ..realisation import ContactSpec, realise_witness
from ..recovery import CENTRE_STEPS, CENTRE_TRAVEL, lateral_axes, sequenced
from ..trajectory import Pose
from .model import SimulationModel
from .trial import classify, run_trial

__all__ = ["CampaignOptions", "SIMULATION_SCHEMA_VERSION", "simulate_schedule", "simulate_point", "versus",
           "combination_trials", "sample_inside", "facet_trials", "facet_constraints", "summarise"]

SIMULATION_SCHEMA_VERSION = "1.6"


@dataclass(frozen=True)
class CampaignOptions:
    """What to simulate.

    Attributes
    ----------
    samples : int
        Wrenches sampled inside each combination's region, and facets crossed per region
        (default 4; 0: command and baseline trials only).
    seed : int
        Random seed of the sampling (default 0).
    band : float or None
        Newtons (dimensionless wrench coordinates): inside samples keep this far inside every
        facet, outside ones cross a facet by it; None: ``max(1 N, 0.05 f_max)``.
    push : float
        Newtons of the baseline push (default 10).
    combinations : int or None
        At most this many combinations per critical point (a seeded random subset; None: all).
    progress_force : float or None
        Newtons: progress means advancing at least what this unbalanced force moves the
        insertor over a trial (``speed_per_newton * progress_force * duration``); None: a fifth
        of ``band``.
    regions : {"command", "necessary"}
        Which region of each combination the agreement trials sample: its command region (the
        default, where the schedule has one) or its necessary (projected) region.
    sequences : bool
        Whether blocked states with a recovery get their sequence trials (default True; each is
        two long MuJoCo runs).
    errors : int
        Random configuration errors per critical point before the last, each played out as a
        robot following the schedule would (:mod:`.errors`; default 0: none).
    """

    samples: int = 4
    seed: int = 0
    band: float | None = None
    push: float = 10.0
    combinations: int | None = None
    progress_force: float | None = None
    regions: str = "command"
    sequences: bool = True
    errors: int = 0

    def __post_init__(self):
        if isinstance(self.errors, bool) or not isinstance(self.errors, int) or self.errors < 0:
            raise InputError(f"errors must be a nonnegative integer; got {self.errors!r}")
        if self.regions not in ("command", "necessary"):
            raise InputError(f"regions must be 'command' or 'necessary'; got {self.regions!r}")
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 0:
            raise InputError(f"samples must be a nonnegative integer; got {self.samples!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise InputError(f"seed must be an integer; got {self.seed!r}")
        for name in ("band", "progress_force"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number of newtons or None; got {v!r}")
        if not (isinstance(self.push, (int, float)) and np.isfinite(self.push) and self.push > 0):
            raise InputError(f"push must be a positive number of newtons; got {self.push!r}")
        if self.combinations is not None and (isinstance(self.combinations, bool) or not isinstance(self.combinations, int)
                                              or self.combinations < 1):
            raise InputError(f"combinations must be a positive integer or None; got {self.combinations!r}")


def _scaling(options: dict) -> np.ndarray:
    return np.r_[1.0, 1.0, 1.0, [1.0 / options["torque_scale"]] * 3]


def _local(region: Polyhedron, s) -> Polyhedron:
    """The region in the coordinates ``u = s * w``, rows unit."""
    from ..schedule import unscale_region

    return unscale_region(region, 1.0 / np.asarray(s))


def _box(options: dict, s) -> tuple:
    b = s * np.r_[[options["force_bound"]] * 3, [options["torque_bound"]] * 3]
    return np.vstack([np.eye(6), -np.eye(6)]), np.concatenate([b, b])


def _null(E):
    if E.shape[0] == 0:
        return np.eye(6)
    _, sv, vt = np.linalg.svd(E)
    rank = int((sv > 1e-10 * max(1.0, sv.max())).sum())
    return vt[rank:].T


def _centre(N, d, E, e, margin):
    """The Chebyshev centre of ``{N u <= d - margin, E u = e}`` (rows unit), or (None, -inf)."""
    from ..lp import solve_lp

    m = N.shape[0]
    A = np.hstack([N, np.ones((m, 1))])
    c = np.zeros(7)
    c[6] = -1.0
    res = solve_lp(c, A, d - margin, np.hstack([E, np.zeros((E.shape[0], 1))]) if E.shape[0] else None,
                   e if E.shape[0] else None, [(None, None)] * 6 + [(None, 1e6)])
    if not res.optimal:
        return None, -np.inf
    return res.x[:6], float(res.x[6])


def sample_inside(region: Polyhedron, box, n: int, band: float, rng, steps: int = 8):
    """Points inside ``region`` (local coordinates) and the box, at least ``band`` inside every
    facet of the region where it is that wide (else anywhere inside, flagged thin), by
    hit-and-run from the Chebyshev centre.

    Returns
    -------
    (list of ndarray (6,), bool)
        The points and whether the band did not fit.
    """
    if region.empty or n <= 0:
        return [], False
    B, b = box
    N = np.vstack([region.normals, B])
    margin = np.concatenate([np.full(region.normals.shape[0], band), np.zeros(B.shape[0])])
    d = np.concatenate([region.offsets, b])
    E, e = region.eq_normals, region.eq_offsets
    x, r = _centre(N, d, E, e, margin)
    thin = x is None or r < 0
    if thin:
        margin = np.zeros_like(margin)
        x, r = _centre(N, d, E, e, margin)
        if x is None or r < 0:
            return [], True
    Z = _null(E)
    lim = d - margin
    out = []
    for _ in range(n):
        for _ in range(steps):
            v = Z @ rng.normal(size=Z.shape[1])
            v /= np.linalg.norm(v)
            Nv = N @ v
            slack = np.maximum(lim - N @ x, 0.0)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = slack / Nv
            hi = t[Nv > 1e-12].min() if np.any(Nv > 1e-12) else 0.0
            lo = t[Nv < -1e-12].max() if np.any(Nv < -1e-12) else 0.0
            x = x + rng.uniform(lo, hi) * v
        out.append(x.copy())
    return out, thin


def facet_trials(region: Polyhedron, box, facets, band: float, far: float):
    """For each facet index in ``facets``: the facet's centre within the box (the point of the
    facet farthest inside the other rows), and the points ``band`` and ``far`` beyond it along
    its normal. Facets that do not meet the box's interior are left out.

    Returns
    -------
    list of (int, ndarray (6,), ndarray (6,))
        ``(facet, near point, far point)`` in local coordinates.
    """
    B, b = box
    out = []
    for k in facets:
        others = [j for j in range(region.normals.shape[0]) if j != k]
        N = np.vstack([region.normals[others], B])
        d = np.concatenate([region.offsets[others], b])
        E = np.vstack([region.eq_normals, region.normals[k][None]])
        e = np.concatenate([region.eq_offsets, [region.offsets[k]]])
        x, r = _centre(N, d, E, e, np.zeros(N.shape[0]))
        if x is None or r <= 0:
            continue
        n = region.normals[k]
        out.append((int(k), x + band * n, x + far * n))
    return out


def facet_constraints(P: Polyhedron, A_local: np.ndarray, normal: np.ndarray, labels) -> list:
    """The contact force constraints behind a facet: the rows with a positive multiplier in the
    LP ``max normal . A f`` over ``f in P``, as ``[contact, kind]`` (``labels`` per row)."""
    from scipy.optimize import linprog

    res = linprog(-(normal @ A_local), A_ub=P.normals, b_ub=P.offsets, bounds=[(None, None)] * P.normals.shape[1],
                  method="highs")
    if res.status != 0:
        return []
    y = -np.asarray(res.ineqlin.marginals)
    big = max(float(np.abs(y).max()), 1e-300)
    return [list(labels[i]) for i in np.flatnonzero(y > 1e-7 * big)]


def _command(point: dict):
    """The point's command wrench and the combinations it covers, or (None, [])."""
    if point.get("command_wrench") is not None:
        return np.asarray(point["command_wrench"], dtype=float), list(point.get("covers") or point["merged"])
    partial = point.get("partial")
    if partial and partial.get("command_wrench") is not None:
        return np.asarray(partial["command_wrench"], dtype=float), list(partial["covers"])
    return None, []


def _insertion(point: dict, reference) -> np.ndarray:
    """Unit direction of the reference point's nominal velocity, container frame."""
    if point.get("twist") is None:
        raise InputError("the schedule's critical points carry no nominal twist (schema 1.3 or later "
                         "is needed; run pipeline run again)")
    v = np.asarray(point["twist"], dtype=float)
    R = np.asarray(point["pose"]["rotation"], dtype=float)
    u = v[:3] + np.cross(v[3:], R @ np.asarray(reference, dtype=float))
    norm = np.linalg.norm(u)
    return u / norm if norm > 0 else u


def _success(cl: dict, obs, seating: bool, keep_contacts, progress: bool = True) -> bool:
    """``keep_contacts``: False (any may be lost), True (all), or the indices that must hold."""
    if cl["outcome"] == "not meaningful" or cl["excess"]:
        return False
    must = set(range(len(obs.held))) if keep_contacts is True else set(keep_contacts or ())
    if must & set(cl["lost"]):
        return False
    if seating or not progress:
        return not must or not (must & set(cl["lost"]))
    return cl["advanced"] or (not keep_contacts and obs.blocked > 1e-3)


def _agrees(kind: str, predicted: dict, cl: dict, obs, f_max, moving: float = 0.0, sim_slip: float = 0.176,
            mu: float = 0.25) -> bool | None:
    if cl["outcome"] == "not meaningful":
        return None
    if kind == "inside":
        ok = not cl["excess"] and not cl["lost"]
        return ok if predicted["outcome"] == "held" else ok and cl["advanced"]
    failed = cl["excess"] or cl["lost"] or not cl["advanced"]
    slides = obs.slides
    for j, what in predicted["constraints"]:
        if what == "breaking" and j in cl["lost"]:
            return True
        if what == "excess" and (cl["excess"] or (f_max is not None and 0 <= j < len(obs.final_forces)
                                                  and _end_force(obs, j) > f_max)):
            return True
        if what in ("jamming", "backwards") and not cl["advanced"]:
            return True
        if what == "sliding" and (not cl["advanced"] or (0 <= j < len(slides) and slides[j]["along"] is not None
                                                          and slides[j]["along"] < moving)):
            return True  # the contact does not slide forward (jams, or runs backwards)
        if what == "slip" and 0 <= j < len(slides) and slides[j]["along"] is not None and \
                np.hypot(slides[j]["along"], slides[j]["across"]) > moving and \
                slides[j]["across"] > sim_slip * max(slides[j]["along"], 0.0):
            # It slides off its predicted direction by more than the slip angle. The speed floor
            # (what a fifth of the band would drive) decides that the contact moves at all; the
            # direction of a motion above it is measured as it is (the floor added to the
            # sideways speed hid slips of 11 to 14 degrees beyond a 10 degree slip angle).
            return True
        if what == "sticking" and 0 <= j < len(slides) and (slides[j]["across"] > moving or (
                j < len(obs.friction_ratio) and obs.friction_ratio[j] > mu / np.sqrt(2.0))):
            return True  # a static contact slips, or its friction leaves the pyramid inside its cone
        if what in ("lateral", "unstable") and failed:
            return True
    return False


def _line_shares_only(predicted: dict, obs) -> bool:
    """Whether every constraint a violation trial crosses is a force bound (breaking, excess) of
    one end of a line contact (``obs.groups``)."""
    groups = obs.groups or ()
    cons = predicted.get("constraints") or []
    return bool(cons) and all(what in ("breaking", "excess") and 0 <= j < len(groups) and len(groups[j]) > 1
                              for j, what in cons)


def _end_force(obs, j: int) -> float:
    """Contact ``j``'s settled force; for an end of a line contact, the line's mean per end."""
    g = obs.groups[j] if obs.groups else (j,)
    return float(np.mean([obs.final_forces[k] for k in g]))


def _observed(obs, cl) -> dict:
    return {"outcome": cl["outcome"], "progress": obs.progress, "speed": obs.speed, "held": list(obs.held),
            "lost": cl["lost"], "largest_force": obs.largest_force, "settled_force": obs.settled_force,
            "contact_forces": list(obs.contact_forces), "final_forces": list(obs.final_forces),
            "slides": list(obs.slides), "friction_ratio": list(obs.friction_ratio),
            "final_gaps": list(obs.final_gaps), "groups": [list(g) for g in obs.groups],
            "new_contacts": obs.new_contacts and [c for c in obs.new_contacts] or [], "rotation": obs.rotation,
            "penetration": obs.penetration, "blocked": obs.blocked, "note": obs.note}


@dataclass(frozen=True, eq=False)
class _PointContext:
    """What every combination of one critical point shares."""

    index: int
    pose: Pose
    scaling: np.ndarray
    box: tuple
    f_max: float | None
    band: float
    progress_force: float
    rotation_limit: float
    insertion: np.ndarray
    command: np.ndarray | None
    covers: tuple
    params: object
    schedule_options: object
    slip_angle: float = float(np.radians(10.0))
    start_overlap: float = 0.0
    """Metres: how far a witness exact on surfaces of revolution may overlap the meshes (the
    samples' chord error, the tessellation's deviation and the geometric tolerance)."""
    sectors: int = 0
    """Samples per circle of the smooth contacts (0: none)."""
    closure: float = 0.0
    """Metres: how far an end of a line contact carrying no force may be open and still be held
    (the point's resolution and the start overlap; :func:`pipeline.simulation.trial.classify`)."""
    recoveries: dict = None
    """Combination index -> its recovery (schedule.json's ``recoveries`` entries with a wrench)."""
    resolution: float = 0.0
    """Metres: the point's resolution."""
    blocked: frozenset = frozenset()
    """The point's blocked combinations (schedule.json's ``blocked``)."""


def _context(sim: SimulationModel, k: int, point: dict, options: dict, campaign: CampaignOptions) -> _PointContext:
    from ..forceconstraints import ForceParameters
    from ..schedule import ScheduleOptions

    s = _scaling(options)
    f_max = options.get("f_max")
    band = campaign.band or max(1.0, 0.05 * (f_max or 20.0))
    pert = point.get("perturbation")
    rotation_limit = max(0.01, float(np.linalg.norm(np.asarray(pert["upper"])[3:]))) if pert else 0.05
    command, covers = _command(point)
    overlap = _start_overlap(point)
    params = ForceParameters(mu=options["mu"], f_min=options.get("f_min"), f_max=f_max,
                             lateral_mu=options.get("lateral_mu"))
    return _PointContext(k, Pose(np.asarray(point["pose"]["rotation"]), np.asarray(point["pose"]["translation"])),
                         s, _box(options, s), f_max, band, campaign.progress_force or band / 5.0, rotation_limit,
                         _insertion(point, sim.reference), command, tuple(covers), params,
                         ScheduleOptions(forces=params, reference=tuple(sim.reference.tolist()),
                                         torque_scale=options["torque_scale"]),
                         float(options.get("slip_angle") or np.radians(10.0)), overlap,
                         int(((point.get("contact_stats") or {}).get("revolution") or {}).get("sectors", 0)),
                         _resolution(point) + overlap,
                         {int(r["combination"]): r for r in point.get("recoveries") or () if sequenced(r)},
                         _resolution(point), frozenset(int(i) for i in point.get("blocked") or ()))


def _resolution(point: dict) -> float:
    """Metres: the point's resolution (schedule.json's ``resolution.resolution``; 0 when absent)."""
    return float((point.get("resolution") or {}).get("resolution") or 0.0)


def _start_overlap(point: dict) -> float:
    stats = point.get("contact_stats") or {}
    rev = stats.get("revolution")
    if not rev:
        return 0.0
    return float(rev.get("chord_error", 0.0)) + float(rev.get("deviation", 0.0)) + \
        float(stats.get("geometric_tolerance", 0.0))


def combination_trials(sim: SimulationModel, ctx: _PointContext, combo: dict, campaign: CampaignOptions,
                       progress=None) -> list:
    """The trials of one combination (module docstring), with a random stream of its own
    (seeded by the campaign's seed, the critical point and the combination), so that the result
    does not depend on how the combinations are shared among processes."""
    from ..contacts import perturbed_pose
    from ..forceconstraints import constraint_labels
    from ..schedule import _contact_data

    rng = np.random.default_rng([campaign.seed, ctx.index, int(combo["index"])])
    if combo.get("witness") is None:
        raise InputError(f"combination {combo.get('index')} has no witness")
    s, pose = ctx.scaling, ctx.pose
    claimed = [ContactSpec.from_dict(c, pose.rotation) for c in combo["contacts"]]
    dq, residual = realise_witness(pose, combo["witness"], claimed, sim.insertor_features,
                                   sim.container_features, length=sim.rotational_length)
    start = perturbed_pose(pose, dq)
    groups = None
    if ctx.sectors and any(c.geometry is not None for c in claimed):
        from ..contacts.revolution import line_contacts

        groups = line_contacts([c.kind for c in claimed], [c.geometry for c in claimed], start.rotation,
                               start.translation, ctx.sectors)
    seating = combo.get("mode") == "seating"
    contacts = combo["contacts"]
    slidings = [c["sliding_direction"] for c in contacts]
    _, P, A = _contact_data([c["point"] for c in contacts], [c["normal"] for c in contacts], slidings,
                            ctx.schedule_options)
    labels = constraint_labels(slidings, ctx.params)
    # The combination's command region when the schedule has one (the wrenches under which the
    # state persists as the admittance model predicts); else its necessary region.
    which = "command_region" if combo.get("command_region") and campaign.regions == "command" else "region"
    region = _local(Polyhedron.from_dict(combo[which]), s)
    row_labels = [tuple(x) for x in combo.get("command_labels", [])] if which == "command_region" else None
    held = {"outcome": "held" if seating else "progress", "region": which}
    plan = []
    covered = ctx.command is not None and combo["index"] in ctx.covers
    if ctx.command is not None:
        promised = combo.get("command_outcome")
        predicted = dict(held, covered=covered)
        if promised is not None:
            predicted.update(outcome="held" if promised["mode"] == "seating" else "progress",
                             active=promised["active"], model=promised)
        plan.append(("command", ctx.command, predicted))
    plan.append(("baseline", np.r_[campaign.push * (pose.rotation.T @ ctx.insertion), np.zeros(3)], held))
    inside, thin = sample_inside(region, ctx.box, campaign.samples, ctx.band, rng)
    plan += [("inside", x / s, dict(held, thin=thin)) for x in inside]
    nf = region.normals.shape[0]
    if campaign.samples and nf:
        picks = rng.choice(nf, min(nf, campaign.samples), replace=False).tolist()
        A_local = s[:, None] * A
        for j, (facet, near, far) in enumerate(facet_trials(region, ctx.box, picks, ctx.band, 10 * ctx.band)):
            crossed = [q for q in range(nf) if region.normals[q] @ near > region.offsets[q] + 1e-12] or [facet]
            cons = []
            for q in crossed:
                found = [list(row_labels[q])] if row_labels is not None and q < len(row_labels) else \
                    facet_constraints(P, A_local, region.normals[q], labels)
                cons += [c for c in found if c not in cons]
            plan.append(("outside", near / s, {"outcome": "violation", "facets": crossed, "constraints": cons}))
            if j == 0:
                plan.append(("far", far / s, {"outcome": "violation", "facets": [facet], "constraints": cons}))
    realised = bool(np.isfinite(residual) and residual <= sim.options.start_tolerance)
    smooth = any(c.geometry is not None for c in claimed)
    overlap = ctx.start_overlap if smooth else 0.0
    tol = max(sim.options.start_tolerance, 2.0 * sim.surface_error, 2.0 * overlap) if smooth else None
    trials = []
    for kind, w, predicted in plan:
        entry = {"combination": combo["index"], "kind": kind, "blocked": int(combo["index"]) in ctx.blocked,
                 "wrench": np.asarray(w, dtype=float).tolist(),
                 "predicted": predicted, "agrees": None, "success": None, "push_success": None}
        spn = sim.options.trial_admittance(float(combo["margin"]), max(float(np.linalg.norm(s * w)), ctx.f_max or 0.0))
        threshold = spn * ctx.progress_force * sim.options.duration
        if not realised:
            entry["observed"] = {"outcome": "not meaningful",
                                 "note": f"the witness was not realised (largest gap {residual:.3g} m after Newton steps)"}
        else:
            obs = run_trial(sim, start, w, claimed, ctx.insertion, speed_per_newton=spn, slidings=slidings,
                            realise_tol=tol, separate=overlap, groups=groups)
            cl = classify(obs, f_max=ctx.f_max, progress_threshold=threshold, rotation_limit=ctx.rotation_limit,
                          duration=sim.options.duration, closure=ctx.closure)
            entry["observed"] = _observed(obs, cl)
            if cl["outcome"] != "not meaningful":
                if kind in ("command", "baseline"):
                    # The baseline's criterion (progress, or resting on something ahead, without
                    # excess force) for both, so that they compare; the command's promise
                    # (its contacts kept too) where it covers the combination.
                    entry["push_success"] = _success(cl, obs, seating, keep_contacts=False)
                    if kind == "command" and covered:
                        promise = predicted.get("active", True)  # the contacts the command keeps closed
                        entry["success"] = _success(cl, obs, predicted["outcome"] == "held", promise)
                    elif kind == "baseline":
                        entry["success"] = entry["push_success"]
                elif kind == "inside" and predicted.get("thin"):
                    # A region thinner than the band has no point the band inside it: its samples
                    # lie on its facets, where either answer is within the model's error. They
                    # are run and recorded, not counted (summary "thin").
                    entry["excluded"] = "the region is thinner than the band"
                elif kind in ("outside", "far") and _line_shares_only(predicted, obs):
                    # The crossed facets ask only how the load is shared between the ends of a
                    # line contact, which a point-contact simulator does not resolve (it loads
                    # the line where the meshes' chords meet): run and recorded, not counted.
                    entry["unresolved"] = ("the crossed facets bound the load's share between the ends of a "
                                           "line contact, which the simulator does not resolve")
                else:
                    entry["agrees"] = _agrees(kind, predicted, cl, obs, ctx.f_max, threshold / sim.options.duration,
                                              sim_slip=np.tan(ctx.slip_angle), mu=ctx.params.mu)
        entry.update(speed_per_newton=spn, progress_threshold=threshold)
        trials.append(entry)
        if progress is not None:
            progress()
    rec = (ctx.recoveries or {}).get(int(combo["index"]))
    if rec is not None and not campaign.sequences:
        for entry in trials:  # skipped: the strict criterion does not count the state
            entry["sequence_skipped"] = True
    if rec is not None and ctx.command is not None and campaign.sequences:
        push = np.r_[campaign.push * (pose.rotation.T @ ctx.insertion), np.zeros(3)]
        taken = 1.0  # spans the recovery's steps before its command may take: the push gets as long
        for kind, first in (("recovery", first_wrench(rec)), ("blocked_baseline", push)):
            entry = {"combination": combo["index"], "kind": kind, "blocked": True, "wrench": first.tolist(),
                     "predicted": {"outcome": "in", "recovery": rec}, "agrees": None, "success": None,
                     "push_success": None}
            if not realised:
                entry["observed"] = {"outcome": "not meaningful",
                                     "note": f"the witness was not realised (largest gap {residual:.3g} m after Newton steps)"}
            else:
                # The recovery's level and centring steps (when it has them) after its slide; the
                # push gets their time on top of the slide's instead (at least a span each).
                level, centre = rec.get("level"), rec.get("centre")  # a centre exists only with a level
                entry.update(sequence_trial(sim, ctx, start, claimed, first, rec, realise_tol=tol, separate=overlap,
                                            groups=groups, level=level if kind == "recovery" else None,
                                            centre=centre if kind == "recovery" else None,
                                            spans=1.0 if kind == "recovery" else taken))
                if kind == "recovery":  # a span each for the slide and the level, the centring's time
                    centred = (entry.get("observed") or {}).get("centre") or {}
                    taken = 1.0 + (level is not None) + max(float(centre is not None),
                                                            float(centred.get("seconds") or 0.0)
                                                            / (RECOVERY_SPAN * sim.options.duration))
                    taken += int(centred.get("commands", centred.get("after") == "command"))  # command spans before
            trials.append(entry)
            if progress is not None:
                progress()
    return trials


def first_wrench(rec: dict) -> np.ndarray:
    """A recovery's first wrench (schedule.json's dict): its slide's, or its level's press where
    it has no slide (the error within the resolution)."""
    return np.asarray(rec["wrench"] if rec.get("wrench") is not None else rec["level"]["wrench"], dtype=float)


def _sequence_distance(rec: dict) -> float:
    """Metres: the distance a recovery's phases are timed by (:func:`sequence_trial`): its slide's
    size, or without a slide the box's lateral reach (the centring's first step times
    :data:`CENTRE_STEPS`), the error the search may have to cover."""
    if rec.get("wrench") is not None or not rec.get("centre"):
        return float(rec["distance"])
    return max(float(rec["distance"]), float(rec["centre"]["step"]) * CENTRE_STEPS)


RECOVERY_SPAN = 20.0
"""A recovery's slide runs at most this many trial durations (1 s by default), at the admittance
that moves the insertor by the slide's size over that time."""
RECOVERY_CHUNKS = 10
"""The slide is checked for the state's contacts having left their faces this many times over
its span."""


def _left_face(sim: SimulationModel, claimed, pose, depth: float, insertion) -> tuple:
    """Whether a blocked state's contacts ahead of the insertor (normal against the insertion
    direction by more than 60 degrees from square: the ones that block it; all when none is)
    have left the face(s) they rested on at ``pose``: each contact with a face (vertex-face,
    face-vertex, a rim on a surface) is beyond that face's plane by more than ``depth``, and each
    edge-edge one below it by as much or its two edges more than ``depth`` apart (the lines of
    two edges, extended, may still cross where the edges have passed each other). A contact on
    a wall along the insertion may stay: sliding down it is going in. Returns (bool, the
    contacts' exact gaps at ``pose``)."""
    from ..realisation import exact_gap, feature_distance

    gaps = [float(exact_gap(k, pose, sim.insertor_features, sim.container_features)) for k in claimed]
    if not claimed:
        return False, gaps
    u = np.asarray(insertion, dtype=float)
    ahead = [j for j, k in enumerate(claimed) if float(np.asarray(k.normal) @ u) < -0.5] or list(range(len(claimed)))
    for j in ahead:
        k, gap = claimed[j], gaps[j]
        if gap < -depth:
            continue
        if k.kind == "edge-edge" and k.geometry is None and feature_distance(
                k, pose, sim.insertor, sim.insertor_features, sim.container, sim.container_features) > depth:
            continue
        return False, gaps
    return True, gaps


@dataclass
class _Phase:
    """What a sequence trial's phase has done so far: progress along the insertion (m), the
    largest force (N) and penetration (m), and the parts run."""

    moved: float = 0.0
    largest: float = 0.0
    deepest: float = 0.0
    parts: int = 0


def _continue_phase(sim, obs, wrench, insertion, spn, duration, parts, phase, done, hold=None):
    """Run ``wrench`` on from where ``obs`` ended (pressed into its contacts as MuJoCo left it)
    in parts of ``duration`` seconds until ``phase.parts`` reaches ``parts`` or ``done(obs,
    phase)``, adding each part to ``phase``; the last observation (not realised: stopped)."""
    while phase.parts < parts:
        tol = max(sim.options.start_tolerance, 2.0 * sim.surface_error, 2.0 * obs.penetration)
        obs = run_trial(sim, obs.end_pose, wrench, [], insertion, speed_per_newton=spn, realise_tol=tol,
                        duration=duration, hold=hold)
        if not obs.realised:
            return obs
        phase.moved += obs.progress
        phase.largest, phase.deepest = max(phase.largest, obs.largest_force), max(phase.deepest, obs.penetration)
        phase.parts += 1
        if done(obs, phase):
            break
    return obs


def _support_centroid(obs, reference, axis):
    """Where the insertor rests at the end of ``obs``: the centroid of MuJoCo's contact points
    that carry force, each place once (rounded to a nanometre), in the plane across ``axis``
    through ``reference`` (insertor frame, metres, relative to the reference); None without
    force. It stands for what a wrist force/torque sensor's moment over its force gives when the
    robot holds the orientation stiffly on rigid parts (the pressure spread evenly over the
    support): the force-weighted centre of MuJoCo's few soft contacts, under a press through
    the reference and a compliant hold, sits near the reference whatever the support (statics:
    the reaction balances the press) and jumps between the ends of an L-shaped support as the
    insertor rocks on it."""
    load = [c for c in obs.final_contacts if c["force"] > 1e-4]
    if not load:
        return None
    x = np.unique(np.round(np.array([c["point"] for c in load], dtype=float), 9), axis=0)
    r = x.mean(axis=0) - np.asarray(reference, dtype=float)
    return r - (r @ axis) * axis


CENTRE_SPANS = 4
"""The centring runs at most this many spans (of :data:`RECOVERY_CHUNKS` steps each)."""
CENTRE_READ = 0.3
"""Before each step of the centring, the press alone runs this fraction of a step (the reading)."""


def _searches(rounds: list):
    """The sequence trial's ``centre`` record from its searches' records (in order): the last's,
    with ``after`` the first's, ``searches`` their count, ``commands`` how many command spans
    ran before the last search's command, and ``seconds``, ``travel`` and ``progress`` summed
    (None without a search)."""
    if not rounds:
        return None
    out = dict(rounds[-1])
    out.update({"after": rounds[0]["after"], "searches": len(rounds),
                "commands": sum(r["after"] == "command" for r in rounds),
                "seconds": sum(r["seconds"] for r in rounds), "travel": sum(r["travel"] for r in rounds),
                "progress": sum(r["progress"] for r in rounds),
                "largest_force": max(r["largest_force"] for r in rounds),
                "penetration": max(r["penetration"] for r in rounds)})
    return out


def _centring(sim, ctx, obs, centre: dict, span: float, depth: float):
    """The centring step (:mod:`pipeline.recovery`) from where ``obs`` ended: the press and the
    nominal orientation held; at most :data:`CENTRE_SPANS` x :data:`RECOVERY_CHUNKS` steps of a
    tenth of a span, each after a reading (the press alone for :data:`CENTRE_READ` of a step,
    then where the insertor rests at its end, :func:`_support_centroid`), each a lateral drive
    away from it along each of the step's axes by that axis's step (halved when its direction
    reverses; an axis whose reading is within the step's ``band`` of the reference keeps its
    direction), at the admittance that moves the insertor by the steps in a step's time under the
    drive less the friction it overcomes (half the drive); until it advances by ``depth``, has
    travelled the limit, or every step is below the floor. Returns (the last observation, the
    step's record)."""
    press = np.asarray(centre["wrench"], dtype=float)
    hold = (ctx.pose.rotation, float(centre["stiffness"]))
    u = ctx.pose.rotation.T @ (np.asarray(ctx.insertion, dtype=float) / np.linalg.norm(ctx.insertion))
    b, limit = float(centre["drive"]), float(centre["limit"])
    # A schedule of 2.7 gave the limit only: the search then spans it (axes across the insertion).
    axes = np.asarray(centre["axes"] if "axes" in centre else lateral_axes(u), dtype=float)
    first = float(centre.get("step", limit / (CENTRE_TRAVEL * CENTRE_STEPS)))
    floor = float(centre.get("floor", first / 100.0))
    band = float(centre.get("band", 0.0))
    along = np.asarray(ctx.insertion, dtype=float) / np.linalg.norm(ctx.insertion)
    part = span / RECOVERY_CHUNKS
    steps = np.full(2, first)
    spn = float(np.linalg.norm(steps)) / (0.5 * b * part)
    ended, travel, seconds, last = "limit", 0.0, 0.0, None
    total = _Phase()

    def run(o, w, duration):  # one part, added to the total
        nonlocal seconds
        seconds += duration
        return _continue_phase(sim, o, w, ctx.insertion, spn, duration, total.parts + 1, total, lambda *_: False,
                               hold=hold)

    for _ in range(CENTRE_SPANS * RECOVERY_CHUNKS):
        obs = run(obs, press, CENTRE_READ * part)  # the reading: the press alone
        if not obs.realised or total.moved >= depth:
            break
        rest = _support_centroid(obs, sim.reference, u)
        if rest is None:
            ended = "no reaction"
            break
        x = axes @ rest
        sign = np.where(np.abs(x) > band, -np.sign(x), 0.0 if last is None else last)
        if last is not None:
            steps = np.where(sign * last < 0, 0.5 * steps, steps)
        last = sign
        v = (sign * steps) @ axes
        if np.all(steps < floor) or not np.any(v):
            ended = "converged"
            break
        spn = float(np.linalg.norm(v)) / (0.5 * b * part)
        at = obs.end_pose.translation
        obs = run(obs, press + np.r_[b * v / np.linalg.norm(v), np.zeros(3)], part)
        if not obs.realised:
            break
        step = obs.end_pose.translation - at
        travel += float(np.linalg.norm(step - (step @ along) * along))
        if total.moved >= depth or travel >= limit:
            break
    if not obs.realised:
        return obs, None
    if total.moved >= depth:
        ended = "advanced"
    return obs, {"progress": total.moved, "travel": travel, "ended": ended, "largest_force": total.largest,
                 "settled_force": obs.settled_force, "penetration": total.deepest, "seconds": seconds,
                 "speed_per_newton": spn}


def sequence_trial(sim: SimulationModel, ctx: _PointContext, start, claimed, first, rec: dict, *,
                   realise_tol=None, separate: float = 0.0, groups=None, level: dict | None = None,
                   centre: dict | None = None, spans: float = 1.0, end_pose: bool = False) -> dict:
    """A blocked state's command sequence (:mod:`pipeline.recovery`) from its witness pose
    ``start``: ``first`` (its recovery wrench, or for comparison the baseline push) until the
    state's contacts have left their faces (:func:`_left_face`, checked :data:`RECOVERY_CHUNKS`
    times), for at most ``spans`` x :data:`RECOVERY_SPAN` trial durations, at the admittance
    under which the recovery's drive moves the insertor by the slide's size in one span (the
    push gets the same admittance, and the level's time too); then, with ``level`` (the
    recovery's level step), its press with the nominal orientation held at its stiffness
    (``run_trial(hold=...)``) until the orientation is within the level's ``tilt`` of the
    nominal and the insertor has advanced by the depth below (checked :data:`RECOVERY_CHUNKS`
    times over at most a span, at the admittance that gives the held orientation a time
    constant of a tenth of the span); with ``centre`` (the recovery's centring step), when the
    level ends without advancing by the depth below, the centring (:func:`_centring`); then, from
    where that ends, the point's command for a span, at the admittance that would move the free
    insertor by the slide's size under the command in a span.

    Success: at the end, the state's contacts have left the face they rested on
    (:func:`_left_face`, by ``depth = max(1 um, 2 x the point's resolution)``: the insertor has
    dropped into the opening), no settled contact force above ``f_max`` in either phase, and
    the command has taken the reference point at least ``depth`` deeper along the insertion.

    Returns
    -------
    dict with ``observed`` (``outcome``, ``slide``: the first phase's observation, ``command``:
    the second's, ``off_face`` and the depths), ``success`` and the phases' admittances; with
    ``end_pose``, also ``end_pose`` (the insertor's pose at the end, a Pose; None when the
    command's part was not realised; absent when the trial was not meaningful before it).
    """
    from scipy.spatial.transform import Rotation

    w = np.asarray(first, dtype=float)
    span = RECOVERY_SPAN * sim.options.duration
    chunks = max(1, int(round(RECOVERY_CHUNKS * spans)))
    distance = _sequence_distance(rec)
    # The slide's admittance moves the insertor by its size in a span under its drive; without a
    # slide, under the level's press.
    force = float(rec.get("drive") or 0.0) if rec.get("wrench") is not None else float(np.linalg.norm(w[:3]))
    spn = distance / (max(force, 1e-3) * span)
    depth = max(1e-6, 2.0 * ctx.resolution)
    # The first wrench until the state's contacts have left their faces (the state has changed,
    # as the schedule's sequence says; progress along the insertion alone is not it: a peg
    # tipping about its corner on the face advances too), checked after each of RECOVERY_CHUNKS
    # parts of the span; each part starts where the last ended, pressed into its contacts as
    # MuJoCo left it.
    obs1 = run_trial(sim, start, w, claimed, ctx.insertion, speed_per_newton=spn, realise_tol=realise_tol,
                     separate=separate, groups=groups, duration=span / RECOVERY_CHUNKS)
    if not obs1.realised:
        return {"observed": {"outcome": "not meaningful", "note": obs1.note}, "speed_per_newton": spn}
    face = {}

    def off_face(obs, phase):
        left, face["gaps"] = _left_face(sim, claimed, obs.end_pose, depth, ctx.insertion)
        return left

    slide = _Phase(obs1.progress, obs1.largest_force, obs1.penetration, 1)
    # Without a slide (nothing to slide back) the first part only presses the start pose into
    # its contacts; the level follows.
    if not off_face(obs1, slide) and (rec.get("wrench") is not None or level is None):
        obs1 = _continue_phase(sim, obs1, w, ctx.insertion, spn, span / RECOVERY_CHUNKS, chunks, slide, off_face)
        if not obs1.realised:
            return {"observed": {"outcome": "not meaningful", "note": obs1.note}, "speed_per_newton": spn}
    slide_gaps = face["gaps"]
    excess1 = ctx.f_max is not None and obs1.settled_force > ctx.f_max * (1.0 + 1e-3)
    # The command then runs as long, at the admittance that would move the free insertor by the
    # slide's size: it must take the insertor deeper by the depth, not only creep.
    spn2 = distance / (max(float(np.linalg.norm(ctx.command[:3])), 1e-3) * span)
    before, levelled = obs1, None
    if level is not None:
        wl, hold = np.asarray(level["wrench"], dtype=float), (ctx.pose.rotation, float(level["stiffness"]))
        # The held orientation's time constant c l^2 / k is a tenth of the span (the level has ten
        # of them to finish): a rotation much faster than that outruns MuJoCo's soft contacts
        # (on the square peg, held orientations with time constants under about 7 ms levelled
        # the peg before it sank and sat it on the rim, whatever the stiffness and admittance).
        spn_level = sim.rotational_length ** 2 * RECOVERY_CHUNKS / (hold[1] * span)
        tilt = {}

        def levelled_in(obs, phase):
            tilt["end"] = float(np.linalg.norm(Rotation.from_matrix(ctx.pose.rotation.T @ obs.end_pose.rotation)
                                               .as_rotvec()))
            return tilt["end"] <= float(level["tilt"]) and phase.moved >= depth

        lv = _Phase()
        before = _continue_phase(sim, before, wl, ctx.insertion, spn_level, span / RECOVERY_CHUNKS, RECOVERY_CHUNKS,
                                 lv, levelled_in, hold=hold)
        if not before.realised:
            return {"observed": {"outcome": "not meaningful", "note": before.note}, "speed_per_newton": spn}
        excess1 = excess1 or (ctx.f_max is not None and before.settled_force > ctx.f_max * (1.0 + 1e-3))
        levelled = {"progress": lv.moved, "tilt": tilt["end"], "largest_force": lv.largest,
                    "settled_force": before.settled_force, "penetration": lv.deepest,
                    "seconds": lv.parts * span / RECOVERY_CHUNKS, "speed_per_newton": spn_level}
    def command_phase(o):
        o = _continue_phase(sim, o, ctx.command, ctx.insertion, spn2, span, 1, _Phase(), lambda *_: False)
        c = classify(o, f_max=ctx.f_max, progress_threshold=depth, rotation_limit=np.inf, duration=span)
        c["advanced"] = o.progress >= depth
        # Brought in: off the face at the end (the slide may leave the insertor at the opening's
        # brink, from where the command takes it in), and deeper by the depth under the command.
        return o, c, _left_face(sim, claimed, o.end_pose, depth, ctx.insertion)

    rounds = []  # the searches' records, in order

    def search(o, after):  # one search from where ``o`` ended, recorded; its excess force noted
        nonlocal excess1
        o, record = _centring(sim, ctx, o, centre, span, depth)
        if record is not None:
            record["after"] = after
            rounds.append(record)
        if o.realised:
            excess1 = excess1 or (ctx.f_max is not None and o.settled_force > ctx.f_max * (1.0 + 1e-3))
        return o

    # The search runs after a level that did not advance, and again (from where it stops) after
    # each command that stalls, at most the centring's ``searches`` times in all.
    searching = centre is not None and levelled is not None
    searches = int(centre.get("searches", 1)) if searching else 0
    if searching and levelled["progress"] < depth:
        before = search(before, "level")
        if not before.realised:
            return {"observed": {"outcome": "not meaningful", "note": before.note}, "speed_per_newton": spn}
    obs2, cl2, (off, gaps) = command_phase(before)
    while (len(rounds) < searches and obs2.realised and cl2["outcome"] != "not meaningful"
           and not (off and cl2["advanced"])):
        # The command stalls: still resting on the face beside the opening (the level or the
        # last search left the insertor tipped part way into it, off by more than the
        # clearance). Search from there, then the command again.
        excess1 = excess1 or bool(cl2["excess"])
        before = search(obs2, "command")
        if not before.realised:
            return {"observed": {"outcome": "not meaningful", "note": before.note}, "speed_per_newton": spn}
        obs2, cl2, (off, gaps) = command_phase(before)
    centred = _searches(rounds)
    observed = {"outcome": "in" if off and not excess1 and cl2["advanced"] and not cl2["excess"] else
                ("excess force" if excess1 or cl2["excess"] else ("on the face" if not off else "stuck")),
                "off_face": off, "depth": depth, "final_gaps": gaps, "slide_gaps": slide_gaps,
                "slide": {"progress": slide.moved, "largest_force": slide.largest, "settled_force": obs1.settled_force,
                          "rotation": float(np.linalg.norm(Rotation.from_matrix(
                              obs1.end_pose.rotation @ start.rotation.T).as_rotvec())),
                          "penetration": slide.deepest, "seconds": slide.parts * span / RECOVERY_CHUNKS},
                "level": levelled, "centre": centred,
                "command": {"outcome": cl2["outcome"], "progress": obs2.progress, "speed": obs2.speed,
                            "largest_force": obs2.largest_force, "settled_force": obs2.settled_force,
                            "penetration": obs2.penetration, "note": obs2.note}}
    if cl2["outcome"] == "not meaningful":
        observed["outcome"] = "not meaningful"
    ok = None if observed["outcome"] == "not meaningful" else observed["outcome"] == "in"
    out = {"observed": observed, "success": ok, "speed_per_newton": spn, "command_speed_per_newton": spn2,
           "progress_threshold": depth}
    if end_pose:
        out["end_pose"] = obs2.end_pose if obs2.realised else None
    return out


def _chosen(point: dict, k: int, campaign: CampaignOptions) -> list:
    """Indices of the combinations of point ``k`` to simulate."""
    n = len(point["combinations"])
    if campaign.combinations is None or n <= campaign.combinations:
        return list(range(n))
    rng = np.random.default_rng([campaign.seed, k])
    return sorted(rng.choice(n, campaign.combinations, replace=False).tolist())


def simulate_point(sim: SimulationModel, point: dict, options: dict, campaign: CampaignOptions, *, index: int = 0,
                   progress=None) -> dict:
    """The trials of one critical point (see the module docstring) and their summary.

    Parameters
    ----------
    sim : SimulationModel
    point : dict
        A critical point of schedule.json.
    options : dict
        The schedule's ``options`` (``mu``, ``f_min``, ``f_max``, ``torque_scale``, bounds).
    campaign : CampaignOptions
    index : int
        The critical point's position in the schedule (part of every random stream's seed).
    progress : callable, optional
        Called with no argument after each trial.
    """
    t0 = time.perf_counter()
    ctx = _context(sim, index, point, options, campaign)
    trials = [t for k in _chosen(point, index, campaign)
              for t in combination_trials(sim, ctx, point["combinations"][k], campaign, progress)]
    return _point_record(point, ctx, index, campaign, trials, time.perf_counter() - t0)


def _point_record(point, ctx, index, campaign, trials, seconds) -> dict:
    return {"s": point["s"], "event": point["event"],
            "command_wrench": None if ctx.command is None else ctx.command.tolist(), "covers": list(ctx.covers),
            "simulated_combinations": [point["combinations"][k]["index"] for k in _chosen(point, index, campaign)],
            "band": ctx.band, "progress_force": ctx.progress_force, "rotation_limit": ctx.rotation_limit,
            "trials": trials, "summary": summarise(trials, seconds)}


def _rate(ok: int, n: int):
    return None if n == 0 else ok / n


def versus(summary: dict, which: str):
    """The two sides of a comparison in a summary, or None when it has no trials: ``which`` =
    ``"blocked"`` (the blocked states' sequences against the push given as long) or ``"strict"``
    (the strict criterion over all states: the command, its sequence where blocked, against the
    push)."""
    if which == "blocked":
        a, b = summary.get("recovery") or {}, summary.get("blocked_baseline") or {}
    else:
        strict = summary.get("strict") or {}
        a, b = strict.get("command") or {}, strict.get("baseline") or {}
    return (a, b) if a.get("trials") else None


def _strict(trials) -> dict:
    """Per simulated combination, whether the part goes on in: at a state that is not blocked, the
    baseline's criterion for the trial (progress, or held against something ahead: at a state
    not blocked, the goal); at a blocked state, whether the sequence trial brought it in (the
    command's sequence, against the push given as long; a blocked state without a recovery is
    not brought in by either, one whose sequence trials were skipped is not counted). ``command``: the command (its sequence where blocked),
    ``baseline``: the push; each ``trials``, ``meaningful``, ``success``, ``rate``."""
    per = {}
    for t in trials:
        per.setdefault(t["combination"], {})[t["kind"]] = t
    out = {}
    for name, plain, sequence in (("command", "command", "recovery"), ("baseline", "baseline", "blocked_baseline")):
        n = ok = meaningful = 0
        for kinds in per.values():
            first = kinds.get(plain)
            if first is None:
                continue
            n += 1
            if first.get("blocked"):
                t = kinds.get(sequence)
                got = (None if first.get("sequence_skipped") else False) if t is None else t["success"]
            else:
                got = first["push_success"]
            if got is not None:
                meaningful += 1
                ok += bool(got)
        out[name] = {"trials": n, "meaningful": meaningful, "success": ok, "rate": _rate(ok, meaningful)}
    return out


def summarise(trials, seconds: float = 0.0, wall: float | None = None) -> dict:
    """Counts and rates of a list of trials (per critical point, or all of them). ``seconds``:
    the time spent simulating them (summed over processes); ``wall``: elapsed time, when given."""
    def pick(kind):
        return [t for t in trials if t["kind"] == kind]

    out = {"trials": len(trials), "not_meaningful": sum(t["observed"]["outcome"] == "not meaningful" for t in trials),
           "seconds": seconds, "seconds_per_trial": seconds / len(trials) if trials else None}
    if wall is not None:
        out["wall_seconds"] = wall
    # The blocked states' command sequences and the baseline push given as long (brought in)
    # count like the command and the push.
    for name, kind, key, covered in (("command", "command", "success", True), ("command_all", "command", "push_success", False),
                                     ("baseline", "baseline", "push_success", False),
                                     ("recovery", "recovery", "success", False),
                                     ("blocked_baseline", "blocked_baseline", "success", False)):
        ts = [t for t in pick(kind) if not covered or t["predicted"].get("covered")]
        meaningful = [t for t in ts if t[key] is not None]
        ok = sum(bool(t[key]) for t in meaningful)
        out[name] = {"trials": len(ts), "meaningful": len(meaningful), "success": ok,
                     "rate": _rate(ok, len(meaningful))}
    out["strict"] = _strict(trials)
    for kind in ("inside", "outside", "far"):
        ts = [t for t in pick(kind) if t["agrees"] is not None]
        ok = sum(bool(t["agrees"]) for t in ts)
        out[kind] = {"trials": len(pick(kind)), "meaningful": len(ts), "agree": ok, "rate": _rate(ok, len(ts)),
                     "thin": sum(bool(t.get("excluded")) for t in pick(kind)),
                     "unresolved": sum(bool(t.get("unresolved")) for t in pick(kind))}
    return out


def simulate_schedule(schedule: dict, sim: SimulationModel, campaign: CampaignOptions = CampaignOptions(), *,
                      workers: int = 1, progress=None) -> dict:
    """Simulate every critical point of a schedule; the simulation.json document.

    Parameters
    ----------
    schedule : dict
        :func:`pipeline.schedule.schedule_to_dict` output (schema 1.3 or later).
    sim : SimulationModel
        Built from the schedule's parts (:func:`pipeline.simulation.model.build_model`).
    campaign : CampaignOptions
    workers : int
        Processes sharing the combinations (forked, on Linux; the result is the same for any
        number, each combination having a random stream of its own).
    progress : callable, optional
        ``progress(total=n)`` once with the number of trials to expect (an upper bound), then
        ``progress()`` after each trial.

    Returns
    -------
    dict
        Schema ``pipeline.simulation`` (docs/simulation.md).
    """
    import multiprocessing

    if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise InputError(f"workers must be a positive integer; got {workers!r}")
    options = schedule["options"]
    points = schedule["critical_points"]
    jobs = [(k, c) for k, p in enumerate(points) for c in _chosen(p, k, campaign)]
    if progress is not None:
        progress(total=len(jobs) * (3 + 2 * campaign.samples) + campaign.errors * max(len(points) - 1, 0))
    t0 = time.perf_counter()
    contexts = [_context(sim, k, p, options, campaign) for k, p in enumerate(points)]
    results = {}
    seconds = [0.0] * len(points)
    forking = workers > 1 and len(jobs) > 1 and can_fork()
    if not forking:
        for k, c in jobs:
            t1 = time.perf_counter()
            results[(k, c)] = combination_trials(sim, contexts[k], points[k]["combinations"][c], campaign, progress)
            seconds[k] += time.perf_counter() - t1
    else:
        from concurrent.futures import FIRST_COMPLETED, wait

        global _JOB
        ctx = multiprocessing.get_context("fork")
        queue = ctx.SimpleQueue() if progress is not None else None
        _JOB = (sim, contexts, points, campaign, queue)
        chunks = [jobs[i::workers * 4] for i in range(min(len(jobs), workers * 4))]
        try:
            with worker_pool(workers) as pool:
                pending = {pool.submit(_forked_trials, chunk) for chunk in chunks}
                while pending:
                    done, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
                    while queue is not None and not queue.empty():
                        queue.get()
                        progress()
                    for f in done:
                        for key, (trials, secs) in f.result().items():
                            results[key] = trials
                            seconds[key[0]] += secs
        finally:
            _JOB = None
    records = [_point_record(p, contexts[k], k, campaign,
                             [t for c in _chosen(p, k, campaign) for t in results[(k, c)]], seconds[k])
               for k, p in enumerate(points)]
    every = [t for r in records for t in r["trials"]]
    error_summary = None
    if campaign.errors:
        from .errors import error_trials, summarise_errors

        last = np.asarray(points[-1]["pose"]["translation"], dtype=float)
        every_error = []
        for k, (p, record) in enumerate(zip(points[:-1], records[:-1])):
            ctx = contexts[k]
            goal = float((last - ctx.pose.translation) @ ctx.insertion)
            trials = error_trials(sim, ctx, p, goal, errors=campaign.errors, seed=campaign.seed, push=campaign.push,
                                  index=k, others=[(contexts[j], points[j]) for j in range(len(points) - 1) if j != k],
                                  progress=progress)
            record["errors"] = {"summary": summarise_errors(trials), "trials": trials}
            every_error += trials
        error_summary = summarise_errors(every_error)
    return {"schema": "pipeline.simulation", "version": SIMULATION_SCHEMA_VERSION,
            "schedule": {"config": schedule.get("config"), "version": schedule.get("version"),
                         "parts": schedule.get("parts")},
            "model": sim.describe(),
            "campaign": {"samples": campaign.samples, "seed": campaign.seed, "band": campaign.band,
                         "push": campaign.push, "combinations": campaign.combinations,
                         "progress_force": campaign.progress_force, "regions": campaign.regions,
                         "sequences": campaign.sequences, "errors": campaign.errors},
            "critical_points": records,
            "summary": {**_overall(records, every, sum(seconds), time.perf_counter() - t0),
                        "errors": error_summary}}


def _overall(records, every, seconds: float, wall: float) -> dict:
    """The summary of every trial; the strict criterion summed over the points (its states are
    per point: combination indices repeat from one point to the next)."""
    out = summarise(every, seconds, wall=wall)
    strict = {}
    for name in ("command", "baseline"):
        parts = [r["summary"]["strict"][name] for r in records]
        n, m, ok = (sum(x[key] for x in parts) for key in ("trials", "meaningful", "success"))
        strict[name] = {"trials": n, "meaningful": m, "success": ok, "rate": _rate(ok, m)}
    out["strict"] = strict
    return out


_JOB = None  # (sim, contexts, points, campaign, progress queue) of the campaign being forked


def _forked_trials(chunk) -> dict:
    sim, contexts, points, campaign, queue = _JOB
    out = {}
    for k, c in chunk:
        t1 = time.perf_counter()
        trials = combination_trials(sim, contexts[k], points[k]["combinations"][c], campaign,
                                    None if queue is None else (lambda: queue.put(1)))
        out[(k, c)] = (trials, time.perf_counter() - t1)
    return out
