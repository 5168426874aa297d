import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.errors import InputError, MeshError
from pipeline.paper import square_peg_meshes
from pipeline.parts import MeshRepairWarning, load_part, part_from_arrays
from pipeline.trajectory import Pose, Trajectory, find_cavity, nominal_trajectory, part_axis

MESHES = Path(__file__).resolve().parent.parent / "meshes" / "third_party"


@pytest.fixture(scope="module")
def square():
    (pv, pf), (bv, bf) = square_peg_meshes()
    return part_from_arrays(pv, pf, name="peg", unit="mm"), part_from_arrays(bv, bf, name="block", unit="mm")


def load(name, unit):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        return load_part(MESHES / name, unit)


def test_pose_validation_and_application():
    with pytest.raises(InputError, match="proper rotation"):
        Pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(InputError, match=r"translation must have length 3"):
        Pose(np.eye(3), np.zeros(2))
    R = Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_matrix()
    np.testing.assert_allclose(Pose(R, [1.0, 0.0, 0.0]).apply([1.0, 0.0, 0.0]), [1.0, 1.0, 0.0], atol=1e-12)


def test_trajectory_interpolates_and_its_twist_is_the_derivative():
    R0 = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    R1 = Rotation.from_rotvec([0.0, 0.4, -0.1]).as_matrix()
    tr = Trajectory(Pose(R0, [0.0, 0.0, 1.0]), Pose(R1, [0.5, 0.0, 0.0]))
    np.testing.assert_allclose(tr.pose(0).rotation, R0, atol=1e-12)
    np.testing.assert_allclose(tr.pose(1).translation, [0.5, 0.0, 0.0])
    # Finite differences of the pose at s = 0.3 against the analytic twist (world-frame rotation rate).
    h, s = 1e-6, 0.3
    Pa, Pb = tr.pose(s - h), tr.pose(s + h)
    v = (Pb.translation - Pa.translation) / (2 * h)
    w = Rotation.from_matrix(Pb.rotation @ Pa.rotation.T).as_rotvec() / (2 * h)
    np.testing.assert_allclose(tr.twist(s), np.concatenate([v, w]), atol=1e-6)


def test_trajectory_rotation_is_scipys_slerp():
    """The pose's closed-form geodesic (Rodrigues) against scipy's Slerp, on random rotations
    up to large angles, and exactly the start's rotation on a pure translation."""
    from scipy.spatial.transform import Slerp

    rng = np.random.default_rng(7)
    for _ in range(50):
        R0, R1 = Rotation.random(2, random_state=int(rng.integers(1 << 31))).as_matrix()
        tr = Trajectory(Pose(R0, [0.0, 0.0, 0.0]), Pose(R1, [0.0, 0.0, -1.0]))
        ref = Slerp([0.0, 1.0], Rotation.from_matrix([R0, R1]))
        for s in (0.0, 0.25, 0.6, 1.0):
            np.testing.assert_allclose(tr.pose(s).rotation, ref([s]).as_matrix()[0], atol=1e-12)
    R = Rotation.from_rotvec([0.3, 0.1, -0.2]).as_matrix()
    straight = Trajectory(Pose(R, [0.0, 0.0, 0.0]), Pose(R, [0.0, 0.0, -1.0]))
    assert np.array_equal(straight.pose(0.4).rotation, R)
    np.testing.assert_array_equal(straight.pose(0.4).translation, [0.0, 0.0, -0.4])


def test_square_peg_blind_hole(square):
    peg, block = square
    cav = find_cavity(block)
    np.testing.assert_allclose(cav.axis, [0.0, 1.0, 0.0], atol=1e-9)
    assert not cav.through and cav.floor == pytest.approx(-0.003) and cav.opening == pytest.approx(0.0)
    tr = nominal_trajectory(peg, block)
    base_start = tr.start.apply(peg.vertices)[:, 1].min()
    base_goal = tr.goal.apply(peg.vertices)[:, 1].min()
    assert base_start == pytest.approx(0.1 * 0.008)  # 10% of the peg's length above the rim
    assert base_goal == pytest.approx(-0.003)  # seated on the floor
    np.testing.assert_allclose(tr.twist()[3:], 0.0)
    with pytest.raises(InputError, match="past the blind hole's floor"):
        nominal_trajectory(peg, block, depth=0.004)


@pytest.mark.parametrize("peg, box, unit", [
    ("agh_scene_props/4gon_peg.stl", "agh_scene_props/4gon_box_t5mm.stl", "mm"),
    ("agh_scene_props/6gon_peg.stl", "agh_scene_props/6gon_box_t5mm.stl", "mm"),
    ("isaacgymenvs_factory/factory_round_peg_8mm_loose.obj", "isaacgymenvs_factory/factory_round_hole_8mm_subdiv_3x.obj", "m"),
])
def test_real_through_holes(peg, box, unit):
    ins, con = load(peg, unit), load(box, unit)
    cav = find_cavity(con)
    assert cav.through
    np.testing.assert_allclose(np.abs(cav.axis), [0.0, 0.0, 1.0], atol=1e-6)
    tr = nominal_trajectory(ins, con, depth=0.005)
    lead = tr.goal.apply(ins.vertices) @ cav.axis
    assert lead.min() == pytest.approx(cav.opening - 0.005)
    # Centred in the clearance: the peg's axis line is the hole's axis line.
    c_ins = tr.goal.apply(ins.trimesh().center_mass)
    c_con = con.trimesh().center_mass
    np.testing.assert_allclose(c_ins[:2], c_con[:2], atol=1e-9)


def test_a_rotated_insertor_is_turned_onto_the_axis(square):
    peg, block = square
    R = Rotation.from_rotvec([0.3, 0.2, -0.4]).as_matrix()
    tilted = part_from_arrays(peg.vertices @ R.T, peg.faces, name="tilted")
    tr = nominal_trajectory(tilted, block)
    axis_after = tr.goal.rotation @ part_axis(tilted)
    assert abs(axis_after @ np.array([0.0, 1.0, 0.0])) == pytest.approx(1.0)
    assert tr.goal.apply(tilted.vertices)[:, 1].min() == pytest.approx(-0.003)


def test_no_axis_or_no_cavity_is_an_error(square):
    import trimesh

    cube = trimesh.creation.box(extents=[1, 1, 1])
    with pytest.raises(MeshError, match="no distinct axis"):
        part_axis(part_from_arrays(cube.vertices, cube.faces, name="cube"))
    slab = trimesh.creation.box(extents=[6, 4, 6])
    with pytest.raises(MeshError, match="meets material at both ends"):
        find_cavity(part_from_arrays(slab.vertices, slab.faces, name="slab"))
