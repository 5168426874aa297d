"""Face-on-face states of planar facets: an insertor face landing flat on a container face beside
the opening (a polygonal peg's end face on the top face around a sharp-rimmed hole).

Why. A peg whose lateral error exceeds the clearance lands its end face on the face around the
hole. Its point-contact states there are not states of the model: tilted so that one corner
touches the face, the end face stands above the hole's rim, which now lies under it, by only the
tilt times the overlap (at most the box's lateral reach less the clearance: a pentagonal peg with
a 20 um clearance and a 40 um box gets 1.6 mrad x 15 um = 2e-8 m, below the resolution), and the
linearisation, which drops that product, even has the rim pierce the end face. The flat contact
itself is no point-contact combination either: its members' applicability rows for their
neighbours along the two faces are zero (the neighbours lie on the plane too), never above a
margin. Without these states such an entry had none, the schedule a plain push, and six random
errors in ten stalled on the top face (:mod:`pipeline.contacts.faces` is the same model for
coaxial planes of revolution).

Model. For an insertor face ``F_i`` and a container face ``F_j`` with opposite normals, whose
polygons do not overlap at the nominal pose (the faces meet only after a lateral error), the
*face contact* is ``F_i``'s plane on ``F_j``'s with an overlap; its members are the overlap
polygon's vertices: ``F_i``'s vertices over ``F_j`` (vertex-face candidates), ``F_j``'s vertices
under ``F_i`` (face-vertex) and the crossings of their edges (edge-edge). Every one of those
candidates has the same plane for its gap, so three of them fix the height and the tilt; each
member must be inside its patch by the margin, with its applicability rows for neighbours on the
plane dropped; every other candidate of the two faces (the *pool*) beside its patch by the
margin (an overlap's vertex set is a state only when the error can change without changing it);
every other candidate and obstacle open by the margin, except the pairs of features that both
touch the two faces (a side face of the peg and a corner of the rim, which meet at the overlap's
boundary: they are the face contact's boundary, and the exact check at the witness, which sees
every pair, decides them). The margin program is the enumeration's (:class:`.search._Problem`).

The vertex set of the overlap is exact for the contact's reactions: a normal force anywhere in
the overlap has the wrench of a combination of forces at its vertices (a polygon's points are
convex combinations of its vertices, and a force's wrench is linear in its point), and so for
the friction cones. The sets are enumerated (:func:`.search.enumerate_combinations`, complete up
to :data:`COPLANAR_MAX_SIZE` members) over the pool, with every pool point's gap row held at
zero as equality cuts of the box: three of them fix the plane, and all of them together are a
set that the problem's symmetries map onto itself, so one state per orbit is searched and the
others are its images. Where the two faces have parallel edges the turn about the normal is
held at zero too: it makes the parallel edges cross anywhere along them, an overlap vertex that
no candidate is (each state found stands for its neighbours at small turns). Such a state
permits no insertion along its normal (the face is ahead of the insertor): it is a *seating*
state of :mod:`pipeline.motion` when the normal opposes the insertion, held, not driven in.

Where the faces overlap at the nominal pose (an end face over the floor) there is no face state:
tilted point contacts have the whole face as their lever there and are distinct states, as for
the coaxial planes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from .states import Combination

__all__ = ["PlanePair", "plane_pairs", "coplanar_combinations", "COPLANAR_MAX_SIZE"]

COPLANAR_POOL_LIMIT = 40
"""The most candidates a face pair's pool may have to be enumerated (the polygonal pegs' are 3 to
24: their faces' vertices and the rims' crossings; a filleted rectangular peg's end face over the
top face has hundreds, one per short edge of the fillets' tessellation)."""

COPLANAR_MAX_SIZE = 10
"""The most members a face state is searched with: the vertices of the overlap of two faces (a
rectangular peg's corner over the face beside the opening: 8)."""


@dataclass(frozen=True)
class PlanePair:
    """An insertor face and a container face with opposite normals, and their pool.

    Attributes
    ----------
    insertor_face, container_face : int
        Polygon faces (indices into the parts' features).
    pool : tuple of int
        Indices (into the contacts then obstacles given to :func:`plane_pairs`) of the point
        contacts of the two faces: the insertor face's vertices on the container face, the
        container face's vertices on the insertor face, their edges' crossings.
    """

    insertor_face: int
    container_face: int
    pool: tuple


def _face_vertices(features, F) -> set:
    return set(np.asarray(features.face_boundaries[F]).reshape(-1).tolist())


def _touches(features, kind: str, index: int, verts: set, faces_of: dict) -> bool:
    """Whether a feature (``kind`` "vertex", "face" or "edge") shares a vertex with a face whose
    vertices are ``verts``."""
    if kind == "vertex":
        return index in verts
    if kind == "edge":
        return bool(verts.intersection(features.edges[index].tolist()))
    got = faces_of.get(index)
    if got is None:
        got = faces_of[index] = _face_vertices(features, index)
    return bool(verts & got)


_SIDES = {"vertex-face": ("vertex", "face"), "face-vertex": ("face", "vertex"), "edge-edge": ("edge", "edge")}


def _in_pool(c, Fi, Fj, vi: set, vj: set, fi, fc) -> bool:
    kind, a, b = c.pair.kind, c.pair.insertor, c.pair.container
    if kind == "vertex-face":
        return b == Fj and a in vi
    if kind == "face-vertex":
        return a == Fi and b in vj
    if kind == "edge-edge":
        return Fi in fi.edge_faces[a].tolist() and Fj in fc.edge_faces[b].tolist()
    return False  # contacts of smooth elements (:mod:`.revolution`)


def plane_pairs(items, pose, fi, fc, *, parallel: float) -> list:
    """The face pairs of a critical point's candidates and obstacles (``items``, each a
    :class:`.states.Contact`): per insertor face and container face with opposite normals
    (within ``parallel``, a sine) that have vertex-face or face-vertex pairs among the items,
    the pool of their point contacts (the items with applicability rows: guards, which have
    none, are points along edges, never a vertex set's member)."""
    R = pose.rotation
    seen = set()
    for c in items:
        if c.pair.kind == "vertex-face":
            F = fc.face_normals[c.pair.container]
            for Fi in fi.incident_faces(_slot(fi, c.pair.insertor)).tolist():
                if np.linalg.norm(R @ fi.face_normals[Fi] + F) < parallel:
                    seen.add((int(Fi), int(c.pair.container)))
        elif c.pair.kind == "face-vertex":
            n = R @ fi.face_normals[c.pair.insertor]
            for Fj in fc.incident_faces(_slot(fc, c.pair.container)).tolist():
                if np.linalg.norm(n + fc.face_normals[Fj]) < parallel:
                    seen.add((int(c.pair.insertor), int(Fj)))
    out = []
    for Fi, Fj in sorted(seen):
        vi, vj = _face_vertices(fi, Fi), _face_vertices(fc, Fj)
        pool = tuple(k for k, c in enumerate(items)
                     if c.applicability[0].shape[0] and _in_pool(c, Fi, Fj, vi, vj, fi, fc))
        out.append(PlanePair(Fi, Fj, pool))
    return out


def _slot(features, v: int) -> int:
    """The feature-vertex slot of mesh vertex ``v``."""
    return int(np.searchsorted(features.feature_vertices, v))


def _parallel_edges(fi, fc, pose, pp: PlanePair, parallel: float) -> bool:
    """Whether an edge of the insertor face is parallel to one of the container face (posed)."""
    def directions(features, F, R):
        loops = np.asarray(features.face_boundaries[F]).reshape(-1, 2)
        d = (features.vertices[loops[:, 1]] - features.vertices[loops[:, 0]]) @ R.T
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    di = directions(fi, pp.insertor_face, pose.rotation)
    dc = directions(fc, pp.container_face, np.eye(3))
    return bool((np.linalg.norm(np.cross(di[:, None], dc[None]), axis=2) < parallel).any())


def _on_plane(c, geometric: float):
    """A pool contact with its applicability rows for neighbours on the plane dropped (their
    offsets are zero: the neighbour lies in the contact plane)."""
    A, a0 = c.applicability
    keep = np.abs(a0) > geometric
    return replace(c, applicability=(A[keep], a0[keep]))


def _witness_points(members, pose, dq, fi, fc) -> np.ndarray:
    """The members' contact points at the witness pose, insertor frame, shape (n, 3): an insertor
    vertex itself, a container vertex carried into the insertor frame, and the point of the
    insertor edge nearest the container edge (their crossing on the plane)."""
    from .states import perturbed_pose

    P = perturbed_pose(pose, dq)
    R, p = P.rotation, P.translation
    out = []
    for c in members:
        a, b = c.pair.insertor, c.pair.container
        if c.pair.kind == "vertex-face":
            out.append(fi.vertices[a])
        elif c.pair.kind == "face-vertex":
            out.append(R.T @ (fc.vertices[b] - p))
        else:
            p1, q1 = fi.vertices[fi.edges[a]]
            p2, q2 = (R.T @ (v - p) for v in fc.vertices[fc.edges[b]])
            u, v, w = q1 - p1, q2 - p2, p1 - p2
            # The closest points of the two lines (the edges cross on the plane; least squares
            # keeps a nearly parallel pair finite).
            A = np.array([[u @ u, -(u @ v)], [u @ v, -(v @ v)]])
            t = np.linalg.lstsq(A, [-(u @ w), -(v @ w)], rcond=None)[0][0]
            out.append(p1 + np.clip(t, 0.0, 1.0) * u)
    return np.array(out, dtype=float)


def _inside(c, dq) -> float:
    """How far inside its patch a contact is at dq (metres; the best of its pieces)."""
    best = -np.inf
    for V, v0 in c.pieces:
        best = max(best, float((v0 + V @ dq).min()) if v0.size else np.inf)
    return best


def coplanar_combinations(contacts, obstacles, perturbation, pose, fi, fc, *, tol, backend: str,
                          resolution: float, reach: float, max_size: int = COPLANAR_MAX_SIZE,
                          symmetry: bool = True, time_limit: float | None = None,
                          pool_limit: int | None = None) -> tuple:
    """The face states of a critical point (module docstring).

    Per face pair, the enumeration (:func:`.search.enumerate_combinations`, complete up to
    ``max_size`` members) over the pool's candidates, with the plane's height and tilt fixed
    by equality rows added to the box, the pool's obstacles and every other candidate and
    obstacle but the boundary's as non-members; its sets of at least three points not on one
    line are the states.

    Parameters
    ----------
    contacts : sequence of Contact
        The candidates (combinations index them).
    obstacles : sequence of Contact
        The guards and reachable obstacles.
    perturbation : Perturbation
    pose : Pose
        The critical point's nominal pose.
    fi, fc : Features
        Of the insertor and of the container (with its clearance).
    resolution, reach : float
        Metres, as for the enumeration (:class:`.search._Problem`).
    max_size : int
        The most members a face state has (the overlap's vertices).
    symmetry : bool
        As for the enumeration.
    time_limit : float, optional
        Seconds of CPU time for all the face pairs together; the pairs not enumerated within it
        are reported incomplete (``stopped``).
    pool_limit : int, optional
        Default :data:`COPLANAR_POOL_LIMIT`. A face pair with more candidates in its pool is not
        enumerated (reported incomplete,
        ``stopped``): the subsets grow exponentially with the pool, and a pool this large is a
        tessellated boundary (a filleted or round face's many short edges), whose face states
        the point-contact sets do not represent well anyway.

    Returns
    -------
    (tuple of Combination, list of dict)
        The combinations whose margin exceeds the resolution (indices into ``contacts``), and
        per face pair its faces, pool size, the states' contact sets, whether its enumeration
        was complete and, where not, why (``stopped``).
    """

    from .search import enumerate_combinations
    from .states import Perturbation

    K = len(contacts)
    items = list(contacts) + list(obstacles)
    pairs = plane_pairs(items, pose, fi, fc, parallel=tol.parallel)
    found, report = {}, []
    faces_i, faces_c = {}, {}
    start = time.process_time()
    pool_limit = COPLANAR_POOL_LIMIT if pool_limit is None else int(pool_limit)
    for pp in pairs:
        pool = set(pp.pool)
        cands = [k for k in pp.pool if k < K]
        entry = {"insertor_face": pp.insertor_face, "container_face": pp.container_face, "pool": len(pp.pool),
                 "states": [], "complete": True}
        report.append(entry)
        if len(cands) < 3:
            continue
        if len(cands) > pool_limit:
            entry.update(complete=False, stopped=f"{len(cands)} candidates in the pool, above the limit of "
                                                 f"{pool_limit} (a tessellated boundary): not enumerated")
            continue
        left = None if time_limit is None else time_limit - (time.process_time() - start)
        if left is not None and left <= 0:
            entry.update(complete=False, stopped="the time limit was spent on the face pairs before it")
            continue
        flat = {k: _on_plane(items[k], resolution) for k in pp.pool}
        # Overlapping at the nominal pose: not a face state (module docstring).
        if any(_inside(flat[k], np.zeros(6)) >= 0 for k in pp.pool):
            continue
        # Three pool points spanning the largest triangle: the pool must not lie on one line.
        pts = np.array([items[k].point for k in pp.pool])
        a = int(np.argmax(np.linalg.norm(pts - pts[0], axis=1)))
        b = int(np.argmax(np.linalg.norm(pts - pts[a], axis=1)))
        c3 = int(np.argmax(np.linalg.norm(np.cross(pts - pts[a], pts[b] - pts[a]), axis=1)))
        if np.linalg.norm(np.cross(pts[c3] - pts[a], pts[b] - pts[a])) <= resolution * np.ptp(pts, axis=0).max():
            continue
        # Every pool point's gap is zero: three of them fix the plane, and all of them are a set
        # of rows that the problem's symmetries map onto itself (so the search finds one face
        # state per orbit, and the schedule maps the others' regions).
        G = np.array([items[k].gap_row for k in pp.pool])
        g0 = np.array([items[k].gap for k in pp.pool])
        if _parallel_edges(fi, fc, pose, pp, tol.parallel):
            # A turn about the normal makes parallel edges of the two faces cross anywhere along
            # them, an overlap vertex that no candidate is (the linearisation cannot place it):
            # the states are found without that turn, each standing for those nearby.
            n = items[pp.pool[a]].normal
            G = np.vstack([G, np.concatenate([np.zeros(3), n])])
            g0 = np.concatenate([g0, [0.0]])
        box = Perturbation(perturbation.lower, perturbation.upper, np.vstack([perturbation.cuts, G, -G]),
                           np.concatenate([perturbation.cut_offsets, -g0, g0]), perturbation.axis)
        vi, vj = _face_vertices(fi, pp.insertor_face), _face_vertices(fc, pp.container_face)
        others = [flat[k] for k in pp.pool if k >= K]
        for k, c in enumerate(items):
            if k in pool:
                continue
            si, sc = _SIDES.get(c.pair.kind, (None, None))
            if si is not None and _touches(fi, si, c.pair.insertor, vi, faces_i) and \
                    _touches(fc, sc, c.pair.container, vj, faces_c):
                continue  # the face contact's boundary
            others.append(c)
        combos, stats = enumerate_combinations([flat[k] for k in cands], box, max_size=max_size, tol=tol,
                                               backend=backend, guards=others, symmetry=symmetry,
                                               resolution=resolution, reach_bound=reach, time_limit=left)
        entry["complete"] = bool(stats["complete"] and not stats["cut"])
        if not entry["complete"]:
            entry["stopped"] = stats.get("stopped") or "some sets were cut"
        for combo in combos:
            members = tuple(cands[i] for i in combo.contacts)
            q = np.array([items[k].point for k in members])
            if len(members) < 3 or np.linalg.matrix_rank(q[1:] - q[0], tol=resolution) < 2:
                continue  # a point or a segment: the point states represent it
            image = None
            if combo.image is not None:  # the symmetry's image of a searched set, in the candidates' numbers
                source, sym = combo.image
                perm = np.arange(K)
                perm[cands] = np.asarray(cands)[sym.permutation[:len(cands)]]
                image = (tuple(cands[i] for i in source), replace(sym, permutation=perm))
            found.setdefault(members, Combination(members, combo.witness, combo.margin, image,
                                                  points=_witness_points([items[k] for k in members], pose,
                                                                         combo.witness, fi, fc)))
            entry["states"].append(list(members))
    return tuple(found[m] for m in sorted(found)), report
