import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import build_parts, build_trajectory, load_config
from pipeline.criticalpoints import critical_points, critical_points_sampled
from pipeline.errors import InputError
from pipeline.parts import MeshRepairWarning
from pipeline.trajectory import Pose, Trajectory

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def setup(name):
    config = load_config(CONFIGS / name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        ins, con = build_parts(config)
    return ins, con, build_trajectory(config, ins, con), config


def check_fcl(points, horizon):
    # python-fcl's mesh distance at each critical pose equals the smallest reported gap, up to the
    # idealisation of subdivided edges as straight feature edges (nanometres on the Factory meshes).
    for p in points:
        gaps = [q.gap for q in p.pairs]
        assert min(gaps) <= horizon * (1 + 1e-9)
        assert p.fcl_distance == pytest.approx(min(gaps), abs=1e-3 * horizon + 1e-12)


def test_square_peg_entry_and_seated():
    ins, con, traj, _ = setup("square_peg.yaml")
    h = 1e-9
    points = critical_points(ins, con, traj, h)
    # Entry: the base (0.8 mm above the rim at s = 0, 3.8 mm of travel) reaches the rim.
    assert points[0].s == pytest.approx(0.8 / 3.8, abs=1e-6)
    # Seated: the base reaches the floor at the end of the path (within the horizon's travel).
    assert points[-1].s == pytest.approx(1.0, abs=2 * h / traj.length)
    # In between only the transient rim contacts leaving again, within 2 h of travel of the entry.
    for p in points[1:-1]:
        assert (p.s - points[0].s) * traj.length <= 2 * h * (1 + 1e-6) and not p.entering
    base = set(np.flatnonzero(np.isclose(ins.vertices[:, 1], -0.004)))
    entering_vertices = {p.insertor for p in points[0].entering if p.kind == "vertex-face"}
    assert entering_vertices == base  # all four base corners arrive at the rim together
    kinds = {p.kind for p in points[0].entering}
    assert kinds == {"vertex-face", "face-vertex", "edge-edge"}
    check_fcl(points, h)


def test_agh_square_entry_and_exit_match_the_clearance():
    ins, con, traj, config = setup("agh_square.yaml")
    h = config.contact_horizon
    points = critical_points(ins, con, traj, h)
    c = (0.028991 - 0.028284) / 2  # lateral gap between the peg's corner and the hole's walls
    vertical = np.sqrt(h**2 - c**2)  # height at which a corner comes within h of the rim
    # The leading end starts 10 mm above the 25 mm top face; 60 mm of travel.
    entry = (0.010 - vertical) / 0.060
    exit_ = (0.060 - vertical) / 0.060  # the leading end reaching the bottom face's rim
    assert points[0].s_range[0] == pytest.approx(entry, abs=2e-4)
    assert points[-1].s_range[0] == pytest.approx(exit_, abs=2e-4)
    check_fcl(points, h)


def test_factory_round_peg_chamfer_reaches_the_rim():
    ins, con, traj, config = setup("factory_round.yaml")
    h = config.contact_horizon
    with pytest.warns(MeshRepairWarning, match="zero-thickness fold"):  # the hole mesh's known defect
        points = critical_points(ins, con, traj, h)
    # The chamfer-cylinder ring (0.5 mm above the base, radius 3.993 mm) comes within h of the
    # rim (radius 4.05 mm) when it is sqrt(h^2 - 0.057^2) above it: base at 8.992 - 0.5 + that.
    gap = 0.0040494 - 0.003993
    expected_base = 0.008992 - 0.0005 + np.sqrt(h**2 - gap**2)
    assert points[0].pose.translation[2] == pytest.approx(expected_base, abs=5e-6)
    # Then the chamfer leaves the rim's horizon once the ring is as far below the rim: from there on
    # only the cylinder faces the rim.
    assert len(points) == 2 and not points[1].entering
    assert points[1].pose.translation[2] == pytest.approx(0.008992 - 0.0005 - np.sqrt(h**2 - gap**2), abs=5e-6)
    check_fcl(points, h)


@pytest.mark.parametrize("name", ["square_peg.yaml", "agh_square.yaml", "agh_hexagonal.yaml"])
def test_sampling_and_bisection_agree_with_the_exact_intervals(name):
    ins, con, traj, config = setup(name)
    h = config.contact_horizon or 1e-6 * float(np.ptp(con.vertices, axis=0).max())
    exact = critical_points(ins, con, traj, h)
    sampled = critical_points_sampled(ins, con, traj, h)
    assert [round(p.s, 5) for p in exact] == [round(p.s, 5) for p in sampled]
    key = lambda pairs: {(q.kind, q.insertor, q.container) for q in pairs}  # noqa: E731
    for a, b in zip(exact, sampled):
        assert key(a.entering) == key(b.entering) and key(a.leaving) == key(b.leaving)


def test_a_rotating_trajectory_by_sampling():
    ins, con, traj, _ = setup("agh_square.yaml")
    from scipy.spatial.transform import Rotation

    # A 0.5 degree twist on the way in moves the corners 0.12 mm, inside the 0.354 mm clearance.
    turn = Rotation.from_rotvec([0.0, 0.0, np.radians(0.5)]).as_matrix()
    rotating = Trajectory(traj.start, Pose(turn, traj.goal.translation))
    h = 5e-4
    points = critical_points_sampled(ins, con, rotating, h)
    assert points and points[0].entering
    check_fcl(points, h)


def test_bad_arguments():
    ins, con, traj, _ = setup("square_peg.yaml")
    with pytest.raises(InputError, match="horizon must be a positive"):
        critical_points(ins, con, traj, 0.0)
    turning = Trajectory(traj.start, Pose(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
                                          traj.goal.translation))
    with pytest.raises(InputError, match="rotation-free"):
        critical_points(ins, con, turning, 1e-9)


def test_a_group_of_events_spans_at_most_the_merge_distance():
    """Events closer than the merge distance are one critical point, but a run of them spaced
    under it is not one group of any length (reported at its last event, the run's first
    states would be out of the box's reach): each group spans at most the merge distance from
    its first event, and consecutive groups are further apart than it from that event."""
    from pipeline.criticalpoints import _group_events

    events = [0.4 * k for k in range(10)]  # 0.4 apart, 3.6 in all
    groups = _group_events(events, lambda a, b: b - a, 1.0)
    assert np.allclose([g[0] for g in groups], [0.0, 1.2, 2.4, 3.6])
    assert all(g[-1] - g[0] <= 1.0 for g in groups)
    assert sum(len(g) for g in groups) == len(events)
    assert all(b[0] - a[0] > 1.0 for a, b in zip(groups, groups[1:]))
    assert _group_events([0.0, 0.3, 0.9], lambda a, b: b - a, 1.0) == [[0.0, 0.3, 0.9]]  # within: one point
