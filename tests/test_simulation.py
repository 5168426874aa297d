"""The MuJoCo harness (pipeline.simulation): its physics against closed forms, Whitney's planar
two-point contact against the project's own projection, pipeline simulate on the square peg, and
bad input."""

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="pipeline[sim] (mujoco) is not installed")

from pipeline.cli import main  # noqa: E402
from pipeline.parts import extract_features, part_from_arrays  # noqa: E402
from pipeline.simulation.model import SimulationOptions, build_model  # noqa: E402
from pipeline.simulation.trial import classify, run_trial  # noqa: E402
from pipeline.testing import prism_part  # noqa: E402
from pipeline.trajectory import Pose  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _box(size, centre):
    import trimesh

    m = trimesh.creation.box(size)
    m.apply_translation(centre)
    return part_from_arrays(m.vertices, m.faces, name="box")


@pytest.fixture(scope="module")
def block():
    """A 2 mm cube resting on a 40 mm plate (top face z = 0), mu = 0.25."""
    cube = _box([0.002, 0.002, 0.002], [0, 0, 0])
    plate = _box([0.04, 0.04, 0.002], [0, 0, -0.001])
    return build_model(cube, plate, mu=0.25, reference=(0, 0, 0), torque_scale=0.002)


@pytest.mark.parametrize("force", [(10.0, 0.0, -20.0), (30.0, 10.0, -40.0), (100.0, 0.0, -20.0)])
@pytest.mark.parametrize("speed_per_newton", [1e-7, 1e-9])
def test_a_pushed_block_slides_at_the_speed_force_friction_and_damping_give(block, force, speed_per_newton):
    """Quasi-static sliding: speed = (|F_t| - mu F_n) / c along F_t, with c = 1/speed_per_newton,
    over three orders of magnitude of the admittance; penetration far below any clearance."""
    pose = Pose(np.eye(3), np.array([0, 0, 0.001]))
    obs = run_trial(block, pose, [*force, 0, 0, 0], [], [1, 0, 0], speed_per_newton=speed_per_newton)
    ft = np.hypot(force[0], force[1])
    expected = (ft - 0.25 * abs(force[2])) * speed_per_newton * force[0] / ft
    assert obs.speed == pytest.approx(expected, rel=0.03)
    assert obs.penetration < 1e-8
    assert obs.largest_force < abs(force[2])  # the block's four corners share the load


@pytest.mark.parametrize("stiffness", [20.0, 80.0])
def test_a_held_orientation_pulls_the_free_insertor_back_at_the_rate_the_admittance_gives(block, stiffness):
    """run_trial(hold=...): the free cube (1 cm above the plate), tilted by 5 mrad about a
    skew axis, turns back towards the held orientation about that axis at the rate the rotational
    spring k and damping c l^2 give: the angle decays as exp(-k t / (c l^2)); without the hold it
    keeps its tilt."""
    from scipy.spatial.transform import Rotation

    axis = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    R0 = Rotation.from_rotvec(0.005 * axis).as_matrix()
    pose = Pose(R0, np.array([0, 0, 0.01]))
    spn, l, T = 1e-6, 0.002, block.options.duration
    obs = run_trial(block, pose, np.zeros(6), [], [0, 0, -1], speed_per_newton=spn, hold=(np.eye(3), stiffness))
    left = Rotation.from_matrix(obs.end_pose.rotation).as_rotvec()
    expected = 0.005 * np.exp(-stiffness * spn * T / l ** 2)
    assert expected < 0.004  # the test turns it measurably
    assert np.linalg.norm(left) == pytest.approx(expected, rel=0.03)
    assert left @ axis == pytest.approx(np.linalg.norm(left), rel=1e-6)  # about the same axis
    free = run_trial(block, pose, np.zeros(6), [], [0, 0, -1], speed_per_newton=spn)
    assert np.linalg.norm(Rotation.from_matrix(free.end_pose.rotation).as_rotvec()) == pytest.approx(0.005, rel=1e-6)


def test_a_block_pushed_below_the_friction_limit_sticks(block):
    pose = Pose(np.eye(3), np.array([0, 0, 0.001]))
    obs = run_trial(block, pose, [4.5, 0, -20, 0, 0, 0], [], [1, 0, 0])
    sliding = (10 - 5) * block.options.speed_per_newton  # what 10 N against the same friction would give
    assert abs(obs.speed) < 2e-3 * sliding  # soft friction creeps, at about a thousandth
    assert classify(obs, f_max=50, progress_threshold=1e-10, rotation_limit=0.1, duration=0.05)["outcome"] == "stuck"



def test_a_loaded_sliding_corner_settles_at_its_quasi_static_force_whatever_the_sampling():
    """A corner of a tilted 28 mm square peg sliding down a wall under a large wrench (the AGH
    square entry's: 90 N across, 0.4 N m) runs a sawtooth in MuJoCo (its force ramping from
    about 32 N to 59 N over some 80 steps, the contact opening for a step, again): the settled
    force, its mean over every step of the second half, is the admittance model's quasi-static
    force (52.1 N) within 1 % however the trial is sampled, while the last fifth's mean (what the
    excess outcome was judged on before) reads it 1 to 4 % off by phase."""
    from scipy.spatial.transform import Rotation

    from pipeline.motion import admittance_solution
    from pipeline.realisation import ContactSpec

    a, l = 0.0141421, 0.05385162936086521
    peg = _box([2 * a, 2 * a, 0.1], [0, 0, 0])
    wall = _box([0.2, 0.02, 0.2], [0, -0.01, 0])  # its face y = 0, normal +y
    sim = build_model(peg, wall, mu=0.25, reference=(0, 0, 0), torque_scale=l)
    R = Rotation.from_rotvec([-0.00445326, 0.00928477, -0.00079372]).as_matrix()
    corner = np.array([a, -a, -0.05])
    X = np.array([[sx * a, sy * a, sz * 0.05] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) @ R.T
    assert np.allclose(X[np.argmin(X[:, 1])], R @ corner)  # the corner (a, -a, -0.05) is lowest
    pose = Pose(R, np.array([0.0, -X[:, 1].min(), 0.0]))
    w = np.array([-1.072, -88.74, -86.941, -0.387, 0.297, -0.322])
    model = admittance_solution([corner], [R.T @ np.array([0, 1.0, 0])], [np.array([0, 0, -1.0])], [0, 0, 0], l, 0.25)
    expected = float((model.L @ w)[0])
    assert 51 < expected < 53
    fi, fc = sim.insertor_features, sim.container_features
    spec = ContactSpec("vertex-face", int(np.argmin(np.linalg.norm(fi.vertices - corner, axis=1))),
                       int(np.argmax(fc.face_normals[:, 1])), (0.0, 1.0, 0.0))
    last = []
    for every in (3, 4, 5, 7):
        obs = run_trial(sim, pose, w, [spec], [0, 0, -1], speed_per_newton=3.9264320183645865e-08, sample_every=every)
        assert obs.held[0]
        assert obs.largest_force > 1.1 * expected  # the sawtooth's peaks
        assert obs.settled_force == pytest.approx(expected, rel=0.01)
        last.append(obs.final_forces[0])
    assert max(abs(f / expected - 1) for f in last) > 0.02

def test_settling_backs_off_onto_every_face_it_came_onto():
    """A wedge pressed 1 um into a V-groove of the same 30 degree slopes: backing off along the
    push leaves it touching both faces, with no contact deeper than the surface error (closed
    form: it moves up by the 1 um it was pressed in); steps along the deepest contact's normal
    (``_push_out``) lift it off both (the trials at a chamfer resting on a chamfer started off
    their contacts that way)."""
    import mujoco

    from pipeline.simulation import trial as T

    t30, mm = np.tan(np.radians(30.0)), 1e-3
    groove = prism_part(np.array([(-4, -4), (4, -4), (4, 0), (2, 0), (0, -2 * t30), (-2, 0), (-4, 0)]) * mm,
                        -2e-3, 2e-3, "groove")
    wedge = prism_part(np.array([(0, 0), (1.5, 1.5 * t30), (1.5, 3), (-1.5, 3), (-1.5, 1.5 * t30)]) * mm
                       + [0.0, -2 * t30 * mm - 1e-6], -1e-3, 1e-3, "wedge")
    sim = build_model(wedge, groove, mu=0.25, reference=(0, 0, 0), torque_scale=0.002)
    inside = np.zeros(sim.model.ngeom, dtype=bool)
    inside[sim.insertor_geoms] = True
    R, p = np.eye(3), np.zeros(3)
    for back_off in (True, False):
        data = mujoco.MjData(sim.model)
        T._place(sim, data, R, p)
        assert -T._contacts(inside, data)[3].min() == pytest.approx(1e-6 * np.cos(np.radians(30.0)), rel=1e-3)
        if back_off:
            q = T._back_off(sim, data, inside, R, p, np.array([0.0, 0.0, -1.0]))
        else:
            q = T._push_out(sim, data, inside, R, p)
        _, nrm, _, dist = T._contacts(inside, data)
        touching = {int(np.sign(n[0])) for n, d in zip(nrm, dist) if abs(n[0]) > 0.1 and d <= 1e-9}
        if back_off:
            assert np.allclose(q, [0.0, 0.0, 1e-6], atol=2e-9)
            assert dist.min() >= -max(1e-10, sim.surface_error) and touching == {-1, 1}
        else:
            assert touching != {-1, 1}


def _whitney(mu=0.25, r=1e-3, L=2e-3, c=2e-4):
    """A planar peg (width 2r) in a slot (width 2r + c), tilted into two-point contact: the slot's
    left rim corner on the peg's left wall at height L above its tip, the peg's bottom right
    corner on the right wall (Whitney's lambda = L / (mu 2 r)). The tilt, 0.1 rad, keeps MuJoCo's
    normals the wall's: below about 0.07 rad its multi-contact collider reports a corner on a wall
    with the corner's face normal."""
    from scipy.optimize import brentq

    w = r + c / 2
    slot = prism_part([(-4e-3, -8e-3), (4e-3, -8e-3), (4e-3, 0), (w, 0), (w, -6e-3), (-w, -6e-3), (-w, 0),
                       (-4e-3, 0)], -3e-3, 3e-3, "slot")
    peg = prism_part([(-r, 0), (r, 0), (r, 6e-3), (-r, 6e-3)], -1e-3, 1e-3, "peg")
    th = brentq(lambda t: 2 * r * np.cos(t) + L * np.sin(t) - 2 * r - c, 0, 0.2)
    ct, st = np.cos(th), np.sin(th)
    R = np.array([[ct, 0, -st], [0, 1, 0], [st, 0, ct]])  # counter-clockwise in x-z (about -y)
    pose = Pose(R, np.array([w - ct * r, 0.0, -(-st * r + ct * L)]))
    return peg, slot, pose


def test_whitney_two_point_contact_slides_inside_its_region_and_sticks_outside():
    """lambda = 4: the region of the two contacts' jamming and breaking rows (project's planar
    constraints, projected), against MuJoCo on a grid of wrenches (insertion force -10 N,
    lateral force and moment varied): where both contacts hold, the peg slides exactly where the
    wrench is inside the region (away from its boundary)."""
    from pipeline.forceconstraints import ForceParameters, combination_force_constraints
    from pipeline.projection import project
    from pipeline.statics import planar_quasi_statics_matrix

    mu, r, L = 0.25, 1e-3, 2e-3
    assert L / (mu * 2 * r) == 4
    peg, slot, pose = _whitney(mu, r, L)
    sim = build_model(peg, slot, mu=mu, reference=(0, 0, 0), torque_scale=0.005, planar=(0, 1, 0))
    # The 2-D model in the peg frame (x, z): contact 1 (rim corner on the left wall) at (-r, L),
    # contact 2 (bottom right corner on the right wall) at (r, 0), both sliding down.
    Rt = pose.rotation.T
    down = (Rt @ [0, 0, -1.0])[[0, 2]]
    normals = np.array([[1.0, 0.0], (Rt @ [-1.0, 0, 0])[[0, 2]]])
    slides = [down - (down @ n) * n for n in normals]
    slides = [m / np.linalg.norm(m) for m in slides]
    P = combination_force_constraints(normals, slides, ForceParameters(mu=mu, f_min=0.0, f_max=None))
    region = project(P, planar_quasi_statics_matrix([[-r, L], [r, 0.0]])).region
    counts = {"inside": 0, "outside": 0}
    for fx in np.linspace(-20, 20, 9):
        for m2 in np.linspace(-0.03, 0.03, 9):
            w2 = np.array([fx, -10.0, m2])  # (Fx, F insertion axis, M about the plane's normal)
            margin = float((region.offsets - region.normals @ w2).min())
            # 3-D: the plane's axis x x z = -y, so M_2d = -My.
            obs = run_trial(sim, pose, [fx, 0, -10.0, 0, -m2, 0], [], [0, 0, -1.0])
            left = sum(c["force"] for c in obs.final_contacts if c["normal"][0] > 0.9)
            right = sum(c["force"] for c in obs.final_contacts if c["normal"][0] < -0.9)
            if left < 1e-3 or right < 1e-3 or abs(margin) < 1e-3:  # rows unit in (N, N, N m)
                continue  # not in two-point contact any more, or on the region's boundary
            slid = obs.speed * 0.05 > 0.2 * sim.options.speed_per_newton * 0.05
            assert slid == (margin > 0), (fx, m2, margin, obs.speed)
            counts["inside" if margin > 0 else "outside"] += 1
    assert counts["inside"] >= 10 and counts["outside"] >= 4, counts


@pytest.fixture(scope="module")
def square_simulation(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["simulate", str(ROOT / "configs" / "square_peg.yaml"), "-o", str(out), "--samples", "1",
                     "--combinations", "6", "-q", "--workers", "2"])
    assert code == 0
    return out


def test_pipeline_simulate_writes_the_documented_summary(square_simulation):
    sim = json.loads((square_simulation / "simulation.json").read_text())
    sched = json.loads((square_simulation / "schedule.json").read_text())
    assert sim["schema"] == "pipeline.simulation" and sim["version"] == "1.6"
    assert len(sim["critical_points"]) == len(sched["critical_points"]) == 3
    for p in sim["critical_points"]:
        summary = p["summary"]
        for key in ("command", "command_all", "baseline", "inside", "outside", "far", "recovery", "blocked_baseline"):
            assert set(summary[key]) >= {"trials", "meaningful", "rate"}
        assert summary["strict"]["command"]["trials"] == summary["strict"]["baseline"]["trials"] == 6
        assert summary["trials"] == len(p["trials"]) > 0
        assert len(p["simulated_combinations"]) == 6
        for t in p["trials"]:
            assert t["kind"] in ("command", "baseline", "inside", "outside", "far", "recovery", "blocked_baseline")
            assert len(t["wrench"]) == 6 and t["observed"]["outcome"]
            meaningful = t["observed"]["outcome"] != "not meaningful"
            if t["kind"] in ("recovery", "blocked_baseline"):  # a blocked state's command sequence
                assert t["combination"] in sched["critical_points"][sim["critical_points"].index(p)]["blocked"]
                assert (t["success"] is not None) == meaningful
            elif t["kind"] in ("command", "baseline"):
                assert (t["push_success"] is not None) == meaningful
                covered = t["kind"] == "baseline" or t["predicted"]["covered"]
                assert (t["success"] is not None) == (meaningful and covered)
            elif t.get("excluded"):  # an inside sample of a region thinner than the band
                assert t["kind"] == "inside" and t["predicted"]["thin"] and t["agrees"] is None
            else:
                assert (t["agrees"] is not None) == meaningful
        assert summary["inside"]["thin"] == sum(bool(t.get("excluded")) for t in p["trials"])
    every = sim["summary"]["strict"]["command"]  # summed over the points, whose indices repeat
    assert every["trials"] == 6 * len(sim["critical_points"])
    page = (square_simulation / "report.html").read_text()
    assert "Simulation (MuJoCo)" in page
    import re

    summary = page[page.index("<table class='summary'>"):]
    summary = summary[:summary.index("</table>")]
    for row, p in zip(re.findall(r"<tr>(.*?)</tr>", summary, re.S)[1:], sim["critical_points"]):
        last = re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)[-1]
        c = p["summary"]["command"]
        assert last == ("&ndash;" if c["rate"] is None else f"{100 * c['rate']:.0f}% ({c['success']} of {c['meaningful']})")


def test_simulate_from_a_schedule_is_the_same_as_from_its_config(square_simulation, tmp_path):
    """The schedule path: the same trials (seeded), and the schedule's own folder by default."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["simulate", str(square_simulation / "schedule.json"), "-o", str(tmp_path), "--samples", "1",
                     "--combinations", "6", "-q", "--workers", "1"]) == 0
    a = json.loads((square_simulation / "simulation.json").read_text())
    b = json.loads((tmp_path / "simulation.json").read_text())
    assert [p["trials"] for p in a["critical_points"]] == [p["trials"] for p in b["critical_points"]]
    assert (tmp_path / "schedule.json").exists()  # written beside it, so that the report belongs with it


def test_obviously_wrong_wrenches_fail(square_simulation):
    """Pulling the peg out, or a large lateral push, at a combination of the seated point: the
    harness classifies both as failures (contacts lost)."""
    from pipeline.config import build_parts, build_trajectory, load_config
    from pipeline.contacts import enlarge_cavity, perturbed_pose
    from pipeline.realisation import ContactSpec, realise_witness

    sched = json.loads((square_simulation / "schedule.json").read_text())
    cfg = load_config(ROOT / "configs" / "square_peg.yaml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ins, con = build_parts(cfg)
        fi, fc = extract_features(ins), extract_features(con)
    traj = build_trajectory(cfg, ins, con)
    wide, fw = enlarge_cavity(con, fc, traj.twist()[:3], cfg.contacts.clearance)
    sim = build_model(ins, wide, mu=0.25, insertor_features=fi, container_features=fw)
    cp = sched["critical_points"][2]
    pose = Pose(np.array(cp["pose"]["rotation"]), np.array(cp["pose"]["translation"]))
    u = np.array(cp["twist"][:3]) / np.linalg.norm(cp["twist"][:3])
    combo = next(c for c in cp["combinations"] if c["dim"] == 6)
    claimed = [ContactSpec.from_dict(c, pose.rotation) for c in combo["contacts"]]
    dq, residual = realise_witness(pose, combo["witness"], claimed, fi, fw, length=0.01)
    assert residual < 1e-12
    start = perturbed_pose(pose, dq)
    lateral = np.cross(u, [1.0, 0, 0]) if abs(u[0]) < 0.9 else np.cross(u, [0, 1.0, 0])
    for wrench in (np.r_[-30 * (pose.rotation.T @ u), 0, 0, 0], np.r_[90 * (pose.rotation.T @ lateral), 0, 0, 0]):
        obs = run_trial(sim, start, wrench, claimed, u, speed_per_newton=1e-8)
        cl = classify(obs, f_max=50, progress_threshold=1e-10, rotation_limit=0.02, duration=0.05)
        assert cl["outcome"] in ("contact lost", "excess force") and cl["lost"], cl


def test_simulate_refuses_a_schedule_of_other_parts_and_writes_nothing(square_simulation, tmp_path, capsys):
    code = main(["simulate", str(square_simulation / "schedule.json"), "--config",
                 str(ROOT / "configs" / "agh_square.yaml"), "-o", str(tmp_path), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "the parts do not match" in err[-1] and "schedule.json" in err[-1]
    assert not any(tmp_path.iterdir())


def test_simulate_tessellation_is_for_step_parts(square_simulation, tmp_path, capsys, monkeypatch):
    """``--tessellation`` re-tessellates STEP solids for the referee; a mesh has nothing finer to
    read: one line naming the option and the part, exit 2, nothing written; from a
    configuration, before the pipeline runs."""
    import pipeline.cli as cli

    code = main(["simulate", str(square_simulation / "schedule.json"), "--tessellation", "1e-7", "-q",
                 "-o", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "--tessellation applies to STEP parts" in err and "square_peg.stl" in err
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []

    def no_run(*args, **kwargs):
        raise AssertionError("the pipeline ran before the option was refused")

    monkeypatch.setattr(cli, "_schedule_run", no_run)
    code = main(["simulate", str(ROOT / "configs" / "square_peg.yaml"), "--tessellation", "1e-7", "-q",
                 "-o", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2 and "--tessellation applies to STEP parts" in err
    assert not any((tmp_path / "run").glob("*"))


def test_simulate_tessellation_reads_the_step_solids_finer():
    """The referee's parts at a finer deflection: the same solids (volumes within the coarser
    deflection's chord loss), more facets, the deflection recorded; the schedule's facet contacts
    would index another mesh, so a schedule with one is refused."""
    pytest.importorskip("OCP", reason="pipeline[cad] is not installed")
    from pipeline.cli import _referee_parts
    from pipeline.config import build_parts, load_config
    from pipeline.errors import InputError

    config = load_config(ROOT / "configs" / "round_peg.yaml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coarse, _ = build_parts(config)
        fine, widened, fi, fw = _referee_parts(config, {"critical_points": []}, 5e-7)
    assert fine.deflection == pytest.approx(5e-7) and coarse.deflection > fine.deflection
    assert fine.faces.shape[0] > 2 * coarse.faces.shape[0]
    v_fine, v_coarse = fine.trimesh().volume, coarse.trimesh().volume
    assert v_coarse < v_fine and v_fine - v_coarse < 1e-3 * v_fine  # chords cut inside a convex solid
    assert fw.vertices.shape[0] == widened.vertices.shape[0]
    facet = {"critical_points": [{"combinations": [{"index": 3, "contacts": [{"type": "vertex-face"}]}]}]}
    with pytest.raises(InputError, match="combination 3 has a contact between facets"):
        _referee_parts(config, facet, 5e-7)


def test_simulate_refuses_a_schedule_without_witnesses(square_simulation, tmp_path, capsys):
    data = json.loads((square_simulation / "schedule.json").read_text())
    del data["critical_points"][1]["combinations"][0]["witness"]
    bad = tmp_path / "schedule.json"
    bad.write_text(json.dumps(data))
    out = tmp_path / "out"
    assert main(["simulate", str(bad), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no witness" in err and str(bad) in err
    assert not out.exists() or not any(out.iterdir())


def test_simulate_refuses_a_container_that_needs_too_many_pieces(tmp_path, monkeypatch):
    """A container whose planar faces give more convex slabs than the harness takes: a MeshError
    naming the file (exit 2 through the CLI)."""
    import pipeline.simulation.model as model
    from pipeline.errors import MeshError

    monkeypatch.setattr(model, "MAX_PIECES", 5)
    plate = _box([0.04, 0.04, 0.002], [0, 0, -0.001])
    with pytest.raises(MeshError, match="convex slabs"):
        build_model(_box([0.002] * 3, [0, 0, 0]), plate, mu=0.25)


def test_simulate_without_mujoco_says_how_to_install_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    assert main(["simulate", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'pipeline[sim]'" in err[0]


def test_simulation_options_refuse_nonsense():
    from pipeline.errors import InputError
    from pipeline.simulation.campaign import CampaignOptions

    with pytest.raises(InputError, match="impedance"):
        SimulationOptions(impedance=1.0)
    with pytest.raises(InputError, match="samples"):
        CampaignOptions(samples=-1)
    with pytest.raises(InputError, match="duration"):
        SimulationOptions(duration=1e-4)


def test_slabs_go_into_the_material_even_under_flipped_faces():
    """A mesh whose top face has a flipped triangle (as the Factory round hole's has): its slab
    must go down into the block, not stand above the face (which made every start at the rim
    "inside the container"). Independent check: every slab vertex inside or on the block."""
    import trimesh

    from pipeline.parts import Part
    from pipeline.simulation.model import convex_pieces

    b = trimesh.creation.box(bounds=[[0, 0, 0], [0.01, 0.01, 0.01]])
    V, F = np.asarray(b.vertices), np.asarray(b.faces).copy()
    top = np.flatnonzero(np.asarray(b.face_normals)[:, 2] > 0.9)[0]
    F[top] = F[top][::-1]  # one top triangle flipped
    part = Part("flipped", "", V, F)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        features = extract_features(part)
    pieces = convex_pieces(part, features, 1e-4)
    assert pieces
    for pts, _ in pieces:
        assert pts.min() >= -1e-12 and pts.max() <= 0.01 + 1e-12


@pytest.mark.parametrize("forces, gaps, groups, lost", [
    ((3.5, 0.0), (1e-6, 1e-6), ((0, 1), (0, 1)), []),        # one end carries the line, the other stays closed
    ((3.5, 0.0), (1e-6, 3e-5), ((0, 1), (0, 1)), [1]),       # the other end opened beyond the closure
    ((0.0, 0.0), (1e-6, 1e-6), ((0, 1), (0, 1)), [0, 1]),    # the line carries nothing: both lost
    ((3.5, 0.0), (1e-6, 1e-6), ((0,), (1,)), [1]),           # two contacts alone: each by its own force
])
def test_ends_of_a_line_contact_are_judged_together(forces, gaps, groups, lost):
    from pipeline.simulation.trial import Observation

    obs = Observation(True, "", 1e-3, 1e-2, 0.0, tuple(f > 1e-3 for f in forces), forces, forces, max(forces), (),
                      0.0, 0.0, Pose(np.eye(3), np.zeros(3)), final_gaps=gaps, groups=groups)
    cl = classify(obs, f_max=50, progress_threshold=1e-6, rotation_limit=0.1, duration=0.05, closure=1e-5)
    assert cl["lost"] == lost
    assert cl["outcome"] == ("progress" if not lost else "contact lost")


def test_the_strict_criterion_counts_blocked_states_by_their_sequences():
    """simulation.json's ``strict`` summary: a state that is not blocked counts by the baseline's
    criterion of its trial; a blocked one only by whether its sequence trial brought it in
    (held on the face is not in), and not at all without one."""
    from pipeline.simulation.campaign import summarise

    def trial(c, kind, blocked, push=None, success=None):
        return {"combination": c, "kind": kind, "blocked": blocked, "push_success": push, "success": success,
                "agrees": None, "predicted": {"covered": True}, "observed": {"outcome": "progress"}}

    trials = [trial(0, "command", False, True, True), trial(0, "baseline", False, False, False),
              trial(1, "command", True, True, True), trial(1, "baseline", True, True, True),
              trial(1, "recovery", True, success=True), trial(1, "blocked_baseline", True, success=False),
              trial(2, "command", True, True, True), trial(2, "baseline", True, True, True)]
    out = summarise(trials)
    assert out["baseline"]["rate"] == pytest.approx(2 / 3)  # the lenient criterion: held counts
    assert out["strict"]["command"] == {"trials": 3, "meaningful": 3, "success": 2, "rate": pytest.approx(2 / 3)}
    assert out["strict"]["baseline"]["success"] == 0
    assert out["recovery"]["success"] == 1 and out["blocked_baseline"]["success"] == 0


def test_skipped_sequences_are_not_counted_by_the_strict_criterion():
    """``--no-sequences``: a blocked state with a recovery whose sequence trials were skipped is
    left out of the strict summary (not brought in by neither); one without a recovery counts as
    not brought in."""
    from pipeline.simulation.campaign import summarise

    def trial(c, kind, **extra):
        return {"combination": c, "kind": kind, "blocked": True, "push_success": True, "success": True,
                "agrees": None, "predicted": {"covered": True}, "observed": {"outcome": "held"}, **extra}

    out = summarise([trial(0, "command", sequence_skipped=True), trial(0, "baseline", sequence_skipped=True),
                     trial(1, "command"), trial(1, "baseline")])["strict"]
    assert out["command"] == {"trials": 2, "meaningful": 1, "success": 0, "rate": 0.0}
    assert out["baseline"]["meaningful"] == 1 and out["baseline"]["success"] == 0


def test_the_level_step_lets_the_square_peg_in_where_the_slide_alone_wedges_it(square_simulation):
    """The square peg's first entry point (1 um clearance): a blocked state's slide takes the
    corner off the top face, but the peg drops in still tilted and the command wedges it; with
    the level step (the nominal orientation held at the recovery's stiffness while pressing) it
    goes in. The level's parameters follow from the configuration's clearance and the peg's
    radius about its axis (sqrt(2) mm for the 2 x 2 mm peg), and schedule.json's sequence
    puts the level between the recovery and the command."""
    from pipeline.recovery import LEVEL_FRACTION, LEVEL_SAFETY

    sched = json.loads((square_simulation / "schedule.json").read_text())
    opts = sched["options"]
    assert opts["clearance"] == 1e-6 and opts["insertor_radius"] == pytest.approx(np.sqrt(2) * 1e-3)
    cp = sched["critical_points"][0]
    rec = cp["recoveries"][0]
    level = rec["level"]
    press = -level["wrench"][1]  # the insertion is -y in the peg's frame
    assert level["wrench"] == [0.0, -press, 0.0, 0.0, 0.0, 0.0] and press > 0
    wedging = 1e-6 / (0.25 * np.sqrt(2) * 1e-3)  # Whitney: c / (mu a)
    assert level["wedging_tilt"] == pytest.approx(wedging)
    assert level["stiffness"] == pytest.approx(LEVEL_SAFETY * press * np.sqrt(2) * 1e-3 / wedging)
    assert level["tilt"] == pytest.approx(LEVEL_FRACTION * wedging)
    kinds = [(x["step"], x.get("combination")) for x in cp["sequence"]]
    k = rec["combination"]
    assert kinds[kinds.index(("recovery", k)) + 1] == ("level", k)
    assert cp["sequence"][kinds.index(("level", k))]["then"].startswith("centre")
    page = (square_simulation / "report.html").read_text()  # the report's recoveries table shows it
    assert f"<td>{press:.3g}, {level['stiffness']:.3g}, {level['tilt'] * 1e3:.3g}</td>" in page
    with_level, without = _sequences_with_and_without_level(sched, ROOT / "configs" / "square_peg.yaml")
    assert with_level["success"] is True
    assert with_level["observed"]["level"]["tilt"] <= level["tilt"]
    assert with_level["observed"]["command"]["progress"] >= with_level["observed"]["depth"]
    assert without["success"] is False and without["observed"]["level"] is None
    assert without["observed"]["command"]["progress"] < without["observed"]["depth"]  # wedged


def test_the_centring_step_lets_the_square_peg_in_where_the_level_leaves_it_on_the_rim(square_simulation):
    """The square peg's second entry point: a blocked state's slide and level leave the peg's end
    a few microns off the opening, resting on the rim (the level ends without advancing) and the
    command wedges it; the centring step (the press and the nominal orientation held, lateral
    steps away from the reaction's centre of pressure along two axes) lets it in. Its parameters:
    twice the friction the level's press holds back; the first step a fifth of the box's lateral
    reach (the reference point is the insertor frame's origin, so the reach is the translation
    bounds' across the insertion: sqrt(2) x 0.1 mm), travel up to three reaches plus the
    clearance; schedule.json's sequence puts it after the level, and the report's table shows
    it."""
    from pipeline.recovery import CENTRE_RATIO

    sched = json.loads((square_simulation / "schedule.json").read_text())
    cp = sched["critical_points"][1]
    assert sched["conventions"]["reference"] == [0.0, 0.0, 0.0]
    rec = cp["recoveries"][0]
    centre, level = rec["centre"], rec["level"]
    press = float(np.linalg.norm(level["wrench"][:3]))
    assert centre["wrench"] == level["wrench"] and centre["stiffness"] == level["stiffness"]
    assert centre["drive"] == pytest.approx(CENTRE_RATIO * 0.25 * press)
    reach = np.hypot(1e-4, 1e-4)
    assert centre["step"] == pytest.approx(reach / 5) and centre["limit"] == pytest.approx(3 * reach + 1e-6)
    assert centre["floor"] == pytest.approx(1e-7)
    assert centre["band"] == pytest.approx(0.05 * sched["options"]["insertor_radius"])
    assert sched["options"]["insertor_radius"] == pytest.approx(np.sqrt(2) * 1e-3, rel=1e-6)  # the 2 mm square's
    axes = np.asarray(centre["axes"])
    assert np.allclose(axes @ axes.T, np.eye(2)) and np.allclose(axes @ [0.0, 1.0, 0.0], 0.0)  # across the insertion
    kinds = [(x["step"], x.get("combination")) for x in cp["sequence"]]
    k = rec["combination"]
    assert kinds[kinds.index(("level", k)) + 1] == ("centre", k)
    assert cp["sequence"][kinds.index(("centre", k))]["limit"]["distance"] == centre["limit"]
    page = (square_simulation / "report.html").read_text()
    assert f"<td>{centre['drive']:.3g}, {centre['step'] * 1e6:.3g}, {centre['limit'] * 1e6:.3g}</td>" in page
    with_centre, without = _sequences_with_and_without_level(sched, ROOT / "configs" / "square_peg.yaml", point=1,
                                                             step="centre")
    depth = with_centre["observed"]["depth"]
    assert without["success"] is False and without["observed"]["centre"] is None
    assert without["observed"]["level"]["progress"] < depth  # the level left it on the rim
    assert with_centre["success"] is True, with_centre["observed"]
    assert with_centre["observed"]["centre"]["ended"] == "advanced"
    assert 0 < with_centre["observed"]["centre"]["travel"] <= centre["limit"] * 1.2


def test_the_lateral_reach_of_a_box_at_a_reference_above_the_insertor_frame():
    """The centring's reach: the reference point 10 mm along the insertion (y) from the frame
    origin; an error (dp, dw) moves it by dp + dw x r, across y (dp_x - L dw_z, dp_z + L dw_x):
    at most sqrt(2) (a + L b) for translations within a and rotations within b, and no sampled
    error of the box moves it farther. The axes of the search are square to the insertion."""
    from pipeline.contacts.states import Perturbation
    from pipeline.recovery import lateral_axes, lateral_reach
    from pipeline.trajectory import Pose

    a, b, L = 1e-4, 0.02, 0.01
    box = Perturbation(np.r_[[-a] * 3, [-b] * 3], np.r_[[a] * 3, [b] * 3])
    pose = Pose(np.eye(3), np.zeros(3))
    reach = lateral_reach(box, pose, [0.0, L, 0.0], [0.0, -1.0, 0.0])
    assert reach == pytest.approx(np.sqrt(2) * (a + L * b))
    q = np.random.default_rng(3).uniform(box.lower, box.upper, size=(2000, 6))
    d = q[:, :3] + np.cross(q[:, 3:], [0.0, L, 0.0])
    assert np.hypot(d[:, 0], d[:, 2]).max() <= reach * (1 + 1e-12)
    for u in ([0.0, -1.0, 0.0], [0.3, 0.4, -0.5]):
        E = lateral_axes(u)
        assert np.allclose(E @ E.T, np.eye(2)) and np.allclose(E @ np.asarray(u), 0.0)


def test_the_level_step_is_slow_enough_for_the_contacts_when_the_command_is_small(tmp_path):
    """With mu = 0.1 the square peg's seated command is a 1 N push, whose admittance (that of
    the command phase) turned the held orientation in under 2 ms, levelling the peg before it
    sank and sitting it on the rim; the level runs at the admittance that gives the held
    orientation a time constant of a tenth of its span, and the peg goes in at both entry
    points."""
    text = (ROOT / "configs" / "square_peg.yaml").read_text().replace("../meshes", str(ROOT / "meshes"))
    cfg = tmp_path / "square_mu01.yaml"
    cfg.write_text(text + "forces: {mu: 0.1}\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["run", str(cfg), "-o", str(tmp_path), "-q", "--workers", "2"]) == 0
    sched = json.loads((tmp_path / "schedule.json").read_text())
    assert sched["options"]["mu"] == 0.1
    for point in (0, 1):
        with_level, _ = _sequences_with_and_without_level(sched, cfg, point, compare=False)
        assert with_level["success"] is True, with_level["observed"]
        spn = with_level["observed"]["level"]["speed_per_newton"]
        stiffness = sched["critical_points"][point]["recoveries"][0]["level"]["stiffness"]
        assert sched["options"]["torque_scale"] ** 2 / (stiffness * spn) == pytest.approx(0.1)


def _schedule_model(sched, config):
    """The MuJoCo model of a schedule's parts (the container widened by the clearance), as
    ``pipeline simulate`` builds it."""
    from pipeline.config import build_parts, build_trajectory, load_config
    from pipeline.contacts import enlarge_cavity

    opts = sched["options"]
    cfg = load_config(config)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ins, con = build_parts(cfg)
        fc = extract_features(con)
    traj = build_trajectory(cfg, ins, con)
    wide, _ = enlarge_cavity(con, fc, traj.twist()[:3], cfg.contacts.clearance)
    return build_model(ins, wide, mu=opts["mu"], reference=sched["conventions"]["reference"],
                       torque_scale=opts["torque_scale"], insertor_features=extract_features(ins),
                       container_features=extract_features(wide))


def _sequences_with_and_without_level(sched, config, point=0, compare=True, step="level"):
    """The first recovery's sequence trial at ``point`` of ``sched``, as the schedule has it and
    with its ``step`` (``"level"`` or ``"centre"``) removed (None when ``compare`` is false)."""
    from pipeline.simulation import campaign as C

    opts = sched["options"]
    cp = sched["critical_points"][point]
    rec = cp["recoveries"][0]
    sim = _schedule_model(sched, config)
    camp = C.CampaignOptions(samples=0, seed=0)
    combo = next(c for c in cp["combinations"] if c["index"] == rec["combination"])
    out = []
    variants = [cp, {**cp, "recoveries": [{**rec, step: None}]}] if compare else [cp]
    for variant in variants:
        ctx = C._context(sim, point, variant, opts, camp)
        trials = {t["kind"]: t for t in C.combination_trials(sim, ctx, combo, camp)}
        out.append(trials["recovery"])
    return out[0], (out[1] if compare else None)


def test_random_errors_are_played_out_as_a_robot_following_the_schedule(square_simulation):
    """``pipeline simulate --errors``: an error is played out from a start that touches nothing.
    With no error the square peg (1 um clearance) goes in under the command alone; 50 um to the
    side, level, its end lands on the top face beside the opening: neither the command nor the
    10 N push gets it in, the stall's reaction identifies one of the point's blocked states, whose
    sequence gets it in (80 um aside, by its search); the summary counts them."""
    from pipeline.simulation import campaign as C
    from pipeline.simulation.errors import error_trial, summarise_errors

    sched = json.loads((square_simulation / "schedule.json").read_text())
    opts = sched["options"]
    cp = sched["critical_points"][0]
    sim = _schedule_model(sched, ROOT / "configs" / "square_peg.yaml")
    ctx = C._context(sim, 0, cp, opts, C.CampaignOptions(samples=0))
    goal = float((np.asarray(sched["critical_points"][-1]["pose"]["translation"]) - ctx.pose.translation)
                 @ ctx.insertion)
    assert goal == pytest.approx(3e-3, rel=1e-3)  # the peg's base 3 mm down to the floor
    straight = error_trial(sim, ctx, cp, goal, np.zeros(6))
    assert straight["note"] is None and straight["command"] is True and straight["sequence"] is None
    assert straight["depth"] > 1e-4
    aside = error_trial(sim, ctx, cp, goal, [5e-5, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert aside["note"] is None and aside["command"] is False and aside["push"] is False
    assert aside["depth"] < 0.1 * straight["depth"]  # resting on the rim beside the opening, not in
    point, combination = aside["identified"]
    assert point == 0 and combination in cp["blocked"] and aside["sequence"] is not None
    assert aside["sequence"] is True and aside["in"] is True
    assert aside["seconds"] > straight["seconds"]
    # 80 um aside the slide (which aims at the state's witness, not at this error) and the level
    # leave it on the face; the search finds the opening and the command takes it in.
    far = error_trial(sim, ctx, cp, goal, [8e-5, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert far["command"] is False and far["push"] is False and far["identified"][0] == 0
    assert far["centre"] == "advanced" and far["sequence"] is True
    out = summarise_errors([straight, aside, far])
    assert out["meaningful"] == 3 and out["command"] == 1 and out["sequence_run"] == 2
    assert out["in"] == 3 and out["push"] == int(straight["push"])


def test_a_second_search_follows_a_command_that_stalls_after_the_first(tmp_path):
    """A Factory rectangular error at its second entry point (dq = -180, 168, 164 um, 3.2, -0.8,
    -2.4 mrad): the stall identifies a blocked state, whose slide and level leave the peg on
    the face; the search ends by tipping it part way into the opening (``advanced``), but beside
    it, and the command then stalls. With one search (schedule 2.8) it stays out; with the
    schedule's two the search runs again from the stall and the command takes it in."""
    from pipeline.simulation import campaign as C
    from pipeline.simulation.errors import error_trial

    cfg = ROOT / "configs" / "factory_rectangular.yaml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["run", str(cfg), "-o", str(tmp_path), "-q", "--workers", "2"]) == 0
    sched = json.loads((tmp_path / "schedule.json").read_text())
    pts = sched["critical_points"]
    centres = [r["centre"] for p in pts for r in p["recoveries"] or () if r.get("centre")]
    assert centres and all(c["searches"] == 2 for c in centres)
    step = next(x for x in pts[1]["sequence"] if x["step"] == "centre")
    assert step["searches"] == 2 and "search again" in step["then"]
    sim = _schedule_model(sched, cfg)
    camp = C.CampaignOptions(samples=0, seed=0)
    dq = [-180e-6, 168e-6, 164e-6, 3.2e-3, -0.8e-3, -2.4e-3]
    out = {}
    for searches in (1, 2):
        for c in centres:
            c["searches"] = searches
        ctx = C._context(sim, 1, pts[1], sched["options"], camp)
        others = [(C._context(sim, 0, pts[0], sched["options"], camp), pts[0])]
        goal = float((np.asarray(pts[-1]["pose"]["translation"]) - ctx.pose.translation) @ ctx.insertion)
        out[searches] = error_trial(sim, ctx, pts[1], goal, dq, others=others)
    one, two = out[1], out[2]
    assert one["command"] is False and one["identified"] == two["identified"] is not None
    assert one["centre"] == "advanced" and one["sequence"] is False and one["in"] is False
    assert two["sequence"] is True and two["in"] is True
    assert two["seconds"] > one["seconds"]  # the second search and the command's span before it


def test_pipeline_simulate_errors_writes_them_per_point_and_in_the_report(square_simulation, tmp_path):
    """``pipeline simulate SCHEDULE --errors 1``: every critical point before the goal gets its
    random errors (none at the goal), the summary sums them, and the report's table shows each
    point's counts."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["simulate", str(square_simulation / "schedule.json"), "-o", str(tmp_path), "--samples", "0",
                     "--combinations", "1", "--no-sequences", "--errors", "1", "-q", "--workers", "1"]) == 0
    sim = json.loads((tmp_path / "simulation.json").read_text())
    points = sim["critical_points"]
    assert sim["campaign"]["errors"] == 1 and "errors" not in points[-1]
    summaries = [p["errors"]["summary"] for p in points[:-1]]
    assert all(len(p["errors"]["trials"]) == e["errors"] == 1 for p, e in zip(points[:-1], summaries))
    total = sim["summary"]["errors"]
    for key in ("errors", "meaningful", "in", "push", "command", "sequence_run", "command_long"):
        assert total[key] == sum(e[key] for e in summaries)
    page = (tmp_path / "report.html").read_text()
    for p, e in zip(points[:-1], summaries):
        m = e["meaningful"]
        assert f"<tr><td>{p['s']:.6f}</td><td>1 ({m})</td>" in page


def test_a_strip_state_within_the_resolution_is_brought_in_by_the_level_and_the_search(square_simulation):
    """The square peg's first entry point: four blocked states rest the peg's end on the 1 um strip
    of the top face beside the opening, their witnesses 2 um off the nominal pose, below the
    6 um resolution, so there is nothing to slide back. Their recovery is the level and the
    search for the opening without a slide: schedule.json's sequence starts them at the level,
    keyed by the state's signature. In MuJoCo the command alone holds the peg there (as the
    model says); the sequence from the witness brings it in (the search advancing it into the
    opening), where the 10 N push as long leaves it on the face. Before, these states had no
    recovery ("nothing to undo")."""
    from pipeline.simulation import campaign as C

    sched = json.loads((square_simulation / "schedule.json").read_text())
    cp = sched["critical_points"][0]
    strip = [r for r in cp["recoveries"] if r["wrench"] is None]
    assert len(strip) == 4
    for r in strip:
        assert 0 < r["distance"] <= cp["resolution"]["resolution"] and "nothing to slide back" in r["note"]
        assert r["level"] is not None and r["centre"] is not None
        steps = [x for x in cp["sequence"] if x.get("combination") == r["combination"]]
        assert [x["step"] for x in steps] == ["level", "centre"]
        assert steps[0]["signature"] == r["signature"] and steps[0]["when"].startswith("stalled")
    sim = _schedule_model(sched, ROOT / "configs" / "square_peg.yaml")
    camp = C.CampaignOptions(samples=0, seed=0)
    ctx = C._context(sim, 0, cp, sched["options"], camp)
    combo = next(c for c in cp["combinations"] if c["index"] == strip[0]["combination"])
    trials = {t["kind"]: t for t in C.combination_trials(sim, ctx, combo, camp)}
    assert trials["command"]["observed"]["outcome"] == "stuck" and trials["command"]["success"] is True  # held
    seq = trials["recovery"]
    assert seq["success"] is True and seq["observed"]["outcome"] == "in"
    assert seq["observed"]["centre"]["ended"] == "advanced"
    assert trials["blocked_baseline"]["success"] is False
    assert trials["blocked_baseline"]["observed"]["outcome"] == "on the face"
