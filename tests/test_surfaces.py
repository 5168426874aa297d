"""Smooth surface patches and their primitives (pipeline.surfaces), on generated tessellations."""

import numpy as np
import pytest
import trimesh

from pipeline.parts import part_from_arrays
from pipeline.surfaces import smooth_patches

pytestmark = pytest.mark.filterwarnings("ignore::pipeline.parts.MeshRepairWarning")


def _part(mesh):
    return part_from_arrays(mesh.vertices, mesh.faces)


@pytest.mark.parametrize("sides", [36, 72, 144, 288])
def test_tessellated_cylinder_is_one_cylinder_at_every_side_count(sides):
    part = _part(trimesh.creation.cylinder(radius=0.004, height=0.02, sections=sides))
    patches = smooth_patches(part)
    kinds = sorted(p.kind for p in patches)
    assert kinds == ["cylinder", "plane", "plane"]
    cyl = next(p for p in patches if p.kind == "cylinder")
    assert cyl.radius == pytest.approx(0.004, rel=1e-9)  # the vertices are on the exact surface
    assert abs(cyl.axis @ [0, 0, 1]) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(cyl.point[:2]) < 1e-12
    assert len(cyl.triangles) == 2 * sides


def test_prisms_stay_prisms():
    for sides in (6, 8, 12):
        part = _part(trimesh.creation.cylinder(radius=0.004, height=0.02, sections=sides))
        patches = smooth_patches(part)
        assert [p.kind for p in patches].count("plane") == sides + 2 and len(patches) == sides + 2


def test_cone_and_annulus():
    cone = smooth_patches(_part(trimesh.creation.cone(radius=0.004, height=0.003, sections=96)))
    c = next(p for p in cone if p.kind == "cone")
    assert c.half_angle == pytest.approx(np.arctan2(0.004, 0.003), abs=1e-9)
    assert c.point == pytest.approx([0, 0, 0.003], abs=1e-12)  # the apex
    ring = smooth_patches(_part(trimesh.creation.annulus(r_min=0.002, r_max=0.004, height=0.01, sections=72)))
    radii = sorted(p.radius for p in ring if p.kind == "cylinder")
    assert radii == pytest.approx([0.002, 0.004], rel=1e-9)


def test_chamfered_peg_patches_against_its_own_vertices():
    """A peg with 45 degree chamfers at both ends (a revolved profile): one cylinder, two cones,
    two planes; the radius equals the side vertices' distance from the axis, measured directly."""
    profile = np.array([[0.0, 0.0], [0.0035, 0.0], [0.004, 0.0005], [0.004, 0.0195], [0.0035, 0.02], [0.0, 0.02]])
    mesh = trimesh.creation.revolve(profile, sections=144)
    patches = smooth_patches(_part(mesh))
    kinds = sorted(p.kind for p in patches)
    assert kinds == ["cone", "cone", "cylinder", "plane", "plane"]
    cyl = next(p for p in patches if p.kind == "cylinder")
    v = np.asarray(mesh.vertices)
    side = v[(v[:, 2] > 0.0004) & (v[:, 2] < 0.0196)]
    assert cyl.radius == pytest.approx(np.linalg.norm(side[:, :2], axis=1).mean(), rel=1e-9)
    for p in patches:
        if p.kind == "cone":
            assert np.degrees(p.half_angle) == pytest.approx(45.0, abs=1e-6)


def test_patch_that_fits_no_primitive_keeps_its_facets_and_says_so():
    mesh = trimesh.creation.cylinder(radius=0.004, height=0.02, sections=72)
    v = np.asarray(mesh.vertices).copy()
    rim = np.linalg.norm(v[:, :2], axis=1) > 1e-9  # the rim vertices (the caps stay planar)
    rng = np.random.default_rng(3)
    v[rim, :2] *= 1 + 0.01 * rng.standard_normal((int(rim.sum()), 1))  # a bumpy wall: 1 % of the radius
    patches = smooth_patches(part_from_arrays(v, mesh.faces))
    bumpy = [p for p in patches if p.kind == "facets"]
    assert bumpy and "no plane, cylinder or cone within the tolerance" in bumpy[0].describe()
    assert bumpy[0].residual > 1e-4 * 0.02  # what the fit missed by, above the tolerance
