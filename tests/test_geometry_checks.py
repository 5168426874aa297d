"""Issue 17: geometry that must be refused or warned about (penetration, wrong axes, units, snapping)."""

import subprocess
import sys
import warnings

import numpy as np
import pytest
import trimesh

from pipeline.config import build_parts, build_trajectory, contact_horizon, load_config
from pipeline.criticalpoints import penetration_depth
from pipeline.errors import ConfigError
from pipeline.paper import square_peg_meshes
from pipeline.testing import prism_part
from pipeline.trajectory import Pose

pytestmark = pytest.mark.filterwarnings("ignore::pipeline.parts.MeshRepairWarning")


def _stl(path, vertices, faces):
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    return path


def _pair(tmp_path, peg_side=2.0, hole_side=2.0, clearance=0.2):
    """A square peg (axis y, frame 4 mm above its base) and a 6 x 6 x 4 mm block with a 3 mm deep
    blind hole (top face y = 0), millimetres."""
    (pv, pf), _ = square_peg_meshes(side=peg_side)
    _, (bv, bf) = square_peg_meshes(side=hole_side, clearance=clearance)
    return _stl(tmp_path / "peg.stl", pv, pf), _stl(tmp_path / "block.stl", bv, bf)


def _config(tmp_path, peg, block, trajectory, extra="", unit="mm"):
    path = tmp_path / "c.yaml"
    path.write_text(f"insertor: {{mesh: {peg}, unit: {unit}}}\ncontainer: {{mesh: {block}, unit: {unit}}}\n"
                    f"trajectory: {trajectory}\n{extra}")
    return load_config(path)


def _poses(start, goal, goal_rotation=None):
    rot = "" if goal_rotation is None else f", rotation: {goal_rotation}"
    return f"{{mode: poses, start: {{translation: {start}}}, goal: {{translation: {goal}{rot}}}}}"


def _trajectory(cfg):
    ins, con = build_parts(cfg)
    return build_trajectory(cfg, ins, con)


def test_penetration_depth_against_the_geometry(tmp_path):
    peg, block = _pair(tmp_path)
    cfg = _config(tmp_path, peg, block, "{mode: auto}")
    ins, con = build_parts(cfg)
    centred = Pose(np.eye(3), np.array([0.0, 0.002, 0.0]))  # base 2 mm down the hole
    assert penetration_depth(ins, con, centred) == 0.0
    shifted = Pose(np.eye(3), np.array([0.0005, 0.002, 0.0]))  # 0.5 mm against a 0.2 mm clearance
    assert penetration_depth(ins, con, shifted) == pytest.approx(0.0003, rel=1e-6)


@pytest.mark.parametrize("trajectory, expected", [
    # against a wall at the start: 0.5 mm off centre, 0.2 mm clearance
    (_poses("[0.0005, 0.002, 0]", "[0.0005, 0.0015, 0]"), r"is 0.3 mm inside the container at the start pose;"),
    # the base (4 mm below the frame) reaches the floor (3 mm deep) after 6 of the 8 mm of travel,
    # and the goal is 2 mm past it
    (_poses("[0, 0.007, 0]", "[0, -0.001, 0]"),
    # (the entry is found by bisection on ray-tested insideness: within a micrometre)
     r"enters the container's material at s = 0.75\d* \(6(\.00\d)? mm of travel\) and goes (2|1.99\d) mm further, to the goal pose"),
    # along z while the hole runs along y: through the block (6 mm) 1 mm below its top, the 2 mm peg
    # entering it after 6 of the 20 mm of travel and leaving it 8 mm later (the samples, 1/63 apart, end
    # at s = 44/63)
    (_poses("[0, 0.003, -0.01]", "[0, 0.003, 0.01]"),
     r"enters the container's material at s = 0.3\d* \(6(\.00\d)? mm of travel\) and goes 7.9\d+ mm further, to s = 0.6984"),
    # a half turn about x inside the hole
    (_poses("[0, 0.002, 0]", "[0, 0.002, 0]", "[[1, 0, 0], [0, -1, 0], [0, 0, -1]]"),
     r"enters the container's material at s = 0\.0\d+ \(0 mm of travel\), until s = 0\.9\d+ "),
])
def test_penetrating_trajectories_are_refused(tmp_path, trajectory, expected):
    peg, block = _pair(tmp_path)
    cfg = _config(tmp_path, peg, block, trajectory)
    with pytest.raises(ConfigError, match="trajectory: the insertor " + expected):
        _trajectory(cfg)


def test_peg_larger_than_the_hole_is_refused_on_every_axis(tmp_path):
    peg, block = _pair(tmp_path, peg_side=3.0, hole_side=2.0, clearance=0.0)
    cfg = _config(tmp_path, peg, block, "{mode: auto}")
    with pytest.raises(ConfigError, match="no principal axis of the container gives a clear insertion.*give "
                                          "trajectory.axis or the trajectory as poses"):
        _trajectory(cfg)


def test_given_axis_through_material_does_not_ask_for_the_axis_again(tmp_path):
    peg, block = _pair(tmp_path, peg_side=3.0, hole_side=2.0, clearance=0.0)
    cfg = _config(tmp_path, peg, block, "{mode: auto, axis: [0, 1, 0]}")
    with pytest.raises(ConfigError) as err:
        _trajectory(cfg)
    assert "along trajectory.axis [0.0, 1.0, 0.0]" in str(err.value) and "give trajectory.axis" not in str(err.value)


def test_cli_refuses_a_penetrating_start_in_one_line(tmp_path):
    peg, block = _pair(tmp_path)
    path = tmp_path / "c.yaml"
    path.write_text(f"insertor: {{mesh: {peg}, unit: mm}}\ncontainer: {{mesh: {block}, unit: mm}}\n"
                    f"trajectory: {_poses('[0.0005, 0.002, 0]', '[0.0005, 0.0015, 0]')}\n")
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(path), "-o", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "0.3 mm inside the container at the start pose" in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "o" / "schedule.json").exists()


def test_wrong_default_axis_falls_back_to_the_cavity(tmp_path):
    """A long bar (its most distinct principal axis is its length) with a slot across it: the
    insertion goes down the slot, not along the bar."""
    bar = prism_part(np.array([[-20, -5], [20, -5], [20, 5], [2, 5], [2, 0], [-2, 0], [-2, 5], [-20, 5]]) * 1e-3,
                     0.0, 0.008)
    peg = prism_part(np.array([[-1.9, 0], [1.9, 0], [1.9, 10], [-1.9, 10]]) * 1e-3, 0.0005, 0.0075)
    a = _stl(tmp_path / "bar.stl", bar.vertices * 1e3, bar.faces)
    b = _stl(tmp_path / "peg.stl", peg.vertices * 1e3, peg.faces)
    cfg = _config(tmp_path, b, a, "{mode: auto}")
    traj = _trajectory(cfg)
    direction = traj.twist()[:3] / traj.length
    assert abs(direction[2]) == pytest.approx(1.0)  # down the slot (z), not along the bar (x)


def test_symmetric_insertor_with_a_given_axis(tmp_path):
    """A sphere has no axis of its own: with the container's axis given, that is enough."""
    _, block = _pair(tmp_path)
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.9)
    peg = _stl(tmp_path / "ball.stl", ball.vertices, ball.faces)
    cfg = _config(tmp_path, peg, block, "{mode: auto, axis: [0, 1, 0]}")
    traj = _trajectory(cfg)
    assert np.allclose(traj.start.rotation, np.eye(3))
    assert traj.goal.translation[1] < traj.start.translation[1]


# -- units ---------------------------------------------------------------------------------------

def test_millimetre_meshes_declared_as_metres(tmp_path):
    peg, block = _pair(tmp_path)
    with pytest.raises(ConfigError, match=r"insertor is 8 m across.*set insertor.unit: mm"):
        build_parts(_config(tmp_path, peg, block, "{mode: auto}", unit="m"))


def test_metre_meshes_declared_as_millimetres(tmp_path):
    (pv, pf), (bv, bf) = square_peg_meshes()
    peg = _stl(tmp_path / "peg.stl", pv * 1e-3, pf)
    block = _stl(tmp_path / "block.stl", bv * 1e-3, bf)
    with pytest.raises(ConfigError, match=r"insertor is 8e-06 m across.*set insertor.unit: m"):
        build_parts(_config(tmp_path, peg, block, "{mode: auto}", unit="mm"))


def test_poses_in_millimetres(tmp_path):
    peg, block = _pair(tmp_path)
    cfg = _config(tmp_path, peg, block, _poses("[0, 6, 0]", "[0, 1, 0]"))
    with pytest.raises(ConfigError, match=r"trajectory.start.translation is 6.00\d m from the container.*metres"):
        _trajectory(cfg)


def test_zero_length_trajectory(tmp_path):
    peg, block = _pair(tmp_path)
    cfg = _config(tmp_path, peg, block, _poses("[0, 0.006, 0]", "[0, 0.006, 0]"))
    with pytest.raises(ConfigError, match="zero-length"):
        _trajectory(cfg)


def test_contact_horizon_of_a_metre(tmp_path):
    peg, block = _pair(tmp_path)
    cfg = _config(tmp_path, peg, block, "{mode: auto}", extra="contact_horizon: 1\n")
    _, con = build_parts(cfg)
    with pytest.raises(ConfigError, match="contact_horizon 1 m is .* times the container's size"):
        contact_horizon(cfg, con)


# -- snapping ------------------------------------------------------------------------------------

def test_nanometre_centring_offsets_are_snapped(tmp_path):
    """The block's hole moved 2 nm off centre: the automatic trajectory is the exact one."""
    (pv, pf), (bv, bf) = square_peg_meshes(clearance=0.2)
    bv = bv.copy()
    hole = np.abs(bv[:, 0]) < 2
    bv[hole, 0] += 2e-6  # millimetres: 2 nm
    peg = _stl(tmp_path / "peg.stl", pv, pf)
    block = _stl(tmp_path / "block.stl", bv, bf)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traj = _trajectory(_config(tmp_path, peg, block, "{mode: auto}"))
    assert traj.start.translation[0] == 0.0 and traj.start.translation[2] == 0.0
    assert np.array_equal(traj.start.rotation, np.eye(3))


# -- meshes --------------------------------------------------------------------------------------

from pipeline.errors import MeshError  # noqa: E402
from pipeline.parts import load_part  # noqa: E402


def test_directory_as_a_mesh(tmp_path):
    folder = tmp_path / "peg.stl"
    folder.mkdir()
    with pytest.raises(MeshError, match="is a directory, not a mesh file"):
        load_part(folder, "mm")


def test_truncated_binary_stl(tmp_path):
    peg, _ = _pair(tmp_path)
    data = peg.read_bytes()
    cut = tmp_path / "cut.stl"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(MeshError, match=r"binary STL whose header announces 12 triangles .* truncated"):
        load_part(cut, "mm")


def test_flat_mesh_is_named_flat(tmp_path):
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]])  # both sides of a square: "closed"
    path = _stl(tmp_path / "flat.stl", square, faces)
    with pytest.raises(MeshError, match="flat"):
        load_part(path, "mm")


def test_non_manifold_mesh_names_its_shared_edges(tmp_path):
    (pv, pf), _ = square_peg_meshes()
    extra = np.vstack([pv, [[0.0, 0.0, 5.0]]])
    fin = np.vstack([pf, [[pf[0][0], pf[0][1], len(pv)], [pf[0][1], pf[0][0], len(pv)]]])  # a fin on an edge
    path = _stl(tmp_path / "fin.stl", extra, fin)
    with pytest.raises(MeshError, match="edges shared by more than two triangles"):
        load_part(path, "mm")


def test_touching_bodies_offer_the_union_and_it_works(tmp_path):
    cap = trimesh.creation.box(extents=[6, 6, 2])
    cap.apply_translation([0, 0, 1])
    stem = trimesh.creation.box(extents=[2, 2, 6])
    stem.apply_translation([0, 0, -3])  # touching the cap's underside over a 2 x 2 mm square
    path = tmp_path / "capped.stl"
    trimesh.util.concatenate([cap, stem]).export(path)
    with pytest.raises(MeshError, match="2 separate bodies.*union: true"):
        load_part(path, "mm")
    pytest.importorskip("manifold3d")
    part = load_part(path, "mm", union=True)
    assert part.trimesh().is_watertight and len(part.trimesh().split(only_watertight=False)) == 1
    assert part.trimesh().volume == pytest.approx((36 * 2 + 4 * 6) * 1e-9, rel=1e-6)


def test_inspect_reports_what_was_loaded(tmp_path):
    (pv, pf), _ = square_peg_meshes()
    path = _stl(tmp_path / "peg.stl", pv, pf)
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "inspect", str(path), "--json"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0
    import json

    info = json.loads(r.stdout)
    mesh = trimesh.load(path)  # independent: trimesh's own reading of the file
    assert info["triangles"] == 12 and info["vertices"] == 8 and info["closed"]
    assert info["volume_mm3"] == pytest.approx(abs(mesh.volume)) == pytest.approx(32.0)
    assert info["size_mm"] == [2.0, 8.0, 2.0] and info["axis"] in ([0.0, 1.0, 0.0], [0.0, -1.0, 0.0])
    assert info["features"] == {"faces": 6, "edges": 12, "convex_edges": 12, "concave_edges": 0, "vertices": 8}
    assert any("merged" in t for t in info["repairs"])  # the STL's 36 corners welded into 8 vertices
    assert [p["kind"] for p in info["surfaces"]] == ["plane"] * 6
    text = subprocess.run([sys.executable, "-m", "pipeline.cli", "inspect", str(path), "--unit", "m"],
                          capture_output=True, text=True, timeout=120).stdout
    assert "NOTE: 8 m across is not a plausible part: is the file in mm?" in text


def test_self_intersecting_mesh_is_refused(tmp_path):
    import fcl

    from pipeline.criticalpoints import _bvh
    from pipeline.parts import self_intersections

    box = trimesh.creation.box(extents=[2, 2, 2])
    V = np.asarray(box.vertices).copy()
    V[0] = -3 * V[0]  # a corner pushed through the opposite faces
    F = np.asarray(box.faces)
    pairs = self_intersections(V, F, 1e-9)
    assert len(pairs)
    for i, j in pairs:  # each reported pair really crosses (FCL on the two triangles alone)
        a = fcl.CollisionObject(_bvh(V[F[i]], [[0, 1, 2]]), fcl.Transform())
        b = fcl.CollisionObject(_bvh(V[F[j]], [[0, 1, 2]]), fcl.Transform())
        assert fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult())
    assert len(self_intersections(np.asarray(box.vertices), F, 1e-9)) == 0
    sphere = trimesh.creation.icosphere(subdivisions=4)
    assert len(self_intersections(np.asarray(sphere.vertices), np.asarray(sphere.faces), 1e-9)) == 0
    path = _stl(tmp_path / "folded.stl", V, F)
    with pytest.raises(MeshError, match=r"intersects itself \(\d+ pairs of triangles cross"):
        load_part(path, "mm")


def test_insertor_modelled_upside_down_is_turned(tmp_path):
    """A T-shaped peg modelled with its flange first (wider than the slot): the path with the
    flange leading runs into the bar, so the automatic trajectory turns the peg end for end (a
    GeometryWarning says so) and the stem goes down the slot to its floor, clear all the way."""
    from pipeline.criticalpoints import path_penetrations
    from pipeline.errors import GeometryWarning

    bar = prism_part(np.array([[-20, -5], [20, -5], [20, 5], [2, 5], [2, 0], [-2, 0], [-2, 5], [-20, 5]]) * 1e-3,
                     0.0, 0.008)
    tee = prism_part(np.array([[-6, -2], [6, -2], [6, 0], [1.9, 0], [1.9, 10], [-1.9, 10], [-1.9, 0], [-6, 0]]) * 1e-3,
                     0.0005, 0.0075)
    a = _stl(tmp_path / "bar.stl", bar.vertices * 1e3, bar.faces)
    b = _stl(tmp_path / "tee.stl", tee.vertices * 1e3, tee.faces)
    cfg = _config(tmp_path, b, a, "{mode: auto}")
    ins, con = build_parts(cfg)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traj = build_trajectory(cfg, ins, con)
    assert any(issubclass(w.category, GeometryWarning) and "turned end for end" in str(w.message) for w in caught)
    R = traj.start.rotation
    assert R @ np.array([0, 0, 1.0]) == pytest.approx([0, 0, -1.0])  # the stem (+z in the model) points down
    tip = traj.goal.apply(ins.vertices)[:, 2].min()
    assert tip == pytest.approx(0.0, abs=1e-12)  # the stem's end on the slot's floor
    assert not path_penetrations(ins, con, traj, 1e-9)
