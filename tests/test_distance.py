"""pipeline.distance: the nearest-triangle distance of a point against every triangle's."""

import numpy as np
import pytest
import trimesh

from pipeline.distance import point_mesh_distance, point_triangle_distance


@pytest.mark.parametrize("mesh", [trimesh.creation.icosphere(2),
                                  trimesh.creation.box([10.0, 0.05, 0.05]),  # long slivers: boxes far apart
                                  trimesh.creation.cylinder(1.0, 8.0, sections=72)])
def test_the_pruned_nearest_distance_is_the_minimum_over_all_triangles(mesh):
    """point_mesh_distance skips the triangles whose boxes are farther than a bound; the
    distances are the brute-force minimum over every triangle, for points all around the mesh,
    on its vertices (0) and a hair off its faces."""
    rng = np.random.default_rng(1)
    tri = np.asarray(mesh.triangles)
    lo, hi = mesh.bounds
    span = hi - lo
    on = mesh.vertices[:50]
    off = mesh.triangles_center[:50] + 1e-7 * mesh.face_normals[:50]
    P = np.vstack([rng.uniform(lo - 0.3 * span, hi + 0.3 * span, (800, 3)), on, off])
    got = point_mesh_distance(P, tri, chunk=20_000)  # several steps
    ref = point_triangle_distance(P[:, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]).min(axis=1)
    assert np.array_equal(got, ref)
    assert np.all(got[800:800 + len(on)] == 0.0) and np.allclose(got[800 + len(on):], 1e-7, rtol=1e-6)
