"""Smooth surface patches of a tessellated part, and the primitive each one is (issue 16, first part).

A CAD tessellation turns a cylinder into dozens of facets; as polyhedral features each facet is
a face and each crease between two facets an edge, so the contact states depend on the mesher.
This module finds the surfaces the mesher approximated: :func:`smooth_patches` splits the mesh
into patches at creases (adjacent triangles whose normals differ by more than ``crease_angle``)
and fits each patch, in order, with a plane, a cylinder and a cone, to its vertices (which a
tessellation puts on the exact surface, while its facets cut chords):

- plane: the vertices' least-squares plane (SVD);
- cylinder: the axis is the direction the patch's face normals are all perpendicular to (the
  smallest right singular vector of the normals), the radius and centre a circle fitted to the
  vertices projected along it (algebraic least squares);
- cone: the axis is the direction the facet normals make one angle with (``n . a = c`` for
  all normals: the null vector of ``[N, -1]``), the apex the least-squares point of the facets'
  planes (each holds it), the half-angle from the vertices' distances to the axis against their
  heights.

A fit is accepted when every vertex lies within ``tolerance`` (relative to the part's size) of
the surface; the first accepted of plane, cylinder, cone is the patch's type. A patch none of
them fits may be a tessellated surface of revolution whose pieces join tangentially (a fillet
between a cylinder and a face): :func:`_revolved_patches` reads its vertices as rings about a
principal axis and splits them into the runs that one line or one arc fits (cylinders, cones,
planes, tori). Otherwise the patch is ``"facets"`` (kept as its planar facets, and said so). The crease angle decides what is a prism and what a
tessellated round: the default, 20 degrees, keeps prisms of up to 17 sides (a hexagon's 60
degrees, a 12-gon's 30) and reads tessellations of 18 sides or more as round.

A part read from STEP has its B-rep faces instead (:func:`brep_patches`): the exact surfaces,
including tori (fillets), whose tangent joins no crease would split.

The patches are reported by ``pipeline inspect``; those that are surfaces of revolution about
the insertion axis become the contact states' smooth elements (:mod:`pipeline.contacts.revolution`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parts import Part

__all__ = ["SurfacePatch", "smooth_patches", "brep_patches", "CREASE_ANGLE", "FIT_TOLERANCE"]

CREASE_ANGLE = float(np.radians(20.0))
"""Radians: adjacent triangles whose normals differ by more than this meet at a crease."""

FIT_TOLERANCE = 1e-4
"""Relative to the part's size: how far a patch's vertices may lie from its fitted primitive (the
parts' planarity tolerance too: OBJ files in metres round coordinates to 1e-6 m, 2e-5 of the
Factory hole's 25 mm). The vertices of a regular prism lie on a cylinder as well: the crease
angle, not this tolerance, tells a prism from a tessellated round."""


@dataclass(frozen=True)
class SurfacePatch:
    """One smooth patch of a part's surface.

    Attributes
    ----------
    kind : {"plane", "cylinder", "cone", "facets"}
    triangles : ndarray of int, shape (t,)
        The mesh triangles of the patch.
    area : float
        Square metres.
    axis : ndarray, shape (3,)
        Plane: its unit normal (outward); cylinder and cone: the unit axis (part frame).
    point : ndarray, shape (3,)
        Plane: a point on it; cylinder: a point on the axis; cone: the apex (metres).
    radius : float or None
        Cylinder: metres.
    half_angle : float or None
        Cone: radians between the axis and the surface.
    residual : float
        Metres: the largest distance of a vertex from the fitted surface.
    minor_radius : float or None
        Torus (from STEP only): the tube's radius, metres; ``radius`` is then the major radius and
        ``point`` the centre.
    """

    kind: str
    triangles: np.ndarray
    area: float
    axis: np.ndarray
    point: np.ndarray
    radius: float | None
    half_angle: float | None
    residual: float
    minor_radius: float | None = None

    def describe(self, unit: float = 1e-3) -> str:
        """One line, lengths in ``unit`` metres (millimetres by default)."""
        u = "mm" if unit == 1e-3 else "m"
        axis = np.round(self.axis, 4).tolist()
        if self.kind == "plane":
            return f"plane, normal {axis}, {len(self.triangles)} triangles"
        if self.kind == "cylinder":
            return (f"cylinder, radius {self.radius / unit:.6g} {u}, axis {axis} through "
                    f"{np.round(self.point / unit, 4).tolist()} {u}, {len(self.triangles)} triangles")
        if self.kind == "cone":
            return (f"cone, half-angle {np.degrees(self.half_angle):.4g} deg, axis {axis}, apex "
                    f"{np.round(self.point / unit, 4).tolist()} {u}, {len(self.triangles)} triangles")
        if self.kind == "torus":
            return (f"torus, radius {self.radius / unit:.6g} {u}, tube {self.minor_radius / unit:.6g} {u}, "
                    f"axis {axis}, {len(self.triangles)} triangles")
        return f"facets (no plane, cylinder or cone within the tolerance), {len(self.triangles)} triangles"


def _patches(mesh, crease: float) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    adj = np.asarray(mesh.face_adjacency)
    smooth = np.asarray(mesh.face_adjacency_angles) <= crease
    t = len(mesh.faces)
    graph = coo_matrix((np.ones(int(smooth.sum())), (adj[smooth, 0], adj[smooth, 1])), shape=(t, t))
    return connected_components(graph, directed=False)[1]


def _fit_plane(V, N):
    c = V.mean(axis=0)
    n = np.linalg.svd(V - c, full_matrices=False)[2][-1]
    if n @ N.mean(axis=0) < 0:
        n = -n
    return n, c, float(np.abs((V - c) @ n).max())


def _fit_cylinder(V, N):
    a = np.linalg.svd(N, full_matrices=False)[2][-1]  # the normals are all perpendicular to the axis
    if np.abs(N @ a).max() > 1e-3:
        return None
    b = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    b /= np.linalg.norm(b)
    c = np.cross(a, b)
    x, y = V @ b, V @ c
    # Circle x^2 + y^2 = 2 x0 x + 2 y0 y + k (algebraic least squares), r^2 = k + x0^2 + y0^2.
    M = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(M, x * x + y * y, rcond=None)
    x0, y0, k = sol
    r = float(np.sqrt(max(k + x0 * x0 + y0 * y0, 0.0)))
    centre = x0 * b + y0 * c
    d = V - centre
    radial = np.linalg.norm(d - np.outer(d @ a, a), axis=1)
    # The arc must turn: a patch whose normals span less than a degree is a plane, not a cylinder.
    if np.ptp(np.arctan2(N @ c, N @ b)) < np.radians(1.0) or r <= 0:
        return None
    return a, centre + ((V.mean(axis=0) - centre) @ a) * a, r, float(np.abs(radial - r).max())


def _fit_cone(V, N):
    A = np.column_stack([N, -np.ones(len(N))])
    w = np.linalg.svd(A, full_matrices=False)[2][-1]
    a, cos = w[:3], w[3]
    scale = np.linalg.norm(a)
    if scale < 1e-12:
        return None
    a, cos = a / scale, cos / scale
    if cos < 0:
        a, cos = -a, -cos
    if np.abs(N @ a - cos).max() > _CONE_NORMALS or not 1e-3 < cos < 1 - 1e-3:
        return None
    return a


_CONE_NORMALS = 0.05
"""How far (in cos) the facet normals may leave one angle with the first axis estimate: loose,
since facets that are not along the rulings (a mesher's diagonals) tilt their normals; the
vertices decide (:func:`_fit_cone_patch`)."""


def _cone_residuals(V, apex, a, half):
    d = V - apex
    along = d @ a
    radial = np.linalg.norm(d - np.outer(along, a), axis=1)
    return radial * np.cos(half) - np.abs(along) * np.sin(half)


def _fit_cone_patch(V, N, centres):
    """(axis, apex, half-angle, residual) of the cone through a patch's vertices, or None.

    A first estimate from the facets (the axis the normals make one angle with, the apex the
    least-squares point of the facet planes, which pass through it when the facets run along
    the rulings), then the vertices' distances to the cone minimised over apex, axis and
    half-angle (scipy's least_squares), since a mesher's facets need not run along rulings.
    """
    from scipy.optimize import least_squares

    a = _fit_cone(V, N)
    if a is None:
        return None
    apex, *_ = np.linalg.lstsq(N, np.einsum("ij,ij->i", N, centres), rcond=None)
    d = V - apex
    along = d @ a
    radial = np.linalg.norm(d - np.outer(along, a), axis=1)
    half = float(np.arctan2((radial * np.abs(along)).sum(), (along * along).sum()))
    res = _cone_residuals(V, apex, a, half)
    scale = float(np.ptp(V, axis=0).max()) or 1.0
    if np.abs(res).max() > 1e-9 * scale and len(V) >= 7:
        b = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        b /= np.linalg.norm(b)
        c = np.cross(a, b)

        def unpack(x):
            axis = a + x[3] * b + x[4] * c
            return apex + x[:3] * scale, axis / np.linalg.norm(axis), half + x[5]

        fit = least_squares(lambda x: _cone_residuals(V, *unpack(x)) / scale, np.zeros(6), method="lm")
        apex2, a2, half2 = unpack(fit.x)
        res2 = _cone_residuals(V, apex2, a2, half2)
        if 0 < half2 < np.pi / 2 and np.abs(res2).max() < np.abs(res).max():
            apex, a, half, res = apex2, a2, half2, res2
    return a, apex, half, float(np.abs(res).max())


def smooth_patches(part: Part, *, crease_angle: float = CREASE_ANGLE, tolerance: float = FIT_TOLERANCE) -> list:
    """The part's smooth surface patches, each fitted with a plane, cylinder or cone.

    Parameters
    ----------
    part : Part
    crease_angle : float
        Radians (default :data:`CREASE_ANGLE`).
    tolerance : float
        Relative to the part's size (default :data:`FIT_TOLERANCE`).

    Returns
    -------
    list of SurfacePatch, largest area first
    """
    mesh = part.trimesh()
    size = float(np.ptp(part.vertices, axis=0).max())
    tol = tolerance * size
    label = _patches(mesh, crease_angle)
    area = np.asarray(mesh.area_faces)
    order = np.argsort(label, kind="stable")
    splits = np.flatnonzero(np.r_[True, label[order][1:] != label[order][:-1], True])
    out = []
    for lo, hi in zip(splits[:-1], splits[1:]):
        tris = np.sort(order[lo:hi])
        ids = np.unique(np.asarray(mesh.faces)[tris])
        V = part.vertices[ids]
        N = np.asarray(mesh.face_normals)[tris]
        total = float(area[tris].sum())
        n, c, res = _fit_plane(V, N)
        if res <= tol:
            out.append(SurfacePatch("plane", tris, total, n, c, None, None, res))
            continue
        cyl = _fit_cylinder(V, N)
        if cyl is not None and cyl[3] <= tol:
            out.append(SurfacePatch("cylinder", tris, total, cyl[0], cyl[1], cyl[2], None, cyl[3]))
            continue
        cone = _fit_cone_patch(V, N, np.asarray(mesh.triangles_center)[tris]) if len(tris) >= 3 else None
        if cone is not None and cone[3] <= tol:
            out.append(SurfacePatch("cone", tris, total, cone[0], cone[1], None, cone[2], cone[3]))
            continue
        revolved = _revolved_patches(part, mesh, tris, tol) if len(tris) >= 8 else None
        if revolved:
            out += revolved
            continue
        out.append(SurfacePatch("facets", tris, total, n, c, None, None, res))
    return sorted(out, key=lambda p: (-p.area, int(p.triangles[0])))


def brep_patches(part: Part) -> list:
    """A STEP part's smooth patches: one per exact surface (B-rep faces on one plane, cylinder,
    cone or torus merged: CAD tools split a cylinder at its seam), with the triangles that
    tessellate it; other surfaces (splines, spheres, ...) are ``"facets"``.

    Returns
    -------
    list of SurfacePatch, largest area first; empty when the part carries no B-rep faces.
    """
    if not part.surfaces or part.triangle_surface is None:
        return []
    size = float(np.ptp(part.vertices, axis=0).max())
    q = FIT_TOLERANCE * size
    mesh = part.trimesh()
    area = np.asarray(mesh.area_faces)
    groups = {}
    for k, x in enumerate(part.surfaces):
        tris = np.flatnonzero(part.triangle_surface == k)
        if tris.size == 0:
            continue
        if x.kind in ("plane", "cylinder", "cone", "torus") and x.axis is not None:
            a = np.asarray(x.axis, dtype=float)
            sign = 1.0 if x.kind == "plane" else (1.0 if a[np.argmax(np.abs(a))] > 0 else -1.0)
            a = sign * a
            if x.kind == "plane":
                where = (round(float(a @ x.point) / q),)
            else:  # a point of the axis line: the one nearest the origin
                c = np.asarray(x.point, dtype=float)
                where = tuple(np.round((c - (c @ a) * a) / q).astype(int).tolist())
                if x.kind != "cylinder":
                    where += (round(float(c @ a) / q),)
            key = (x.kind, tuple(np.round(a * 1e6).astype(int).tolist()), where,
                   round((x.radius or 0.0) / q), round((x.minor_radius or 0.0) / q),
                   round(float(x.half_angle or 0.0) * 1e6))
        else:
            key = ("facets", k)
        groups.setdefault(key, []).append((k, tris))
    out = []
    for key, members in groups.items():
        tris = np.sort(np.concatenate([t for _, t in members]))
        x = part.surfaces[members[0][0]]
        kind = key[0]
        axis = np.asarray(x.axis, dtype=float) if x.axis is not None else np.zeros(3)
        point = np.asarray(x.point, dtype=float) if x.point is not None else np.zeros(3)
        out.append(SurfacePatch(kind, tris, float(area[tris].sum()), axis, point,
                                x.radius if kind in ("cylinder", "torus") else None,
                                x.half_angle if kind == "cone" else None, 0.0,
                                x.minor_radius if kind == "torus" else None))
    out.sort(key=lambda p: -p.area)
    return out


REVOLVED_TANGENTIAL = 0.1
"""Largest tangential component (about the axis) of a patch's facet normals for
:func:`_revolved_patches` to read it as a tessellated surface of revolution (a 72-gon's
triangles: about 0.015)."""


def _clusters(P: np.ndarray, tol: float) -> np.ndarray:
    """Labels of the points ``P`` (n, 2) split first by their second coordinate, then by their
    first, wherever sorted neighbours are more than ``tol`` apart (O(n log n))."""
    label = np.zeros(len(P), dtype=int)
    for axis in (1, 0):
        order = np.lexsort((P[:, axis], label))
        key, x = label[order], P[order, axis]
        label = np.empty(len(P), dtype=int)
        label[order] = np.cumsum(np.r_[True, (key[1:] != key[:-1]) | (np.diff(x) > tol)]) - 1
    return label


def _revolved_patches(part: Part, mesh, tris: np.ndarray, tol: float) -> list | None:
    """A smooth patch that no single primitive fits (a fillet joining a cylinder and a face
    tangentially, with no crease between them), read as a tessellated surface of revolution: its
    vertices lie on rings about one of the part's principal axes; the rings, in order along the
    meridian, are split greedily into the longest runs that one line (a cylinder, cone or plane)
    or one circular arc (a torus: four rings at least, radius at most the part's size, and only
    where it runs farther than the line) fits within ``tol``; each run's triangles are one patch. None
    when the patch is not such a surface (normals off the meridian planes, rings that do not
    form one meridian line)."""
    faces = np.asarray(mesh.faces)[tris]
    N = np.asarray(mesh.face_normals)[tris]
    C = np.asarray(mesh.triangles_center)[tris]
    o = np.asarray(mesh.center_mass, dtype=float)
    best = None
    for a in np.asarray(mesh.principal_inertia_vectors, dtype=float):
        a = a / np.linalg.norm(a)
        d = C - o
        radial = d - np.outer(d @ a, a)
        u = radial / np.maximum(np.linalg.norm(radial, axis=1), 1e-300)[:, None]
        tangential = float(np.abs(np.einsum("ij,ij->i", N, np.cross(a, u))).max())
        if best is None or tangential < best[0]:
            best = (tangential, a)
    if best is None or best[0] > REVOLVED_TANGENTIAL:
        return None
    a = best[1]
    ids = np.unique(faces)
    d = part.vertices[ids] - o
    z = d @ a
    rho = np.linalg.norm(d - np.outer(z, a), axis=1)
    P = np.column_stack([rho, z])
    # Rings: vertices at one (rho, z) within the tolerance (split in z, then in rho, where sorted
    # neighbours are farther apart than it: every vertex of a ring is at one point of the plane).
    ring = _clusters(P, tol)
    where = np.full(int(ids.max()) + 1, -1)
    where[ids] = ring
    R = int(ring.max()) + 1
    centre = np.array([P[ring == k].mean(axis=0) for k in range(R)])
    spread = max(float(np.abs(P - centre[ring]).max()), 0.0)
    if spread > tol:
        return None
    # The rings in order along the meridian: a path through the mesh's edges between rings.
    fr = where[faces]
    e = np.concatenate([fr[:, [0, 1]], fr[:, [1, 2]], fr[:, [2, 0]]])
    e = np.unique(np.sort(e[e[:, 0] != e[:, 1]], axis=1), axis=0)
    degree = np.bincount(e.ravel(), minlength=R)
    if R < 2 or degree.max() > 2 or (degree == 1).sum() != 2:
        return None
    nxt = {k: [] for k in range(R)}
    for x, y in e.tolist():
        nxt[x].append(y)
        nxt[y].append(x)
    order = [int(np.flatnonzero(degree == 1)[0])]
    while len(order) < R:
        step = [y for y in nxt[order[-1]] if y not in order[-2:]]
        if not step:
            return None
        order.append(step[0])
    Q = centre[order]
    size = float(np.ptp(part.vertices, axis=0).max())

    def line_fits(i, j):
        A, B = Q[i], Q[j]
        t = B - A
        L = float(np.linalg.norm(t))
        if L == 0:
            return False
        nrm = np.array([t[1], -t[0]]) / L
        return bool(np.abs((Q[i:j + 1] - A) @ nrm).max() <= tol)

    def arc_fit(i, j):
        X = Q[i:j + 1]
        M = np.column_stack([2 * X[:, 0], 2 * X[:, 1], np.ones(len(X))])
        sol, *_ = np.linalg.lstsq(M, (X * X).sum(axis=1), rcond=None)
        c = sol[:2]
        r = float(np.sqrt(max(sol[2] + c @ c, 0.0)))
        if r <= 0 or np.abs(np.linalg.norm(X - c, axis=1) - r).max() > tol:
            return None
        return c, r

    runs = []  # (kind, i, j, data)
    i = 0
    while i < R - 1:
        j = i + 1
        while j + 1 < R and line_fits(i, j + 1):
            j += 1
        # An arc needs four rings (any three lie on a circle) and must do better than the line.
        k = i + 3
        arc = None
        while k < R and arc_fit(i, k) is not None and arc_fit(i, k)[1] <= size:
            arc, k = (arc_fit(i, k), k), k + 1
        if arc is not None and arc[1] > j:
            (c, r), j = arc
            runs.append(("torus", i, j, (c, r)))
        else:
            runs.append(("line", i, j, None))
        i = j
    position = np.empty(R, dtype=int)
    position[order] = np.arange(R)
    tri_lo, tri_hi = position[fr].min(axis=1), position[fr].max(axis=1)
    area = np.asarray(mesh.area_faces)[tris]
    out = []
    # A face across the axis meshed from its rim alone (a disc's fan: every corner on one ring)
    # is a plane of its own, not part of the run through that ring.
    disc = (tri_lo == tri_hi) & (np.abs(N @ a) > 1.0 - 1e-6)
    for k in np.unique(tri_lo[disc]):
        mine = disc & (tri_lo == k)
        nrm = a if float(np.mean(N[mine] @ a)) > 0 else -a
        out.append(SurfacePatch("plane", tris[mine], float(area[mine].sum()), nrm, o + Q[k, 1] * a, None, None, 0.0))
    taken = disc.copy()
    for kind, i, j, data in runs:
        mine = (tri_lo >= i) & (tri_hi <= j) & ~taken
        taken |= mine
        t = tris[mine]
        if t.size == 0:
            continue
        A, B = Q[i], Q[j]
        if kind == "torus":
            c, r = data
            patch = SurfacePatch("torus", t, float(area[mine].sum()), a, o + c[1] * a, float(c[0]), None, 0.0, r)
        elif abs(B[0] - A[0]) <= tol:
            patch = SurfacePatch("cylinder", t, float(area[mine].sum()), a, o, float(0.5 * (A[0] + B[0])), None, 0.0)
        elif abs(B[1] - A[1]) <= tol:
            nrm = a if float(np.mean(N[mine] @ a)) > 0 else -a
            patch = SurfacePatch("plane", t, float(area[mine].sum()), nrm, o + 0.5 * (A[1] + B[1]) * a, None, None, 0.0)
        else:
            slope = (B[0] - A[0]) / (B[1] - A[1])  # d rho / d z
            apex = A[1] - A[0] / slope
            patch = SurfacePatch("cone", t, float(area[mine].sum()), a, o + apex * a, None,
                                 float(np.arctan(abs(slope))), 0.0)
        out.append(patch)
    return out if sum(len(p.triangles) for p in out) == len(tris) else None
