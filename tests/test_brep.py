"""STEP input (pipeline.brep, the pipeline[cad] extra): exact surfaces, tessellation, bad files.

The parts are made here with build123d, so every expected value (radii, angles, areas, volumes)
is the construction's, not the reader's; the mesh-side fits of pipeline.surfaces are an
independent check of the tessellation.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("build123d")

from build123d import Align, Axis, Box, Compound, Cylinder, Pos, Shell, chamfer, export_step  # noqa: E402

from pipeline.brep import read_step  # noqa: E402
from pipeline.config import build_parts, load_config  # noqa: E402
from pipeline.errors import ConfigError, MeshError  # noqa: E402
from pipeline.parts import extract_features, load_part  # noqa: E402
from pipeline.surfaces import smooth_patches  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def chamfered_peg(radius=4.0, length=20.0, c=0.5):
    peg = Cylinder(radius, length, align=(Align.CENTER, Align.CENTER, Align.MIN))
    return chamfer(peg.edges().group_by(Axis.Z)[0], c)


@pytest.fixture(scope="module")
def peg_step(tmp_path_factory):
    path = tmp_path_factory.mktemp("step") / "peg.step"
    export_step(chamfered_peg(), str(path))
    return path


def test_exact_surfaces_of_a_chamfered_peg(peg_step):
    solid = read_step(peg_step)
    kinds = sorted(s.kind for s in solid.surfaces)
    assert kinds == ["cone", "cylinder", "plane", "plane"]
    cyl = next(s for s in solid.surfaces if s.kind == "cylinder")
    cone = next(s for s in solid.surfaces if s.kind == "cone")
    assert cyl.radius == pytest.approx(4e-3, rel=1e-12)
    assert abs(abs(cyl.axis @ [0, 0, 1]) - 1) < 1e-12
    assert cyl.area == pytest.approx(2 * np.pi * 4e-3 * 19.5e-3, rel=1e-9)
    assert cone.half_angle == pytest.approx(np.pi / 4, rel=1e-12)
    # The apex of the tip's cone: 3.5 mm below the tip (z = 0), on the axis.
    assert np.allclose(cone.point, [0, 0, -3.5e-3], atol=1e-12)
    planes = [s for s in solid.surfaces if s.kind == "plane"]
    assert sorted(round(float(p.axis[2])) for p in planes) == [-1, 1]  # outward normals: tip down, top up


def test_tessellation_keeps_to_its_deflection(peg_step):
    for deflection in (2e-5, 2e-6):
        part = load_part(peg_step, None, deflection=deflection)
        assert part.deflection == deflection and len(part.surfaces) == 4
        # Every vertex on the exact surfaces; every facet centroid within the deflection of them.
        r = np.linalg.norm(part.vertices[:, :2], axis=1)
        z = part.vertices[:, 2]
        side = z > 0.5e-3 + 1e-9
        assert np.abs(r[side] - 4e-3).max() < 1e-9
        centres = part.vertices[part.faces].mean(axis=1)
        rc, zc = np.linalg.norm(centres[:, :2], axis=1), centres[:, 2]
        wall = (zc > 0.5e-3 + 1e-7) & (zc < 20e-3 - 1e-7) & (rc > 3.9e-3)
        assert wall.sum() > 10
        edges = np.concatenate([(part.vertices[part.faces[:, i]] + part.vertices[part.faces[:, (i + 1) % 3]]) / 2
                                for i in range(3)])
        on_wall = (edges[:, 2] > 0.5e-3 + 1e-7) & (edges[:, 2] < 20e-3 - 1e-7)
        deviation = 4e-3 - np.linalg.norm(edges[on_wall, :2], axis=1)
        assert deviation.max() <= deflection and (4e-3 - rc[wall]).max() <= deflection
        mesh = part.trimesh()
        assert mesh.is_watertight
        exact = np.pi * 16 * 19.5 + np.pi / 3 * 0.5 * (16 + 4 * 3.5 + 3.5 ** 2)  # mm^3: cylinder + frustum
        assert mesh.volume * 1e9 == pytest.approx(exact, rel=40 * deflection / 4e-3)


def test_mesh_fits_recover_the_exact_surfaces(peg_step):
    """pipeline.surfaces, from the tessellation only, against the B-rep's own surfaces."""
    part = load_part(peg_step, None, deflection=2e-6)
    patches = {p.kind: p for p in smooth_patches(part)}
    assert set(patches) == {"plane", "cylinder", "cone"}
    assert patches["cylinder"].radius == pytest.approx(4e-3, abs=1e-9)
    assert patches["cone"].half_angle == pytest.approx(np.pi / 4, abs=1e-6)
    assert np.allclose(patches["cone"].point, [0, 0, -3.5e-3], atol=1e-8)


def test_bad_step_files_get_clear_errors(tmp_path):
    two = tmp_path / "two.step"
    export_step(Compound([Box(1, 1, 1), Pos(3, 0, 0) * Box(1, 1, 1)]), str(two))
    with pytest.raises(MeshError, match=r"two.step: holds 2 solids"):
        load_part(two, None)
    peg = chamfered_peg()
    open_shell = tmp_path / "open.step"
    export_step(Shell(peg.faces()[:-1]), str(open_shell))
    with pytest.raises(MeshError, match=r"open.step: holds no solid.*open shell"):
        load_part(open_shell, None)
    garbage = tmp_path / "garbage.step"
    garbage.write_text("ISO-10303-21;\nnot a step file\n")
    with pytest.raises(MeshError, match="garbage.step"):
        load_part(garbage, None)
    good = tmp_path / "peg.step"
    export_step(peg, str(good))
    from pipeline.errors import InputError

    with pytest.raises(InputError, match=r"peg.step: a STEP file carries its own length unit"):
        load_part(good, "m")


def _config(tmp_path, text):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


def test_configured_step_parts_and_their_bad_fields(tmp_path):
    export_step(chamfered_peg(), str(tmp_path / "peg.step"))
    block = Box(20, 20, 15, align=(Align.CENTER, Align.CENTER, Align.MAX)) - \
        Pos(0, 0, -10) * Cylinder(4.05, 10, align=(Align.CENTER, Align.CENTER, Align.MIN))
    export_step(block, str(tmp_path / "block.step"))
    good = ("insertor: {mesh: peg.step, tessellation: 1.0e-5}\ncontainer: {mesh: block.step}\n"
            "trajectory: {mode: auto}\n")
    config = load_config(_config(tmp_path, good))
    assert config.insertor.unit == "mm" and config.insertor.tessellation == 1e-5
    ins, con = build_parts(config)
    assert ins.deflection == 1e-5 and con.deflection == pytest.approx(1e-4 * 20e-3)
    assert len(extract_features(con).face_normals) > 10
    with pytest.raises(ConfigError, match=r"insertor.unit: a STEP file carries its own length unit"):
        load_config(_config(tmp_path, good.replace("tessellation: 1.0e-5", "unit: m")))
    with pytest.raises(ConfigError, match=r"insertor.tessellation \(metres.*must be positive"):
        load_config(_config(tmp_path, good.replace("1.0e-5", "-1.0")))
    (tmp_path / "peg.stl").write_bytes(b"")
    with pytest.raises(ConfigError, match=r"insertor.tessellation applies to STEP files only"):
        load_config(_config(tmp_path, good.replace("peg.step,", "peg.stl, unit: mm,")))
    # A tessellation coarser than the clearance it is meant to resolve.
    coarse = good + "contacts: {clearance: 5.0e-6}\n"
    with pytest.raises(ConfigError, match=r"insertor.tessellation: .*not below the clearance"):
        build_parts(load_config(_config(tmp_path, coarse)))


def test_cli_inspect_of_a_step_file(peg_step):
    out = subprocess.run([sys.executable, "-m", "pipeline.cli", "inspect", str(peg_step), "--tessellation", "1e-5"],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "STEP B-rep: 4 faces" in out.stdout and "exact cylinder r = 4 mm" in out.stdout
    assert "half-angle 45 deg" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "pipeline.cli", "inspect", str(ROOT / "meshes/square_peg/square_peg.stl"),
                          "--tessellation", "1e-5"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "STEP files only" in bad.stderr


def _exact_distance(x, pts):
    """Distance (m) of points (n, 3) from an ExactSurface (plane, cylinder, cone, torus)."""
    a = None if x.axis is None else np.asarray(x.axis) / np.linalg.norm(x.axis)
    d = pts - x.point
    if x.kind == "plane":
        return np.abs(d @ a)
    z = d @ a
    rho = np.linalg.norm(d - np.outer(z, a), axis=1)
    if x.kind == "cylinder":
        return np.abs(rho - x.radius)
    if x.kind == "cone":  # apex at point: rho = |z| tan(half)
        return np.abs(rho * np.cos(x.half_angle) - np.abs(z) * np.sin(x.half_angle))
    if x.kind == "torus":
        return np.abs(np.hypot(rho - x.radius, z) - x.minor_radius)
    raise AssertionError(x.kind)


def test_every_triangle_knows_its_face_and_lies_on_it():
    """The filleted peg's and the hole block's triangles each carry their B-rep face, and their
    vertices lie on that face's exact surface (within the tessellation's deflection)."""
    for name in ("round_peg_fillet.step", "round_hole_block.step"):
        part = load_part(ROOT / "meshes" / "round_peg" / name, None, deflection=2e-6)
        owner = part.triangle_surface
        assert owner is not None and owner.shape == (part.faces.shape[0],) and (owner >= 0).all()
        for k, x in enumerate(part.surfaces):
            ids = np.unique(part.faces[owner == k])
            assert ids.size, (name, k)
            assert _exact_distance(x, part.vertices[ids]).max() < 1e-9, (name, x.kind)


def test_a_filleted_peg_is_a_profile_with_one_arc():
    """The fillet (a torus: tube 0.5 mm, centre circle 3.5 mm, 0.5 mm above the tip) tangent to the
    cylinder and the tip's face: read from the B-rep's faces (no crease separates them on the mesh) as
    chords of its meridian arc whose ends lie on the exact arc, no farther inside it than
    ARC_SAGITTA, all of them one element with its circles, the arc's ends where the tip's face
    and the cylinder begin."""
    from pipeline.contacts.revolution import ARC_SAGITTA, profile

    part = load_part(ROOT / "meshes" / "round_peg" / "round_peg_fillet.step", None, deflection=2e-6)
    from pipeline.surfaces import brep_patches

    assert sorted(p.kind for p in brep_patches(part)) == ["cylinder", "plane", "plane", "torus"]
    prof = profile(part)
    arc = [j for j, k in enumerate(prof.kinds) if k == "torus"]
    assert len(arc) >= 10 and len({int(prof.segment_element[j]) for j in arc}) == 1
    element = int(prof.segment_element[arc[0]])
    centre, r = np.array([3.5e-3, 0.5e-3]), 0.5e-3
    ends = prof.segments[arc].reshape(-1, 2)
    assert np.abs(np.linalg.norm(ends - centre, axis=1) - r).max() < 1e-9
    mids = prof.segments[arc].mean(axis=1)
    inside = r - np.linalg.norm(mids - centre, axis=1)
    assert (inside > 0).all() and inside.max() <= ARC_SAGITTA * (1 + 1e-9)
    assert prof.sagitta == pytest.approx(inside.max())
    on_arc = [c for c in range(len(prof.circles)) if prof.circle_element[c] == element]
    assert len(on_arc) == len(arc) + 1  # the chords' ends, the two tangent ones included
    pts = {tuple(np.round(prof.circles[c] * 1e6).astype(int)) for c in on_arc}
    assert (3500, 0) in pts and (4000, 500) in pts
    # The only other circle is the top rim.
    others = [c for c in range(len(prof.circles)) if c not in on_arc]
    assert len(others) == 1 and np.allclose(prof.circles[others[0]], [4e-3, 20e-3], atol=1e-9)
