"""Parts from CAD meshes: loading, validation and repair, and their polyhedral features.

A *part* is a closed, consistently oriented triangle mesh of one solid, in metres (the internal
length unit), in the part's own frame. :func:`load_part` reads STL, OBJ, PLY, OFF or GLB with
trimesh, converts the declared unit, merges vertices by position (exporters often split them by
normal), and validates: degenerate faces, T-junction cracks (welded), winding consistency and
outward orientation (fixed), watertightness and the number of bodies (checked). Every repair is
reported in a :class:`MeshRepairWarning` that names the file; a mesh that cannot be used raises
:class:`~pipeline.errors.MeshError` naming the file and the problem.

:func:`extract_features` turns the mesh into the features point contacts are made of:
planar polygon faces (coplanar adjacent triangles merged, with outward unit normal and boundary
edges), sharp edges (between two different polygon faces, with both faces, convexity and
dihedral angle) and vertices (endpoints of sharp edges). Everything is vectorised over triangles
and edges, so a tessellated curved surface (a 144-sided peg) costs no Python loop per triangle.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .errors import InputError, MeshError

__all__ = ["UNITS", "MeshRepairWarning", "Part", "Features", "load_part", "part_from_arrays", "extract_features",
           "translated"]

#: Length units a mesh file may declare, as metres per unit.
UNITS = {"m": 1.0, "mm": 1e-3}

#: Readable file endings.
FORMATS = (".stl", ".obj", ".ply", ".off", ".glb")


class MeshRepairWarning(UserWarning):
    """A mesh was changed on loading (the message says how)."""


@dataclass(frozen=True, eq=False)
class Part:
    """A validated solid.

    Attributes
    ----------
    name : str
    source : str
        The file it came from ("" when built from arrays).
    vertices : ndarray, shape (n, 3)
        Positions in metres, in the part frame.
    faces : ndarray of int, shape (t, 3)
        Triangles, counter-clockwise seen from outside (outward normals).
    repairs : tuple of str
        What loading changed.
    surfaces : tuple of pipeline.brep.ExactSurface
        The exact surfaces of a part read from STEP, one per B-rep face (empty for meshes).
    deflection : float or None
        Metres: a STEP part's tessellation deflection (None for meshes).
    triangle_surface : ndarray of int, shape (t,), or None
        A STEP part's: per triangle, the B-rep face (index into ``surfaces``) it tessellates
        (-1 where none is known); None for meshes.
    origin : ndarray, shape (3,), or None
        Where this part frame's origin lies in the file's own coordinates (metres), when the
        frame was moved from the file's (:func:`translated`); None when it is the file's.
    """

    name: str
    source: str
    vertices: np.ndarray
    faces: np.ndarray
    repairs: tuple = ()
    surfaces: tuple = ()
    deflection: float | None = None
    triangle_surface: np.ndarray | None = None
    origin: np.ndarray | None = None

    def trimesh(self):
        """The part as a ``trimesh.Trimesh`` (no further processing)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def translated(part: Part, origin) -> Part:
    """The same solid in a part frame whose origin is ``origin`` (metres, shape (3,), in the
    part's present frame; axes unchanged): vertices and exact surfaces less ``origin``, and
    ``Part.origin`` where that lies in the file's coordinates."""
    o = np.asarray(origin, dtype=float).reshape(3)
    surfaces = tuple(replace(f, point=None if f.point is None else np.asarray(f.point, dtype=float) - o)
                     for f in part.surfaces)
    before = np.zeros(3) if part.origin is None else np.asarray(part.origin, dtype=float)
    return replace(part, vertices=part.vertices - o, surfaces=surfaces, origin=before + o)


@dataclass(frozen=True, eq=False)
class Features:
    """Polyhedral features of a part, in the part frame (metres).

    Attributes
    ----------
    vertices : ndarray, shape (n, 3)
        The mesh vertices (features index into them).
    face_normals : ndarray, shape (F, 3)
        Outward unit normal of each polygon face.
    face_offsets : ndarray, shape (F,)
        ``face_normals[i] . x = face_offsets[i]`` on face i.
    face_areas : ndarray, shape (F,)
    triangle_face : ndarray of int, shape (t,)
        Polygon face of each mesh triangle.
    face_boundaries : tuple of ndarray, shape (b_i, 2)
        Vertex-index pairs of each face's boundary edges, oriented counter-clockwise seen from
        outside (a face with a hole has an outer and an inner loop among them).
    edges : ndarray of int, shape (E, 2)
        Sharp edges as vertex-index pairs.
    edge_faces : ndarray of int, shape (E, 2)
        The two polygon faces meeting at each edge.
    edge_convex : ndarray of bool, shape (E,)
        True where the solid is convex across the edge.
    edge_angles : ndarray, shape (E,)
        Angle between the two face normals, radians (0 would be flat).
    feature_vertices : ndarray of int, shape (V,)
        Vertices that are endpoints of sharp edges.
    vertex_edge_ptr, vertex_edges : ndarray of int, shapes (V + 1,) and (2E,)
        Incident sharp edges of feature vertex ``feature_vertices[i]``:
        ``vertex_edges[vertex_edge_ptr[i]:vertex_edge_ptr[i + 1]]`` (compressed rows).
    vertex_face_ptr, vertex_faces : ndarray of int
        Incident polygon faces of each feature vertex, in the same layout.
    """

    vertices: np.ndarray
    face_normals: np.ndarray
    face_offsets: np.ndarray
    face_areas: np.ndarray
    triangle_face: np.ndarray
    face_boundaries: tuple
    edges: np.ndarray
    edge_faces: np.ndarray
    edge_convex: np.ndarray
    edge_angles: np.ndarray
    feature_vertices: np.ndarray
    vertex_edge_ptr: np.ndarray
    vertex_edges: np.ndarray
    vertex_face_ptr: np.ndarray
    vertex_faces: np.ndarray

    def incident_edges(self, i: int) -> np.ndarray:
        """Sharp edges (indices into ``edges``) at feature vertex ``i``."""
        return self.vertex_edges[self.vertex_edge_ptr[i]:self.vertex_edge_ptr[i + 1]]

    def incident_faces(self, i: int) -> np.ndarray:
        """Polygon faces at feature vertex ``i``."""
        return self.vertex_faces[self.vertex_face_ptr[i]:self.vertex_face_ptr[i + 1]]

    @property
    def counts(self) -> dict:
        """``{"faces": F, "edges": E, "vertices": V}``."""
        return {"faces": int(self.face_normals.shape[0]), "edges": int(self.edges.shape[0]),
                "vertices": int(self.feature_vertices.shape[0])}


def _warn(repairs: list, source: str, text: str) -> None:
    repairs.append(text)
    warnings.warn(f"{source}: {text}", MeshRepairWarning, stacklevel=3)


def _unique_ints(x: np.ndarray) -> np.ndarray:
    """Sorted distinct values of an integer array (a sort and a mask: numpy's hash-based
    ``unique`` was four times slower on a third of a million triangles)."""
    x = np.sort(np.asarray(x).reshape(-1))
    return x[np.r_[True, x[1:] != x[:-1]]] if x.size else x


def _boundary_edges(faces: np.ndarray):
    """Directed edges that belong to one triangle only: (edges (b, 2), owning face (b,), slot (b,))."""
    directed = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1).reshape(-1, 2)
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    once = counts[inverse.reshape(-1)] == 1
    idx = np.flatnonzero(once)
    return directed[idx], idx // 3, idx % 3


def _weld_t_junctions(vertices: np.ndarray, faces: np.ndarray, tol: float, max_rounds: int = 20):
    """Split triangles whose boundary edge has another boundary vertex lying on it.

    A T-junction crack is an edge a-b of one triangle with the vertices of a finer neighbouring
    edge chain lying on it; splitting a-b at those vertices closes the crack. Returns the new faces
    and how many triangles were split.
    """
    split = 0
    for _ in range(max_rounds):
        edges, owner, slot = _boundary_edges(faces)
        if edges.shape[0] == 0:
            break
        bverts = np.unique(edges)
        a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
        ab = b - a
        length2 = np.einsum("ij,ij->i", ab, ab)
        P = vertices[bverts]
        t = np.einsum("ejk,ek->ej", P[None, :, :] - a[:, None, :], ab) / np.maximum(length2[:, None], 1e-300)
        foot = a[:, None, :] + t[:, :, None] * ab[:, None, :]
        dist = np.linalg.norm(P[None, :, :] - foot, axis=2)
        on = (dist <= tol) & (t > 1e-9) & (t < 1 - 1e-9)
        on &= bverts[None, :] != edges[:, :1]
        on &= bverts[None, :] != edges[:, 1:]
        hit = np.flatnonzero(on.any(axis=1))
        if hit.size == 0:
            break
        keep = np.ones(faces.shape[0], dtype=bool)
        new = []
        done = set()
        for e in hit:
            f = int(owner[e])
            if f in done:  # one split per triangle per round; the rest next round
                continue
            done.add(f)
            inner = bverts[on[e]][np.argsort(t[e, on[e]])]
            i, j = edges[e]
            c = faces[f][(slot[e] + 2) % 3]
            chain = [i, *inner.tolist(), j]
            new.extend([chain[q], chain[q + 1], c] for q in range(len(chain) - 1))
            keep[f] = False
            split += 1
        faces = np.vstack([faces[keep], np.array(new, dtype=faces.dtype)])
    return faces, split


SELF_CHECK_LIMIT = 500_000
"""Triangles: meshes up to this size are checked for self-intersection (larger ones are not,
and a MeshRepairWarning says so)."""


def self_intersections(vertices: np.ndarray, faces: np.ndarray, tol: float) -> np.ndarray:
    """Pairs of triangles that share no vertex and cross each other (an edge of one passing
    through the other's interior by more than ``tol``), shape (k, 2).

    Candidates from the triangles' bounding boxes (:func:`_box_pairs`, a uniform grid), then
    exact segment-triangle tests (Moller-Trumbore, strict interiors). Coplanar overlaps are not
    reported.
    """
    tri = vertices[faces]
    lo, hi = tri.min(axis=1) - tol, tri.max(axis=1) + tol
    i, j = _box_pairs(lo, hi)
    fi, fj = faces[i], faces[j]
    shared = (fi[:, :, None] == fj[:, None, :]).any(axis=(1, 2))
    i, j = i[~shared], j[~shared]
    if i.size == 0:
        return np.zeros((0, 2), dtype=int)
    hit = np.zeros(i.size, dtype=bool)
    for a, b in ((i, j), (j, i)):  # edges of a through triangles of b
        A, B = tri[a], tri[b]
        for k in range(3):
            p, q = A[:, k], A[:, (k + 1) % 3]
            hit |= _segment_crosses(p, q, B, tol)
    return np.stack([i[hit], j[hit]], axis=1)


def _box_pairs(lo: np.ndarray, hi: np.ndarray):
    """Index pairs ``i < j`` of overlapping boxes (shapes (n, 3)): boxes hashed into a uniform
    grid of twice the median box size; the few boxes spanning more than 4 cells along an axis are
    compared with every box directly. Linear in the number of boxes for a mesh of even triangles."""
    n = len(lo)
    ext = (hi - lo).max(axis=1)
    h = max(2.0 * float(np.median(ext)), 1e-300)
    a, b = np.floor(lo / h).astype(np.int64), np.floor(hi / h).astype(np.int64)
    span = b - a + 1
    big = np.flatnonzero(span.max(axis=1) > 4)
    small = np.setdiff1d(np.arange(n), big)
    pairs = []
    # Small boxes: every cell they touch (at most 4 x 4 x 4), pairs within a cell.
    cells_per = np.prod(span[small], axis=1)
    owner = np.repeat(small, cells_per)
    k = np.arange(owner.size) - np.repeat(np.cumsum(cells_per) - cells_per, cells_per)
    sp = span[owner]
    cell = a[owner] + np.stack([k % sp[:, 0], (k // sp[:, 0]) % sp[:, 1], k // (sp[:, 0] * sp[:, 1])], axis=1)
    cell = cell - cell.min(axis=0) if cell.size else cell
    dims = cell.max(axis=0) + 1 if cell.size else np.ones(3, dtype=np.int64)
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    size = np.diff(np.r_[start, owner.size])
    for m in np.unique(size[size > 1]):
        groups = owner[start[size == m][:, None] + np.arange(m)[None, :]]
        r, c = np.triu_indices(m, 1)
        pairs.append(np.stack([groups[:, r].ravel(), groups[:, c].ravel()], axis=1))
    # Big boxes against every box.
    for g in big:
        other = np.flatnonzero(np.all((lo[g] <= hi) & (lo <= hi[g]), axis=1))
        other = other[other != g]
        pairs.append(np.stack([np.full(other.size, g), other], axis=1))
    if not pairs:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    p = np.sort(np.concatenate(pairs), axis=1)
    code = np.sort(p[:, 0].astype(np.int64) * n + p[:, 1])
    code = code[np.r_[True, code[1:] != code[:-1]]]
    p = np.stack([code // n, code % n], axis=1)
    keep = np.all((lo[p[:, 0]] <= hi[p[:, 1]]) & (lo[p[:, 1]] <= hi[p[:, 0]]), axis=1)
    return p[keep, 0], p[keep, 1]


def _segment_crosses(p: np.ndarray, q: np.ndarray, tri: np.ndarray, tol: float) -> np.ndarray:
    """Whether segments p-q pass through the interiors of triangles ``tri`` (shapes (k, 3), (k, 3, 3))."""
    d = q - p
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    n = np.cross(e1, e2)
    area2 = np.linalg.norm(n, axis=1)
    length = np.linalg.norm(d, axis=1)
    ok = np.abs(det) > 1e-12 * area2 * np.maximum(length, 1e-300)  # not parallel
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - tri[:, 0]
    u = np.einsum("ij,ij->i", s, h) * inv
    qv = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, qv) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    # Strictly inside: margins of tol (metres) in the triangle's barycentric and the segment's terms.
    eps_t = tol / np.maximum(length, 1e-300)
    eps_b = tol * np.linalg.norm(np.stack([e1, e2], axis=1), axis=2).max(axis=1) / np.maximum(area2, 1e-300)
    return ok & (t > eps_t) & (t < 1 - eps_t) & (u > eps_b) & (v > eps_b) & (u + v < 1 - eps_b)


def _union(mesh, label: str):
    """The union of a mesh's closed bodies (manifold3d), one solid; MeshError when it is not."""
    import trimesh

    try:
        import manifold3d
    except ImportError as exc:
        from .errors import DependencyError

        raise DependencyError(f"{label}: the union of the part's bodies needs manifold3d: "
                              "pip install manifold3d (or pipeline[cad])") from exc
    total = None
    for body in mesh.split(only_watertight=False):
        if body.volume < 0:
            body.invert()
        m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.asarray(body.vertices, dtype=np.float32),
                                                tri_verts=np.asarray(body.faces, dtype=np.uint32)))
        total = m if total is None else total + m
    out = total.to_mesh()
    joined = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=False)
    joined.merge_vertices()
    if len(joined.split(only_watertight=False)) != 1:
        raise MeshError(f"{label}: the part's bodies do not touch, so their union is not one solid either")
    return joined


def part_from_arrays(vertices, faces, *, name: str = "part", source: str = "", unit: str = "m",
                     union: bool = False) -> Part:
    """Validate and repair a triangle mesh given as arrays (see :func:`load_part`)."""
    import trimesh

    label = source or name
    if unit not in UNITS:
        raise InputError(f"{label}: unit must be one of {', '.join(UNITS)}; got {unit!r}")
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] < 4:
        raise MeshError(f"{label}: a solid needs at least 4 vertices of 3 coordinates; got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] < 4:
        raise MeshError(f"{label}: a solid needs at least 4 triangles; got faces of shape {F.shape}")
    if not np.all(np.isfinite(V)):
        raise MeshError(f"{label}: the mesh has non-finite vertex coordinates")
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise MeshError(f"{label}: face indices out of range 0..{V.shape[0] - 1}")
    repairs: list = []
    V = V * UNITS[unit]
    size = float(np.ptp(V, axis=0).max())
    if size <= 0:
        raise MeshError(f"{label}: the mesh has no extent")
    mesh = trimesh.Trimesh(V, F, process=False)
    n_before = mesh.vertices.shape[0]
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    if mesh.vertices.shape[0] < n_before:
        _warn(repairs, label, f"merged {n_before - mesh.vertices.shape[0]} duplicate vertices by position")
    good = mesh.nondegenerate_faces(height=1e-9 * size)
    if not np.all(good):
        mesh.update_faces(good)
        mesh.remove_unreferenced_vertices()
        _warn(repairs, label, f"removed {int((~good).sum())} degenerate faces")
    if not mesh.is_watertight:
        faces, split = _weld_t_junctions(np.asarray(mesh.vertices), np.asarray(mesh.faces), 1e-7 * size)
        if split:
            mesh = trimesh.Trimesh(np.asarray(mesh.vertices), faces, process=False)
            _warn(repairs, label, f"welded T-junction cracks by splitting {split} triangles")
    centred = np.asarray(mesh.vertices) - np.asarray(mesh.vertices).mean(axis=0)
    thickness = float(np.linalg.svd(centred, compute_uv=False)[-1]) / np.sqrt(len(centred))
    if thickness <= 1e-9 * size:
        raise MeshError(f"{label}: the mesh is flat (all its vertices lie in one plane): a surface, not a solid")
    if not mesh.is_watertight:
        _, counts = np.unique(np.sort(np.asarray(mesh.edges), axis=1), axis=0, return_counts=True)
        open_edges, shared = int((counts == 1).sum()), int((counts > 2).sum())
        what = [f"{open_edges} open edges" if open_edges else "", f"{shared} edges shared by more than two "
                "triangles" if shared else ""]
        if not any(what):
            what = ["triangles whose edges do not pair up"]
        raise MeshError(f"{label}: the mesh is not closed ({', '.join(w for w in what if w)} remain after repair)")
    bodies = mesh.split(only_watertight=False)
    if len(bodies) != 1 and union:
        mesh = _union(mesh, label)
        _warn(repairs, label, f"joined its {len(bodies)} bodies into one solid (union)")
        bodies = [mesh]
    if len(bodies) != 1:
        raise MeshError(f"{label}: the mesh has {len(bodies)} separate bodies; a part must be one solid. If they "
                        "touch (a cap on its peg), set union: true in the part's entry of the configuration "
                        "to join them (manifold3d)")
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        _warn(repairs, label, "made the triangle winding consistent")
    if mesh.volume < 0:
        mesh.invert()
        _warn(repairs, label, "flipped the mesh so that normals point outwards")
    if not mesh.is_winding_consistent or mesh.volume <= 1e-12 * size**3:
        raise MeshError(f"{label}: the mesh does not enclose a volume (is it flat or self-intersecting?)")
    if len(mesh.faces) <= SELF_CHECK_LIMIT:
        crossing = self_intersections(np.asarray(mesh.vertices), np.asarray(mesh.faces), 1e-9 * size)
        if len(crossing):
            where = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[crossing[0, 0]]].mean(axis=0)
            raise MeshError(f"{label}: the mesh intersects itself ({len(crossing)} pairs of triangles cross, "
                            f"e.g. triangles {crossing[0, 0]} and {crossing[0, 1]} near "
                            f"{np.round(where / UNITS[unit], 4).tolist()} {unit}); repair it in the CAD tool")
    else:
        _warn(repairs, label, f"not checked for self-intersection ({len(mesh.faces)} triangles, more than "
                              f"{SELF_CHECK_LIMIT})")
    return Part(name, source, np.array(mesh.vertices, dtype=float), np.array(mesh.faces, dtype=np.int64), tuple(repairs))


def _check_stl(path: Path) -> None:
    """A binary STL's size must match its triangle count (a truncated file otherwise fails deep
    inside the reader, with a message about text encodings)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(84)
    if size < 84:
        if not head.lstrip().startswith(b"solid"):
            raise MeshError(f"{path}: too short for an STL file ({size} bytes): truncated?")
        return
    n = int.from_bytes(head[80:84], "little")
    if 84 + 50 * n == size:
        return
    if head.lstrip().startswith(b"solid"):
        return  # ASCII STL (its own parser reports errors)
    raise MeshError(f"{path}: a binary STL whose header announces {n} triangles ({84 + 50 * n} bytes), "
                    f"but the file has {size} bytes: truncated or corrupt")


def load_part(path, unit: str | None, name: str | None = None, *, union: bool = False,
              deflection: float | None = None) -> Part:
    """Load a mesh file, or a STEP file's solid, as a validated part.

    Parameters
    ----------
    path : str or Path
        STL, OBJ, PLY, OFF or GLB; or STEP (``.step``, ``.stp``: :func:`pipeline.brep.read_step`,
        which needs the ``pipeline[cad]`` extra).
    unit : {"mm", "m"} or None
        The file's length unit; the part is converted to metres. A STEP file carries its own
        unit (read in millimetres): None or "mm".
    deflection : float, optional
        STEP only: metres, the tessellation's largest distance from the exact surfaces (default
        :data:`pipeline.brep.DEFAULT_DEFLECTION` of the part's size).
    name : str, optional
        Defaults to the file's stem.
    union : bool
        Join a mesh of several closed bodies that touch (a cap and its peg) into one solid
        (manifold3d) instead of refusing it.

    Raises
    ------
    MeshError
        The file is missing or unreadable, or the mesh cannot be made a single closed solid.
    InputError
        An unknown unit.
    """
    import trimesh

    from .brep import STEP_FORMATS

    path = Path(path)
    if path.is_dir():
        raise MeshError(f"{path}: is a directory, not a mesh file")
    if path.suffix.lower() not in FORMATS + STEP_FORMATS:
        raise MeshError(f"{path}: unsupported format {path.suffix or '(none)'}; use one of "
                        f"{', '.join(FORMATS + STEP_FORMATS)}")
    if not path.is_file():
        raise MeshError(f"{path}: no such file")
    if path.suffix.lower() in STEP_FORMATS:
        return _load_step(path, unit, name, union, deflection)
    if deflection is not None:
        raise InputError(f"{path}: a tessellation deflection applies to STEP files only; a mesh is already "
                         f"tessellated")
    if unit is None:
        raise InputError(f"{path}: a mesh file needs its length unit (mm or m)")
    if path.suffix.lower() == ".stl":
        _check_stl(path)
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except ImportError as exc:  # a reader's fallback for files it cannot parse
        raise MeshError(f"{path}: cannot read the mesh: it looks corrupt or truncated (the reader gave up "
                        f"with {type(exc).__name__}: {exc})") from exc
    except Exception as exc:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot read the mesh ({type(exc).__name__}: {exc})") from exc
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise MeshError(f"{path}: the file holds no triangles")
    return part_from_arrays(mesh.vertices, mesh.faces, name=name or path.stem, source=str(path), unit=unit,
                            union=union)


def _load_step(path: Path, unit, name, union: bool, deflection) -> Part:
    """:func:`load_part` of a STEP file."""
    from dataclasses import replace

    from .brep import read_step

    if unit not in (None, "mm"):
        raise InputError(f"{path}: a STEP file carries its own length unit (OpenCASCADE reads it in millimetres): "
                         f"give unit mm or none, not {unit!r}")
    solid = read_step(path, deflection)
    part = part_from_arrays(solid.vertices, solid.faces, name=name or path.stem, source=str(path), unit="m",
                            union=union)
    # The loaded part's triangles (welded, degenerate ones dropped, maybe turned) matched to the
    # tessellation's by their corners: which B-rep face each one tessellates.
    def keys(V, F):
        return [tuple(sorted(map(tuple, np.round(V[f] / solid.deflection * 16).astype(np.int64).tolist()))) for f in F]

    owner = dict(zip(keys(solid.vertices, solid.faces), solid.triangle_surface.tolist()))
    which = np.array([owner.get(k, -1) for k in keys(part.vertices, part.faces)], dtype=np.int64)
    return replace(part, surfaces=solid.surfaces, deflection=solid.deflection, triangle_surface=which)


def _group_triangles(adj, angles, flat_tol, t):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    flat = angles < flat_tol
    graph = coo_matrix((np.ones(int(flat.sum())), (adj[flat, 0], adj[flat, 1])), shape=(t, t))
    return connected_components(graph, directed=False)[1]


def extract_features(part: Part, angle_tol: float = 1e-3, planar_tol: float = 1e-4) -> Features:
    """The part's polygon faces, sharp edges and vertices.

    Parameters
    ----------
    part : Part
    angle_tol : float
        Adjacent triangles whose normals differ by less than this (radians) are one planar face.
        The default, 1e-3 rad (0.06 degrees), absorbs the warp that rounded file coordinates
        leave in flat quads (1e-6 to 1e-4 rad measured on the Factory meshes) and stays below
        the steps of CAD tessellations of curved surfaces (2.5 degrees on the 144-sided peg).
    planar_tol : float
        A merged face whose vertices leave its plane by more than this times the part's size is
        not planar (a fine tessellation merged step by step); its triangles are then grouped with
        a strict angle (1e-9 rad) instead. The default leaves room for coordinates rounded to
        1e-6 (OBJ files in metres) on parts of a few centimetres.

    Returns
    -------
    Features
    """
    mesh = part.trimesh()
    t = mesh.faces.shape[0]
    adj = mesh.face_adjacency  # (p, 2) triangle pairs sharing an edge
    adj_edges = mesh.face_adjacency_edges  # (p, 2) the shared edge's vertices
    angles = mesh.face_adjacency_angles
    size = float(np.ptp(mesh.vertices, axis=0).max())
    tri_face = _group_triangles(adj, angles, angle_tol, t)
    # Planarity check per group: distance of every triangle's vertices from its group's mean plane.
    area = mesh.area_faces
    n_groups = tri_face.max() + 1
    gn = np.zeros((n_groups, 3))
    np.add.at(gn, tri_face, mesh.face_normals * area[:, None])
    gn /= np.linalg.norm(gn, axis=1)[:, None]
    gc = np.zeros((n_groups, 3))
    np.add.at(gc, tri_face, mesh.triangles_center * area[:, None])
    gc /= np.bincount(tri_face, weights=area, minlength=n_groups)[:, None]
    height = np.abs(np.einsum("tkj,tj->tk", mesh.triangles - gc[tri_face][:, None, :], gn[tri_face])).max(axis=1)
    bad_group = np.zeros(n_groups, dtype=bool)
    np.maximum.at(bad_group, tri_face, height > planar_tol * size)
    if bad_group.any():
        strict = _group_triangles(adj, angles, 1e-9, t)
        bad_tri = bad_group[tri_face]
        tri_face = np.where(bad_tri, n_groups + strict, tri_face)
    _, tri_face = np.unique(tri_face, return_inverse=True)
    tri_face = _merge_touching_coplanar(mesh, tri_face, angle_tol, planar_tol * size)
    n_faces = int(tri_face.max()) + 1
    flat = tri_face[adj[:, 0]] == tri_face[adj[:, 1]]
    # Face normal: area-weighted mean of its triangles' normals (they agree within angle_tol).
    normals = np.zeros((n_faces, 3))
    np.add.at(normals, tri_face, mesh.face_normals * area[:, None])
    face_area = np.bincount(tri_face, weights=area, minlength=n_faces)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    centroid = np.zeros((n_faces, 3))
    np.add.at(centroid, tri_face, mesh.triangles_center * area[:, None])
    centroid /= face_area[:, None]
    offsets = np.einsum("ij,ij->i", normals, centroid)
    sharp = ~flat
    mesh_edges = np.sort(adj_edges[sharp], axis=1)
    mesh_edge_faces = np.sort(tri_face[adj[sharp]], axis=1)
    edges, edge_faces, chain = _merge_collinear(mesh_edges, mesh_edge_faces, mesh.vertices.shape[0])
    first = np.unique(chain, return_index=True)[1]
    edge_convex = np.asarray(mesh.face_adjacency_convex)[sharp][first]
    edge_angles = angles[sharp][first]
    # Boundary edges of each polygon face: triangle edges whose neighbour lies in another face,
    # kept in the triangle's (counter-clockwise from outside) direction.
    directed = np.stack([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]], axis=1).reshape(-1, 2)
    owner = np.repeat(np.arange(t), 3)
    nv = np.int64(mesh.vertices.shape[0])
    key = np.sort(directed, axis=1)
    on_boundary = np.isin(key[:, 0].astype(np.int64) * nv + key[:, 1],
                          mesh_edges[:, 0].astype(np.int64) * nv + mesh_edges[:, 1])
    bf = tri_face[owner[on_boundary]]
    bd = directed[on_boundary]
    order = np.argsort(bf, kind="stable")
    splits = np.searchsorted(bf[order], np.arange(n_faces + 1))
    bd_sorted = bd[order]
    boundaries = tuple(bd_sorted[splits[i]:splits[i + 1]] for i in range(n_faces))
    if n_faces < 4 or edges.shape[0] < 6:
        raise MeshError(f"{part.source or part.name}: feature extraction found {n_faces} planar faces and "
                        f"{edges.shape[0]} sharp edges, too few for a closed solid (a smooth surface merged "
                        "into one face?)")
    _warn_folds(part, mesh, tri_face, normals, offsets, planar_tol * size)
    fv = _unique_ints(edges)
    slot = np.full(mesh.vertices.shape[0], -1)
    slot[fv] = np.arange(fv.size)
    ve_ptr, ve = _compressed(slot[edges.reshape(-1)], np.repeat(np.arange(edges.shape[0]), 2), fv.size)
    tri_v = mesh.faces.reshape(-1)
    at_feature = slot[tri_v] >= 0
    vf_ptr, vf = _compressed(slot[tri_v][at_feature], np.repeat(tri_face, 3)[at_feature], fv.size)
    return Features(
        vertices=np.asarray(mesh.vertices),
        face_normals=normals,
        face_offsets=offsets,
        face_areas=face_area,
        triangle_face=tri_face,
        face_boundaries=boundaries,
        edges=edges,
        edge_faces=edge_faces,
        edge_convex=edge_convex,
        edge_angles=edge_angles,
        feature_vertices=fv,
        vertex_edge_ptr=ve_ptr,
        vertex_edges=ve,
        vertex_face_ptr=vf_ptr,
        vertex_faces=vf,
    )


def _warn_folds(part: Part, mesh, tri_face, normals, offsets, dist_tol: float) -> None:
    """Warn about zero-thickness folds: two faces in one plane with opposite normals that overlap.

    Such a fold (seen in the Factory round hole's source mesh) encloses no volume, so loading accepts
    it, but its inward-facing face is not a surface a contact can touch. Not repaired yet.
    """
    from scipy.spatial import cKDTree

    # Candidate pairs: faces whose planes coincide with opposite normals. Each plane as the point
    # (n, d / size) with the sign chosen so that d >= 0 (or the normal's first nonzero component
    # positive when d is 0): a fold's two faces map to nearly the same point (a k-d tree finds
    # them in O(F log F) instead of comparing every pair of faces).
    size = max(float(np.ptp(mesh.vertices, axis=0).max()), 1e-300)
    flip = np.where(np.abs(offsets) > dist_tol, np.sign(offsets), np.sign(normals[np.arange(len(normals)),
                                                                                np.argmax(np.abs(normals) > 1e-9, axis=1)]))
    flip[flip == 0] = 1.0
    canon = np.column_stack([normals * flip[:, None], np.abs(offsets) / size])
    pairs = cKDTree(canon).query_pairs(r=max(1.5e-3, 2 * dist_tol / size), output_type="ndarray")
    if pairs.size == 0:
        return
    i, j = pairs[:, 0], pairs[:, 1]
    opposite = (np.einsum("ij,ij->i", normals[i], normals[j]) < -1 + 1e-6) & (np.abs(offsets[i] + offsets[j]) <= dist_tol)
    folds = []
    for a, b in zip(i[opposite], j[opposite]):
        tris_a = mesh.triangles[tri_face == a]
        centres_b = mesh.triangles_center[tri_face == b]
        # A centroid of one face inside a triangle of the other (barycentric test in the common plane).
        u, v = tris_a[:, 1] - tris_a[:, 0], tris_a[:, 2] - tris_a[:, 0]
        w = centres_b[:, None, :] - tris_a[None, :, 0]
        uu, vv, uv = np.einsum("ij,ij->i", u, u), np.einsum("ij,ij->i", v, v), np.einsum("ij,ij->i", u, v)
        wu, wv = np.einsum("kij,ij->ki", w, u), np.einsum("kij,ij->ki", w, v)
        den = uu * vv - uv**2
        ok = den > 0
        x = np.where(ok, (vv * wu - uv * wv) / np.where(ok, den, 1.0), -1.0)
        y = np.where(ok, (uu * wv - uv * wu) / np.where(ok, den, 1.0), -1.0)
        if np.any((x > 1e-9) & (y > 1e-9) & (x + y < 1 - 1e-9)):
            folds.append((int(a), int(b)))
    if folds:
        label = part.source or part.name
        warnings.warn(f"{label}: {len(folds)} zero-thickness fold(s): faces {folds[:3]} lie in one plane with "
                      "opposite normals and overlap (not repaired)", MeshRepairWarning, stacklevel=3)


def _compressed(keys: np.ndarray, values: np.ndarray, n: int):
    """Group ``values`` by ``keys`` in 0..n-1 into compressed rows (ptr (n + 1,), sorted unique values)."""
    if not keys.size:
        return np.zeros(n + 1, dtype=int), np.zeros(0, dtype=int)
    span = np.int64(max(int(values.max()) + 1, 1))
    code = _unique_ints(keys.astype(np.int64) * span + values)  # 1-D: much faster than unique rows
    ptr = np.searchsorted(code // span, np.arange(n + 1))
    return ptr, code % span


def _merge_touching_coplanar(mesh, tri_face: np.ndarray, angle_tol: float, dist_tol: float) -> np.ndarray:
    """Join polygon faces that lie in one plane and share a vertex.

    Coplanar pieces of one face can meet at vertices only (a T-junction inside a face of a
    subdivided export); for contacts they are one planar face. Coplanar faces that do not touch
    (two separate studs) stay apart.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = int(tri_face.max()) + 1
    area = mesh.area_faces
    normal = np.zeros((n, 3))
    np.add.at(normal, tri_face, mesh.face_normals * area[:, None])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    point = mesh.vertices[mesh.faces[np.unique(tri_face, return_index=True)[1], 0]]
    offset = np.einsum("ij,ij->i", normal, point)
    rows = np.repeat(tri_face, 3)
    inc = coo_matrix((np.ones(rows.size), (rows, mesh.faces.reshape(-1))), shape=(n, mesh.vertices.shape[0])).tocsr()
    inc.data[:] = 1.0
    touching = (inc @ inc.T).tocoo()
    i, j = touching.row, touching.col
    sel = i < j
    i, j = i[sel], j[sel]
    # Same plane: the smaller face's vertices lie within dist_tol of the larger face's plane, and
    # the normals agree in direction (slivers from welded cracks have inaccurate normals, so
    # the test is on distances, not angles).
    face_area = np.bincount(tri_face, weights=area, minlength=n)
    cand = np.flatnonzero(np.einsum("ij,ij->i", normal[i], normal[j]) > 0.5)
    order = np.argsort(tri_face, kind="stable")
    starts = np.searchsorted(tri_face[order], np.arange(n + 1))
    same = np.zeros(i.size, dtype=bool)
    if cand.size:
        big = np.where(face_area[i[cand]] >= face_area[j[cand]], i[cand], j[cand])
        small = np.where(face_area[i[cand]] >= face_area[j[cand]], j[cand], i[cand])
        # Every triangle of each small face against its big face's plane, all pairs at once.
        count = starts[small + 1] - starts[small]
        pair = np.repeat(np.arange(cand.size), count)
        tri = order[np.repeat(starts[small], count) + np.arange(pair.size) - np.repeat(np.cumsum(count) - count, count)]
        dist = np.abs(np.einsum("tkj,tj->tk", mesh.triangles[tri], normal[big[pair]]) - offset[big[pair]][:, None])
        worst = np.zeros(cand.size)
        np.maximum.at(worst, pair, dist.max(axis=1))
        same[cand] = worst <= dist_tol
    if not same.any():
        return tri_face
    graph = coo_matrix((np.ones(int(same.sum())), (i[same], j[same])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    merged = label[tri_face]
    # Pairwise closeness is not transitive: on a finely tessellated curved surface each pair of
    # neighbours is within dist_tol of one plane while the chain of them is not. A merged group
    # stands only if all of its vertices lie within dist_tol of its own mean plane; the others
    # keep their faces.
    m = int(merged.max()) + 1
    gn = np.zeros((m, 3))
    np.add.at(gn, merged, mesh.face_normals * area[:, None])
    gn /= np.maximum(np.linalg.norm(gn, axis=1), 1e-300)[:, None]
    ga = np.bincount(merged, weights=area, minlength=m)
    gc = np.zeros((m, 3))
    np.add.at(gc, merged, mesh.triangles_center * area[:, None])
    gc /= np.maximum(ga, 1e-300)[:, None]
    height = np.abs(np.einsum("tkj,tj->tk", mesh.triangles - gc[merged][:, None, :], gn[merged])).max(axis=1)
    bad = np.zeros(m, dtype=bool)
    np.maximum.at(bad, merged, height > dist_tol)
    if bad.any():
        merged = np.where(bad[merged], m + tri_face, merged)
        _, merged = np.unique(merged, return_inverse=True)
    return merged


def _merge_collinear(edges: np.ndarray, faces: np.ndarray, n_vertices: int):
    """Merge chains of mesh edges between the same two planar faces into single feature edges.

    Two planes meet in one line, so mesh edges with the same face pair that share a vertex are
    pieces of one straight edge (subdivided meshes split edges into many). Returns the feature
    edges (endpoint pairs), their face pairs and, for every mesh edge, the feature edge it joined.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = edges.shape[0]
    if m == 0:
        return edges, faces, np.zeros(0, dtype=int)
    # Key each mesh edge end as (vertex, face pair); ends with the same key belong to one chain.
    span = np.int64(int(faces.max()) + 1)
    _, pair_id = np.unique(faces[:, 0].astype(np.int64) * span + faces[:, 1], return_inverse=True)
    ends = np.concatenate([edges[:, 0], edges[:, 1]]).astype(np.int64) + n_vertices * np.concatenate([pair_id, pair_id])
    _, end_id = np.unique(ends, return_inverse=True)
    ids = np.concatenate([np.arange(m), np.arange(m)])
    graph = coo_matrix((np.ones(2 * m), (ids, m + end_id)), shape=(m + end_id.max() + 1,) * 2)
    _, label = connected_components(graph, directed=False)
    _, chain = np.unique(label[:m], return_inverse=True)
    # A chain's endpoints are the vertices that occur once among its mesh edges.
    key = np.concatenate([chain, chain]).astype(np.int64) * n_vertices + np.concatenate([edges[:, 0], edges[:, 1]])
    uniq, counts = np.unique(key, return_counts=True)
    tips = uniq[counts == 1]
    tip_chain, tip_vertex = tips // n_vertices, tips % n_vertices
    n_chains = int(chain.max()) + 1
    out = np.full((n_chains, 2), -1, dtype=np.int64)
    order = np.argsort(tip_chain, kind="stable")
    tip_chain, tip_vertex = tip_chain[order], tip_vertex[order]
    start = np.searchsorted(tip_chain, np.arange(n_chains))
    ok = np.bincount(tip_chain, minlength=n_chains) == 2
    out[ok, 0] = tip_vertex[start[ok]]
    out[ok, 1] = tip_vertex[start[ok] + 1]
    # A chain without two tips (a closed loop cannot be straight) keeps its mesh edges as they are.
    if not ok.all():
        loose = np.flatnonzero(~ok[chain])
        chain = chain.copy()
        chain[loose] = n_chains + np.arange(loose.size)
        out = np.vstack([out, edges[loose]])
        ok = np.concatenate([ok, np.ones(loose.size, dtype=bool)])
    chain_faces = np.zeros((out.shape[0], 2), dtype=faces.dtype)
    chain_faces[chain] = faces  # every mesh edge of a chain has the chain's face pair
    remap = np.cumsum(ok) - 1
    return np.sort(out[ok], axis=1), chain_faces[ok], remap[chain]
