"""Candidate contacts of a critical point, linearised (see :mod:`pipeline.contacts`): gap rows,
patch and applicability rows, the guards and the reachable obstacles; and the container widened
by a clearance."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..criticalpoints import CriticalPoint, FeaturePair, pairs_within
from ..errors import InputError
from ..parts import Features, Part, extract_features
from ..polyhedron import check_vector
from ..tolerances import DEFAULT, Tolerances
from ..trajectory import Trajectory
from .states import Contact, Excluded, Perturbation, _cross, _unit

__all__ = ["enlarge_cavity", "offset_faces", "linearise_contacts", "reachable_obstacles", "box_reach", "EDGE_GUARD_POINTS",
           "GUARD_POINTS"]


def enlarge_cavity(container: Part, features: Features, axis, clearance: float) -> tuple[Part, Features]:
    """Widen the container laterally by ``clearance`` (metres): every face plane moves into the
    material by ``clearance`` times the length of its normal's component perpendicular to
    ``axis`` (a hole wall by the full clearance, a face normal to the axis not at all).

    Each vertex moves by the least-squares displacement that keeps its incident faces' planes
    moved that way (exact where at most three independent planes meet, as on prismatic holes).
    Topology and feature indices are unchanged, so the critical points of the nominal parts
    still index the features of the widened container.

    Parameters
    ----------
    container : Part
    features : Features
        ``extract_features(container)``.
    axis : array-like, shape (3,)
        Insertion axis, container frame.
    clearance : float
        Metres, nonnegative.

    Returns
    -------
    (Part, Features)
    """
    c = float(clearance)
    if not np.isfinite(c) or c < 0:
        raise InputError(f"clearance must be a finite nonnegative number of metres, got {clearance!r}")
    if c == 0:
        return container, features
    a = _unit(check_vector(axis, "axis", size=3))
    n = features.face_normals
    return offset_faces(container, features, c * np.linalg.norm(n - np.outer(n @ a, a), axis=1))


def offset_faces(part: Part, features: Features, amounts) -> tuple[Part, Features]:
    """Move every face plane of a part into its material by ``amounts`` (metres, shape (F,);
    negative moves it out), vertices by least squares over their incident faces; topology and
    feature indices unchanged. ``offset_faces(part, f, np.full(F, d))`` erodes the part by d."""
    n = features.face_normals
    target = -np.asarray(amounts, dtype=float)
    keys = np.unique(np.stack([part.faces.reshape(-1), np.repeat(features.triangle_face, 3)], axis=1), axis=0)
    splits = np.flatnonzero(np.diff(keys[:, 0])) + 1
    V = part.vertices.copy()
    for group in np.split(keys, splits):
        faces = group[:, 1]
        if np.all(target[faces] == 0):
            continue
        V[group[0, 0]] += np.linalg.lstsq(n[faces], target[faces], rcond=None)[0]
    # Offsets: area-weighted mean over each face's triangles of n . (triangle centroid).
    tri = V[part.faces]
    centroids = tri.mean(axis=1)
    area = 0.5 * np.linalg.norm(_cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    tf = features.triangle_face
    num = np.bincount(tf, weights=area * np.einsum("ij,ij->i", n[tf], centroids), minlength=n.shape[0])
    offsets = num / np.bincount(tf, weights=area, minlength=n.shape[0])
    from dataclasses import replace

    moved = Part(name=part.name, source=part.source, vertices=V, faces=part.faces, repairs=part.repairs)
    return moved, replace(features, vertices=V, face_offsets=offsets)


def _interior_direction(normal, other_normal, edge_dir):
    """Unit direction in a face, perpendicular to an edge, pointing away from the edge into the
    face (convex edge: away from the other face's outward side)."""
    t = _unit(_cross(normal, edge_dir))
    return np.where((np.einsum("...i,...i->...", t, other_normal) > 0)[..., None], -t, t)


def _boundary(n, coords, loops, tol: Tolerances):
    """A polygon face's boundary edges for :func:`_pieces`: ``(a, dirs, length, m, reflex)``,
    the edges' start points, unit directions and lengths, their in-plane normals pointing into
    the face, and the reflex corners as ``{i: j}`` (edge i ends where edge j starts and turns
    clockwise seen from ``n``). ``loops``: (B, 2) vertex-index pairs (interior on the left
    seen from ``n``), ``coords``: the vertex coordinates (container frame)."""
    a, b = coords[loops[:, 0]], coords[loops[:, 1]]
    d = b - a
    length = np.linalg.norm(d, axis=1)
    keep = length > 0
    a, d, length, loops = a[keep], d[keep], length[keep], loops[keep]
    dirs = d / length[:, None]
    m = _cross(n, dirs)
    starts = {int(v): j for j, v in enumerate(loops[:, 0].tolist())}
    reflex = {}
    for i, v in enumerate(loops[:, 1].tolist()):
        j = starts.get(v)
        if j is not None and j != i and np.dot(_cross(dirs[i], dirs[j]), n) < -tol.parallel:
            reflex[i] = j
    return a, dirs, length, m, reflex


def _pieces(y, n, boundary, radius, p, moving: bool):
    """Local convex pieces of a polygon face's patch around point ``y``.

    ``boundary``: :func:`_boundary` of the face. ``moving``: the polygon belongs to the insertor
    (face-vertex), else the point does (vertex-face). Returns a list of (rows, offsets) or None
    when no edge is within ``radius`` and the point is outside.
    """
    a, dirs, length, m, reflex = boundary
    yp = y - np.dot(y - a[0], n) * n  # projection on the face plane
    # Distance from the projected point to each boundary segment.
    u = np.clip(np.einsum("ij,ij->i", yp - a, dirs), 0, length)
    dist = np.linalg.norm(a + u[:, None] * dirs - yp, axis=1)
    near = np.flatnonzero(dist <= radius)
    if near.size == 0:
        return None
    value = np.einsum("ij,ij->i", m, y - a)
    if moving:
        grad = np.hstack([-m, _cross(m, y - p)])
    else:
        grad = np.hstack([m, _cross(y - p, m)])
    # Reflex corners among the near edges: at one, the patch is the union of two half-planes.
    near_set = set(near.tolist())
    corners = [(i, j) for i, j in reflex.items() if i in near_set and j in near_set]
    pieces = [near_set]
    for i, j in corners[:3]:  # more than three reflex corners within reach: keep the first three
        pieces = [q - {j} for q in pieces] + [q - {i} for q in pieces]
    out, seen = [], set()
    for q in pieces:
        key = tuple(sorted(q))
        if key in seen:
            continue
        seen.add(key)
        idx = np.array(key, dtype=int)
        out.append((grad[idx], value[idx]))
    return out


def _reach(x, p, perturbation: Perturbation) -> float:
    """Largest displacement of point x (container frame) over the perturbation box, metres (bound)."""
    big = np.maximum(np.abs(perturbation.lower), np.abs(perturbation.upper))
    return float(np.linalg.norm(big[:3]) + np.linalg.norm(big[3:]) * np.linalg.norm(x - p))


def sliding_direction(twist, pose, x, n):
    """The unit direction of the nominal motion of the insertor point ``x`` in the tangent plane of
    normal ``n`` (both container frame), in the insertor frame; None when the motion is along the
    normal (or zero). ``twist``: the trajectory's ``[v, w]`` (container frame, of the insertor frame
    origin)."""
    vel = twist[:3] + _cross(twist[3:], x - pose.translation)
    tangential = vel - np.dot(vel, n) * n
    norm = np.linalg.norm(tangential)
    if norm <= 1e-9 * max(np.linalg.norm(vel), 1e-300):
        return None
    return pose.rotation.T @ (tangential / norm)


def box_reach(insertor: Part, pose, perturbation: Perturbation) -> float:
    """Metres: the largest displacement of any insertor vertex (at ``pose``) over the box, a bound
    on any gap's change; :func:`_reach` of the farthest vertex."""
    x = pose.apply(insertor.vertices)
    big = np.maximum(np.abs(perturbation.lower), np.abs(perturbation.upper))
    return float(np.linalg.norm(big[:3]) + np.linalg.norm(big[3:]) * np.linalg.norm(x - pose.translation, axis=1).max())


def _complex_step(fun, n_batch: int, h: float = 1e-30):
    """Values and Jacobians of ``fun(dq)`` (dq complex, shape (K, 6)) at dq = 0 by complex steps.

    ``fun`` returns an array (K, r); returns (values (K, r), jac (K, r, 6)). Exact to round-off
    for analytic functions.
    """
    zero = np.zeros((n_batch, 6), dtype=complex)
    values = np.real(fun(zero))
    jac = np.empty(values.shape + (6,))
    for k in range(6):
        dq = zero.copy()
        dq[:, k] = 1j * h
        jac[..., k] = np.imag(fun(dq)) / h
    return values, jac


def linearise_contacts(insertor: Part, container: Part, critical_point: CriticalPoint, trajectory: Trajectory,
                       perturbation: Perturbation, *, insertor_features: Features | None = None,
                       container_features: Features | None = None, tol: Tolerances = DEFAULT,
                       behind: float | None = None, members=(), within_turn: bool = True) -> tuple:
    """Linearised candidate contacts of a critical point.

    Parameters
    ----------
    insertor, container : Part
        The parts with their clearance (see :func:`enlarge_cavity`).
    critical_point : CriticalPoint
        Its ``pairs`` are the candidates; ``pose`` the nominal pose.
    trajectory : Trajectory
        For the sliding directions (nominal motion).
    perturbation : Perturbation
        For the local patch radius (the reach of the perturbation).
    insertor_features, container_features : Features, optional
        Must index like the ones the critical point was computed with.
    behind : float, optional
        Metres: a vertex-face or face-vertex pair (and a guard point of one) whose vertex lies
        over the face (its projection inside the polygon by more than this from its boundary)
        and behind the face's plane by more than this at the (penetration-free) pose is
        excluded. Near a corner of a convex part such a feature lies within reach of the face
        while outside the part (the corner's other face is between them); the linearised pair
        would read as penetrating by its depth, and as an obstacle it made every state of the
        point impossible (a triangular peg seated in its hole: the hole's rim points past the
        peg's corners). A vertex behind the plane but beside the polygon (a peg's corner inside
        the hole, below the top face) is kept: an error can put it on the face. None
        (default): none excluded.
    members : collection of (kind, insertor id, container id)
        Pairs never excluded for lying behind (a combination's own contacts, linearised again
        at its witness, where they are closed to within the model's error).
    within_turn : bool
        True (default, a critical point's linearisation): two edges nearer parallel than the
        perturbation's largest turn are a parallel pair, since the box turns them parallel,
        where their edge-edge rows are singular (the lines' closest point runs off to infinity:
        two tessellated arcs' edges, 0.1 m off). False: only edges parallel to within
        ``tol.parallel`` (a witness's refinement, whose steps stay near the witness, where the
        rows of edges a few milliradians apart are valid; the box's far corners do not matter).

    Returns
    -------
    (tuple of Contact, tuple of Excluded, tuple of Contact)
        Candidates, excluded pairs, and guards: points along parallel edge pairs that take part
        in the non-penetration constraints only.
    """
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    pose = critical_point.pose
    R, p = pose.rotation, pose.translation
    PI = pose.apply(fi.vertices)  # insertor vertices, container frame
    CV = fc.vertices
    twist = trajectory.twist(critical_point.s)
    slot_i = np.full(fi.vertices.shape[0], -1)
    slot_i[fi.feature_vertices] = np.arange(fi.feature_vertices.size)
    slot_c = np.full(CV.shape[0], -1)
    slot_c[fc.feature_vertices] = np.arange(fc.feature_vertices.size)
    contacts, excluded, guards = [], [], []
    # The box turns the insertor by at most this angle: edges nearer parallel than that can turn
    # parallel inside it, where the edge-edge linearisation is singular (their lines' closest
    # point runs off to infinity), so they are parallel pairs.
    turn = float(np.linalg.norm(np.maximum(np.abs(perturbation.lower[3:]), np.abs(perturbation.upper[3:])))) \
        if within_turn else 0.0
    boundaries = {}  # face boundaries (for the patches) by polygon, at this pose

    def neighbours(features, slot, v):
        out = []
        for e in features.incident_edges(slot[v]):
            a, b = features.edges[e]
            out.append(b if a == v else a)
        return np.array(out, dtype=int)

    def sliding(x, n):
        return sliding_direction(twist, pose, x, n)

    def beside_corner(g0, x, n, coords, loops, tris):
        """Over the face and behind its plane by more than ``behind`` at this (penetration-free)
        pose: outside the part beside a corner (the ``behind`` parameter)."""
        return behind is not None and g0 < -behind and _over_face(x, n, coords, loops, tris, behind)

    def make(pair, x, n, g0, pieces, app):
        contacts.append(Contact(pair, x, n, R.T @ (x - p), R.T @ n, sliding(x, n), float(g0),
                                np.concatenate([n, _cross(x - p, n)]), tuple(pieces), app))

    def edge_guards(pair, x, e, nf, offset, moving, coords, loops, tris):
        """Points along the edges from a vertex-face (face-vertex) candidate's vertex, as obstacles
        of its face: with the vertex just in front of the face, an edge heading into it pierces
        the face next to the vertex with both its ends outside, which no pair of features sees.
        ``nf``: the face's outward normal, ``nf . y = offset`` on its plane."""
        reach = _reach(x, p, perturbation)
        length = np.linalg.norm(e, axis=1)
        into = (e @ nf) < -tol.edge_side * length  # the edges that head into the face
        steps = reach * np.arange(1, EDGE_GUARD_POINTS + 1) / EDGE_GUARD_POINTS
        ys = [x + d * u for u, le in zip(e[into] / length[into, None], length[into]) for d in steps if d <= 0.5 * le]
        if not ys:
            return
        ys = np.array(ys)
        n = -nf if moving else nf  # container into insertor
        for y, pieces in zip(ys, _patches(ys, nf, coords, loops, tris, [reach] * len(ys), p, moving, tol, boundaries)):
            g0 = nf @ y - offset
            # Over the face and behind its plane at the (penetration-free) pose: the edge crossed
            # the plane beside the face, and the point is outside the part beside a corner.
            if pieces is not None and not beside_corner(g0, y, nf, coords, loops, tris):
                guards.append(Contact(pair, y, n, R.T @ (y - p), R.T @ n, None, float(g0),
                                      np.concatenate([n, _cross(y - p, n)]), tuple(pieces),
                                      (np.zeros((0, 6)), np.zeros(0))))

    edge_edge = []
    for pair in critical_point.pairs:
        if pair.kind == "vertex-face":
            v, F = pair.insertor, pair.container
            x, n = PI[v], fc.face_normals[F]
            g0 = float(n @ x - fc.face_offsets[F])
            tris = CV[container.faces[fc.triangle_face == F]]
            if (pair.kind, v, F) not in members and beside_corner(g0, x, n, CV, fc.face_boundaries[F], tris):
                excluded.append(Excluded(pair, f"the vertex is over the face, {-g0:.3g} m behind its plane (outside "
                                               f"the part beside a corner: another face's pair)"))
                continue
            pieces = _patch(x, n, CV, fc.face_boundaries[F], tris, _reach(x, p, perturbation), p, False, tol,
                            boundaries)
            if pieces is None:
                excluded.append(Excluded(pair, "the vertex is off the face by more than the perturbation's reach"))
                continue
            e = PI[neighbours(fi, slot_i, v)] - x
            app = (np.hstack([np.zeros_like(e), _cross(e, n)]), e @ n)
            make(pair, x, n, g0, pieces, app)
            edge_guards(pair, x, e, n, fc.face_offsets[F], False, CV, fc.face_boundaries[F], tris)
        elif pair.kind == "face-vertex":
            F, w = pair.insertor, pair.container
            nf = R @ fi.face_normals[F]
            n = -nf
            a0 = PI[fi.face_boundaries[F][0, 0]]
            x = CV[w]
            g0 = float(nf @ (x - a0))
            tris = PI[insertor.faces[fi.triangle_face == F]]
            if (pair.kind, F, w) not in members and beside_corner(g0, x, nf, PI, fi.face_boundaries[F], tris):
                excluded.append(Excluded(pair, f"the vertex is over the insertor face, {-g0:.3g} m behind its plane "
                                               f"(outside the part beside a corner: another face's pair)"))
                continue
            pieces = _patch(x, nf, PI, fi.face_boundaries[F], tris, _reach(x, p, perturbation), p, True, tol,
                            boundaries)
            if pieces is None:
                excluded.append(Excluded(pair, "the vertex is off the insertor face by more than the perturbation's reach"))
                continue
            e = CV[neighbours(fc, slot_c, w)] - x
            app = (np.hstack([np.zeros_like(e), _cross(e, n)]), -(e @ n))
            make(pair, x, n, g0, pieces, app)
            edge_guards(pair, x, e, nf, nf @ a0, True, PI, fi.face_boundaries[F], tris)
        else:
            E, G = pair.insertor, pair.container
            if not (fi.edge_convex[E] and fc.edge_convex[G]):
                excluded.append(Excluded(pair, "concave edge: no point contact with an edge of a reflex dihedral"))
                continue
            a1, b1 = PI[fi.edges[E]]
            a2, b2 = CV[fc.edges[G]]
            e, f = b1 - a1, b2 - a2
            sine = float(np.linalg.norm(_cross(_unit(e), _unit(f))))
            if sine < max(tol.parallel, np.sin(turn)):
                excluded.append(Excluded(pair, ("parallel edges" if sine < tol.parallel else
                                                f"nearly parallel edges ({np.arcsin(sine):.3g} rad apart, within the "
                                                f"perturbation's {turn:.3g} rad of turn)")
                                         + ": a line contact, not a point-contact candidate; "
                                         "guarded against penetration by points along the edge"))
                # A slight rotation makes the edges cross, with the crossing anywhere along them
                # (the linearisation is singular there), so either edge could sink through the
                # other's faces unseen: points along each stand guard, as obstacles of both faces
                # of the other (never members of a combination). The insertor edge's points
                # against the container faces (vertex-face), and the container edge's against
                # the insertor faces (face-vertex): a peg edge that has passed below a hole's
                # bottom rim leaves the rim edge to cut into the peg's side face.
                # Interior points only: the ends are vertices with candidates of their own.
                t = np.linspace(0.0, 1.0, GUARD_POINTS + 2)[1:-1, None]
                for xs, faces, feats, coords, mesh, moving in ((a1 + t * e, fc.edge_faces[G], fc, CV, container, False),
                                                               (a2 + t * f, fi.edge_faces[E], fi, PI, insertor, True)):
                    reach = [_reach(x, p, perturbation) for x in xs]
                    for F in faces:
                        nf = (R @ feats.face_normals[F]) if moving else feats.face_normals[F]  # outward
                        a0 = coords[feats.face_boundaries[F][0, 0]]  # on the (posed) insertor face's plane
                        n = -nf if moving else nf  # container into insertor
                        tris = coords[mesh.faces[feats.triangle_face == F]]
                        for x, pieces in zip(xs, _patches(xs, nf, coords, feats.face_boundaries[F], tris, reach, p,
                                                          moving, tol, boundaries)):
                            if pieces is not None:
                                g0 = nf @ (x - a0) if moving else n @ x - feats.face_offsets[F]
                                guards.append(Contact(pair, x, n, R.T @ (x - p), R.T @ n, None, float(g0),
                                                      np.concatenate([n, _cross(x - p, n)]), tuple(pieces),
                                                      (np.zeros((0, 6)), np.zeros(0))))
                continue
            edge_edge.append((pair, a1, e, a2, f))
    if edge_edge:
        _edge_edge(edge_edge, fi, fc, R, p, make, tol)
    return tuple(contacts), tuple(excluded), tuple(guards)


EDGE_GUARD_POINTS = 3
"""Points along each edge that leaves a vertex-face (face-vertex) candidate's vertex towards its
face, at multiples of the perturbation's reach (up to half the edge), that guard against the
edge piercing the face (:func:`linearise_contacts`)."""
GUARD_POINTS = 15
"""Interior points along each edge of a parallel edge pair that guard against it sinking through
the container edge's faces (the depth between two points is below the edge's tilt times their
spacing: 2e-3 rad x 1/64 of a 2 mm edge is 6e-8 m)."""


def _over_face(y, n, coords, loops, triangles, margin: float) -> bool:
    """Whether the projection of ``y`` on the plane (unit normal ``n``) of the polygon
    (``triangles``, shape (m, 3, 3); boundary edges ``loops``, shape (k, 2), indices into
    ``coords``) lies inside it by more than ``margin`` metres from its boundary."""
    from ..distance import point_triangle_distance, segment_segment_distance

    y = np.asarray(y, dtype=float)
    yp = y - float((y - triangles[0, 0]) @ n) * n
    if point_triangle_distance(yp[None], triangles[:, 0], triangles[:, 1], triangles[:, 2]).min() > margin:
        return False  # beside the polygon
    loops = np.asarray(loops, dtype=int).reshape(-1, 2)
    a, b = coords[loops[:, 0]], coords[loops[:, 1]]
    return bool(segment_segment_distance(yp[None], yp[None], a, b).min() > margin)


def _patch(y, n, coords, loops, triangles, reach, p, moving, tol, boundaries=None):
    """Pieces of a polygon patch, or None when the point's projection is off the polygon by more
    than the perturbation's reach (a patch with no rows when no boundary is within reach: the
    point is well inside, always valid)."""
    return _patches(np.asarray(y, dtype=float)[None], n, coords, loops, triangles, [reach], p, moving, tol,
                    boundaries)[0]


def _patches(ys, n, coords, loops, triangles, reach, p, moving, tol, boundaries=None):
    """:func:`_patch` for several points ``ys`` (shape (k, 3)) of one polygon, with the
    distances to the polygon computed together; ``reach``: one per point. ``boundaries``: a dict
    in which :func:`_boundary` results are kept for one posed pair of parts, by polygon."""
    from ..distance import point_triangle_distance

    radius = 2.0 * np.asarray(reach, dtype=float) + 1e-15
    yp = ys - ((ys - triangles[0, 0]) @ n)[:, None] * n
    off = point_triangle_distance(yp[:, None, :], triangles[None, :, 0], triangles[None, :, 1],
                                  triangles[None, :, 2]).min(axis=1)
    out, boundary = [], None
    for y, o, rad in zip(ys, off, radius):
        if o > rad:
            out.append(None)
            continue
        if boundary is None:
            key = (moving, id(loops))
            entry = None if boundaries is None else boundaries.get(key)
            if entry is not None and entry[0] is loops:  # the same polygon (an id can be reused)
                boundary = entry[1]
            else:
                boundary = _boundary(n, coords, loops, tol)
                if boundaries is not None:
                    boundaries[key] = (loops, boundary)
        pieces = _pieces(y, n, boundary, rad, p, moving)
        out.append([(np.zeros((0, 6)), np.zeros(0))] if pieces is None else pieces)
    return out


def _edge_edge(items, fi, fc, R, p, make, tol):
    """Edge-edge candidates, vectorised: rows by complex-step differentiation of the exact
    closest-point parameters and contact-plane normal under the first-order motion."""
    pairs = [it[0] for it in items]
    a1, e, a2, f = (np.array([it[k] for it in items]) for k in (1, 2, 3, 4))
    E = np.array([pr.insertor for pr in pairs])
    G = np.array([pr.container for pr in pairs])
    le, lf = np.linalg.norm(e, axis=1), np.linalg.norm(f, axis=1)
    ed, fd = e / le[:, None], f / lf[:, None]
    # Inward directions of each part's two faces at its edge (insertor ones posed).
    ni = fi.face_normals[fi.edge_faces[E]] @ R.T  # (K, 2, 3)
    nc = fc.face_normals[fc.edge_faces[G]]
    ti = np.stack([_interior_direction(ni[:, 0], ni[:, 1], ed), _interior_direction(ni[:, 1], ni[:, 0], ed)], axis=1)
    sc = np.stack([_interior_direction(nc[:, 0], nc[:, 1], fd), _interior_direction(nc[:, 1], nc[:, 0], fd)], axis=1)
    n0 = _unit(_cross(e, f))
    score = -np.einsum("ki,ki->k", n0, sc.sum(axis=1)) + np.einsum("ki,ki->k", n0, ti.sum(axis=1))
    # A tie (both parts' faces leave their edges to the same side of the plane, as where a peg's
    # bottom edge passes over a hole's bottom rim): sign by the closest points instead, so that
    # symmetric pairs do not get normals signed by rounding noise.
    r0 = a1 - a2
    ee, ef, ff, re, rf = (np.einsum("ki,ki->k", x, y) for x, y in ((e, e), (e, f), (f, f), (r0, e), (r0, f)))
    den0 = ee * ff - ef * ef
    apart = np.einsum("ki,ki->k", n0, r0 + ((ef * rf - ff * re) / den0)[:, None] * e
                      - ((ee * rf - ef * re) / den0)[:, None] * f)
    score = np.where(np.abs(score) > tol.edge_side, score, apart)
    sign = np.where(score >= 0, 1.0, -1.0)

    def dot(x, y):
        return np.einsum("...i,...i->...", x, y)

    def fun(dq):
        dp, dw = dq[:, :3], dq[:, 3:]
        A1 = a1 + dp + _cross(dw, a1 - p)
        Ee = e + _cross(dw, e)
        r = A1 - a2
        AA, BB, CC, DD, EE = dot(Ee, Ee), dot(Ee, f), dot(f, f), dot(r, Ee), dot(r, f)
        den = AA * CC - BB * BB
        u = (BB * EE - CC * DD) / den
        v = (AA * EE - BB * DD) / den
        nv = _cross(Ee, f)
        nn = sign[:, None] * nv / np.sqrt(dot(nv, nv))[:, None]
        T = ti + _cross(dw[:, None, :], ti)
        return np.concatenate([
            np.stack([u * le, (1 - u) * le, v * lf, (1 - v) * lf], axis=1),
            le[:, None] * np.einsum("ki,kji->kj", nn, T),
            -lf[:, None] * np.einsum("ki,kji->kj", nn, sc),
            u[:, None], v[:, None],
        ], axis=1)

    values, jac = _complex_step(fun, len(items))
    u, v = values[:, 8], values[:, 9]
    n = sign[:, None] * n0
    xi = a1 + u[:, None] * e
    xc = a2 + v[:, None] * f
    g0 = np.einsum("ki,ki->k", n, xi - xc)
    # The lever of the gap row is the lines' closest point, which for two nearly parallel edges
    # can lie a metre off both segments (such a pair is not applicable: u, v outside [0, 1]).
    # Taking the point on the segment instead made the AGH square's witness refinement more
    # than ten times slower (its obstacles' rows changed which disjunctions the search meets);
    # what the far lever spoiled, the reach that scales the margin tolerance, is bounded by the
    # box's own displacement of the insertor instead (search._Problem, ``reach_bound``).
    for k, pair in enumerate(pairs):
        make(pair, xi[k], n[k], g0[k], [(jac[k, :4], values[k, :4])], (jac[k, 4:8], values[k, 4:8]))


def reachable_obstacles(insertor: Part, container: Part, critical_point: CriticalPoint, trajectory: Trajectory,
                        perturbation: Perturbation, *, insertor_features: Features, container_features: Features,
                        tol: Tolerances = DEFAULT, keep=None, behind: float | None = None,
                        within_turn: bool = True) -> tuple:
    """The feature pairs that the perturbation can bring into contact but that are not the
    critical point's (they are farther apart than the contact horizon), linearised as obstacles.

    The candidates are the critical point's pairs, within the contact horizon; the box can move
    an insertor point by up to its reach (:func:`_reach`, largest over the insertor's vertices),
    which is more than the horizon when the bounds default to it (Factory round peg: 0.35 mm
    against 0.1 mm). Pairs within that reach take part in the non-penetration constraints (never
    as members), with their own guard points; without them, witnesses of the Factory round peg's
    second critical point sank the hole's rim 45 um into the peg's chamfer, a pair 0.1 to 0.35 mm
    apart at the nominal pose.

    ``keep``: optional predicate on ``(kind, insertor id, container id)``; pairs it refuses are
    left out (those of features that :mod:`.revolution` models instead). ``behind`` and
    ``within_turn``: as for :func:`linearise_contacts`.

    Returns
    -------
    tuple of Contact
    """
    pose = critical_point.pose
    reach = max(_reach(x, pose.translation, perturbation) for x in pose.apply(insertor.vertices))
    near = pairs_within(insertor, container, pose, reach, insertor_features, container_features)
    known = {(pr.kind, pr.insertor, pr.container) for pr in critical_point.pairs}
    extra = tuple(FeaturePair(kind, a, b, gap) for (kind, a, b), gap in sorted(near.items())
                  if (kind, a, b) not in known and (keep is None or keep(kind, a, b)))
    if not extra:
        return ()
    obstacles, _, guards = linearise_contacts(insertor, container, replace(critical_point, pairs=extra), trajectory,
                                              perturbation, insertor_features=insertor_features,
                                              container_features=container_features, tol=tol, behind=behind,
                                              within_turn=within_turn)
    return obstacles + guards
