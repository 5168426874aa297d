import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import build_parts, build_trajectory, load_config
from pipeline.errors import ConfigError, InputError
from pipeline.parts import MeshRepairWarning

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
MESH = (CONFIGS.parent / "meshes" / "square_peg" / "square_peg.stl").as_posix()
BLOCK = (CONFIGS.parent / "meshes" / "square_peg" / "square_hole_block.stl").as_posix()


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_example_config_gives_a_trajectory_into_its_hole(path):
    config = load_config(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        ins, con = build_parts(config)
    traj = build_trajectory(config, ins, con)
    # The insertor starts outside the container's bounding box and ends inside it.
    lo, hi = con.vertices.min(axis=0), con.vertices.max(axis=0)
    start, goal = traj.start.apply(ins.vertices), traj.goal.apply(ins.vertices)
    inside = lambda pts: np.all((pts >= lo - 1e-12) & (pts <= hi + 1e-12), axis=1)  # noqa: E731
    assert not inside(start).any()
    assert inside(goal).any()
    assert traj.length > 0


def write(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, message", [
    ("insertor: {mesh: a.stl, unit: mm}\n", "missing field container"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\ncolour: red\n", "unknown field colour"),
    (f"insertor: {{mesh: {MESH}, unit: inch}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n", "insertor.unit must be one of m, mm"),
    (f"insertor: {{mesh: nope.stl, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n", "insertor.mesh: no such file"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\ntrajectory: {{mode: spiral}}\n",
     "trajectory.mode must be 'auto' or 'poses'"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\ntrajectory: {{depth: -1}}\n",
     "trajectory.depth must be positive"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n"
     "trajectory: {mode: poses, start: {translation: [0, 0]}, goal: {translation: [0, 0, 0]}}\n",
     r"trajectory.start: translation must have length 3"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n"
     "trajectory: {mode: poses, start: {translation: [0, 0, 1], rotation: [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}, "
     "goal: {translation: [0, 0, 0]}}\n", "trajectory.start: rotation must be a proper rotation"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\ntrajectory: {{mode: poses}}\n",
     "missing field trajectory.start"),
    ("insertor: [unclosed\n", "not valid YAML"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\ncontacts: {{maximise_margins: 1}}\n",
     "contacts.maximise_margins must be true or false; got 1"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\ncontacts: {{time_limit: 0}}\n",
     r"contacts.time_limit \(seconds, or null for no limit\) must be positive; got 0"),
    (f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\ncontacts: {{round_bounds: yes please}}\n",
     "contacts.round_bounds must be true or false; got 'yes please'"),
])
def test_config_errors_name_the_field(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, text))


def test_the_time_limit_defaults_to_two_minutes_and_null_removes_it(tmp_path):
    """Absent (with or without a contacts section): DEFAULT_TIME_LIMIT, 120 s; null: none; a
    number: that number."""
    from pipeline.config import DEFAULT_TIME_LIMIT

    assert DEFAULT_TIME_LIMIT == 120.0
    parts = f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n"
    for extra, expect in (("", 120.0), ("contacts: {max_size: 2}\n", 120.0), ("contacts: {time_limit: null}\n", None),
                          ("contacts: {time_limit: 7.5}\n", 7.5)):
        assert load_config(write(tmp_path, parts + extra)).contacts.time_limit == expect, extra


def test_depth_past_the_floor_names_the_trajectory(tmp_path):
    config = load_config(write(tmp_path, f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n"
                                         "trajectory: {depth: 0.01}\n"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        ins, con = build_parts(config)
    with pytest.raises(ConfigError, match="trajectory: depth 0.01 goes past the blind hole's floor"):
        build_trajectory(config, ins, con)


def test_cli_trajectory(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "pipeline.cli", *a], capture_output=True, text=True, timeout=120)  # noqa: E731
    ok = run("trajectory", str(CONFIGS / "square_peg.yaml"), "--json")
    assert ok.returncode == 0, ok.stderr
    assert '"frame": "insertor2container"' in ok.stdout
    bad = run("trajectory", str(write(tmp_path, "insertor: 3\n")))
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "missing field container" in bad.stderr


def test_cli_critical_points():
    import json

    run = lambda *a: subprocess.run([sys.executable, "-m", "pipeline.cli", *a], capture_output=True, text=True, timeout=120)  # noqa: E731
    out = run("critical-points", str(CONFIGS / "agh_square.yaml"), "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["horizon"] == 0.0005 and data["frame"] == "insertor2container"
    first = data["critical_points"][0]
    assert {"s", "s_range", "pose", "event", "pairs", "fcl_distance"} <= set(first)
    assert {"kind", "insertor", "container", "gap"} == set(first["pairs"][0])
    table = run("critical-points", str(CONFIGS / "square_peg.yaml"))
    assert table.returncode == 0 and "3 critical points (exact)" in table.stdout  # entry, transient rim contacts leaving, seated


def test_configured_axis_gives_the_same_trajectory_as_the_symmetry(tmp_path):
    base = load_config(CONFIGS / "square_peg.yaml")
    given = load_config(write(tmp_path, f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n"
                                        "trajectory: {axis: [0, 2, 0], depth: 0.002}\n"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        ins, con = build_parts(base)
    auto = build_trajectory(base, ins, con)
    axis = build_trajectory(given, ins, con)
    np.testing.assert_allclose(axis.start.translation, auto.start.translation, atol=1e-12)
    assert axis.goal.apply(ins.vertices)[:, 1].min() == pytest.approx(-0.002)  # 2 mm deep, not seated
    bad = write(tmp_path, f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n"
                          "trajectory: {axis: [0, 0, 0]}\n")
    with pytest.raises(ConfigError, match="trajectory.axis must be three finite numbers, not all zero"):
        load_config(bad)


def test_round_bounds_follow_the_insertion_axis(tmp_path):
    """contacts.round_bounds: the perturbation rounded about the trajectory's insertion direction,
    the box kept as its outer bound."""
    from pipeline.config import build_perturbation

    config = load_config(write(tmp_path, f"insertor: {{mesh: {MESH}, unit: mm}}\ncontainer: {{mesh: {BLOCK}, unit: mm}}\n"
                                         "contacts: {round_bounds: true}\n"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        ins, con = build_parts(config)
    traj = build_trajectory(config, ins, con)
    pert = build_perturbation(config, ins, con, traj)
    v = traj.twist()[:3] / np.linalg.norm(traj.twist()[:3])
    assert np.allclose(pert.axis, v) and pert.cuts.shape == (64, 6)
    assert np.abs(pert.cuts[:, :3] @ v).max() < 1e-12 and np.abs(pert.cuts[:, 3:] @ v).max() < 1e-12
    assert pert.to_dict()["shape"] == "round" and pert.to_dict()["sides"] == 32
    with pytest.raises(InputError, match="round_bounds needs the trajectory"):
        build_perturbation(config, ins, con)


ROUND = CONFIGS.parent / "meshes" / "round_peg"


def _round_config(tmp_path, extra=""):
    return load_config(write(tmp_path, f"insertor: {{mesh: {(ROUND / 'round_peg_36.stl').as_posix()}, unit: mm}}\n"
                                       f"container: {{mesh: {(ROUND / 'round_hole_block_36.stl').as_posix()}, unit: mm}}\n"
                                       + extra))


def test_default_horizon_is_twice_the_parts_clearance(tmp_path):
    """Without contact_horizon, parts with a clearance get twice their nearest lateral approach
    (python-fcl) as the horizon: on the 36-gon peg (r 4 mm) in its 36-gon hole (4.05 mm) with
    vertices on the circles, the parallel sides are 50 um cos(pi / 36) apart (closed form; the STL
    files' single precision: 1e-4 of it); a
    configured horizon is kept; the zero-clearance square peg keeps the tiny default."""
    from pipeline.config import build_perturbation, contact_horizon, horizon_choice
    from pipeline.criticalpoints import nominal_clearance

    config = _round_config(tmp_path)
    ins, con = build_parts(config)
    traj = build_trajectory(config, ins, con)
    c = nominal_clearance(ins, con, traj)
    assert not c.touching and c.distance == pytest.approx(50e-6 * np.cos(np.pi / 36), rel=1e-4)
    h, how = horizon_choice(config, con, ins, traj)
    assert h == pytest.approx(2 * c.distance) and "clearance" in how
    assert build_perturbation(config, ins, con, traj).upper[0] == pytest.approx(h)
    assert contact_horizon(config, con) == pytest.approx(1e-6 * np.ptp(con.vertices, axis=0).max())  # no parts: tiny
    given = _round_config(tmp_path, "contact_horizon: 0.0003\n")
    assert horizon_choice(given, con, ins, traj) == (0.0003, "configured")
    square = load_config(CONFIGS / "square_peg.yaml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        si, sc = build_parts(square)
    st = build_trajectory(square, si, sc)
    assert nominal_clearance(si, sc, st, contact=1e-9).touching
    assert horizon_choice(square, sc, si, st)[0] == pytest.approx(1e-6 * np.ptp(sc.vertices, axis=0).max())


def test_cli_says_the_default_horizon(tmp_path):
    import json

    _round_config(tmp_path)
    out = subprocess.run([sys.executable, "-m", "pipeline.cli", "critical-points", str(tmp_path / "c.yaml"), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "contact_horizon" in out.stderr and "default for parts with a clearance" in out.stderr
    data = json.loads(out.stdout)
    assert data["horizon"] == pytest.approx(2 * 50e-6 * np.cos(np.pi / 36), rel=1e-4)
    assert len(data["critical_points"]) >= 2  # the chamfers' entry and the seat, not the floor alone


def _revolved_pair(tmp_path, peg_profile, hole_radius):
    import trimesh

    def revolve(profile):
        return trimesh.creation.revolve(np.asarray(profile, dtype=float), sections=72)

    revolve(peg_profile).export(tmp_path / "peg.stl")
    box = trimesh.creation.box(extents=(16, 16, 10))
    box.apply_translation([0, 0, -5])
    box.difference(revolve([[0, -8], [hole_radius, -8], [hole_radius, 1], [0, 1]]), engine="manifold").export(
        tmp_path / "block.stl")
    return load_config(write(tmp_path, f"insertor: {{mesh: {(tmp_path / 'peg.stl').as_posix()}, unit: mm}}\n"
                                       f"container: {{mesh: {(tmp_path / 'block.stl').as_posix()}, unit: mm}}\n"))


def test_a_stepped_pin_seats_on_its_shoulder(tmp_path):
    """A stepped pin (r 3 mm for 5 mm, then a 5 mm collar) in an 8 mm deep hole (r 3.03 mm): the
    automatic trajectory ends where the collar meets the top face (said as a GeometryWarning),
    not at the floor through the block; a pin wider than the hole does not seat (the path's check
    refuses it as before)."""
    from pipeline.criticalpoints import fcl_distance, penetration_depth
    from pipeline.errors import GeometryWarning

    config = _revolved_pair(tmp_path, [[0, 0], [3, 0], [3, 5], [5, 5], [5, 15], [0, 15]], 3.03)
    ins, con = build_parts(config)
    with pytest.warns(GeometryWarning, match="seats 6.5 mm along the insertion"):
        traj = build_trajectory(config, ins, con)
    goal = traj.goal.apply(ins.vertices)
    collar = np.abs(ins.vertices[:, 2] - 5e-3) < 1e-9
    assert np.abs(goal[collar, 2]).max() < 1e-8  # the collar's face on the top face
    assert fcl_distance(ins, con, traj.goal) < 1e-8 and penetration_depth(ins, con, traj.goal) <= 1e-8
    from pipeline.config import _seat_before, path_tolerance

    wide = _revolved_pair(tmp_path, [[0, 0], [3.1, 0], [3.1, 15], [0, 15]], 3.03)
    wi, wc = build_parts(wide)
    along = build_trajectory(wide, wi, wc, check=False)  # into the floor, through the top face
    assert _seat_before(wi, wc, along, path_tolerance(wide, wc)) is None  # it stops at the opening


def test_an_insertor_in_assembly_coordinates_gives_the_schedule_of_its_own_frame(tmp_path, capsys):
    """The perturbation's rotations turn about the insertor frame origin. Parts exported in
    assembly coordinates put it far from the insertor (the square peg and its block moved by
    100 mm: the box's reach was 3.2 mm instead of 0.2 mm, and the contact states took 88 s
    instead of 3 s, with other states). Now the insertor frame is moved onto the part (its
    bounding box's centre), said in one line: the moved pair's schedule is the original's, state
    for state and command for command; configured poses and an explicit torque reference are
    carried over from the file's frame. The examples' origins are on their insertors: not moved."""
    import json

    import trimesh

    from pipeline.cli import main
    from pipeline.config import build_schedule_options
    from pipeline.errors import GeometryWarning

    root = Path(__file__).resolve().parents[1]
    shift = np.array([100.0, 50.0, 0.0])  # mm
    for name in ("square_peg", "square_hole_block"):
        m = trimesh.load(root / "meshes" / "square_peg" / f"{name}.stl")
        m.apply_translation(shift)
        m.export(tmp_path / f"{name}.stl")
    text = (root / "configs" / "square_peg.yaml").read_text().replace("../meshes/square_peg/", "")
    (tmp_path / "far.yaml").write_text(text)
    for path in sorted(CONFIGS.glob("*.yaml")):
        if "step" not in path.read_text():
            assert all(p.origin is None for p in build_parts(load_config(path))), path
    far = load_config(tmp_path / "far.yaml")
    with pytest.warns(GeometryWarning, match="insertor file's origin is 109 mm") as said:
        ins, con = build_parts(far)
    assert sum("container file's origin" in str(w.message) for w in said) == 1
    assert np.allclose(ins.origin, shift * 1e-3) and np.allclose(ins.vertices.mean(axis=0), 0.0, atol=1e-12)
    block = build_parts(load_config(CONFIGS / "square_peg.yaml"))[1].vertices  # the block in its own frame
    centre = (block.max(axis=0) + block.min(axis=0)) / 2
    assert np.allclose(con.origin, centre + shift * 1e-3, atol=1e-12)  # its file's bounding box centre
    assert np.allclose(con.vertices, block - centre, atol=1e-12)
    # Configured poses are of the files' frames: the same path through the moved block.
    near = load_config(CONFIGS / "square_peg.yaml")
    ins0, con0 = build_parts(near)
    t0 = build_trajectory(near, ins0, con0)
    p0, p1 = t0.pose(0.0).translation, t0.pose(1.0).translation
    (tmp_path / "poses.yaml").write_text(text.replace("  mode: auto", "  mode: poses\n"
                                         f"  start: {{translation: {p0.tolist()}}}\n  goal: {{translation: {p1.tolist()}}}"))
    moved = load_config(tmp_path / "poses.yaml")
    with pytest.warns(GeometryWarning):
        ti = build_trajectory(moved, *build_parts(moved))
    for s in (0.0, 0.5, 1.0):  # x_c' + o_c = x_i' + o_i + p: p' = p + o_i - o_c
        assert np.allclose(ti.pose(s).translation, t0.pose(s).translation - centre, atol=1e-12)
    # An explicit reference is a point of the file's frame.
    (tmp_path / "ref.yaml").write_text(text + "schedule: {reference: [0.1, 0.05, 0.0]}\n")
    ref = load_config(tmp_path / "ref.yaml")
    with pytest.warns(GeometryWarning):
        moved_ref = build_parts(ref)[0]
    assert np.allclose(build_schedule_options(ref, moved_ref).reference, 0.0, atol=1e-12)
    # The schedule of the moved pair is the original's.
    out = {}
    for key, path in (("near", CONFIGS / "square_peg.yaml"), ("far", tmp_path / "far.yaml")):
        assert main(["run", str(path), "-o", str(tmp_path / key), "-q"]) == 0
        out[key] = json.loads((tmp_path / key / "schedule.json").read_text())
    assert "frame is moved to the centre of its bounding box" in capsys.readouterr().err
    assert out["far"]["parts"]["insertor"]["origin"] == pytest.approx((shift * 1e-3).tolist())
    assert out["far"]["parts"]["container"]["origin"] == pytest.approx(np.asarray(con.origin).tolist())
    assert "origin" not in out["near"]["parts"]["insertor"] and "origin" not in out["near"]["parts"]["container"]
    a, b = out["near"]["critical_points"], out["far"]["critical_points"]
    assert len(a) == len(b) == 3
    for pa, pb in zip(a, b):
        assert pa["s"] == pytest.approx(pb["s"], abs=1e-9)
        assert np.allclose(pa["command_wrench"], pb["command_wrench"], atol=1e-9)
        def features(point):
            return [[(k["type"], k["insertor_feature"], k["container_feature"]) for k in c["contacts"]]
                    for c in point["combinations"]]

        assert features(pa) == features(pb)
        for ca, cb in zip(pa["combinations"], pb["combinations"]):  # points in the insertor frame
            assert np.allclose([k["point"] for k in ca["contacts"]], [k["point"] for k in cb["contacts"]], atol=1e-12)
        assert np.allclose([c["margin"] for c in pa["combinations"]], [c["margin"] for c in pb["combinations"]],
                           rtol=1e-6, atol=1e-12)


def _stl(tmp_path, name, mesh):
    path = tmp_path / f"{name}.stl"
    mesh.export(path)
    return path


def _pair_config(tmp_path, peg, block, name="pair"):
    p, b = _stl(tmp_path, f"{name}_peg", peg), _stl(tmp_path, f"{name}_block", block)
    cfg = tmp_path / f"{name}.yaml"
    cfg.write_text(f"name: {name}\ninsertor: {{mesh: {p}, unit: mm}}\ncontainer: {{mesh: {b}, unit: mm}}\n")
    return cfg


def _blind_hole_pair(tmp_path, peg, extents, hole, name):
    """A peg (millimetres, centred at its origin: moved to stand on z = 0) and a block of
    ``extents`` under z = 0 less ``hole`` (centred at z = 0: moved to open at the top face, 10
    mm deep): (configuration, insertor, container)."""
    import trimesh

    peg.apply_translation([0, 0, 10])
    block = trimesh.creation.box(extents=extents)
    block.apply_translation([0, 0, -extents[2] / 2])
    hole.apply_translation([0, 0, -5 + 0.005])
    block = trimesh.boolean.difference([block, hole], engine="manifold")
    cfg = load_config(_pair_config(tmp_path, peg, block, name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        ins, con = build_parts(cfg)
    return cfg, ins, con


def test_a_hole_off_the_containers_centroid_is_found_by_its_section(tmp_path):
    """An 8.1 mm square blind hole 10 mm off the centre of a 40 x 20 x 15 mm block: the line
    through the block's centroid meets only material, and the principal axes of inertia are
    tilted by 13 mrad. Before, the automatic trajectory "inserted" the peg 2.2 mm along a tilted
    axis onto the block's bottom face; now it goes down the hole's centre to its floor (by hand),
    with no penetration (FCL and ray tests), and says so."""
    import trimesh

    from pipeline.criticalpoints import path_penetrations
    from pipeline.errors import GeometryWarning
    from pipeline.trajectory import hole_sections

    hole = trimesh.creation.box(extents=[8.1, 8.1, 10.01])
    hole.apply_translation([10, 0, 0])
    cfg, ins, con = _blind_hole_pair(tmp_path, trimesh.creation.box(extents=[8, 8, 20]), [40, 20, 15], hole, "offset")
    tilt = np.asarray(con.trimesh().principal_inertia_vectors)
    assert np.abs(tilt).max(axis=1).min() < 1 - 1e-5  # the principal axes are tilted
    holes = hole_sections(con, [0, 0, 1])
    assert len(holes) == 1 and holes[0].area == pytest.approx(8.1e-3 ** 2, rel=1e-6)  # single-precision STL
    assert holes[0].centre[:2] == pytest.approx([0.01, 0.0], abs=1e-9)
    with pytest.warns(GeometryWarning, match="through the centre of the hole"):
        traj = build_trajectory(cfg, ins, con)
    assert traj.goal.translation == pytest.approx([0.01, 0.0, -0.01], abs=1e-12)  # the peg's end on the floor
    assert traj.start.translation[:2] == pytest.approx([0.01, 0.0], abs=1e-12)
    assert np.allclose(traj.goal.rotation, np.eye(3))
    assert path_penetrations(ins, con, traj, 1e-9) == []


def test_a_d_shaped_peg_is_centred_in_its_d_shaped_hole(tmp_path):
    """An 8 mm D-shaped shaft (a flat 3.2 mm from the axis) in a D-shaped hole 0.05 mm larger:
    the block's centroid is 0.2 mm from the hole's, so the peg centred on it went through the
    hole's wall and the automatic trajectory was refused. Now the line goes through the centre
    of the hole's section, and the path is clear; the peg's centroid there was 0.7 um off the
    hole's (their offsets from the cylinders' axes differ with the clearance), so the trajectory
    is then moved onto the cylinders' common axis (the contacts of smooth elements need them
    coaxial, :func:`pipeline.trajectory.coaxial_trajectory`)."""
    import trimesh

    from pipeline.criticalpoints import path_penetrations
    from pipeline.errors import GeometryWarning
    from pipeline.trajectory import find_cavity, hole_sections, nominal_trajectory

    def d_shape(radius, flat, height, sections=128):
        cyl = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
        cut = trimesh.creation.box(extents=[2 * radius, 4 * radius, 2 * height])
        cut.apply_translation([flat + radius, 0, 0])
        return trimesh.boolean.difference([cyl, cut], engine="manifold")

    cfg, ins, con = _blind_hole_pair(tmp_path, d_shape(4.0, 3.2, 20), [20, 20, 15], d_shape(4.05, 3.25, 10.01),
                                     "dshaft")
    centroid_line = nominal_trajectory(ins, con, cavity=find_cavity(con, [0, 0, 1]))
    assert path_penetrations(ins, con, centroid_line, 1e-9, first=True)  # the old path: through the wall
    with pytest.warns(GeometryWarning) as said:
        traj = build_trajectory(cfg, ins, con)
    assert any("through the centre of the hole" in str(w.message) for w in said)
    assert any("cylinder axis on the container's" in str(w.message) for w in said)
    assert path_penetrations(ins, con, traj, 1e-9) == []
    (h,) = hole_sections(con, [0, 0, 1])
    lateral = traj.goal.translation[:2] + np.asarray(ins.trimesh().center_mass)[:2]
    assert lateral == pytest.approx(h.centre[:2], abs=2e-6)  # within the move
    from pipeline.contacts.revolution import coaxial_profiles, placed

    pi, pc = coaxial_profiles(ins, con, traj)
    assert placed(pi, pc, traj.goal, 0.0) is not None  # the cylinders coaxial
    assert np.hypot(pc.origin[0], pc.origin[1]) < 1e-7  # the hole's axis: the block's z axis (as fitted)
    assert traj.goal.translation[2] == pytest.approx(-0.01, abs=1e-9)


def test_the_tightest_hole_is_tried_first(tmp_path):
    """A plate with a 20 mm bore at its centre's side and an 8.1 mm square hole: an 8 mm peg goes
    into the square hole (the bore, larger, is clear all the way and would touch nothing); the
    insertor's end section is its 8 mm square (by hand)."""
    import trimesh

    from pipeline.errors import GeometryWarning
    from pipeline.trajectory import end_section_area

    peg = trimesh.creation.box(extents=[8, 8, 20])
    peg.apply_translation([0, 0, 10])
    block = trimesh.creation.box(extents=[60, 30, 15])
    block.apply_translation([0, 0, -7.5])
    bore = trimesh.creation.cylinder(radius=10, height=40, sections=64)
    bore.apply_translation([-15, 0, 0])
    square = trimesh.creation.box(extents=[8.1, 8.1, 10.01])
    square.apply_translation([15, 0, -5 + 0.005])  # a blind hole 10 mm deep
    block = trimesh.boolean.difference([block, bore, square], engine="manifold")
    cfg = load_config(_pair_config(tmp_path, peg, block, "two holes"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        ins, con = build_parts(cfg)
    assert end_section_area(ins) == pytest.approx(64e-6, rel=1e-6)
    with pytest.warns(GeometryWarning, match="through the centre of the hole"):
        traj = build_trajectory(cfg, ins, con)
    assert traj.goal.translation == pytest.approx([0.015, 0.0, -0.01], abs=1e-9)


def test_hole_sections_are_the_inner_loops_largest_first():
    """A plate with a 6 mm square hole and a 4 mm round one (64-gon): two holes, areas and
    centres by hand (the 64-gon's area r^2 * 32 sin(pi / 32)), largest first; a solid block has
    none."""
    import trimesh

    from pipeline.parts import part_from_arrays
    from pipeline.trajectory import hole_sections

    plate = trimesh.creation.box(extents=[0.04, 0.02, 0.005])
    square = trimesh.creation.box(extents=[0.006, 0.006, 0.01])
    square.apply_translation([-0.01, 0.0, 0.0])
    rod = trimesh.creation.cylinder(radius=0.002, height=0.01, sections=64)
    rod.apply_translation([0.012, 0.003, 0.0])
    plate = trimesh.boolean.difference([plate, square, rod], engine="manifold")
    holes = hole_sections(part_from_arrays(plate.vertices, plate.faces, name="plate"), [0, 0, 1])
    # (manifold3d's booleans move vertices by up to about 3e-8 m)
    assert [h.area for h in holes] == pytest.approx([0.006 ** 2, 0.002 ** 2 * 32 * np.sin(np.pi / 32)], rel=1e-4)
    assert holes[0].centre[:2] == pytest.approx([-0.01, 0.0], abs=1e-7)
    assert holes[1].centre[:2] == pytest.approx([0.012, 0.003], abs=1e-7)
    solid = trimesh.creation.box(extents=[0.04, 0.02, 0.005])
    assert hole_sections(part_from_arrays(solid.vertices, solid.faces, name="solid"), [0, 0, 1]) == []


def _sleeve_pair(tmp_path, bore, offset=0.0):
    """A tube (bore radius ``bore`` mm, ``offset`` mm off its axis along x; outer radius 6 mm,
    10 mm long) and a 20 x 20 x 5 mm base with an 8 mm pin of radius 3 mm standing 4 mm off the
    base's centre."""
    import trimesh

    if offset:
        outer = trimesh.creation.revolve(np.array([[0, 0], [6, 0], [6, 10], [0, 10]], float), sections=72)
        hole = trimesh.creation.revolve(np.array([[0, -1], [bore, -1], [bore, 11], [0, 11]], float), sections=72)
        hole.apply_translation([offset, 0, 0])
        tube = outer.difference(hole, engine="manifold")
    else:
        tube = trimesh.creation.revolve(np.array([[bore, 0], [6, 0], [6, 10], [bore, 10], [bore, 0]], float),
                                        sections=72)
    tube.export(tmp_path / "sleeve.stl")
    base = trimesh.creation.box(extents=(20, 20, 5))
    base.apply_translation([0, 0, -2.5])
    pin = trimesh.creation.revolve(np.array([[0, -1], [3, -1], [3, 8], [0, 8]], float), sections=72)
    pin.apply_translation([4, 0, 0])
    base.union(pin, engine="manifold").export(tmp_path / "base.stl")
    return load_config(write(tmp_path, f"insertor: {{mesh: {(tmp_path / 'sleeve.stl').as_posix()}, unit: mm}}\n"
                                       f"container: {{mesh: {(tmp_path / 'base.stl').as_posix()}, unit: mm}}\n"))


def test_a_sleeve_goes_over_a_pin(tmp_path):
    """The cavity in the insertor: a tube over a pin that stands off its base's centre. The
    container's axis lines meet material at both ends (no cavity opens in it) and the line
    through its centroid beside the pin runs the tube into the pin: the automatic trajectory
    puts the tube's axis through the pin's section centre (4 mm off, by construction) and ends
    where the tube's end meets the base's top face (found by FCL), said in one line. A block
    without a pin gets find_pin's error. A tube whose bore is 1.5 mm off its axis has the bore,
    not its centroid, put on the pin's line."""
    from pipeline.criticalpoints import fcl_distance, path_penetrations, penetration_depth
    from pipeline.errors import GeometryWarning, MeshError
    from pipeline.trajectory import find_pin

    config = _sleeve_pair(tmp_path, 3.05)
    ins, con = build_parts(config)
    with pytest.warns(GeometryWarning, match="over the container's pin") as said:
        traj = build_trajectory(config, ins, con)
    assert any("seats" in str(w.message) and "over the pin" in str(w.message) for w in said)
    goal = traj.goal.apply(ins.vertices)
    # The parts' frames are moved onto their bounding boxes' centres: the base's top face is
    # 6.5 mm above the block's centre (z from -5 to 8), the pin's axis 2 mm off it (x from -10 to 7).
    top = con.vertices[:, 2].min() + 5e-3
    assert np.abs(goal[:, 2].min() - top) < 1e-7  # the tube's end on the base's top face
    axis_x = con.vertices[:, 0].min() + 14e-3
    assert np.allclose(goal[:, :2].mean(axis=0), [axis_x, 0.0], atol=1e-6)  # coaxial with the pin
    assert np.allclose(traj.twist()[:3] / traj.length, [0, 0, -1], atol=1e-9)
    assert fcl_distance(ins, con, traj.goal) < 1e-7 and penetration_depth(ins, con, traj.goal) <= 1e-8
    assert not path_penetrations(ins, con, traj, 1e-8)
    import trimesh

    trimesh.creation.box(extents=(20, 20, 5)).export(tmp_path / "plain.stl")
    plain = build_parts(load_config(write(tmp_path, f"insertor: {{mesh: {(tmp_path / 'sleeve.stl').as_posix()}, "
                                                    f"unit: mm}}\ncontainer: {{mesh: {(tmp_path / 'plain.stl').as_posix()}, "
                                                    "unit: mm}\n")))[1]
    with pytest.raises(MeshError, match="no pin at either end"):
        find_pin(plain, [0, 0, 1])
    # A bore 1.5 mm off the tube's axis: the bore's centre goes on the pin's line, not the
    # tube's centroid (about 0.5 mm from it, ten clearances: the path would run into the pin).
    eccentric = _sleeve_pair(tmp_path, 3.05, offset=1.5)
    ins, con = build_parts(eccentric)
    with pytest.warns(GeometryWarning, match="over the container's pin"):
        traj = build_trajectory(eccentric, ins, con)
    goal = traj.goal.apply(ins.vertices)
    lowest = goal[:, 2] < goal[:, 2].min() + 1e-9
    inner = lowest & (np.hypot(goal[:, 0] - axis_x, goal[:, 1]) < 3.2e-3)  # the bore's rim at the tube's end
    assert inner.sum() >= 36
    assert np.allclose(np.hypot(goal[inner, 0] - axis_x, goal[inner, 1]), 3.05e-3, atol=2e-6)  # coaxial with the pin
    assert not path_penetrations(ins, con, traj, 1e-8)


def test_a_geometric_tolerance_above_the_measured_clearance_is_refused(tmp_path):
    """Without ``contacts.clearance`` the parts' own clearance is measured (a 3 mm pin in a
    3.03 mm hole: 30 um); a geometric tolerance above it makes every state inside the cavity
    indistinguishable, and is refused naming the field and both figures; one below it is not."""
    from pipeline.config import horizon_choice

    config = _revolved_pair(tmp_path, [[0, 0], [3, 0], [3, 15], [0, 15]], 3.03)
    ins, con = build_parts(config)
    traj = build_trajectory(config, ins, con)
    text = (tmp_path / "c.yaml").read_text()
    for geo, bad in ((1e-4, True), (1e-6, False)):
        cfg = load_config(write(tmp_path, text + f"contacts: {{geometric_tolerance: {geo}}}\n"))
        if bad:
            with pytest.raises(ConfigError, match=r"contacts.geometric_tolerance \(0.0001 m\) exceeds the parts' "
                                                  r"clearance \(3e-05 m"):
                horizon_choice(cfg, con, ins, traj)
        else:
            assert horizon_choice(cfg, con, ins, traj)[0] > 0


def _tilted_hole_pair(tmp_path, radius, half_length, peg_radius, block_z=0.0):
    """A 30 x 30 x 15 mm block centred at ``block_z`` mm with a hole of ``radius`` mm tilted 20
    degrees about y through the origin, ``half_length`` mm each way (30: through; 10 with the
    block below the origin: blind), and a round peg of ``peg_radius`` mm, 20 mm long (72-gons)."""
    import trimesh

    block = trimesh.creation.box(extents=(30, 30, 15))
    block.apply_translation([0, 0, block_z])
    hole = trimesh.creation.revolve(np.array([[0, -half_length], [radius, -half_length], [radius, half_length],
                                              [0, half_length]], float), sections=72)
    hole.apply_transform(trimesh.transformations.rotation_matrix(np.radians(20.0), [0, 1, 0]))
    block.difference(hole, engine="manifold").export(tmp_path / "block.stl")
    trimesh.creation.revolve(np.array([[0, 0], [peg_radius, 0], [peg_radius, 20], [0, 20]], float),
                             sections=72).export(tmp_path / "peg.stl")
    return load_config(write(tmp_path, f"insertor: {{mesh: {(tmp_path / 'peg.stl').as_posix()}, unit: mm}}\n"
                                       f"container: {{mesh: {(tmp_path / 'block.stl').as_posix()}, unit: mm}}\n"))


def test_a_tilted_through_hole_is_followed_along_its_own_axis(tmp_path):
    """A 30 x 30 x 15 mm block with a through hole tilted 20 degrees from its thickness (r
    3.05 mm through the block's centre) and a round peg (r 3 mm): the principal axes and the
    faces' normals miss the hole; the holes of the end sections are the hole's two ends, 5.5 mm
    apart across the axis. Inserting along the thickness through one end's centre stopped after
    2.8 mm against the hole's wall, read as a seat (exit 0). Now the line through the two ends'
    centres is the insertion axis: within 2 mrad of the hole's (by construction), the path clear
    of the block, said in one line."""
    from pipeline.criticalpoints import path_penetrations
    from pipeline.errors import GeometryWarning

    tilt = np.radians(20.0)
    config = _tilted_hole_pair(tmp_path, 3.05, 30.0, 3.0)
    ins, con = build_parts(config)
    with pytest.warns(GeometryWarning, match="the axis of a tilted through hole") as said:
        traj = build_trajectory(config, ins, con)
    assert not any("seats" in str(w.message) for w in said)
    d = traj.twist()[:3] / traj.length
    axis = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    assert np.arccos(min(1.0, abs(float(d @ axis)))) < 2e-3
    assert traj.length > 15e-3  # through the block, not 2.8 mm into it
    assert not path_penetrations(ins, con, traj, 1e-8)


def test_a_wall_met_along_the_path_is_not_a_seat(tmp_path):
    """A round peg pushed straight down into a blind hole tilted 20 degrees meets the hole's
    wall a few millimetres in. That is not a seat (a face ahead of the insertor, as a collar's
    on the top face): the face the peg meets faces across the path (its normal 70 degrees from
    the insertion's reverse), so ``_seat_before`` gives None and the caller's check refuses the
    path (before, the automatic trajectory ended there, exit 0, its states those of a peg
    jammed in the wall). The stepped pin's collar on the top face stays a seat."""
    from pipeline.config import _seat_before, path_tolerance
    from pipeline.trajectory import Pose, Trajectory

    config = _tilted_hole_pair(tmp_path, 4.05, 10.0, 4.0, block_z=-7.5)
    ins, con = build_parts(config)
    # The parts' frames are their bounding boxes' centres: the block's top face at z = 7.5 mm.
    top, bottom = con.vertices[:, 2].max(), ins.vertices[:, 2].min()
    straight = Trajectory(Pose(np.eye(3), np.array([0.0, 0.0, top - bottom + 1e-3])),
                          Pose(np.eye(3), np.array([0.0, 0.0, top - bottom - 9e-3])))
    from pipeline.criticalpoints import path_penetrations

    tol = path_tolerance(config, con)
    assert path_penetrations(ins, con, straight, tol, first=True)  # it does run into the wall
    assert _seat_before(ins, con, straight, tol) is None
    collar = _revolved_pair(tmp_path, [[0, 0], [3, 0], [3, 5], [5, 5], [5, 15], [0, 15]], 3.03)
    ci, cc = build_parts(collar)
    along = build_trajectory(collar, ci, cc, check=False)
    assert _seat_before(ci, cc, along, path_tolerance(collar, cc)) is not None
