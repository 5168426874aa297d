"""Nominal insertion trajectories: the pose ``insertor2container`` as a function of s in [0, 1].

Frames: ``insertor`` (the insertor part's mesh frame) and ``container`` (the container's mesh frame).
A pose ``A2B`` maps coordinates in frame A to frame B: ``x_B = R x_A + p``. The trajectory is a
straight line in translation and a geodesic (slerp) in rotation between a start and a goal pose.
Its twist ``[v, w]`` (translation first) is the derivative with respect to s, in the container
frame, with ``v`` the velocity of the insertor frame origin.

:func:`nominal_trajectory` computes the trajectory from the parts' symmetry, as the paper's CAD
planner does: each part's axis is its principal axis of inertia with the most distinct moment; the
container's cavity is found by intersecting its axis line with its triangles (where the line
through the centroid gives no clear path, through the centre of a hole of its cross-sections:
:func:`hole_sections`, tried by :func:`pipeline.config.build_trajectory`); the insertor is
centred on that line, starts clear of the opening and ends seated on the cavity floor (blind hole)
or at a given depth (through hole).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import InputError, MeshError
from .parts import Part
from .polyhedron import check_matrix, check_vector
from .statics import skew

__all__ = ["Pose", "Trajectory", "Cavity", "HoleSection", "part_axis", "hole_sections", "tilted_holes",
           "end_section_area",
           "find_cavity", "find_pin", "nominal_trajectory"]


@dataclass(frozen=True, eq=False)
class Pose:
    """A rigid transform ``A2B``: ``x_B = rotation @ x_A + translation``.

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        Proper rotation matrix.
    translation : ndarray, shape (3,)
        Metres.
    """

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self):
        R = check_matrix(self.rotation, "rotation", rows=3, cols=3)
        if not (np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0):
            raise InputError("rotation must be a proper rotation matrix (orthonormal, determinant +1)")
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", check_vector(self.translation, "translation", size=3))

    @classmethod
    def identity(cls) -> "Pose":
        return cls(np.eye(3), np.zeros(3))

    def apply(self, points) -> np.ndarray:
        """Transform points, shape (..., 3), from frame A to frame B."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def matrix(self) -> np.ndarray:
        """The 4 x 4 homogeneous matrix."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation, self.translation
        return T

    def to_dict(self) -> dict:
        return {"rotation": self.rotation.tolist(), "translation": self.translation.tolist()}


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Straight-line insertion ``insertor2container(s)``, s in [0, 1].

    Attributes
    ----------
    start, goal : Pose
        ``insertor2container`` at s = 0 and s = 1.
    """

    start: Pose
    goal: Pose

    @cached_property
    def _rotvec(self) -> np.ndarray:
        """The rotation from the start to the goal, ``goal.rotation @ start.rotation.T``, as a
        rotation vector (container frame, radians)."""
        from scipy.spatial.transform import Rotation

        return Rotation.from_matrix(self.goal.rotation @ self.start.rotation.T).as_rotvec()

    def pose(self, s: float) -> Pose:
        """``insertor2container`` at parameter s (clipped to [0, 1]): the translation linear in
        s, the rotation along the geodesic from the start's (spherical linear interpolation),
        ``exp(s [w]) start.rotation`` with ``w`` the start-to-goal rotation vector."""
        s = float(np.clip(s, 0.0, 1.0))
        w = s * self._rotvec
        angle = float(np.linalg.norm(w))
        if angle == 0.0:
            R = self.start.rotation
        else:  # Rodrigues' formula
            K = skew(w / angle)
            R = (np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)) @ self.start.rotation
        return Pose(R, (1 - s) * self.start.translation + s * self.goal.translation)

    def twist(self, s: float = 0.0) -> np.ndarray:
        """``[v, w]`` = d/ds of the pose, in the container frame (constant along the line).

        Returns
        -------
        ndarray, shape (6,)
            ``v`` in metres per unit s (velocity of the insertor frame origin), ``w`` in radians per
            unit s.
        """
        return np.concatenate([self.goal.translation - self.start.translation, self._rotvec])

    @property
    def length(self) -> float:
        """Distance travelled by the insertor frame origin, metres."""
        return float(np.linalg.norm(self.goal.translation - self.start.translation))

    def to_dict(self) -> dict:
        return {"start": self.start.to_dict(), "goal": self.goal.to_dict()}


@dataclass(frozen=True)
class Cavity:
    """The container's cavity along its axis.

    Attributes
    ----------
    axis : ndarray, shape (3,)
        Unit vector in the container frame pointing out of the opening.
    point : ndarray, shape (3,)
        A point of the axis line, container frame: the container's centroid, a hole's section
        centre (:func:`hole_sections`) or a pin's (:func:`find_pin`).
    opening : float
        Axis coordinate (``axis . x``) of the opening face.
    floor : float or None
        Axis coordinate of the cavity floor for a blind hole; None for a through hole.
    far_side : float
        Axis coordinate of the container's far end.
    """

    axis: np.ndarray
    point: np.ndarray
    opening: float
    floor: float | None
    far_side: float

    @property
    def through(self) -> bool:
        return self.floor is None


def part_axis(part: Part, tol: float = 1e-3) -> np.ndarray:
    """The part's symmetry axis: its principal axis of inertia with the most distinct moment.

    Raises
    ------
    MeshError
        When the three principal moments are equal within ``tol`` (relative), so no axis stands out.
    """
    mesh = part.trimesh()
    moments = np.asarray(mesh.principal_inertia_components, dtype=float)
    vectors = np.asarray(mesh.principal_inertia_vectors, dtype=float)
    gaps = [min(abs(moments[i] - moments[j]) for j in range(3) if j != i) for i in range(3)]
    k = int(np.argmax(gaps))
    if gaps[k] <= tol * max(abs(moments).max(), 1e-300):
        raise MeshError(f"{part.source or part.name}: the principal moments of inertia are equal, so the part has "
                        "no distinct axis; give the insertion axis in the configuration")
    return vectors[k] / np.linalg.norm(vectors[k])


def _line_hits(triangles: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Parameters t where the line ``origin + t direction`` crosses the triangles (Moller-Trumbore)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = b - a, c - a
    pvec = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = origin - a
    u = np.einsum("ij,ij->i", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = (qvec @ direction) * inv
    t = np.einsum("ij,ij->i", e2, qvec) * inv
    hit = ok & (u >= -1e-12) & (v >= -1e-12) & (u + v <= 1 + 1e-12)
    return np.unique(np.round(t[hit], 12))


SECTION_DEPTH = 0.01
"""Fraction of the container's extent along the axis: :func:`hole_sections` cuts it this far
inside each end (below a chamfer's or a counterbore's first millimetre on a 100 mm part: the
hole's loop there is the chamfer's, centred like the hole)."""
FACE_SNAP = 0.1
"""Radians: :func:`hole_sections` turns the axis onto the normal of a planar face of the
container within this angle (an off-centre hole tilts the principal axes of inertia: 13 mrad for
a 8 mm hole 10 mm off the centre of a 40 x 20 x 15 mm block)."""


@dataclass(frozen=True)
class HoleSection:
    """A hole in a cross-section of the container across the axis (container frame).

    Attributes
    ----------
    centre : ndarray, shape (3,)
        The area centroid of the hole's loop, metres.
    area : float
        Square metres.
    axis : ndarray, shape (3,)
        The (snapped) axis of the section's plane; for a tilted through hole
        (:func:`tilted_holes`) the hole's own axis.
    tilted : bool
        Whether it is a tilted through hole of :func:`tilted_holes` (``centre`` the midpoint of
        its two ends' centres).
    """

    centre: np.ndarray
    area: float
    axis: np.ndarray
    tilted: bool = False


def _loop_area_centroid(Q: np.ndarray) -> tuple[float, np.ndarray]:
    """Signed area and area centroid of a closed 2D loop (shape (m, 2), first point repeated or not)."""
    x, y = Q[:, 0], Q[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * float(cross.sum())
    if abs(area) < 1e-300:
        return 0.0, Q.mean(axis=0)
    c = np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)
    return area, c


def _inside_loop(q: np.ndarray, Q: np.ndarray) -> bool:
    """Whether 2D point ``q`` is inside the closed loop ``Q`` (even-odd rule)."""
    x, y = Q[:, 0], Q[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    crosses = (y > q[1]) != (yn > q[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = x + (q[1] - y) * (xn - x) / (yn - y)
    return bool(np.count_nonzero(crosses & (xs > q[0])) % 2)


def _face_axis(mesh, a: np.ndarray) -> np.ndarray:
    """``a`` turned onto the nearest normal of a planar face (facet) of the mesh with at least 1 %
    of its area, when within :data:`FACE_SNAP`; else ``a``."""
    normals = np.asarray(mesh.facets_normal, dtype=float).reshape(-1, 3)
    areas = np.asarray(mesh.facets_area, dtype=float).reshape(-1)
    big = normals[areas >= 0.01 * float(mesh.area)] if normals.size else normals
    if not len(big):
        return a
    cos = big @ a
    k = int(np.argmax(np.abs(cos)))
    if abs(cos[k]) >= np.cos(FACE_SNAP):
        return np.sign(cos[k]) * big[k] / np.linalg.norm(big[k])
    return a


def _end_sections(mesh, a: np.ndarray):
    """The mesh's cross-sections :data:`SECTION_DEPTH` of its extent inside each end along unit
    ``a`` (the far end first): ``(level, loops, u, v)`` per section that trimesh could cut, the
    loops as 2D points in the plane's basis ``u, v`` (shape (m, 2) each)."""
    u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    proj = mesh.vertices @ a
    lo, hi = float(proj.min()), float(proj.max())
    for level in (hi - SECTION_DEPTH * (hi - lo), lo + SECTION_DEPTH * (hi - lo)):
        try:
            section = mesh.section(plane_origin=level * a, plane_normal=a)
        except Exception:  # noqa: BLE001 - trimesh raises assorted errors on degenerate cuts
            section = None
        if section is None:
            continue
        loops = [np.asarray(d, dtype=float) for d in section.discrete if len(d) >= 4]
        yield level, [np.stack([L @ u, L @ v], axis=1) for L in loops], u, v


def hole_sections(container: Part, axis) -> list:
    """The holes of the container's cross-sections near both ends along ``axis``.

    The axis is first turned onto a planar face's normal when one is within :data:`FACE_SNAP`.
    The container is cut :data:`SECTION_DEPTH` of its extent inside each end; a loop of a section
    that lies inside another loop of it is a hole (its area centroid and area). This finds a
    cavity anywhere in the container, where the line through the centroid
    (:func:`find_cavity`'s first choice) meets only material: a plate with an off-centre hole.

    Returns
    -------
    list of HoleSection
        Largest first.
    """
    mesh = container.trimesh()
    a = np.asarray(axis, dtype=float)
    a = _face_axis(mesh, a / np.linalg.norm(a))
    out = []
    for level, flat, u, v in _end_sections(mesh, a):
        for i, Q in enumerate(flat):
            area, c = _loop_area_centroid(Q)
            if area == 0.0 or not any(j != i and _inside_loop(Q[0], P) for j, P in enumerate(flat)):
                continue
            out.append(HoleSection(level * a + c[0] * u + c[1] * v, abs(area), a))
    # A through hole appears at both ends: keep one per line.
    kept = []
    for h in sorted(out, key=lambda h: -h.area):
        if not any(np.linalg.norm((h.centre - k.centre) - ((h.centre - k.centre) @ a) * a) < 1e-3 * np.sqrt(k.area)
                   for k in kept):
            kept.append(h)
    return kept


TILT_AREAS = 0.02
"""Relative: two holes at opposite ends of the container whose areas agree within this are read
as the two ends of one through hole (:func:`tilted_holes`)."""


def tilted_holes(holes) -> list:
    """Through holes tilted from the sections' axis: pairs of :func:`hole_sections` at opposite
    ends of the container, of equal areas (within :data:`TILT_AREAS`), whose centres are not on
    one line along the axis (a straight through hole's two ends are kept once by
    :func:`hole_sections`). The hole's axis is the line through the two centres.

    Returns
    -------
    list of HoleSection
        Per pair: ``centre`` the midpoint of the two centres, ``axis`` the unit direction from
        one to the other (towards the first's end), ``area`` the mean of the two sections'
        areas times the cosine of the tilt (the hole's own cross-section); largest first.
    """
    out = []
    for i, h in enumerate(holes):
        a = np.asarray(h.axis, dtype=float)
        for k in holes[i + 1:]:
            d = np.asarray(h.centre, dtype=float) - np.asarray(k.centre, dtype=float)
            along = float(d @ a)
            if abs(along) <= 1e-12 or abs(h.area - k.area) > TILT_AREAS * max(h.area, k.area):
                continue
            lateral = float(np.linalg.norm(d - along * a))
            if lateral <= 1e-3 * np.sqrt(h.area):
                continue
            t = d / np.linalg.norm(d)
            out.append(HoleSection(0.5 * (h.centre + k.centre), 0.5 * (h.area + k.area) * abs(float(t @ a)), t, True))
    return sorted(out, key=lambda h: -h.area)


def end_section_area(part: Part) -> float | None:
    """Square metres: the smaller of the part's cross-section areas :data:`SECTION_DEPTH` of its
    length inside each end along :func:`part_axis` (material only: loops inside an odd number of
    others are holes and count negative), or None when the part has no distinct axis. For an
    insertor, the section that enters a hole first (a pin's, not its head's)."""
    try:
        a = part_axis(part)
    except MeshError:
        return None
    areas = []
    for _, flat, _, _ in _end_sections(part.trimesh(), a):
        total = 0.0
        for i, Q in enumerate(flat):
            depth = sum(1 for j, P in enumerate(flat) if j != i and _inside_loop(Q[0], P))
            total += (-1.0 if depth % 2 else 1.0) * abs(_loop_area_centroid(Q)[0])
        areas.append(total)
    return min(areas) if areas else None


def find_cavity(container: Part, axis=None, *, point=None) -> Cavity:
    """Locate the cavity on the container's axis line (through its centroid, or ``point``).

    Parameters
    ----------
    container : Part
    axis : array-like, shape (3,), optional
        Default: :func:`part_axis` of the container, turned onto a planar face's normal within
        :data:`FACE_SNAP` (as :func:`hole_sections`).
    point : array-like, shape (3,), optional
        A point of the axis line (container frame, metres): a hole's centre from
        :func:`hole_sections`. Default: the container's centroid.

    Raises
    ------
    MeshError
        When the axis line passes through material at both ends (no opening along the axis).
    """
    mesh = container.trimesh()
    a = _face_axis(mesh, part_axis(container)) if axis is None else check_vector(axis, "axis", size=3)
    a = a / np.linalg.norm(a)
    centre = np.asarray(mesh.center_mass if point is None else point, dtype=float)
    proj = mesh.vertices @ a
    lo, hi = float(proj.min()), float(proj.max())
    size = hi - lo
    hits = _line_hits(mesh.triangles, centre - (centre @ a) * a, a)  # axis coordinates of crossings
    eps = 1e-9 * max(size, 1.0)
    if hits.size == 0:
        return Cavity(a, centre, hi, None, lo)
    top_open = hits.max() < hi - eps
    bottom_open = hits.min() > lo + eps
    if top_open:
        return Cavity(a, centre, hi, float(hits.max()), lo)
    if bottom_open:
        return Cavity(-a, centre, -lo, float(-hits.min()), -hi)
    raise MeshError(f"{container.source or container.name}: the container's axis line meets material at both ends, "
                    "so no cavity opens along it; give the trajectory in the configuration")


PIN_RATIO = 0.8
"""A container's end section is a pin (:func:`find_pin`) when its material is one loop whose area
is at most this fraction of the other end's: a prism's two ends are equal, a pin on a base is
much smaller than the base."""


def find_pin(container: Part, axis=None) -> Cavity:
    """A protrusion at one end of the container along the axis, for an insertor with the cavity:
    a sleeve, a bearing or a gear put over a pin or a shaft.

    The container is cut :data:`SECTION_DEPTH` of its extent inside each end (as
    :func:`hole_sections`); an end whose material is a single loop of at most :data:`PIN_RATIO`
    of the other end's area is the pin's. The result reads as a through cavity whose opening is
    the pin's end and whose far side is the container's other end, on the line through the pin
    section's area centroid: the insertor's leading end goes from clear of the pin's tip to the
    far end, and the caller stops it where it first seats (on the base, or with a blind bore on
    the pin's tip; :func:`pipeline.config.build_trajectory`).

    Raises
    ------
    MeshError
        When neither end is such a pin (naming the sections' areas).
    """
    mesh = container.trimesh()
    a = _face_axis(mesh, part_axis(container)) if axis is None else check_vector(axis, "axis", size=3)
    a = _face_axis(mesh, a / np.linalg.norm(a))
    proj = mesh.vertices @ a
    lo, hi = float(proj.min()), float(proj.max())
    ends = []
    for level, flat, u, v in _end_sections(mesh, a):
        outer = [Q for i, Q in enumerate(flat) if not any(j != i and _inside_loop(Q[0], P) for j, P in enumerate(flat))]
        areas = [_loop_area_centroid(Q) for Q in outer]
        total = sum(abs(x) for x, _ in areas)
        centre = areas[0][1] if len(areas) == 1 else None
        ends.append((level, total, None if centre is None else level * a + centre[0] * u + centre[1] * v))
    if len(ends) == 2:
        (l0, a0, c0), (l1, a1, c1) = sorted(ends, key=lambda e: e[1])
        if c0 is not None and a0 > 0 and a0 <= PIN_RATIO * a1:
            d = a if l0 > 0.5 * (lo + hi) else -a
            return Cavity(d, c0, float((mesh.vertices @ d).max()), None, float((mesh.vertices @ d).min()))
    text = ", ".join(f"{x * 1e6:.4g} mm^2" for _, x, _ in ends) or "none could be cut"
    raise MeshError(f"{container.source or container.name}: no pin at either end of the container along "
                    f"{np.round(a, 6).tolist()} (its end sections' material areas: {text}; a pin is one loop at "
                    f"most {PIN_RATIO:g} of the other end's)")


def _rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector u to unit vector v."""
    from scipy.spatial.transform import Rotation

    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(np.clip(u @ v, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def nominal_trajectory(insertor: Part, container: Part, *, depth: float | None = None,
                       clearance_start: float | None = None, cavity: Cavity | None = None,
                       flip: bool = False, insertor_point=None) -> Trajectory:
    """The straight insertion along the container's cavity axis.

    Parameters
    ----------
    insertor, container : Part
        In their own mesh frames; if the two frames roughly agree (a CAD assembly), the insertor's
        orientation about and along its axis is kept as close to the given one as possible.
    depth : float, optional
        Metres past the opening that the insertor's leading end reaches at s = 1. Default: the floor
        of a blind hole, the far side of a through hole. A depth beyond a blind hole's floor is an
        error.
    clearance_start : float, optional
        Metres between the leading end and the opening at s = 0; default 10% of the insertor's length.
    cavity : Cavity, optional
        Default: :func:`find_cavity`.
    flip : bool
        Turn the insertor end for end (the larger of the two turns that align its axis): for a
        part modelled the other way up, like a cap whose open end faces away from its peg.
    insertor_point : array-like, shape (3,), optional
        A point of the insertor (its frame, metres) put on the cavity's axis line instead of its
        centroid: the centre of a sleeve's bore that is off the sleeve's centroid.

    Returns
    -------
    Trajectory
        ``insertor2container`` from clear of the opening to the goal, without rotation. Lateral
        offsets below :data:`SNAP` of the parts' size (the model's default resolution: the
        centroids of two tessellated symmetric parts differ by nanometres) are set to zero, and
        a rotation within 1e-9 of one by multiples of 90 degrees is made exact, so that an
        automatic trajectory is as exact as one given by poses.
    """
    cav = find_cavity(container) if cavity is None else cavity
    axis = _snap(cav.axis, SNAP)
    cav = Cavity(axis / np.linalg.norm(axis), cav.point, cav.opening, cav.floor, cav.far_side)
    try:
        a_ins = part_axis(insertor)
    except MeshError:  # equal principal moments (a sphere, a cube): any axis; keep the part's orientation
        a_ins = cav.axis
    ins_mesh = insertor.trimesh()
    # Point the insertor's axis along the cavity axis with the smaller turn (frames of an assembly).
    target = cav.axis if (a_ins @ cav.axis >= 0) != bool(flip) else -cav.axis
    R = _snap_rotation(_rotation_between(a_ins, target))
    verts = insertor.vertices @ R.T
    centroid = np.asarray(ins_mesh.center_mass if insertor_point is None else insertor_point, dtype=float) @ R.T
    # Leading end: the insertor's extreme point against the cavity axis (it enters first).
    along = verts @ cav.axis
    leading, trailing = float(along.min()), float(along.max())
    length = trailing - leading
    gap = 0.1 * length if clearance_start is None else float(clearance_start)
    if gap < 0:
        raise InputError(f"clearance_start must be nonnegative; got {clearance_start!r}")
    if depth is None:
        goal_level = cav.floor if cav.floor is not None else cav.far_side
    else:
        if depth <= 0:
            raise InputError(f"depth must be positive; got {depth!r}")
        goal_level = cav.opening - float(depth)
        if cav.floor is not None and goal_level < cav.floor - 1e-12:
            raise InputError(f"depth {depth} goes past the blind hole's floor ({cav.opening - cav.floor:.6g} deep)")
    # Lateral: the insertor's centroid (or ``insertor_point``) on the cavity axis line.
    lateral = (cav.point - (cav.point @ cav.axis) * cav.axis) - (centroid - (centroid @ cav.axis) * cav.axis)
    size = float(max(np.ptp(container.vertices, axis=0).max(), np.ptp(insertor.vertices, axis=0).max()))
    lateral = _snap(lateral, SNAP * size)
    start_p = _snap(lateral + (cav.opening + gap - leading) * cav.axis, 1e-12 * size)
    goal_p = _snap(lateral + (goal_level - leading) * cav.axis, 1e-12 * size)
    return Trajectory(Pose(R, start_p), Pose(R, goal_p))


COAXIAL_SNAP = 0.02
"""Fraction of the container's largest cylinder or cone radius: an automatic trajectory
whose insertor axis passes this close to the container's (both parts' surfaces of revolution
parallel to the insertion) is moved onto it (:func:`coaxial_trajectory`)."""
COAXIAL_TILT = 1e-3
"""Radians: the largest turn of the insertor that :func:`coaxial_trajectory` makes."""


def coaxial_trajectory(insertor: Part, container: Part, trajectory: Trajectory, profiles=None):
    """The trajectory moved across the insertion so that the insertor's surfaces of revolution
    are coaxial with the container's, when they nearly are; else None.

    Why: an automatic trajectory puts the insertor's centroid on the hole section's centre. For a
    round peg the centroid is on the axis, but for a D-shaped shaft (a cylinder with a flat) in a
    D-shaped hole the two centroids sit off their cylinders' axes by amounts that differ with the
    clearance (micrometres): the cylinders are then not coaxial, and the rims and cylinders are
    not read as contacts of smooth elements (:mod:`pipeline.contacts.revolution`). The nominal
    pose of such a fit is its cylinders' common axis.

    Parameters
    ----------
    insertor, container : Part
    trajectory : Trajectory
        Straight, without rotation.
    profiles : (Profile or None, Profile or None), optional
        The parts' :func:`pipeline.contacts.revolution.profile` when the caller has them.

    Returns
    -------
    (Trajectory, float) or None
        The moved trajectory (turned by at most :data:`COAXIAL_TILT`) and how far its goal's
        translation moved (metres); None when the parts have no
        surfaces of revolution parallel to the insertion, are coaxial already (within the
        revolution model's tolerance) or their axes are farther apart than
        :data:`COAXIAL_SNAP` of the container's radius.
    """
    from .contacts.revolution import _PARALLEL, placed, profile

    twist = trajectory.twist()
    if np.linalg.norm(twist[3:]) > 0 or np.linalg.norm(twist[:3]) == 0:
        return None
    pi, pc = profiles if profiles is not None else (profile(insertor), profile(container))
    if pi is None or pc is None:
        return None
    goal = trajectory.goal
    u = twist[:3] / np.linalg.norm(twist[:3])
    a = pc.axis
    ai = goal.rotation @ pi.axis
    if np.linalg.norm(np.cross(u, a)) > _PARALLEL or np.linalg.norm(np.cross(ai, a)) > COAXIAL_TILT:
        return None
    if placed(pi, pc, goal, 0.0) is not None:
        return None  # coaxial already
    # Turn the insertor's axis onto the container's (the principal axis of inertia that aligned
    # it is off the cylinder's axis by micro-radians on a D-shaped shaft), about its own axis
    # point at the goal, then move it across onto the container's axis.
    R = _rotation_between(ai, a if ai @ a > 0 else -a) @ goal.rotation
    pivot = goal.rotation @ pi.origin + goal.translation
    d = pivot - pc.origin
    d = d - (d @ a) * a  # the insertor's axis off the container's, across it
    radius = max(float(np.abs(pc.segments[q][:, 0]).max()) for q in range(len(pc.kinds)) if pc.kinds[q] != "plane")
    if np.linalg.norm(d) > COAXIAL_SNAP * radius:
        return None

    shift = pivot - d - R @ pi.origin - goal.translation  # the goal's translation change
    out = Trajectory(Pose(R, trajectory.start.translation + shift), Pose(R, goal.translation + shift))
    return out, float(np.linalg.norm(shift))


SNAP = 1e-6
"""Relative to the parts' size: lateral offsets of an automatic trajectory below this are zero
(the same fraction as the contact states' default geometric tolerance, the model's resolution)."""


def _snap(x: np.ndarray, tol: float) -> np.ndarray:
    """Components within ``tol`` of zero set to zero."""
    x = np.array(x, dtype=float)
    x[np.abs(x) <= tol] = 0.0
    return x


def _snap_rotation(R: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """``R`` rounded to a signed permutation matrix when it is within ``tol`` of one."""
    Q = np.round(R)
    if np.all(np.abs(R - Q) <= tol) and np.allclose(Q @ Q.T, np.eye(3)):
        return Q + 0.0
    return R
