"""Rims against coaxial surfaces of revolution (pipeline.contacts.revolution): the profiles against
the construction, the sampled rows against finite differences of the exact gaps, witnesses against
FCL on the meshes, and the states against the tessellation (36 to 288 sides)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from pipeline.contacts import contact_states, perturbed_pose
from pipeline.contacts.revolution import (REVOLUTION_KINDS, chord_error, coaxial_profiles, exact_revolution_gaps,
                                          revolution_states, sectors)
from pipeline.testing import configured_pair

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT / "meshes" / "round_peg"


def _config(tmp_path_factory, sides: int) -> Path:
    folder = tmp_path_factory.mktemp(f"round{sides}")
    path = folder / "round.yaml"
    path.write_text(f"name: round peg {sides}\n"
                    f"insertor: {{mesh: {(MESHES / f'round_peg_{sides}.stl').as_posix()}, unit: mm}}\n"
                    f"container: {{mesh: {(MESHES / f'round_hole_block_{sides}.stl').as_posix()}, unit: mm}}\n"
                    "trajectory: {mode: auto}\ncontact_horizon: 0.0001\n")
    return path


@lru_cache(maxsize=None)
def _states(path: str):
    s = configured_pair(path)
    prof = coaxial_profiles(s.ins, s.wide, s.traj)
    out = [contact_states(s.ins, s.wide, cp, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                          profiles=prof, horizon=1e-4) for cp in s.cps]
    return s, prof, out


@pytest.fixture(scope="module")
def configs(tmp_path_factory):
    return {n: str(_config(tmp_path_factory, n)) for n in (36, 72, 144, 288)}


def test_profiles_are_the_construction(configs):
    """meshes/make_round_peg.py: peg radius 4 mm with a 0.5 mm 45 degree tip chamfer, hole 4.05 mm,
    10 mm deep, with a 0.5 mm rim chamfer; heights relative to each profile's origin."""
    s = configured_pair(configs[72])
    pi, pc = coaxial_profiles(s.ins, s.wide, s.traj)
    assert abs(abs(pi.axis @ [0, 0, 1]) - 1) < 1e-9 and abs(abs(pc.axis @ [0, 0, 1]) - 1) < 1e-9
    cyl = pi.segments[pi.kinds.index("cylinder")] * 1e3
    assert np.allclose(cyl[:, 0], 4.0, atol=1e-6) and np.ptp(cyl[:, 1]) == pytest.approx(19.5, abs=1e-6)
    # The peg's convex circles: tip (3.5), chamfer to cylinder (4.0, 0.5 above), top rim (4.0).
    r = sorted(np.round(pi.circles[:, 0] * 1e3, 6).tolist())
    assert r == [3.5, 4.0, 4.0]
    tip = pi.circles[np.argmin(pi.circles[:, 0])]
    junction = [c for c in pi.circles if abs(c[0] - 4e-3) < 1e-9 and abs(c[1] - tip[1]) < 1e-3][0]
    assert abs(junction[1] - tip[1]) == pytest.approx(0.5e-3, abs=1e-9)
    # The hole's: its rim (4.55 at the top face) and the chamfer's lower edge (4.05, 0.5 below);
    # the floor's corner is concave, no circle.
    assert sorted(np.round(pc.circles[:, 0] * 1e3, 6).tolist()) == [4.05, 4.55]
    hole = pc.segments[pc.kinds.index("cylinder")] * 1e3
    assert np.allclose(hole[:, 0], 4.05, atol=1e-6) and np.ptp(hole[:, 1]) == pytest.approx(9.5, abs=1e-6)
    # The facets' deviation from the surfaces: the 72-gon's sagitta, r (1 - cos(pi / 72)).
    assert pi.deviation == pytest.approx(4e-3 * (1 - np.cos(np.pi / 72)), rel=0.05)


def test_sampled_rows_are_the_exact_gaps_derivatives(configs):
    """Each sampled contact's gap and gap row against the exact gap of its material point (central
    differences), and its normal against the exact surface's."""
    s, prof, states = _states(configs[72])
    for st in states:
        cands = [c for c in st.candidates if c.kind in REVOLUTION_KINDS]
        assert cands
        h = 1e-7
        for c in cands[::7]:
            g0 = exact_revolution_gaps([c], st.pose, np.zeros(6))[0, 0]
            assert g0 == pytest.approx(c.gap, abs=1e-12)
            steps = np.eye(6) * h
            num = (exact_revolution_gaps([c], st.pose, steps)[0] - exact_revolution_gaps([c], st.pose, -steps)[0]) / (2 * h)
            assert np.allclose(num, c.gap_row, atol=1e-6), (c.pair, num, c.gap_row)


def test_states_are_smooth_elements_and_witnesses_realise(configs):
    """No combination holds two samples of one pair of elements; every witness closes its contacts on
    the exact surfaces, no rim passes a surface between the samples by more than their chord error,
    and the meshes at the witness pose (FCL) overlap by no more than the samples' chord error and the
    tessellation's own deviation."""
    from pipeline.realisation import penetration

    s, (pi, pc), states = _states(configs[72])
    assert [st.stats["complete"] for st in states] == [True] * len(states)
    for st in states:
        K = st.stats["revolution"]["sectors"]
        assert K == sectors(st.stats["reach"]) and K % 8 == 0
        assert st.combinations
        for combo in st.combinations:
            members = [st.candidates[i] for i in combo.contacts]
            pairs = [(c.kind, tuple(c.geometry["elements"])) for c in members]
            assert len(set(pairs)) == len(pairs)
            gaps = exact_revolution_gaps(members, st.pose, combo.witness)[:, 0]
            assert np.abs(gaps).max() < 1e-3 * st.stats["geometric_tolerance"] + 1e-12
        for combo in st.combinations[:: max(1, len(st.combinations) // 25)]:
            P = perturbed_pose(st.pose, combo.witness)
            depth = (st.stats["geometric_tolerance"] + st.stats["revolution"]["deviation"]
                     + st.stats["revolution"]["chord_error"])
            assert not penetration(s.ins, s.wide, P, depth)
        assert st.stats["resolution"] >= chord_error(st.stats["reach"], K)


def _signature(st):
    return sorted(tuple(map(tuple, g["pairs"])) for g in revolution_states(st.candidates, st.combinations,
                                                                              st.stats["revolution"]["sectors"]))


def test_tessellation_independence(configs):
    """The generated peg and hole at 36, 72, 144 and 288 sides: the same critical points (the smooth
    elements' own events) with the same states of smooth elements at each."""
    base = None
    for n in (36, 72, 144, 288):
        s, prof, states = _states(configs[n])
        sig = [(_signature(st), st.s) for st in states]
        if base is None:
            base = sig
            assert len(base) == 3 and all(b[0] for b in base)
            continue
        assert len(sig) == len(base), n
        for (states_n, s_n), (states_0, s_0) in zip(sig, base):
            assert states_n == states_0, n
            # The critical points are the smooth elements' own events: the same s at every count.
            assert abs(s_n - s_0) * s.traj.length < 1e-9


@pytest.mark.parametrize("mu, depth", [(0.25, 5e-3), (0.5, 2e-3)])
def test_whitney_round_peg_two_point_section_is_the_planar_region(configs, mu, depth):
    """Whitney's round peg in two-point contact: the peg's rim on the wall at one side, the hole's
    rim on the peg's side at the other, ``depth`` apart along the axis. The wrench region of the two
    sampled contacts (jamming rows only), cut by the plane of tilt (Fy = Mx = Mz = 0), is the planar
    two-point region of pipeline.paper for the same (mu, L, r): Whitney's closed form."""
    from dataclasses import replace

    from pipeline.criticalpoints import CriticalPoint
    from pipeline.forceconstraints import ForceParameters, combination_force_constraints
    from pipeline.paper import whitney_halfspace
    from pipeline.polyhedron import Polyhedron
    from pipeline.projection import project
    from pipeline.statics import quasi_statics_matrix
    from pipeline.testing import assert_same_region
    from pipeline.contacts.revolution import revolution_contacts

    s = configured_pair(configs[72])
    pi, pc = coaxial_profiles(s.ins, s.wide, s.traj)
    goal = s.traj.pose(1.0)  # seated
    # Lift the peg so that its rim (the chamfer's upper edge, 4 mm) is `depth` below the hole's
    # chamfer edge (4.05 mm), both as heights along the container's axis.
    hole_edge = pc.circles[np.argmin(pc.circles[:, 0])]
    junction = [c for c in pi.circles if abs(c[0] - 4e-3) < 1e-9 and c[1] < pi.circles[:, 1].max() - 1e-3][0]
    x = goal.rotation @ (pi.origin + junction[1] * pi.axis) + goal.translation
    lift = (hole_edge[1] - depth) - float((x - pc.origin) @ pc.axis)
    pose = replace(goal, translation=goal.translation + lift * pc.axis)
    cp = CriticalPoint(1.0, (1.0, 1.0), pose, "", (), (), (), 0.0)
    cands, guards, K = revolution_contacts(pi, pc, cp, s.traj, s.pert, horizon=1e-4, reach=1e-3, geometric=1e-9)
    rim = [c for c in cands + guards if c.kind == "circle-surface" and pc.kinds[c.pair.container] == "cylinder"
           and c.normal_insertor[0] < -0.999 and abs(c.point_insertor[0] - 4e-3) < 1e-9]
    side = [c for c in cands + guards if c.kind == "surface-circle" and pi.kinds[c.pair.insertor] == "cylinder"
            and c.normal_insertor[0] > 0.999]
    assert len(rim) == 1 and len(side) == 1
    a, b = rim[0], side[0]
    # The planar frame: x across, y = the insertion axis (up), origin midway between the contacts
    # across (the peg's rim at 4 mm, the hole's at 4.05 mm) at the wall contact's height.
    ref = a.point_insertor
    L = float(b.point_insertor[2] - ref[2])
    r = 0.5 * float(a.point_insertor[0] - b.point_insertor[0])
    assert L == pytest.approx(depth, abs=1e-9) and r == pytest.approx(4.025e-3, abs=1e-9)
    centre = ref - np.array([r, 0.0, 0.0])
    params = ForceParameters(mu, f_min=None, f_max=None, lateral_mu=None)
    P = combination_force_constraints([b.normal_insertor, a.normal_insertor],
                                      [b.sliding_direction, a.sliding_direction], params)
    A = quasi_statics_matrix([b.point_insertor, a.point_insertor], reference=centre)
    region = project(P, A, method="dd").region
    # The section Fy = Mx = Mz = 0, in (Fx, Fz, My); the planar moment about the out-of-plane axis
    # of (x, y = z) is -My.
    keep = [0, 2, 4]
    flip = np.array([1.0, 1.0, -1.0])
    N, d = region.normals[:, keep] * flip, region.offsets
    live = np.linalg.norm(N, axis=1) > 1e-12
    assert (d[~live] >= -1e-12).all()  # rows of Fy, Mx, Mz only hold on the section
    E = region.eq_normals[:, keep] * flip if region.eq_normals.size else np.zeros((0, 3))
    assert np.allclose(E, 0.0) or E.shape[0] == 0
    section = Polyhedron(N[live], d[live])
    assert_same_region(section, whitney_halfspace(mu, L, r))


def test_commands_and_regions_converge_with_the_side_count(configs):
    """At the generated pair's second critical point (the rim entering the bore): the same command
    wrench at 36 to 288 sides, and the merged command region's support values in the twelve axis
    directions (newtons, newton metres) the same as the 288-gon's within 1e-6 of the largest: the
    critical points are the smooth elements' own events (the same s at every side count) and the
    profiles are fitted to vertices on the exact surfaces, so nothing of the facets is left (with
    the facets' events, which move by the sagitta, they differed by up to 2.3 times the relative
    sagitta, 1 - cos(pi / N))."""
    from pipeline.schedule import schedule_point

    dirs = np.vstack([np.eye(6), -np.eye(6)])
    out = {}
    for n in (36, 72, 144, 288):
        s, prof, states = _states(configs[n])
        sp = schedule_point(states[1], "", s.cfg.schedule.for_insertor(s.ins))
        assert sp.command_wrench is not None
        out[n] = (np.asarray(sp.command_wrench), np.array([sp.merge["region"].support(d) for d in dirs]))
    ref_w, ref_s = out[288]
    gaps = []
    for n in (36, 72, 144):
        w, sup = out[n]
        assert np.allclose(w, ref_w, atol=1e-9)
        gap = float(np.abs(sup - ref_s).max())
        assert gap <= 1e-6 * float(np.abs(ref_s).max()), (n, gap)
        gaps.append(gap)


def test_cli_contacts_lists_the_states_of_smooth_elements(configs):
    import subprocess
    import sys

    s, prof, states = _states(configs[72])
    out = subprocess.run([sys.executable, "-m", "pipeline.cli", "contacts", configs[72]], capture_output=True,
                         text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    counts = [int(line.split()[0]) for line in out.stdout.splitlines() if "states of smooth elements" in line]
    assert counts == [len(revolution_states(st.candidates, st.combinations, st.stats["revolution"]["sectors"]))
                      for st in states]
    assert "32 sampled directions" in out.stdout and "circle-surface (circle" in out.stdout


def test_line_contacts_are_the_ends_of_parallel_elements(configs):
    """The chamfer entry's only state is the peg's chamfer lying on the hole's: by the construction
    (both chamfers at 45 degrees), its two sampled contacts are the ends of one line, the hole's
    chamfer bounded by the hole's circle of the other contact, the peg's chamfer by the peg's circle
    of the first; at the seated point, a rim and a wall at directions more than one and a half
    sectors apart (a tilted peg's two-point contact) are never one line."""
    from pipeline.contacts.revolution import line_contacts

    s, (pi, pc), states = _states(configs[72])
    entry, seated = states[0], states[-1]
    K = entry.stats["revolution"]["sectors"]
    for combo in entry.combinations:
        members = [entry.candidates[i] for i in combo.contacts]
        P = perturbed_pose(entry.pose, combo.witness)
        groups = line_contacts([c.kind for c in members], [c.geometry for c in members], P.rotation,
                               P.translation, K)
        assert groups == [(0, 1), (0, 1)], (combo.contacts, groups)
        # The construction: both chamfers' meridians at 45 degrees, the ends their circles.
        for c in members:
            a, b = np.asarray(c.geometry["line"])
            assert abs(abs((b - a)[0]) - abs((b - a)[1])) < 1e-9
    apart = 0
    for combo in seated.combinations:
        members = [seated.candidates[i] for i in combo.contacts]
        if len(members) < 2 or any(c.geometry is None for c in members):
            continue
        P = perturbed_pose(seated.pose, combo.witness)
        groups = line_contacts([c.kind for c in members], [c.geometry for c in members], P.rotation,
                               P.translation, K)
        pts = np.array([c.geometry["point"] for c in members])
        for j in range(len(members)):
            for k in groups[j]:
                if k == j:
                    continue
                # Grouped ends point the same way round the axis (within 1.5 sectors).
                X = [P.apply(pts[q]) if members[q].kind == "circle-surface" else pts[q] for q in (j, k)]
                az = [np.arctan2(x[1], x[0]) for x in X]
                d = abs((az[0] - az[1] + np.pi) % (2 * np.pi) - np.pi)
                assert d <= 3 * np.pi / K + 1e-9
            apart += len(groups[j]) == 1
    assert apart > 0


def test_a_pushed_chamfer_on_chamfer_keeps_its_line_in_mujoco(configs):
    """The chamfer entry's line state in MuJoCo under a 5 N push along the insertion (the schedule's
    command there): MuJoCo loads one place of the line (where the 72-gon's chords meet), so the
    other end carries nothing, but stays closed within the point's resolution; judged as one line
    the state is kept and the peg progresses, judged as two point contacts one is lost."""
    pytest.importorskip("mujoco", reason="pipeline[sim] (mujoco) is not installed")
    from pipeline.contacts.revolution import line_contacts
    from pipeline.realisation import ContactSpec, realise_witness
    from pipeline.simulation.model import build_model
    from pipeline.simulation.trial import classify, run_trial

    s, prof, states = _states(configs[72])
    st = states[0]
    sim = build_model(s.ins, s.wide, mu=0.25, insertor_features=s.fi, container_features=s.fw)
    combo = st.combinations[0]
    members = [st.candidates[i] for i in combo.contacts]
    claimed = [ContactSpec(c.kind, c.pair.insertor, c.pair.container, tuple(c.normal.tolist()), c.geometry)
               for c in members]
    dq, residual = realise_witness(st.pose, combo.witness, claimed, s.fi, s.fw, length=sim.rotational_length)
    start = perturbed_pose(st.pose, dq)
    groups = line_contacts([c.kind for c in claimed], [c.geometry for c in claimed], start.rotation,
                           start.translation, st.stats["revolution"]["sectors"])
    assert groups == [(0, 1), (0, 1)]
    rev = st.stats["revolution"]
    overlap = rev["chord_error"] + rev["deviation"] + st.stats["geometric_tolerance"]
    u = s.traj.twist()[:3] / np.linalg.norm(s.traj.twist()[:3])
    wrench = np.r_[5.0 * (start.rotation.T @ u), 0, 0, 0]
    obs = run_trial(sim, start, wrench, claimed, u, separate=overlap, groups=groups, speed_per_newton=1e-6,
                    realise_tol=max(sim.options.start_tolerance, 2 * overlap))
    assert obs.realised, obs.note
    closure = st.stats["resolution"] + overlap
    assert sum(obs.final_forces) > 1.0 and max(obs.final_gaps) < closure
    line = classify(obs, f_max=50, progress_threshold=1e-7, rotation_limit=0.05, duration=sim.options.duration,
                    closure=closure)
    assert line["outcome"] == "progress", line
    alone = classify(obs.__class__(**{**obs.__dict__, "groups": ((0,), (1,))}), f_max=50, progress_threshold=1e-7,
                     rotation_limit=0.05, duration=sim.options.duration, closure=closure)
    assert min(obs.final_forces) > 1e-3 or alone["outcome"] == "contact lost"


def test_a_filleted_peg_meets_the_hole_where_the_exact_torus_does():
    """The generated peg with a 0.5 mm fillet (STEP, pipeline[cad]) in the chamfered hole: the first
    critical point is where the exact torus comes within the horizon of the hole's chamfer edge
    (closed form: |Q - C(s)| - r = h), not where the facets' events end (0.257, the rim passing the
    bore, before the smooth elements' events); there the state is that edge on the fillet, at the
    seated point the fillet on the floor; every witness closes its contacts on the surfaces and
    leaves the meshes apart (FCL) beyond the chords', samples' and mesher's errors."""
    pytest.importorskip("build123d")
    from pipeline.realisation import penetration

    path = str(ROOT / "configs" / "round_peg_fillet.yaml")
    s, (pi, pc), states = _states(path)
    assert len(s.cps) == len(states) >= 3
    h = s.cfg.contact_horizon
    Q = np.array([4.05e-3, -0.5e-3])  # the chamfer's lower edge (rho, z), container frame
    r, centre = 0.5e-3, np.array([3.5e-3, 0.5e-3, 0.0])  # the fillet's arc, peg frame (rho, z)

    def distance(x):
        C = s.traj.pose(x).apply(np.array([[centre[0], 0.0, centre[1]]]))[0]
        return np.hypot(Q[0] - np.hypot(C[0], C[1]), Q[1] - C[2]) - r

    from scipy.optimize import brentq

    grid = np.linspace(0.0, 1.0, 2001)
    inside = np.flatnonzero(np.array([distance(x) for x in grid]) <= h)
    first = brentq(lambda x: distance(x) - h, grid[inside[0] - 1], grid[inside[0]])
    assert abs(s.cps[0].s_range[0] - first) * s.traj.length < 2e-6, (s.cps[0].s_range, first)
    arc = int(pi.segment_element[pi.kinds.index("torus")])
    floor = next(j for j, k in enumerate(pc.kinds)  # the hole's floor: the plane out to the bore
                 if k == "plane" and abs(pc.segments[j, :, 0].max() - 4.05e-3) < 1e-9)
    entry, seated = states[0], states[-1]
    pairs = {tuple(map(tuple, g["pairs"])) for g in revolution_states(entry.candidates, entry.combinations,
                                                                          entry.stats["revolution"]["sectors"])}
    assert (("surface-circle", 0, arc),) in pairs, pairs
    fams = {tuple(seated.candidates[i].geometry["family"]) for c in seated.combinations for i in c.contacts
            if seated.candidates[i].kind == "circle-surface"}
    assert (arc, pc.family(segment=floor)) in fams, fams
    for st in states:
        assert st.stats["complete"]
        for combo in st.combinations[:: max(1, len(st.combinations) // 20)]:
            members = [st.candidates[i] for i in combo.contacts]
            gaps = exact_revolution_gaps(members, st.pose, combo.witness)[:, 0]
            assert np.abs(gaps).max() < 1e-3 * st.stats["geometric_tolerance"] + 1e-12
            P = perturbed_pose(st.pose, combo.witness)
            depth = (st.stats["geometric_tolerance"] + st.stats["revolution"]["deviation"]
                     + st.stats["revolution"]["chord_error"])
            assert not penetration(s.ins, s.wide, P, depth)


def test_a_filleted_peg_from_stl_is_read_as_from_step(tmp_path):
    """The filleted peg and the hole tessellated to STL (5 um, from the STEP files): the crease
    patches cannot split the fillet from the cylinder and the tip (tangent joins), so the mesh is
    read as a tessellated surface of revolution (rings about the principal axis, split into the
    runs one line or one arc fits): a cylinder of 4 mm, a torus of 3.5 mm with a 0.5 mm tube, the
    tip's disc; and the pair has the STEP pair's critical points and states of smooth elements."""
    pytest.importorskip("build123d")
    from pipeline.parts import load_part
    from pipeline.surfaces import smooth_patches

    for name in ("round_peg_fillet", "round_hole_block"):
        load_part(MESHES / f"{name}.step", None, deflection=5e-6).trimesh().export(tmp_path / f"{name}.stl")
    kinds = {p.kind: p for p in smooth_patches(load_part(tmp_path / "round_peg_fillet.stl", "m"))}
    assert set(kinds) == {"cylinder", "torus", "plane"}
    assert kinds["cylinder"].radius == pytest.approx(4e-3, abs=1e-8)
    assert kinds["torus"].radius == pytest.approx(3.5e-3, abs=1e-8)
    assert kinds["torus"].minor_radius == pytest.approx(0.5e-3, abs=1e-8)
    path = tmp_path / "fillet.yaml"
    path.write_text(f"insertor: {{mesh: {(tmp_path / 'round_peg_fillet.stl').as_posix()}, unit: m}}\n"
                    f"container: {{mesh: {(tmp_path / 'round_hole_block.stl').as_posix()}, unit: m}}\n"
                    "trajectory: {mode: auto}\ncontact_horizon: 0.0001\n")
    s_stl, _, stl = _states(str(path))
    s_step, _, step = _states(str(ROOT / "configs" / "round_peg_fillet.yaml"))
    assert len(stl) == len(step)
    for a, b in zip(stl, step):
        assert abs(a.s - b.s) * s_step.traj.length < 1e-8
        assert _signature(a) == _signature(b)


def test_the_exact_check_sees_rims_deep_in_a_wall_and_past_a_reflex_corner(configs):
    """The exact check that replaces FCL between the profiles (FCL checks only the triangles off
    them): a rim 50 um inside the hole's wall, within the box's reach, is found inside by its
    depth; a rim beyond the floor's corner with the wall (the profile's one reflex corner), over
    neither segment, is found inside by its distance from the corner; the nominal pose is clear."""
    from pipeline.contacts.revolution import _all_pair_gaps, reflex_corners

    s = configured_pair(configs[36])
    pi, pc = coaxial_profiles(s.ins, s.wide, s.traj)
    corners = reflex_corners(pc)
    assert len(corners) == 1 and reflex_corners(pi) == []
    C = corners[0][0]
    from pipeline.contacts.revolution import _meridian
    floor_corner = np.array([4.05e-3, -10e-3])
    rho, z = _meridian(np.array([[floor_corner[0], 0.0, floor_corner[1]]]), pc.origin, pc.axis)
    assert np.allclose(C, [rho[0], z[0]], atol=1e-9)
    I = np.eye(3)
    window = 1.5e-4
    # Nominal, 5 mm in: clear (the 36-gon's wall is 50 um cos(pi / 36) away; the circles' check is exact).
    best, deepest = _all_pair_gaps(pi, pc, I, np.array([0, 0, -5e-3]), 144, window=window)
    assert deepest > 0 and best == pytest.approx(50e-6, abs=1e-9)
    # 0.1 mm off the axis: the peg's rims 50 um into the wall.
    _, deepest = _all_pair_gaps(pi, pc, I, np.array([1e-4, 0, -5e-3]), 144, window=window)
    assert deepest == pytest.approx(-50e-6, abs=1e-7)
    # The chamfer's upper rim (4.0 mm, 0.5 mm above the tip) 30 um beyond the wall and 20 um below
    # the floor: inside by 36 um, over neither the floor nor the wall.
    _, deepest = _all_pair_gaps(pi, pc, I, np.array([8e-5, 0, -10.52e-3]), 144, window=window)
    assert deepest == pytest.approx(-np.hypot(30e-6, 20e-6), abs=1e-7)
