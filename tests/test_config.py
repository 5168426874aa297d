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
