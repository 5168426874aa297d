"""STEP input: a CAD solid read with its exact surfaces, and tessellated for the mesh stages (issue 16).

A STEP file holds a boundary representation: faces on exact surfaces (planes, cylinders, cones,
spheres, tori, splines) bounded by exact curves. :func:`read_step` reads it with OpenCASCADE
(through build123d, the ``pipeline[cad]`` extra), requires exactly one closed solid, records
every face's surface (:class:`ExactSurface`: type, axis, radius, cone half-angle, area) and
tessellates the solid with a stated *linear deflection*: no point of a facet is farther than
that from the exact surface (OpenCASCADE's ``BRepMesh``; its angular deflection is set loose so
that the linear one decides). The tessellation is what FCL, the feature extraction and the
simulation see; the exact surfaces are what :func:`pipeline.surfaces.smooth_patches` recovers
from a mesh only approximately, and ``pipeline inspect`` prints both.

Units: OpenCASCADE converts a STEP file's own length unit to millimetres on reading, so a STEP
part needs no ``unit`` (``mm`` is accepted; anything else is refused as a contradiction); the
part is returned in metres like every other.

Default deflection (:data:`DEFAULT_DEFLECTION`): 1e-4 of the part's size (0.8 um on an 8 mm
peg, about 160 facets around it). The configuration must keep it below the clearance (a
tessellation coarser than the gap it is meant to resolve is refused, :mod:`pipeline.config`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import DependencyError, MeshError

__all__ = ["ExactSurface", "StepSolid", "read_step", "DEFAULT_DEFLECTION", "ANGULAR_DEFLECTION", "STEP_FORMATS"]

STEP_FORMATS = (".step", ".stp")

DEFAULT_DEFLECTION = 1e-4
"""Relative to the part's size: the default linear deflection of the tessellation."""

ANGULAR_DEFLECTION = 0.5
"""Radians: OpenCASCADE's angular deflection, loose so that the linear one decides the facets."""


@dataclass(frozen=True)
class ExactSurface:
    """The exact surface of one B-rep face, in the part frame (metres).

    Attributes
    ----------
    kind : str
        ``"plane"``, ``"cylinder"``, ``"cone"``, ``"sphere"``, ``"torus"``, or OpenCASCADE's name
        in lower case for other surfaces (``"bspline"``, ``"bezier"``, ``"revolution"``, ...).
    area : float
        Square metres.
    axis : ndarray, shape (3,) or None
        Plane: its unit normal (outward from the solid); cylinder, cone, torus: the unit axis.
    point : ndarray, shape (3,) or None
        Plane: a point on it; cylinder, torus: a point on the axis; cone: the apex; sphere: the centre.
    radius : float or None
        Cylinder, sphere: metres; cone: at ``point`` plus its reference (OpenCASCADE's RefRadius);
        torus: the major radius.
    half_angle : float or None
        Cone: radians between the axis and the surface.
    minor_radius : float or None
        Torus: metres, the tube's radius (a fillet's).
    """

    kind: str
    area: float
    axis: np.ndarray | None
    point: np.ndarray | None
    radius: float | None
    half_angle: float | None
    minor_radius: float | None = None

    def text(self) -> str:
        """E.g. ``cylinder r = 4 mm, axis [0, 0, 1], 201 mm^2``."""
        out = self.kind
        if self.radius is not None:
            out += f" r = {self.radius * 1e3:.6g} mm"
        if self.minor_radius is not None:
            out += f", tube r = {self.minor_radius * 1e3:.6g} mm"
        if self.half_angle is not None:
            out += f", half-angle {np.degrees(self.half_angle):.4g} deg"
        if self.axis is not None:
            out += f", {'normal' if self.kind == 'plane' else 'axis'} {np.round(self.axis, 6).tolist()}"
        return out + f", {self.area * 1e6:.4g} mm^2"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "area_mm2": self.area * 1e6,
                "axis": None if self.axis is None else self.axis.tolist(),
                "point_mm": None if self.point is None else (self.point * 1e3).tolist(),
                "radius_mm": None if self.radius is None else self.radius * 1e3,
                "half_angle_deg": None if self.half_angle is None else float(np.degrees(self.half_angle)),
                "minor_radius_mm": None if self.minor_radius is None else self.minor_radius * 1e3,
                "text": self.text()}


@dataclass(frozen=True, eq=False)
class StepSolid:
    """A STEP file's solid: its tessellation and exact surfaces.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3)
        Metres, part frame (the file's frame).
    faces : ndarray of int, shape (t, 3)
        Triangles, outward normals.
    surfaces : tuple of ExactSurface
        One per B-rep face.
    deflection : float
        Metres: the linear deflection the tessellation was made with.
    triangle_surface : ndarray of int, shape (t,)
        Per triangle, the B-rep face (index into ``surfaces``) it tessellates.
    """

    vertices: np.ndarray
    faces: np.ndarray
    surfaces: tuple
    deflection: float
    triangle_surface: np.ndarray | None = None


def _require_build123d(path):
    try:
        import build123d  # noqa: F401
    except ImportError as exc:
        raise DependencyError(f"{path}: reading STEP files needs build123d (OpenCASCADE): "
                              "pip install build123d (or pipeline[cad])") from exc


def _surface(face) -> ExactSurface:
    """The exact surface of a build123d Face (millimetres in, metres out)."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.GeomAbs import GeomAbs_Cone, GeomAbs_Cylinder, GeomAbs_Plane, GeomAbs_Sphere, GeomAbs_Torus
    from OCP.TopAbs import TopAbs_REVERSED

    adaptor = BRepAdaptor_Surface(face.wrapped)
    kind = adaptor.GetType()
    area = float(face.area) * 1e-6

    def vec(d):
        return np.array([d.X(), d.Y(), d.Z()], dtype=float)

    axis = point = radius = angle = minor = None
    if kind == GeomAbs_Plane:
        pos = adaptor.Plane().Position()
        axis = vec(pos.Direction())
        if face.wrapped.Orientation() == TopAbs_REVERSED:
            axis = -axis
        point, name = vec(pos.Location()) * 1e-3, "plane"
    elif kind == GeomAbs_Cylinder:
        c = adaptor.Cylinder()
        axis, point, radius, name = vec(c.Axis().Direction()), vec(c.Location()) * 1e-3, c.Radius() * 1e-3, "cylinder"
    elif kind == GeomAbs_Cone:
        c = adaptor.Cone()
        axis, point, name = vec(c.Axis().Direction()), vec(c.Apex()) * 1e-3, "cone"
        radius, angle = c.RefRadius() * 1e-3, abs(c.SemiAngle())
    elif kind == GeomAbs_Sphere:
        s = adaptor.Sphere()
        point, radius, name = vec(s.Location()) * 1e-3, s.Radius() * 1e-3, "sphere"
    elif kind == GeomAbs_Torus:
        t = adaptor.Torus()
        axis, point, radius, name = vec(t.Axis().Direction()), vec(t.Location()) * 1e-3, t.MajorRadius() * 1e-3, "torus"
        minor = t.MinorRadius() * 1e-3
    else:
        name = str(kind).split(".")[-1].replace("GeomAbs_", "").lower().replace("surfaceof", "")
    return ExactSurface(name, area, axis, point, radius, angle, minor)


def read_step(path, deflection: float | None = None, *, angular: float = ANGULAR_DEFLECTION) -> StepSolid:
    """Read a STEP file's one solid with its exact surfaces, and tessellate it.

    Parameters
    ----------
    path : str or Path
    deflection : float, optional
        Metres: the tessellation's largest distance from the exact surface; default
        :data:`DEFAULT_DEFLECTION` times the solid's size.
    angular : float
        Radians: OpenCASCADE's angular deflection (module docstring).

    Returns
    -------
    StepSolid

    Raises
    ------
    MeshError
        The file is unreadable, holds no solid, several solids, or a solid that is not closed.
    DependencyError
        build123d is not installed.
    """
    path = Path(path)
    _require_build123d(path)
    from build123d import import_step

    if deflection is not None and not (np.isfinite(deflection) and deflection > 0):
        raise MeshError(f"{path}: the tessellation deflection must be a positive number of metres; got {deflection!r}")
    try:
        shape = import_step(str(path))
    except Exception as exc:  # OCP raises several types for unreadable files
        raise MeshError(f"{path}: cannot read the STEP file ({type(exc).__name__}: {exc})") from exc
    solids = shape.solids()
    if len(solids) == 0:
        shells = shape.shells()
        what = f"{len(shells)} shell(s) and {len(shape.faces())} face(s)" if shells else f"{len(shape.faces())} face(s)"
        raise MeshError(f"{path}: holds no solid, only {what} (an open shell or surfaces): export the part as a "
                        f"closed solid")
    if len(solids) > 1:
        raise MeshError(f"{path}: holds {len(solids)} solids; a part must be one solid (fuse them in the CAD "
                        f"tool, or export each part to its own file)")
    solid = solids[0]
    if not solid.is_valid or not _closed(solid):
        raise MeshError(f"{path}: the solid is not closed (an open shell, or an invalid B-rep): repair it in the "
                        f"CAD tool")
    bb = solid.bounding_box()
    size = max(bb.size.X, bb.size.Y, bb.size.Z) * 1e-3
    tol = DEFAULT_DEFLECTION * size if deflection is None else float(deflection)
    try:
        from OCP.BRepMesh import BRepMesh_IncrementalMesh

        # An absolute deflection (build123d's own meshing makes it relative to each edge's
        # size, up to five times the deviation asked for); tessellate() then collects it.
        BRepMesh_IncrementalMesh(solid.wrapped, tol * 1e3, False, angular, True)
        # Face by face (each keeps the mesh just made), so that every triangle knows its face.
        pts, tris, owner = [], [], []
        for k, face in enumerate(solid.faces()):
            fp, ft = face.tessellate(tol * 1e3, angular)
            tris.append(np.asarray(ft, dtype=np.int64).reshape(-1, 3) + len(pts))
            pts += [[q.X, q.Y, q.Z] for q in fp]
            owner.append(np.full(len(ft), k, dtype=np.int64))
    except Exception as exc:
        raise MeshError(f"{path}: OpenCASCADE could not tessellate the solid ({type(exc).__name__}: {exc})") from exc
    import trimesh

    faces = np.vstack(tris) if tris else np.zeros((0, 3), dtype=np.int64)
    if faces.shape[0] == 0:
        raise MeshError(f"{path}: the tessellation of the solid has no triangles")
    # BRepMesh meshes each face on its own over shared edge points: weld them into one mesh.
    mesh = trimesh.Trimesh(np.array(pts, dtype=float) * 1e-3, faces, process=False)
    mesh.merge_vertices()
    return StepSolid(np.asarray(mesh.vertices), np.asarray(mesh.faces), tuple(_surface(f) for f in solid.faces()), tol,
                     np.concatenate(owner))


def _closed(solid) -> bool:
    """Whether every edge of the solid bounds two of its faces (OpenCASCADE's free bounds)."""
    from OCP.ShapeAnalysis import ShapeAnalysis_FreeBounds
    from OCP.TopAbs import TopAbs_EDGE
    from OCP.TopExp import TopExp_Explorer

    analysis = ShapeAnalysis_FreeBounds(solid.wrapped)
    for wires in (analysis.GetClosedWires(), analysis.GetOpenWires()):
        if TopExp_Explorer(wires, TopAbs_EDGE).More():
            return False
    return True
