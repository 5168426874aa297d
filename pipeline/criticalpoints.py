"""Critical points of a straight insertion: where the set of feature pairs within the contact horizon changes.

Feature pairs are vertex-face (insertor vertex, container face), face-vertex (insertor face,
container vertex) and edge-edge (insertor edge, container edge), over the features of
:func:`pipeline.parts.extract_features`. A pair is *within the horizon* h at s when the distance
between its features, with the insertor at ``trajectory.pose(s)``, is at most h (h: the clearance
plus the perturbation bounds; a tiny h for zero-clearance nominal parts like the paper's).

For a straight, rotation-free trajectory every pair's distance is a convex function of s (a point
or segment moving along a line against a convex triangle or segment), so each pair is within the
horizon on one interval of s. :func:`critical_points` finds the intervals exactly (to floating-point
resolution: a vectorised golden-section search for the minimum, then bisection for both ends),
after an axis-aligned bounding-box sweep that discards pairs that never come near, merges the
triangle-level intervals of each polygon face, and reports the interval ends inside [0, 1] as
critical points. Each critical point carries python-fcl's minimum distance between the two meshes
at that pose; the tests check that it equals the smallest reported gap (to 1e-3 of the horizon: the
features idealise a subdivided edge as one straight edge, which differs from rounded mesh
coordinates by nanometres on the Factory parts).

Trajectories that rotate go through :func:`critical_points_sampled`: the pair set (by
:func:`pairs_within`) at evenly spaced s, recursive bisection where it changes. On straight
trajectories both methods give the same critical points (tested), which cross-checks the exact one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .distance import point_mesh_distance, point_triangle_distance, segment_segment_distance
from .errors import InputError
from .parts import Features, Part, extract_features
from .trajectory import Pose, Trajectory

__all__ = ["FeaturePair", "CriticalPoint", "critical_points", "critical_points_sampled", "pairs_within", "fcl_distance",
           "Clearance", "nominal_clearance"]


@dataclass(frozen=True)
class FeaturePair:
    """A candidate contact: ``kind`` is "vertex-face", "face-vertex" or "edge-edge"; ``insertor`` and
    ``container`` index the features (vertex: mesh vertex index; face and edge: index in Features);
    ``gap`` is their distance at the critical point, metres."""

    kind: str
    insertor: int
    container: int
    gap: float

    def to_dict(self) -> dict:
        return {"kind": self.kind, "insertor": self.insertor, "container": self.container, "gap": self.gap}


@dataclass(frozen=True)
class CriticalPoint:
    """A parameter where the set of feature pairs within the horizon changes.

    Attributes
    ----------
    s : float
        Where the critical point is reported: the last event of its group, when all the group's
        pairs are within the horizon.
    s_range : (float, float)
        First and last event of the group (equal for an isolated event).
    pose : Pose
        ``insertor2container`` at s.
    event : str
        Which pairs enter and leave the horizon there, by kind.
    pairs : tuple of FeaturePair
        Every pair within the horizon at s.
    entering, leaving : tuple of FeaturePair
    fcl_distance : float
        Minimum distance between the meshes at s by python-fcl (0 when they touch or overlap).
    """

    s: float
    s_range: tuple
    pose: Pose
    event: str
    pairs: tuple
    entering: tuple
    leaving: tuple
    fcl_distance: float

    def to_dict(self) -> dict:
        return {"s": self.s, "s_range": list(self.s_range), "pose": self.pose.to_dict(), "event": self.event,
                "pairs": [p.to_dict() for p in self.pairs], "entering": [p.to_dict() for p in self.entering],
                "leaving": [p.to_dict() for p in self.leaving], "fcl_distance": self.fcl_distance}


def _bvh(vertices, faces):
    import fcl

    m = fcl.BVHModel()
    m.beginModel(len(vertices), len(faces))
    m.addSubModel(np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int32))
    m.endModel()
    return m


def collision_pair(insertor: Part, container: Part) -> tuple:
    """python-fcl collision objects of the two meshes, the container's at its own frame; place the
    insertor with :func:`place`."""
    import fcl

    return (fcl.CollisionObject(_bvh(insertor.vertices, insertor.faces), fcl.Transform()),
            fcl.CollisionObject(_bvh(container.vertices, container.faces), fcl.Transform()))


def place(obj, pose: Pose):
    """Set a collision object's transform to ``pose`` (insertor2container); returns it."""
    import fcl

    obj.setTransform(fcl.Transform(pose.rotation, pose.translation))
    return obj


def meets(a, b) -> bool:
    """Whether two placed collision objects' meshes meet (FCL's collision test: crossing or
    touching)."""
    import fcl

    return bool(fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()))


def fcl_distance(insertor: Part, container: Part, pose: Pose) -> float:
    """Minimum distance between the insertor at ``pose`` (insertor2container) and the container (FCL)."""
    import fcl

    a, b = collision_pair(insertor, container)
    return max(0.0, float(fcl.distance(place(a, pose), b, fcl.DistanceRequest(), fcl.DistanceResult())))


@dataclass(frozen=True)
class Clearance:
    """The parts' nominal clearance along a trajectory (:func:`nominal_clearance`).

    Attributes
    ----------
    distance : float
        Metres: the smallest *lateral* nearest approach of the insertor to the container over
        the sampled poses before the goal (0 when they touch there: zero-clearance nominal parts;
        ``inf`` when no nearest approach is lateral).
    s : float
        Where it is reached, or where they touch (nan with ``inf``).
    touching : bool
        The parts touch (within ``contact``, confirmed by FCL's collision test) at a sampled pose
        before the goal; the search stops there.
    """

    distance: float
    s: float
    touching: bool


def nominal_clearance(insertor: Part, container: Part, trajectory: Trajectory, *, samples: int = 129,
                      contact: float = 0.0) -> Clearance:
    """How far the insertor stays from the container across the insertion (python-fcl).

    At ``samples`` poses evenly spaced in ``[0, 1)`` (the goal, where a blind hole's floor is
    reached, left out), the meshes' nearest points; an approach is *lateral* when the segment
    between them makes more than 60 degrees with the insertion direction (a wall beside the
    insertor, not a face ahead of it such as the floor or the top face around the hole). A
    distance at most ``contact`` (metres) counts as touching.

    Returns
    -------
    Clearance
    """
    import fcl

    axis = np.asarray(trajectory.twist()[:3], dtype=float)
    length = float(np.linalg.norm(axis))
    axis = axis / length if length > 0 else np.array([0.0, 0.0, 1.0])
    a, b = collision_pair(insertor, container)
    best, where = np.inf, float("nan")
    for s in np.arange(samples) / samples:
        place(a, trajectory.pose(float(s)))
        result = fcl.DistanceResult()
        d = max(0.0, float(fcl.distance(a, b, fcl.DistanceRequest(enable_nearest_points=True), result)))
        v = np.asarray(result.nearest_points[1], dtype=float) - np.asarray(result.nearest_points[0], dtype=float)
        if d <= contact:
            # python-fcl's distance is sometimes 0 for meshes apart (nearest points tens of
            # micrometres apart): touching only when the collision test agrees.
            if meets(a, b):
                return Clearance(0.0, float(s), True)
            continue
        if abs(v @ axis) <= 0.5 * max(float(np.linalg.norm(v)), 1e-300) and d < best:
            best, where = d, float(s)
    return Clearance(float(best), where, False)


_DEPTH_SAMPLE = 4000  # vertices per part at most in a penetration depth estimate


_MESHES: dict = {}  # id(part) -> (part, trimesh.Trimesh): the ray tests' spatial index is built once per part


def _cached_mesh(part: Part):
    hit = _MESHES.get(id(part))
    if hit is None or hit[0] is not part:
        if len(_MESHES) > 16:
            _MESHES.clear()
        hit = _MESHES[id(part)] = (part, part.trimesh())
    return hit[1]


_DISTANCE_FIRST = 20_000_000
"""Point-triangle pairs up to which :func:`_point_depths` measures distances before ray tests."""
_ON_SURFACE = 1e-9
"""Relative to the part's size: points this near its surface are on it (depth 0)."""


def _point_depths(points: np.ndarray, part: Part) -> np.ndarray:
    """How far each point lies inside ``part`` (metres; 0 outside), shape (n,): inside by trimesh's
    ray test (one call for all the points), the distance to the surface exact over all triangles
    (trimesh's own closest points, through its spatial index, came out 5 % long on a millimetre
    block)."""
    out = np.zeros(len(points))
    if len(points) == 0:
        return out
    mesh = _cached_mesh(part)
    tri = np.asarray(mesh.triangles, dtype=float)

    def distances(k):
        return point_mesh_distance(points[k], tri)

    candidates = np.arange(len(points))
    if len(points) * len(tri) <= _DISTANCE_FIRST:
        # Small meshes: the distances first, and the ray test only for the points off the
        # surface (points on it, like a zero-clearance peg's in its hole, are 0 either way and
        # are the ray test's slowest, most ambiguous case).
        d = distances(candidates)
        off = d > _ON_SURFACE * max(float(np.ptp(tri.reshape(-1, 3), axis=0).max()), 1e-300)
        candidates = candidates[off]
        if candidates.size:
            inside = candidates[_contains(mesh, points[candidates])]
            out[inside] = d[inside]
        return out
    inside = np.flatnonzero(_contains(mesh, points))
    if inside.size:
        out[inside] = distances(inside)
    return out


_CONTAINS_CHUNK = 20_000
"""Points per call of trimesh's ray test: its candidate ray-triangle pairs are held at once (a
path's 64 poses of a 5,000-triangle block, 500,000 points, needed 79 million of them, more than
the machine's memory)."""


def _contains(mesh, points: np.ndarray) -> np.ndarray:
    """trimesh's inside test (``mesh.contains``), :data:`_CONTAINS_CHUNK` points at a time;
    shape (n,) of bool."""
    out = np.zeros(len(points), dtype=bool)
    for lo in range(0, len(points), _CONTAINS_CHUNK):
        out[lo:lo + _CONTAINS_CHUNK] = np.asarray(mesh.contains(points[lo:lo + _CONTAINS_CHUNK]), dtype=bool)
    return out


def _near(points: np.ndarray, part: Part) -> np.ndarray:
    """Indices of the points within the part's bounds, evenly thinned to at most _DEPTH_SAMPLE."""
    lo, hi = _cached_mesh(part).bounds
    keep = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1))
    if keep.size > _DEPTH_SAMPLE:  # deterministic thinning of very fine meshes
        keep = keep[np.linspace(0, keep.size - 1, _DEPTH_SAMPLE).astype(int)]
    return keep


def _surface_points(part: Part) -> np.ndarray:
    """The part's vertices and seven evenly spaced points on each of its edges, shape (n, 3)."""
    mesh = _cached_mesh(part)
    e = mesh.vertices[np.asarray(mesh.edges_unique)]
    t = np.arange(1, 8)[None, :, None] / 8.0
    along = e[:, :1] + t * (e[:, 1:] - e[:, :1])
    return np.vstack([np.asarray(part.vertices, dtype=float), along.reshape(-1, 3)])


def penetration_depths(insertor: Part, container: Part, poses) -> np.ndarray:
    """How far the insertor at each pose (insertor2container) and the container interpenetrate,
    metres (0 when apart or touching), shape (len(poses),).

    FCL decides whether the surfaces cross (its own penetration depths of mesh pairs are those
    of triangle pairs, 2 mm for two faces that merely touch, so they are not used); the depth is
    then the largest distance of a point of either part inside the other, over the vertices and
    seven points along every edge (at most 4,000 points of each part within the other's bounds
    per pose, evenly thinned); the points of all the colliding poses are tested together. It is
    a lower bound of the true depth, exact when the deepest point is a vertex: use it against a
    tolerance.
    """
    poses = list(poses)
    out = np.zeros(len(poses))
    a, b = collision_pair(insertor, container)
    P_ins, P_con = _surface_points(insertor), _surface_points(container)
    ins_pts, ins_owner, con_pts, con_owner = [], [], [], []
    for k, pose in enumerate(poses):
        if not meets(place(a, pose), b):
            continue
        x = pose.apply(P_ins)
        keep = _near(x, container)
        ins_pts.append(x[keep])
        ins_owner.append(np.full(keep.size, k))
        y = (P_con - pose.translation) @ pose.rotation  # container points in the insertor frame
        keep = _near(y, insertor)
        con_pts.append(y[keep])
        con_owner.append(np.full(keep.size, k))
    for pts, owner, part in ((ins_pts, ins_owner, container), (con_pts, con_owner, insertor)):
        if pts:
            np.maximum.at(out, np.concatenate(owner), _point_depths(np.vstack(pts), part))
    return out


def penetration_depth(insertor: Part, container: Part, pose: Pose) -> float:
    """:func:`penetration_depths` at one pose, metres."""
    return float(penetration_depths(insertor, container, [pose])[0])


def path_penetrations(insertor: Part, container: Part, trajectory: Trajectory, tol: float, *,
                      samples: int = 64, first: bool = False) -> list:
    """Where along the trajectory the parts interpenetrate by more than ``tol`` metres.

    Parameters
    ----------
    trajectory : Trajectory
    tol : float
        Metres; touching (zero-clearance parts) and round-off are below it.
    samples : int
        Evenly spaced values of s in [0, 1] examined (both ends included).
    first : bool
        Stop at the first penetrating sample (a screen of candidate paths: the depths are
        measured pose by pose, and a path through material costs one measurement, not one per
        colliding pose, up to a minute on a 2,000-triangle D-shaped hole).

    Returns
    -------
    list of (s, depth)
        The penetrating samples, by s; depth in metres (with ``first``, at most one).
    """
    values = np.linspace(0.0, 1.0, max(2, int(samples))).tolist()
    if first:
        a, b = collision_pair(insertor, container)
        for s in values:
            pose = trajectory.pose(s)
            if meets(place(a, pose), b):
                d = penetration_depth(insertor, container, pose)
                if d > tol:
                    return [(float(s), float(d))]
        return []
    depths = penetration_depths(insertor, container, [trajectory.pose(s) for s in values])
    out = [(float(s), float(d)) for s, d in zip(values, depths) if d > tol]
    return out


def _intervals(phi, n: int, h: float, iterations: int = 48):
    """For n convex functions phi(s, idx) on [0, 1]: (s_in, s_out, ok) of {s : phi <= h}."""
    idx = np.arange(n)
    lo, hi = np.zeros(n), np.ones(n)
    g = (np.sqrt(5) - 1) / 2
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = phi(x1, idx), phi(x2, idx)
    for _ in range(iterations):
        left = f1 <= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + g * (hi - lo))
        x1n = np.where(left, hi - g * (hi - lo), x2)
        # Stepping left keeps x1 as the new x2; stepping right keeps x2 as the new x1.
        f1, f2 = np.where(left, phi(x1n, idx), f2), np.where(left, f1, phi(x2n, idx))
        x1, x2 = x1n, x2n
    s_min = 0.5 * (lo + hi)
    f_ends = np.stack([phi(np.zeros(n), idx), phi(np.ones(n), idx), phi(s_min, idx)])
    best = np.argmin(f_ends, axis=0)
    s_min = np.choose(best, [np.zeros(n), np.ones(n), s_min])
    ok = f_ends.min(axis=0) <= h

    def root(a, b, inside_at_a):
        # phi crosses h once between a and b; inside_at_a tells on which side it is inside.
        for _ in range(iterations):
            m = 0.5 * (a + b)
            inside = phi(m, idx) <= h
            move_a = inside == inside_at_a
            a, b = np.where(move_a, m, a), np.where(move_a, b, m)
        return a if inside_at_a else b

    s_in = np.where(f_ends[0] <= h, 0.0, root(np.zeros(n), s_min.copy(), False))
    s_out = np.where(f_ends[1] <= h, 1.0, root(s_min.copy(), np.ones(n), True))
    return s_in, s_out, ok


def _check_horizon(horizon) -> float:
    if not (np.isfinite(horizon) and horizon > 0):
        raise InputError(f"horizon must be a positive number of metres; got {horizon!r}")
    return float(horizon)


def _group_events(events, gap, merge: float) -> list:
    """Sort events and group those within ``merge`` of their group's first one, as measured by
    ``gap(a, b)``: a group spans at most ``merge``. (Chained from each event to the next, a run of
    events spaced under ``merge`` made one group of any length, reported at its last event: a
    triangular peg's entry, where its end meets the top face, was reported 0.1 mm deeper than
    that with a horizon of 60 um, and its states on the face were out of the box's reach.)"""
    groups = []
    for s in sorted(events):
        if groups and gap(groups[-1][0], s) <= merge:
            groups[-1].append(s)
        else:
            groups.append([s])
    return groups


def _sweep_overlap(lo_a, hi_a, lo_b, hi_b):
    """Index pairs (i, j) where box i of a overlaps box j of b."""
    ov = np.all((lo_a[:, None, :] <= hi_b[None, :, :]) & (lo_b[None, :, :] <= hi_a[:, None, :]), axis=2)
    return np.nonzero(ov)


def critical_points(insertor: Part, container: Part, trajectory: Trajectory, horizon: float, *,
                    insertor_features: Features | None = None, container_features: Features | None = None,
                    merge_distance: float | None = None) -> list:
    """Critical points of a straight, rotation-free insertion (exact pair intervals; FCL check).

    Parameters
    ----------
    insertor, container : Part
    trajectory : Trajectory
        Must not rotate (start and goal rotations equal).
    horizon : float
        Contact horizon, metres, positive.
    merge_distance : float, optional
        Events less than this far apart along the path (metres of travel) are one critical point,
        reported at the last of them (when all their pairs have entered). Tessellated curved
        surfaces make many facet pairs enter within micrometres of each other. Default: the horizon.

    Returns
    -------
    list of CriticalPoint, by increasing s
    """
    if not np.allclose(trajectory.start.rotation, trajectory.goal.rotation, atol=1e-12):
        raise InputError("critical_points handles straight rotation-free trajectories; this one rotates")
    h = _check_horizon(horizon)
    merge = float(h if merge_distance is None else merge_distance)
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    P0 = trajectory.start.apply(insertor.vertices)  # insertor vertices at s = 0, container frame
    D = trajectory.goal.translation - trajectory.start.translation
    CV = container.vertices
    travel = float(np.linalg.norm(D))
    s_tol = 1e-9 if travel == 0 else max(1e-9, 1e-12 / travel)
    tri_c = CV[container.faces]  # (tc, 3, 3)
    tri_i = P0[insertor.faces]  # (ti, 3, 3) at s = 0
    records = []  # (kind, insertor feature, container feature, s_in, s_out, phi closure data)

    def add(kind, ins_key, con_key, phi, n):
        if n == 0:
            return
        s_in, s_out, ok = _intervals(phi, n, h)
        for k in np.flatnonzero(ok):
            records.append((kind, int(ins_key[k]), int(con_key[k]), float(s_in[k]), float(s_out[k])))

    # Vertex-face: insertor feature vertices sweeping against container triangles.
    v = fi.feature_vertices
    lo_v = np.minimum(P0[v], P0[v] + D) - h
    hi_v = np.maximum(P0[v], P0[v] + D) + h
    i, t = _sweep_overlap(lo_v, hi_v, tri_c.min(axis=1), tri_c.max(axis=1))
    pv, tc = P0[v][i], tri_c[t]
    add("vertex-face", v[i], fc.triangle_face[t],
        lambda s, k: point_triangle_distance(pv[k] + s[:, None] * D, tc[k, 0], tc[k, 1], tc[k, 2]), i.size)
    # Face-vertex: container feature vertices against insertor triangles (moving the vertex by -s D).
    w = fc.feature_vertices
    lo_w = np.minimum(CV[w], CV[w] - D) - h
    hi_w = np.maximum(CV[w], CV[w] - D) + h
    j, t2 = _sweep_overlap(lo_w, hi_w, tri_i.min(axis=1), tri_i.max(axis=1))
    pw, ti = CV[w][j], tri_i[t2]
    add("face-vertex", fi.triangle_face[t2], w[j],
        lambda s, k: point_triangle_distance(pw[k] - s[:, None] * D, ti[k, 0], ti[k, 1], ti[k, 2]), j.size)
    # Edge-edge: insertor feature edges sweeping against container feature edges.
    ea, eb = P0[fi.edges[:, 0]], P0[fi.edges[:, 1]]
    lo_e = np.minimum(np.minimum(ea, eb), np.minimum(ea, eb) + D) - h
    hi_e = np.maximum(np.maximum(ea, eb), np.maximum(ea, eb) + D) + h
    ca, cb = CV[fc.edges[:, 0]], CV[fc.edges[:, 1]]
    e, f = _sweep_overlap(lo_e, hi_e, np.minimum(ca, cb), np.maximum(ca, cb))
    a1, b1, a2, b2 = ea[e], eb[e], ca[f], cb[f]
    add("edge-edge", e, f,
        lambda s, k: segment_segment_distance(a1[k] + s[:, None] * D, b1[k] + s[:, None] * D, a2[k], b2[k]), e.size)

    # Merge triangle-level intervals into feature-pair intervals (union of overlapping pieces).
    records.sort(key=lambda r: (r[0], r[1], r[2], r[3]))
    merged = []
    for kind, a, b, s_in, s_out in records:
        if merged and tuple(merged[-1][:3]) == (kind, a, b) and s_in <= merged[-1][4] + s_tol:
            merged[-1][4] = max(merged[-1][4], s_out)
        else:
            merged.append([kind, a, b, s_in, s_out])
    events = sorted({round(s, 12) for m in merged for s in (m[3], m[4]) if s_tol < s < 1 - s_tol}
                    | {1.0 for m in merged if m[3] >= 1 - s_tol})
    # Group events closer than merge_distance of travel; report each group at its last event.
    groups = _group_events(events, lambda a, b: (b - a) * travel, max(merge, s_tol * travel))

    def gap(kind, a, b, s):
        if kind == "vertex-face":
            tris = tri_c[fc.triangle_face == b]
            return float(point_triangle_distance(P0[a] + s * D, tris[:, 0], tris[:, 1], tris[:, 2]).min())
        if kind == "face-vertex":
            tris = tri_i[fi.triangle_face == a] + s * D
            return float(point_triangle_distance(CV[b], tris[:, 0], tris[:, 1], tris[:, 2]).min())
        return float(segment_segment_distance(P0[fi.edges[a, 0]] + s * D, P0[fi.edges[a, 1]] + s * D,
                                              CV[fc.edges[b, 0]], CV[fc.edges[b, 1]]))

    out = []
    for group in groups:
        first, s = group[0] - s_tol, group[-1]
        within = [m for m in merged if m[3] - s_tol <= s <= m[4] + s_tol]
        pairs = tuple(FeaturePair(k, a, b, gap(k, a, b, s)) for k, a, b, _, _ in within)
        entering = tuple(p for p, m in zip(pairs, within) if first <= m[3] <= s + s_tol)
        left = [m for m in merged if first <= m[4] <= s + s_tol and m[4] < 1 - s_tol]
        leaving = tuple(FeaturePair(k, a, b, gap(k, a, b, s)) for k, a, b, _, _ in left)
        pose = trajectory.pose(s)
        out.append(CriticalPoint(s, (group[0], group[-1]), pose, _describe(entering, leaving), pairs, entering, leaving,
                                 fcl_distance(insertor, container, pose)))
    return out


def _describe(entering, leaving) -> str:
    def count(pairs):
        kinds = {}
        for p in pairs:
            kinds[p.kind] = kinds.get(p.kind, 0) + 1
        return ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())) or "none"

    return f"enter: {count(entering)}; leave: {count(leaving)}"


def pairs_within(insertor: Part, container: Part, pose: Pose, horizon: float, fi: Features, fc: Features) -> dict:
    """Feature pairs within ``horizon`` with the insertor at ``pose``: ``{(kind, ins, con): gap}``."""
    P = pose.apply(insertor.vertices)
    CV = container.vertices
    tri_c, tri_i = CV[container.faces], P[insertor.faces]
    h = float(horizon)
    out = {}

    def collect(kind, ins_key, con_key, d):
        for a, b, g in zip(ins_key[d <= h], con_key[d <= h], d[d <= h]):
            key = (kind, int(a), int(b))
            out[key] = min(out.get(key, np.inf), float(g))

    v = fi.feature_vertices
    i, t = _sweep_overlap(P[v] - h, P[v] + h, tri_c.min(axis=1), tri_c.max(axis=1))
    collect("vertex-face", v[i], fc.triangle_face[t], point_triangle_distance(P[v][i], *np.moveaxis(tri_c[t], 1, 0)))
    w = fc.feature_vertices
    j, t2 = _sweep_overlap(CV[w] - h, CV[w] + h, tri_i.min(axis=1), tri_i.max(axis=1))
    collect("face-vertex", fi.triangle_face[t2], w[j], point_triangle_distance(CV[w][j], *np.moveaxis(tri_i[t2], 1, 0)))
    ea, eb = P[fi.edges[:, 0]], P[fi.edges[:, 1]]
    ca, cb = CV[fc.edges[:, 0]], CV[fc.edges[:, 1]]
    e, f = _sweep_overlap(np.minimum(ea, eb) - h, np.maximum(ea, eb) + h, np.minimum(ca, cb), np.maximum(ca, cb))
    collect("edge-edge", e, f, segment_segment_distance(ea[e], eb[e], ca[f], cb[f]))
    return out


def critical_points_sampled(insertor: Part, container: Part, trajectory: Trajectory, horizon: float, *,
                            samples: int = 200, insertor_features: Features | None = None,
                            container_features: Features | None = None, merge_distance: float | None = None,
                            s_tol: float = 1e-7) -> list:
    """Critical points of any trajectory (rotating ones included) by sampling and bisection.

    The pair set is evaluated at ``samples`` evenly spaced s; between two samples whose sets differ,
    the interval is bisected (recursively, where the midpoint's set differs from either end) down to
    ``s_tol``. A pair that enters and leaves the horizon between two samples is missed: raise
    ``samples`` for fine features. Events are grouped as in :func:`critical_points`.
    """
    _check_horizon(horizon)
    if samples < 2:
        raise InputError(f"samples must be at least 2; got {samples!r}")
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    cache = {}

    def at(s):
        if s not in cache:
            cache[s] = pairs_within(insertor, container, trajectory.pose(s), horizon, fi, fc)
        return cache[s]

    events = []

    def refine(a, b):
        if b - a <= s_tol:
            events.append(b)
            return
        m = 0.5 * (a + b)
        if at(m).keys() != at(a).keys():
            refine(a, m)
        if at(m).keys() != at(b).keys():
            refine(m, b)

    grid = np.linspace(0.0, 1.0, samples)
    for a, b in zip(grid[:-1], grid[1:]):
        if at(a).keys() != at(b).keys():
            refine(float(a), float(b))
    # Travel for grouping: the largest displacement of an insertor vertex between the poses.
    def travel(s0, s1):
        return float(np.abs(trajectory.pose(s1).apply(insertor.vertices) - trajectory.pose(s0).apply(insertor.vertices)).max())

    merge = float(horizon if merge_distance is None else merge_distance)
    groups = _group_events(events, travel, merge)
    out = []
    for group in groups:
        s0, s1 = group[0], group[-1]
        before = at(max(0.0, s0 - s_tol))
        now = at(s1)
        pairs = tuple(FeaturePair(k, a, b, g) for (k, a, b), g in sorted(now.items()))
        entering = tuple(p for p in pairs if (p.kind, p.insertor, p.container) not in before)
        leaving = tuple(FeaturePair(k, a, b, g) for (k, a, b), g in sorted(before.items()) if (k, a, b) not in now)
        pose = trajectory.pose(s1)
        out.append(CriticalPoint(s1, (s0, s1), pose, _describe(entering, leaving), pairs, entering, leaving,
                                 fcl_distance(insertor, container, pose)))
    return out
