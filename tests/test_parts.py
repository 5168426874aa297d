import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError, MeshError
from pipeline.parts import MeshRepairWarning, extract_features, load_part, part_from_arrays

MESHES = Path(__file__).resolve().parent.parent / "meshes" / "third_party"
AGH = MESHES / "agh_scene_props"
FACTORY = MESHES / "isaacgymenvs_factory"


def load_quiet(path, unit):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        return load_part(path, unit)


def box(lo=(0, 0, 0), hi=(1, 1, 1)):
    import trimesh

    b = trimesh.creation.box(bounds=[lo, hi])
    return np.asarray(b.vertices), np.asarray(b.faces)


def euler(f):
    """V - E + F of the feature graph, minus the faces' inner boundary loops (face holes)."""
    return f.counts["vertices"] - f.counts["edges"] + f.counts["faces"]


@pytest.mark.parametrize("name, faces, edges, vertices, concave", [
    ("4gon_peg.stl", 6, 12, 8, 0),
    ("4gon_box_t5mm.stl", 10, 24, 16, 4),
    ("6gon_peg.stl", 8, 18, 12, 0),
    ("6gon_box_t5mm.stl", 12, 30, 20, 6),
])
def test_agh_polyhedra(name, faces, edges, vertices, concave):
    part = load_quiet(AGH / name, "mm")
    f = extract_features(part)
    assert f.counts == {"faces": faces, "edges": edges, "vertices": vertices}
    assert int((~f.edge_convex).sum()) == concave  # the hole's vertical edges are concave
    np.testing.assert_allclose(np.linalg.norm(f.face_normals, axis=1), 1.0)
    # Every face's vertices lie on its plane, and the normal points out of the solid.
    for i in range(faces):
        tris = part.faces[f.triangle_face == i]
        np.testing.assert_allclose(part.vertices[tris] @ f.face_normals[i], f.face_offsets[i], atol=1e-9)
    assert euler(f) == 2  # genus 0 pegs; the boxes have genus 1 and two annular faces: 2 - 2 + 2
    # Every vertex of these polyhedra has three edges and three faces; an edge's faces meet at its ends.
    for i in range(vertices):
        assert f.incident_edges(i).size == 3 and f.incident_faces(i).size == 3
        for e in f.incident_edges(i):
            assert set(f.edge_faces[e]) <= set(f.incident_faces(i))


def test_units_are_converted_to_metres():
    peg = load_quiet(AGH / "4gon_peg.stl", "mm")
    np.testing.assert_allclose(np.ptp(peg.vertices, axis=0), [0.028284, 0.028284, 0.1], atol=1e-6)
    with pytest.raises(InputError, match="unit must be one of m, mm; got 'inch'"):
        load_part(AGH / "4gon_peg.stl", "inch")


def test_vertices_split_by_normal_are_merged_with_a_warning():
    with pytest.warns(MeshRepairWarning, match=r"4gon_peg.stl: merged 28 duplicate vertices"):
        part = load_part(AGH / "4gon_peg.stl", "mm")
    assert part.vertices.shape == (8, 3) and "merged 28 duplicate vertices by position" in part.repairs


def test_factory_round_peg_144_sided_with_chamfers():
    f = extract_features(load_quiet(FACTORY / "factory_round_peg_8mm_loose.obj", "m"))
    # 144 sides + 2 x 144 chamfer facets + 2 end caps; four rings of 144 vertices.
    assert f.counts == {"faces": 434, "edges": 1008, "vertices": 576}
    assert f.edge_convex.all() and euler(f) == 2
    # Dihedral angles: 2.5 degrees between side facets, 2.5 cos(45) between chamfer facets (their
    # normals are tilted by 45 degrees), 45 degrees where a chamfer meets a side or a cap.
    expected = np.array([360 / 144, 360 / 144 * np.cos(np.radians(45)), 45.0])
    angles = np.degrees(f.edge_angles)
    nearest = np.abs(angles[:, None] - expected[None, :]).min(axis=1)
    assert nearest.max() < 0.05
    counts = np.bincount(np.abs(angles[:, None] - expected[None, :]).argmin(axis=1), minlength=3)
    assert counts.tolist() == [144, 288, 576]


@pytest.mark.parametrize("name", ["factory_rectangular_peg_8mm_loose_subdiv_3x.obj",
                                  "factory_rectangular_hole_8mm_subdiv_3x.obj"])
def test_subdivided_edges_are_merged_into_straight_feature_edges(name):
    f = extract_features(load_quiet(FACTORY / name, "m"))
    assert f.counts == {"faces": 10, "edges": 24, "vertices": 16}


def test_t_junction_cracks_are_welded():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        part = load_part(FACTORY / "factory_round_hole_8mm_subdiv_3x.obj", "m")
    messages = [str(w.message) for w in caught if issubclass(w.category, MeshRepairWarning)]
    assert any("welded T-junction cracks by splitting 4 triangles" in m for m in messages), messages
    assert part.trimesh().is_watertight
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        f = extract_features(part)
    horizontal = np.abs(f.face_normals[:, 2]) < 1e-3
    assert horizontal.sum() == 144 + 4  # the hole's walls and the block's sides
    # Known defect of the source mesh: 26 downward triangles in the top face's plane (a fold),
    # which stay one extra face until fold removal exists; extract_features warns about it.
    assert f.counts["faces"] == 151
    with pytest.warns(MeshRepairWarning, match="1 zero-thickness fold"):
        extract_features(part)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshRepairWarning)  # no false alarm on a clean mesh
        extract_features(load_quiet(AGH / "4gon_box_t5mm.stl", "mm"))


def test_bad_meshes_get_clear_errors(tmp_path):
    with pytest.raises(MeshError, match=r"nope.stl: no such file"):
        load_part(tmp_path / "nope.stl", "mm")
    with pytest.raises(MeshError, match=r"unsupported format .iges"):
        load_part(tmp_path / "part.iges", "mm")
    with pytest.raises(MeshError, match=r"part.step: no such file"):
        load_part(tmp_path / "part.step", "mm")
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01not a mesh")
    with pytest.raises(MeshError, match="garbage.stl"):
        load_part(garbage, "mm")
    V, F = box()
    with pytest.raises(MeshError, match=r"open.*not closed \(\d+ open edges"):
        part_from_arrays(V, F[:-1], source="open")
    V2, F2 = box((3, 3, 3), (4, 4, 4))
    with pytest.raises(MeshError, match="2 separate bodies"):
        part_from_arrays(np.vstack([V, V2]), np.vstack([F, F2 + len(V)]), source="two")
    with pytest.raises(MeshError, match="non-finite"):
        part_from_arrays(np.where(V == 1, np.nan, V), F, source="nan")


def test_inverted_and_degenerate_meshes_are_repaired():
    V, F = box()
    with pytest.warns(MeshRepairWarning, match="flipped the mesh"):
        part = part_from_arrays(V, F[:, ::-1], source="inverted")
    assert part.trimesh().volume == pytest.approx(1.0)
    F_deg = np.vstack([F, [[0, 0, 1]]])
    with pytest.warns(MeshRepairWarning, match="removed 1 degenerate faces"):
        part = part_from_arrays(V, F_deg, source="degenerate")
    assert part.faces.shape[0] == 12


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".off", ".glb"])
def test_every_supported_format_loads_to_the_same_features(tmp_path, suffix):
    import trimesh

    source = load_quiet(AGH / "6gon_box_t5mm.stl", "mm")
    path = tmp_path / f"box{suffix}"
    trimesh.Trimesh(source.vertices * 1e3, source.faces, process=False).export(path)
    part = load_quiet(path, "mm")
    assert extract_features(part).counts == {"faces": 12, "edges": 30, "vertices": 20}
    np.testing.assert_allclose(part.trimesh().volume, source.trimesh().volume, rtol=1e-6)


def test_fine_sphere_keeps_its_faces_planar():
    """A 20,480-triangle sphere: neighbouring triangles are each within the planar tolerance of
    one plane, their chain is not. Before, the coplanar merge joined them transitively (at
    327,680 triangles into one face with no edges). Every face must be planar (checked by SVD
    of its vertices, independently of the extraction)."""
    import trimesh

    from pipeline.parts import extract_features, part_from_arrays

    mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.01)
    part = part_from_arrays(mesh.vertices, mesh.faces)
    f = extract_features(part)
    assert len(f.face_normals) > 10_000 and len(f.edges) > 10_000
    tri = part.vertices[part.faces]
    size = float(np.ptp(part.vertices, axis=0).max())
    worst = 0.0
    for face in range(0, len(f.face_normals), 97):  # a sample of faces
        pts = tri[f.triangle_face == face].reshape(-1, 3)
        worst = max(worst, np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)[-1] / np.sqrt(len(pts)))
    assert worst <= 1e-4 * size


def test_features_that_cannot_make_a_solid_are_an_error(monkeypatch):
    """A mesh whose features collapse (here: every triangle forced into one face) is refused,
    never returned as a part with no edges."""
    import trimesh

    import pipeline.parts as parts

    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.01)
    part = parts.part_from_arrays(mesh.vertices, mesh.faces)
    monkeypatch.setattr(parts, "_merge_touching_coplanar", lambda mesh, tri_face, *a: np.zeros_like(tri_face))
    with pytest.raises(MeshError, match="feature extraction found 1 planar faces and 0 sharp edges"):
        parts.extract_features(part)
