"""Face-on-face states of coaxial planes (pipeline.contacts.faces): a sharp-rimmed round peg landing
on the face beside a sharp-rimmed hole."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from pipeline.contacts import Perturbation, contact_states, perturbed_pose
from pipeline.contacts.faces import is_face_combination
from pipeline.contacts.revolution import coaxial_profiles
from pipeline.testing import configured_pair, pair_config

ROOT = Path(__file__).resolve().parents[1]
R_PEG, R_HOLE = 3.0, 3.03  # mm: a 30 um radial clearance, no chamfer on either part
SIDES = 72


def _sharp_pair(folder: Path) -> Path:
    """A sharp round peg (r 3 mm, 15 mm long) and its sharp blind hole (r 3.03 mm, 8 mm deep, in a
    16 x 16 x 10 mm block, top face z = 0): the profiles revolved with 72 sides (vertices on the
    circles), the hole by manifold3d's boolean."""
    import trimesh

    def revolve(profile):
        return trimesh.creation.revolve(np.asarray(profile, dtype=float), sections=SIDES)

    peg = revolve([[0, 0], [R_PEG, 0], [R_PEG, 15], [0, 15]])
    cavity = revolve([[0, -8], [R_HOLE, -8], [R_HOLE, 1], [0, 1]])
    box = trimesh.creation.box(extents=(16, 16, 10))
    box.apply_translation([0, 0, -5])
    block = box.difference(cavity, engine="manifold")
    return pair_config(folder, peg, block, "sharp", "trajectory: {mode: auto}\ncontact_horizon: 0.0001\n")


@lru_cache(maxsize=None)
def _entry(path: str, translation: float = 1e-4):
    s = configured_pair(path)
    prof = coaxial_profiles(s.ins, s.wide, s.traj)
    pert = s.pert if translation == 1e-4 else Perturbation.box(translation, s.pert.upper[3:])
    cp = s.cps[0]  # the rims come within the horizon of the faces beside them
    return s, contact_states(s.ins, s.wide, cp, s.traj, pert, insertor_features=s.fi, container_features=s.fw,
                             profiles=prof, horizon=1e-4)


@pytest.fixture(scope="module")
def sharp(tmp_path_factory):
    return str(_sharp_pair(tmp_path_factory.mktemp("sharp")))


def test_a_sharp_peg_lands_flat_beside_the_hole(sharp):
    """At the entry, the face states: the peg's end face level with the block's top face (its
    bottom vertices at z = 0 within a nanometre, so the face is flat on it) after a lateral error
    above the 30 um clearance, and the peg nowhere inside the block (its vertices outside the
    hole's radius are not below the top face), checked on the meshes at the realised witness
    poses, and the meshes overlapping nowhere beyond the model's tolerances (FCL of the whole
    meshes); one state of smooth elements, in every sampled direction."""
    from pipeline.realisation import penetration

    s, st = _entry(sharp)
    faces = [c for c in st.combinations if is_face_combination(st.contacts_of(c))]
    assert st.stats["faces"]["pairs"] == 1 and len(faces) == st.stats["revolution"]["sectors"]
    assert all(c.margin > st.stats["resolution"] for c in faces)
    bottom = np.abs(s.ins.vertices[:, 2]) < 1e-12
    for c in faces:
        pose = perturbed_pose(st.pose, c.witness)
        V = pose.apply(s.ins.vertices)
        assert np.abs(V[bottom, 2]).max() < 1e-9  # flat on z = 0
        centre = V[bottom].mean(axis=0)
        assert np.hypot(*centre[:2]) > (R_HOLE - R_PEG) * 1e-3  # off the axis by more than the clearance
        outside = np.hypot(V[:, 0], V[:, 1]) > R_HOLE * 1e-3
        assert V[outside, 2].min() > -1e-9  # resting on the top face, not in the block
        assert all(st.candidates[i].normal @ np.array([0, 0, 1.0]) > 1 - 1e-12 for i in c.contacts)
        depth = st.stats["geometric_tolerance"] + st.stats["revolution"]["deviation"] + st.stats["revolution"]["chord_error"]
        assert not penetration(s.ins, s.wide, pose, depth)  # the whole meshes, by FCL
    states = [g for g in st.stats["revolution"]["states"] if len(g["pairs"]) == 3 and len({tuple(p) for p in g["pairs"]}) == 1]
    assert len(states) == 1 and len(states[0]["combinations"]) == len(faces)


def test_face_states_are_blocked_and_held(sharp):
    """The face states permit no further insertion short of the goal: the schedule marks them
    blocked, and the command holds them (a plain push within f_max)."""
    from pipeline.schedule import ScheduleOptions, schedule_point

    s, st = _entry(sharp)
    point = schedule_point(st, options=ScheduleOptions().for_insertor(s.ins))
    faces = {k for k, c in enumerate(st.combinations) if is_face_combination(st.contacts_of(c))}
    assert faces and set(point.merge["blocked"]) == faces
    assert all(r.motion.mode == "seating" for r in point.regions if r.index in faces)
    assert faces <= set(point.merge["covers"]) and point.guarantee["blocked"] == len(faces)
    W = np.asarray(point.command_wrench)
    assert np.allclose(W[[0, 1, 3, 4, 5]], 0) and W[2] < 0  # a push along the insertion (-z of the peg)


def test_no_face_state_within_the_clearance(sharp):
    """With lateral errors bounded below the clearance the end face cannot reach the top face:
    no face state."""
    _, st = _entry(sharp, 2e-5)
    assert st.stats["faces"]["pairs"] == 1
    assert not any(is_face_combination(st.contacts_of(c)) for c in st.combinations)


def test_a_chamfered_pair_has_no_face_pairs(tmp_path):
    """The generated chamfered pair: the end face and the top face are 1.05 mm apart across the
    chamfers, beyond the horizon; the states are the chamfers' as before."""
    mesh = ROOT / "meshes" / "round_peg"
    path = tmp_path / "chamfered36.yaml"
    path.write_text(f"insertor: {{mesh: {(mesh / 'round_peg_36.stl').as_posix()}, unit: mm}}\n"
                    f"container: {{mesh: {(mesh / 'round_hole_block_36.stl').as_posix()}, unit: mm}}\n"
                    "trajectory: {mode: auto}\ncontact_horizon: 0.0001\n")
    _, st = _entry(str(path))
    assert st.stats["faces"]["pairs"] == 0
    assert st.combinations and not any(is_face_combination(st.contacts_of(c)) for c in st.combinations)


def test_shares_at_the_sharp_entry(sharp):
    """Errors drawn in the box (translation +-0.1 mm) at the entry: those that touch nothing are the
    ones within the clearance laterally, up to the model's resolution (a rim within it of the top
    face's edge counts as on it): between pi (c - resolution)^2 / (2 E)^2 and pi c^2 / (2 E)^2 of
    the box (4.5 % and 7.1 %), within three standard errors; errors whose rim is carried into the
    top face off the face states are not free (they were: 58 %). An error carried through the top
    face between the rim's samples (the end face lower over the opening, its rim meeting the face
    where the rims cross) tips onto the face under the push: it is the face state (in MuJoCo, 32
    of 40 random errors of the generated sharp pair's entry ended resting on the face, 8 went in,
    none hung on the rim), so the face states take most of the errors beyond the clearance (41 %
    of the box here when those were counted as other, 51 % other), and no more than them."""
    from pipeline.contacts.shares import state_shares
    from pipeline.schedule import ScheduleOptions

    s, st = _entry(sharp)
    sh = state_shares(st, length=ScheduleOptions().for_insertor(s.ins).torque_scale)
    c, E = (R_HOLE - R_PEG) * 1e-3, 1e-4
    res = st.stats["resolution"]
    low, high = (np.pi * x * x / (2 * E) ** 2 for x in (c - res, c))
    se = np.sqrt(high * (1 - high) / sh.samples)
    assert low - 3 * se < sh.free < high + 3 * se
    faces = [k for k, combo in enumerate(st.combinations) if is_face_combination(st.contacts_of(combo))]
    on_face = sum(sh.shares[k] for k in faces)
    beyond = 1.0 - np.pi * (c + res) ** 2 / (2 * E) ** 2  # laterally beyond the clearance and the resolution
    assert 0.6 < on_face < beyond + 3 * np.sqrt(beyond * (1 - beyond) / sh.samples)
    assert sh.other < 0.25


def test_face_states_get_recoveries_that_slide_them_back(sharp):
    """Every face state (blocked) gets a recovery (pipeline.recovery): the slide keeps the end face
    on the top face (no normal velocity at its contacts), takes the peg's bottom centre back towards
    the hole's axis, and its wrench, with the contacts pressing and rubbing against the slide,
    leaves a pure drive along the slide: the quasi-static balance, solved here by least squares
    for the press p and the drive b, has no residual, with 0 < p <= f_max per contact."""
    from pipeline.schedule import ScheduleOptions, schedule_point

    s, st = _entry(sharp)
    opts = ScheduleOptions().for_insertor(s.ins)
    point = schedule_point(st, options=opts)
    recs = {r.combination: r for r in point.merge["recoveries"]}
    assert recs and set(recs) == set(point.merge["blocked"])
    ref, L, mu = np.asarray(opts.reference), opts.torque_scale, opts.forces.mu
    for k, r in recs.items():
        assert r.wrench is not None and r.outcome.ok and r.distance > st.stats["resolution"]
        combo = st.combinations[k]
        cs = st.contacts_of(combo)
        x = np.array([c.point_insertor for c in cs])
        n = np.array([c.normal_insertor for c in cs])
        t = r.twist
        assert np.linalg.norm(t[:3]) + L * np.linalg.norm(t[3:]) == pytest.approx(1.0)
        v = t[:3] + np.cross(t[3:], x - ref)
        assert np.abs(np.einsum("ij,ij->i", v, n)).max() < 1e-9  # sliding on the face, not leaving it
        pose = perturbed_pose(st.pose, combo.witness)
        centre = pose.apply(np.zeros(3))  # the peg's bottom centre (its frame's origin), container frame
        moving = pose.rotation @ (t[:3] + np.cross(t[3:], -ref))
        assert centre[:2] @ moving[:2] < 0  # towards the hole's axis
        # The balance: W + p * sum_i (n_i - mu m_i) / K (as wrenches) = b * C t / |t|_C.
        m = v - np.einsum("ij,ij->i", v, n)[:, None] * n
        m /= np.linalg.norm(m, axis=1)[:, None]
        f = (n - mu * m) / len(x)
        contact = np.r_[f.sum(axis=0), np.cross(x - ref, f).sum(axis=0)]
        Ct = np.r_[t[:3], L ** 2 * t[3:]] / np.linalg.norm(np.r_[t[:3], L * t[3:]])
        A = np.column_stack([-contact, Ct])
        (p, b), *_ = np.linalg.lstsq(A, r.wrench, rcond=None)
        assert np.linalg.norm(A @ [p, b] - r.wrench) < 1e-9 * np.linalg.norm(r.wrench)
        assert 0 < p <= opts.forces.f_max * len(x) and b > mu * p  # the drive beats the friction
        assert b == pytest.approx(r.drive)


def test_a_recovery_brings_a_face_state_in_where_the_push_does_not(sharp):
    """MuJoCo, from a face state's witness (the peg's end face on the top face beside the hole):
    the recovery slides it off the face (its rim's samples end below the top face by more than
    the depth) and the command then takes it deeper; the baseline push, given the same time and
    admittance, leaves it on the face. Both are the campaign's sequence trials."""
    pytest.importorskip("mujoco", reason="pipeline[sim] (mujoco) is not installed")
    from pipeline.schedule import ScheduleOptions, point_to_dict, schedule_point, schedule_to_dict
    from pipeline.simulation import campaign as C
    from pipeline.simulation.model import build_model

    s, st = _entry(sharp)
    opts = ScheduleOptions().for_insertor(s.ins)
    point = schedule_point(st, options=opts)
    doc = schedule_to_dict([point], options=opts)
    cp = doc["critical_points"][0]
    sim = build_model(s.ins, s.wide, mu=doc["options"]["mu"], reference=doc["conventions"]["reference"],
                      torque_scale=doc["options"]["torque_scale"], insertor_features=s.fi, container_features=s.fw)
    camp = C.CampaignOptions(samples=0, seed=0)
    ctx = C._context(sim, 0, cp, doc["options"], camp)
    k = point.merge["blocked"][0]
    trials = {t["kind"]: t for t in C.combination_trials(sim, ctx, cp["combinations"][k], camp)}
    rec, push = trials["recovery"], trials["blocked_baseline"]
    assert rec["success"] is True and rec["observed"]["off_face"]
    assert max(rec["observed"]["final_gaps"]) < -rec["observed"]["depth"]
    assert rec["observed"]["command"]["progress"] >= rec["observed"]["depth"]
    assert push["success"] is False and not push["observed"]["off_face"]
    assert trials["command"]["push_success"]  # the command alone holds it on the face
    entry = point_to_dict(point)
    assert entry["recoveries"][0]["combination"] == k
    steps = entry["sequence"]  # the command, then one recovery step per blocked state, back to the command
    assert steps[0]["step"] == "command" and steps[0]["wrench"] == cp["command_wrench"]
    assert [x["combination"] for x in steps[1:]] == point.merge["blocked"]
    assert all(x["then"] == "command" and len(x["signature"]) == 6 for x in steps[1:])
    distances = {r["combination"]: r["distance"] for r in entry["recoveries"]}
    assert all(x["limit"]["distance"] == distances[x["combination"]] > 0 for x in steps[1:])
    assert steps[1]["wrench"] == rec["predicted"]["recovery"]["wrench"]


def test_frictionless_face_states_still_get_a_drive(sharp):
    """With mu = 0 the press holds nothing back, yet the insertor only moves with a drive: every
    face state still gets a recovery wrench, with a drive, predicted to slide."""
    from dataclasses import replace

    from pipeline.recovery import recovery
    from pipeline.schedule import ScheduleOptions

    s, st = _entry(sharp)
    opts = ScheduleOptions().for_insertor(s.ins)
    opts = replace(opts, forces=replace(opts.forces, mu=0.0))
    faces = [k for k, c in enumerate(st.combinations) if is_face_combination(st.contacts_of(c))]
    for k in faces[:4]:
        r = recovery(st, k, opts, st.stats["resolution"])
        assert r.wrench is not None and r.outcome.ok and r.drive > 0
