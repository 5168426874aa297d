"""Contact states at a critical point: linearised C-surface patches and LP enumeration of the
point-contact combinations that small configuration errors can produce (paper, section 6).

Model
-----
Frames and perturbation. At a critical point the insertor has the nominal pose
``insertor2container = (R, p)``. A perturbation is a twist ``dq = (dp, dw)``, shape (6,), both
parts in the **container frame**: ``dp`` (metres) translates the insertor frame origin and ``dw``
(radians, a rotation vector) rotates the insertor about that origin. The perturbed pose is
``(expm([dw]x) R, p + dp)`` (:func:`perturbed_pose`), so to first order an insertor point ``x``
(container frame) moves to ``x + dp + dw x (x - p)``. The perturbation is bounded by a box,
``Perturbation.lower <= dq <= upper``.

Candidates. Every feature pair of the critical point is a candidate point contact with a contact
point ``x`` (on the insertor, container frame), a unit normal ``n`` pointing from the container
into the insertor, and the first-order gap ``g(dq) = g0 + [n, (x - p) x n] . dq``
(../shared/reference/NOTES.md). ``g0`` is the signed distance along ``n`` between the features'
supporting planes or lines at the nominal pose, on the parts *with their clearance*: for
zero-clearance nominal parts like the paper's, a lateral clearance widens the cavity first
(:func:`enlarge_cavity`).

- vertex-face: insertor vertex ``x``, container face normal ``n``;
- face-vertex: container vertex ``x``, ``n`` = minus the insertor face normal;
- edge-edge: the closest points of the two edge lines, ``n = +-(e x f) / |e x f|``, signed to
  point out of the container.

Patch validity, linearised in dq, with every row a signed distance in metres (positive inside):
a vertex-face contact point must stay inside the face polygon (one row per boundary edge near
the point; next to a reflex corner of the polygon the patch is the union of two half-planes,
kept as two *pieces*), a face-vertex contact inside the insertor face, an edge-edge contact
inside both segments (rows ``u |e|``, ``(1 - u) |e|``, ``v |f|``, ``(1 - v) |f|``). Applicability
rows: a vertex-face contact needs its neighbours (other ends of its sharp edges) above the face
(``n . (x_k - x) >= 0``), a face-vertex contact the container vertex's neighbours below the
insertor face, an edge-edge contact each part's two faces on its own side of the contact plane
(the faces' inward directions times the edge length). Edge pairs at a concave edge, parallel
edges (line contacts, which their endpoints' contacts represent) and points outside their face
by more than the perturbation's reach are excluded, with the reason recorded.

Obstacles. Besides the candidates, some points and pairs take part in the non-penetration
constraints only, never as members (*guards*, :func:`linearise_contacts`): points along both
edges of each parallel pair, against the other edge's faces; points along the edges that leave
a vertex-face (face-vertex) candidate's vertex towards its face, against that face (an edge can
pierce a face with both its ends outside); and the feature pairs within the perturbation's
reach that are beyond the contact horizon (:func:`reachable_obstacles`).

Combinations. A set C of candidates is *possible* when one dq inside the box closes every contact
in C (``g = 0``, its patch and applicability rows ``>= t``) while every other candidate stays open
by ``t``: its gap is ``>= t``, or its point is outside its patch by ``t``, or ``t`` under the
patch's plane and beside it (a vertex below the plane of a face it is not over does not penetrate
it). C is possible when ``t > tol.margin * reach``. A branch and bound over those disjunctions
decides it with linear programs (HiGHS), branching first on a relaxation with fewer options (gap
``>= t``, or beside the patch at all) and on the exact options only at the relaxation's leaves.
By default it searches depth first and stops at the first leaf with such a margin, whose
maximiser (the largest margin in that convex cell of the free space) is the combination's
witness; ``maximise=True`` searches every cell for the largest margin. When the members alone
cannot close with a positive margin no superset can either (adding closed contacts only removes
freedom), so the enumeration (apriori style) never examines them.

Symmetry. The signed permutations of the container axes that map the box and every candidate's
rows onto another candidate's (:func:`problem_symmetries`, checked on the programs) map possible
sets onto possible sets, witnesses by ``diag(Q, det(Q) Q)``; by default the enumeration searches
one set per orbit and maps the answers.
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .criticalpoints import CriticalPoint, FeaturePair, pairs_within
from .errors import InputError
from .lp import LPResult, solve_lp
from .parts import Features, Part, extract_features
from .polyhedron import check_vector
from .tolerances import DEFAULT, Tolerances
from .trajectory import Pose, Trajectory

if TYPE_CHECKING:  # only for the annotation of contact_graph
    import networkx

__all__ = ["Perturbation", "Contact", "Excluded", "Combination", "ContactStates", "enlarge_cavity", "offset_faces",
           "linearise_contacts", "enumerate_combinations", "contact_states", "contact_states_along", "perturbed_pose",
           "contact_graph", "Symmetry", "problem_symmetries", "reachable_obstacles"]


def _cross(a, b):
    """``np.cross`` over the last axis (length 3), broadcast, without its axis bookkeeping
    (which costs more than the product on the small arrays here)."""
    a, b = np.asarray(a), np.asarray(b)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True, eq=False)
class Perturbation:
    """Bounds on the perturbation twist ``dq = (dp, dw)`` (container frame, about the insertor
    frame origin): ``lower <= dq <= upper``, shape (6,), metres then radians."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "lower", check_vector(self.lower, "perturbation lower", size=6))
        object.__setattr__(self, "upper", check_vector(self.upper, "perturbation upper", size=6))

    @classmethod
    def box(cls, translation, rotation) -> "Perturbation":
        """Symmetric bounds: ``|dp_i| <= translation`` (metres), ``|dw_i| <= rotation`` (radians);
        each a number or three numbers, nonnegative."""
        t = np.broadcast_to(np.asarray(translation, dtype=float), (3,))
        r = np.broadcast_to(np.asarray(rotation, dtype=float), (3,))
        if np.any(t < 0) or np.any(r < 0):
            raise InputError(f"perturbation bounds must be nonnegative, got translation {t.tolist()}, rotation {r.tolist()}")
        half = np.concatenate([t, r])
        return cls(-half, half)

    def problem(self) -> str | None:
        """Why no contact state can be found inside these bounds, or None."""
        bad = np.flatnonzero(self.lower > self.upper)
        if bad.size:
            k = int(bad[0])
            return (f"conflicting bounds: dq[{k}] lower {self.lower[k]:.6g} > upper {self.upper[k]:.6g}")
        if np.all(self.lower == self.upper):
            return "zero perturbation: the bounds admit only one configuration"
        return None

    def to_dict(self) -> dict:
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist()}


@dataclass(frozen=True, eq=False)
class Contact:
    """A candidate point contact, linearised at the nominal pose of its critical point.

    Attributes
    ----------
    pair : FeaturePair
        Kind and feature ids (``insertor``, ``container``) as in the critical point.
    point, normal : ndarray, shape (3,)
        Contact point (on the insertor) and unit normal (container into insertor), container frame.
    point_insertor, normal_insertor : ndarray, shape (3,)
        The same in the insertor frame (the frame of the wrench schedule).
    sliding_direction : ndarray, shape (3,) or None
        Unit direction of the nominal motion of the contact point in the contact's tangent plane,
        insertor frame; None when the nominal motion is along the normal (or zero).
    gap : float
        ``g0``, metres.
    gap_row : ndarray, shape (6,)
        ``[n, (x - p) x n]``: ``g(dq) = gap + gap_row @ dq``.
    pieces : tuple of (ndarray (k, 6), ndarray (k,))
        Patch rows and offsets per convex piece: inside when ``offsets + rows @ dq >= 0``, metres.
    applicability : (ndarray (a, 6), ndarray (a,))
        Applicability rows and offsets, same form.
    """

    pair: FeaturePair
    point: np.ndarray
    normal: np.ndarray
    point_insertor: np.ndarray
    normal_insertor: np.ndarray
    sliding_direction: np.ndarray | None
    gap: float
    gap_row: np.ndarray
    pieces: tuple
    applicability: tuple

    @property
    def kind(self) -> str:
        return self.pair.kind

    def to_dict(self) -> dict:
        """Contact data in the insertor frame (metres)."""
        return {"type": self.kind, "insertor_feature": self.pair.insertor, "container_feature": self.pair.container,
                "point": self.point_insertor.tolist(), "normal": self.normal_insertor.tolist(),
                "sliding_direction": None if self.sliding_direction is None else self.sliding_direction.tolist(),
                "gap": self.gap}


@dataclass(frozen=True)
class Excluded:
    """A feature pair that is not a point-contact candidate, and why."""

    pair: FeaturePair
    reason: str


@dataclass(frozen=True, eq=False)
class Combination:
    """A possible combination of point contacts.

    Attributes
    ----------
    contacts : tuple of int
        Indices into ``ContactStates.candidates``, increasing.
    witness : ndarray, shape (6,)
        The margin-maximising perturbation ``dq`` (container frame, metres and radians).
    margin : float
        Metres: every other candidate is open (or off its patch) and every closed contact inside
        its patch by at least this.
    image : tuple or None
        ``(contacts, symmetry)`` when the combination was not searched but mapped from the
        searched one ``contacts`` by ``symmetry`` (:class:`Symmetry`; see
        :func:`enumerate_combinations`), else None.
    """

    contacts: tuple
    witness: np.ndarray
    margin: float
    image: tuple | None = None

    @property
    def size(self) -> int:
        return len(self.contacts)


@dataclass(frozen=True, eq=False)
class ContactStates:
    """Output of :func:`contact_states` for one critical point.

    Attributes
    ----------
    s : float
        The critical point's parameter.
    pose : Pose
        Its nominal ``insertor2container``.
    perturbation : Perturbation
    candidates : tuple of Contact
    excluded : tuple of Excluded
    combinations : tuple of Combination
        Possible combinations, by size then candidate indices.
    stats : dict
        ``examined`` (sets tested by LP), ``possible``, ``closable`` (sets whose members close
        inside the box with a positive margin when the other candidates are ignored), ``cut``
        (sets one larger than ``max_size`` that the enumeration would have examined next), ``undecided`` and ``undecided_sets`` (sets whose
        branch and bound reached ``NODE_LIMIT`` nodes without finding a positive margin: they
        may be possible; their supersets are still examined), ``complete`` (False when a time
        limit stopped the enumeration; ``stopped`` says where and ``unexamined`` counts at
        least the sets left), ``lps`` (programs solved, a batch of root programs counting as
        one), ``batches`` and ``batched_dead`` (sets found dead in them), ``seconds``,
        ``by_type``.
    reason : str or None
        Why there are no combinations, when there are none.
    twist : ndarray, shape (6,), or None
        The trajectory's nominal twist at ``s`` (container frame, ``[v, w]`` per unit s, ``v`` of
        the insertor frame origin): the insertion direction the sliding directions follow.
    graph : networkx.Graph
        The contact-state graph (:func:`contact_graph`), built when first asked for.
    """

    s: float
    pose: Pose
    perturbation: Perturbation
    candidates: tuple
    excluded: tuple
    combinations: tuple
    stats: dict
    reason: str | None = None
    twist: np.ndarray | None = None

    @property
    def graph(self):
        """The contact-state graph (:func:`contact_graph`), built on first use."""
        g = self.__dict__.get("_graph")
        if g is None:
            g = contact_graph(self.combinations)
            object.__setattr__(self, "_graph", g)
        return g

    def contacts_of(self, combination: Combination) -> list:
        return [self.candidates[i] for i in combination.contacts]

    def signature(self, combination: Combination) -> str:
        """E.g. ``"2 edge-edge + 1 vertex-face"``."""
        return _signature(c.kind for c in self.contacts_of(combination))

    def to_dict(self) -> dict:
        return {
            "s": self.s, "pose": self.pose.to_dict(), "perturbation": self.perturbation.to_dict(),
            "candidates": len(self.candidates),
            "excluded": [{"pair": e.pair.to_dict(), "reason": e.reason} for e in self.excluded],
            "combinations": [{"contacts": [self.candidates[i].to_dict() for i in c.contacts],
                              "type": self.signature(c), "witness": c.witness.tolist(), "margin": c.margin}
                             for c in self.combinations],
            "stats": self.stats, "reason": self.reason,
        }


def _signature(kinds) -> str:
    counts = {}
    for k in kinds:
        counts[k] = counts.get(k, 0) + 1
    return " + ".join(f"{n} {k}" for k, n in sorted(counts.items()))


def perturbed_pose(pose: Pose, dq) -> Pose:
    """The finite pose of a perturbation: ``(expm([dw]x) R, p + dp)`` (exponential map)."""
    from scipy.spatial.transform import Rotation

    dq = check_vector(dq, "dq", size=6)
    return Pose(Rotation.from_rotvec(dq[3:]).as_matrix() @ pose.rotation, pose.translation + dq[:3])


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
                       container_features: Features | None = None, tol: Tolerances = DEFAULT) -> tuple:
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
    boundaries = {}  # face boundaries (for the patches) by polygon, at this pose

    def neighbours(features, slot, v):
        out = []
        for e in features.incident_edges(slot[v]):
            a, b = features.edges[e]
            out.append(b if a == v else a)
        return np.array(out, dtype=int)

    def sliding(x, n):
        vel = twist[:3] + _cross(twist[3:], x - p)
        tangential = vel - np.dot(vel, n) * n
        norm = np.linalg.norm(tangential)
        if norm <= 1e-9 * max(np.linalg.norm(vel), 1e-300):
            return None
        return R.T @ (tangential / norm)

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
            if pieces is not None:
                g0 = nf @ y - offset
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
            if np.linalg.norm(_cross(_unit(e), _unit(f))) < tol.parallel:
                excluded.append(Excluded(pair, "parallel edges: a line contact, not a point-contact candidate; "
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
    from .distance import point_triangle_distance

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
    for k, pair in enumerate(pairs):
        make(pair, xi[k], n[k], g0[k], [(jac[k, :4], values[k, :4])], (jac[k, 4:8], values[k, 4:8]))


# ----------------------------------------------------------------------------------------------
# Enumeration


NODE_LIMIT = 2000
"""Branch-and-bound nodes per set; a set that reaches it is reported as undecided."""
DIVE = True
"""Depth-first searches dive (:meth:`_Problem.best_margin`)."""
FAIL_FIRST_AFTER = 30
"""After this many nodes of one set's search, branch on the violated piece whose best option is
furthest from holding (fail first) rather than the most violated one: long searches (the
Factory peg's singletons) otherwise branch on far-away pieces whose choice does not matter and
backtrack through them all when a neighbour of the members fails."""
ORDER_BY_LEAVES = True
"""Branches try first the option that a subset's leaf (or else the last leaf found) took."""
DIVE_MISSES = 2
"""Failed nodes inside a dive's subtree after which the search gives the dive up."""
BATCH_PENALTY = 1e3
"""Cost per unit of a gap equality's slack in :meth:`_Problem.batch_roots` (scaled units)."""
BATCH_SIZE = 32
"""Sets per program of :meth:`_Problem.batch_roots`."""


class _Problem:
    """The candidates' rows stacked for the margin LPs."""

    def __init__(self, contacts, perturbation: Perturbation, tol: Tolerances, backend: str):
        self.contacts = contacts
        self.K = len(contacts)
        self.lower, self.upper = perturbation.lower, perturbation.upper
        self.backend = backend
        self.G = np.array([c.gap_row for c in contacts]).reshape(-1, 6)
        self.g0 = np.array([c.gap for c in contacts], dtype=float)
        center = 0.5 * (self.lower + self.upper)
        half = 0.5 * (self.upper - self.lower)
        self.center, self.half = center, half
        # Largest change of any gap over the box: the scale of margins.
        change = np.abs(self.G) @ half + np.abs(self.G @ center)
        self.reach = float(change.max()) if self.K else 0.0
        self.tol = tol.margin * max(self.reach, 1e-300)
        self.scale = self.reach if self.reach > 0 else 1.0
        self.gap = tol.margin_gap
        self.cap = max(self.reach, float(np.abs(self.g0).max()) if self.K else 0.0) + self.tol
        # Flattened patch rows of every (contact, piece), for the open-by-margin checks.
        rows, offs, owner = [], [], []
        self.piece_keys = []
        for j, c in enumerate(contacts):
            for q, (Vr, v0) in enumerate(c.pieces):
                self.piece_keys.append((j, q))
                rows.append(Vr)
                offs.append(v0)
                owner.append(np.full(v0.shape[0], len(self.piece_keys) - 1))
        self.PV = np.vstack(rows) if rows else np.zeros((0, 6))
        self.pv0 = np.concatenate(offs) if offs else np.zeros(0)
        self.pown = np.concatenate(owner) if owner else np.zeros(0, dtype=int)
        self.piece_owner = np.array([j for j, _ in self.piece_keys], dtype=int)
        self.n_pieces = len(self.piece_keys)
        # Pieces of candidates along one line against one face (the guards of a parallel edge
        # pair) form a group, which the depth-first search dives through at once.
        groups = {}
        owner_group = np.array([groups.setdefault((c.pair.kind, c.pair.insertor, c.pair.container,
                                                   tuple(np.round(c.normal, 9))), j)
                                for j, c in enumerate(contacts)], dtype=int)
        piece_group = owner_group[self.piece_owner] if self.n_pieces else np.zeros(0, dtype=int)
        # Per piece: the pieces of its group when there are several, else None.
        members_of = {}
        for q, grp in enumerate(piece_group.tolist()):
            members_of.setdefault(grp, []).append(q)
        self.group_of_piece = [np.array(members_of[grp]) if len(members_of[grp]) > 1 else None
                               for grp in piece_group.tolist()]
        # The rows are grouped by piece (pown is sorted): per-piece maxima by reduceat.
        self._row_pieces, self._row_starts = np.unique(self.pown, return_index=True)
        bounds = np.searchsorted(self.pown, np.arange(self.n_pieces + 1))
        self._piece_rows = [np.arange(bounds[q], bounds[q + 1]) for q in range(self.n_pieces)]
        self._index_rows: dict = {}
        self._option_lists: dict = {}
        self.leaf = self.last_leaf = None  # choices of the last set's leaf, and of the last leaf found
        # Pieces that can never be within the margin cap: their gap stays above it over the box.
        gmin = self.g0 - np.abs(self.G) @ half + self.G @ center
        self.always_open = gmin[self.piece_owner] >= self.cap if self.n_pieces else np.zeros(0, dtype=bool)
        self.lps = 0
        self._scaled_choices, self._scaled_members = {}, {}
        # z = (dq, t) scaled (see _scaled): dq = center + half z[:6], t = scale z[6].
        self._unscale_ab = (np.concatenate([center, [0.0]]), np.concatenate([half, [self.scale]]))
        bounds = np.array(self._bounds())
        cost = np.zeros(7)
        cost[6] = -1.0
        self._columns = (cost, np.ascontiguousarray(bounds[:, 0]), np.ascontiguousarray(bounds[:, 1]))

    def openness(self, dq, exact: bool = True):
        """Per piece, at dq: by how much (metres) it is open, so that it is open by ``t`` when
        the value is ``>= t``.

        ``exact``: the largest of its gap, its distance outside the patch (across the row it is
        most outside), and its depth under the plane when it is beside the patch. Otherwise the
        relaxation the search branches on first: the gap, or ``inf`` when beside the patch at all.
        """
        out, outside = self._piece_values(dq)
        if outside is not None:
            if exact:
                under = np.where(outside >= 0, -out[self.pown], -np.inf)
                per_row = np.maximum(outside, under)
            else:
                per_row = np.where(outside >= 0, np.inf, -np.inf)
            pieces = self._row_pieces
            out[pieces] = np.maximum(out[pieces], np.maximum.reduceat(per_row, self._row_starts))
        return out

    def _piece_values(self, dq):
        """Each piece's gap at dq (metres, shape (pieces,)) and each patch row's distance outside
        its patch (shape (rows,), None when there are no rows)."""
        gap = (self.g0 + self.G @ dq)[self.piece_owner]
        return gap, (-(self.pv0 + self.PV @ dq) if self.PV.shape[0] else None)

    def best_slack(self, dq, t):
        """Per piece: the largest slack at ``(dq, t)`` of its relaxed options (open: gap - t;
        beside across a row: the distance outside it)."""
        out, outside = self._piece_values(dq)
        out -= t
        if outside is not None:
            pieces = self._row_pieces
            out[pieces] = np.maximum(out[pieces], np.maximum.reduceat(outside, self._row_starts))
        return out

    def enough(self, best_t):
        """Bounds up to this cannot improve ``best_t`` enough to matter: within the relative gap
        ``tol.margin_gap`` of a positive margin (or ``tol.margin * 1e-3`` absolute)."""
        if best_t == -np.inf:
            return -np.inf
        return best_t + max(self.tol * 1e-3, self.gap * best_t)

    def incremental_solver(self):
        """A highspy solver of this problem's own (the shared one in pipeline.lp gets a new model
        on every call there), created on first use."""
        if getattr(self, "_solver", None) is None:
            from .lp import new_highs

            self._solver = new_highs()
        return self._solver

    def _rows(self, members, member_piece, choices):
        """Rows ``A z <= b`` of the margin LP in dq-space (z = (dq, t)), their owners (-1 for
        members' rows), and the equalities."""
        rows, rhs, owners = [], [], []
        for j in members:
            Vr, v0 = self.contacts[j].pieces[member_piece[j]]
            Ar, a0 = self.contacts[j].applicability
            for M, m0 in ((Vr, v0), (Ar, a0)):
                if M.shape[0]:
                    rows.append(np.hstack([-M, np.ones((M.shape[0], 1))]))
                    rhs.append(m0)
                    owners += [-1] * M.shape[0]
        for q, choice in choices:
            r_, b_, o_ = self._choice_rows(q, choice)
            rows.append(r_)
            rhs.append(b_)
            owners += o_
        A_ub = np.vstack(rows) if rows else np.zeros((0, 7))
        b_ub = np.concatenate([np.ravel(x) for x in rhs]) if rhs else np.zeros(0)
        A_eq = np.hstack([self.G[list(members)], np.zeros((len(members), 1))])
        b_eq = -self.g0[list(members)]
        return A_ub, b_ub, np.array(owners, dtype=int), A_eq, b_eq

    def _choice_rows(self, q, choice):
        """Rows ``A z <= b`` (z = (dq, t)) of the options ``choice`` (a tuple of ``(how, row)``)
        taken for piece ``q``, and their owner.

        "open": gap ``>= t``; "beside": outside the patch across the row; "off": outside by
        ``t`` across it; "under": ``t`` under the plane and outside the patch across the row.
        """
        j = int(self.piece_owner[q])
        rows, rhs = [], []
        for how, r in choice:
            if how == "open":
                rows.append(np.concatenate([-self.G[j], [1.0]])), rhs.append(self.g0[j])
            elif how == "off":
                rows.append(np.concatenate([self.PV[r], [1.0]])), rhs.append(-self.pv0[r])
            else:
                if how == "under":
                    rows.append(np.concatenate([self.G[j], [1.0]])), rhs.append(-self.g0[j])
                rows.append(np.concatenate([self.PV[r], [0.0]])), rhs.append(-self.pv0[r])
        return np.array(rows), rhs, [j] * len(rows)

    def _options(self, q, dq, t, exact: bool):
        """The branches on piece ``q`` at the node solution ``(dq, t)``, most promising first
        (largest slack at dq): each a tuple of ``(how, row)``.

        Relaxed: open (gap ``>= t``) or beside the patch across one of its rows. Exact: open, off
        by ``t`` across a row, or ``t`` under the plane and beside it across a row (a point on
        the wall just below a rim is t away from the rim's top face though neither of the
        others holds).
        """
        j = self.piece_owner[q]
        g = float(self.g0[j] + self.G[j] @ dq)
        rows = self._piece_rows[q]
        outside = -(self.pv0[rows] + self.PV[rows] @ dq)
        options = self._option_lists.get((q, exact))
        if options is None:
            rs = rows.tolist()
            if exact:
                options = [(("open", -1),)] + [o for r in rs for o in ((("off", r),), (("under", r),))]
            else:
                options = [(("open", -1),)] + [(("beside", r),) for r in rs]
            self._option_lists[(q, exact)] = options
        if exact:
            slack = np.empty(1 + 2 * rows.size)
            slack[1::2] = outside - t
            slack[2::2] = np.minimum(-g - t, outside)
        else:
            slack = np.empty(1 + rows.size)
            slack[1:] = outside
        slack[0] = g - t
        # Stable, so that ties keep the order above (open first, then by row), as before.
        return [options[k] for k in np.argsort(-slack, kind="stable")]

    def scaled_member(self, j, piece):
        """Candidate ``j``'s rows as a member closed on patch piece ``piece``, scaled
        (:meth:`_scaled`) and laid out for highspy (row-wise values, row lower and upper
        bounds: its inequalities, then its gap row as an equality), computed once."""
        key = (j, piece)
        out = self._scaled_members.get(key)
        if out is None:
            A_ub, b_ub, _, A_eq, b_eq = self._rows((j,), {j: piece}, [])
            (A1, b1), (A2, b2) = self._scaled(A_ub, b_ub), self._scaled(A_eq, b_eq)
            out = self._scaled_members[key] = (np.concatenate([A1.ravel(), A2.ravel()]),
                                               np.concatenate([np.full(b1.shape, -np.inf), b2]),
                                               np.concatenate([b1, b2]))
        return out

    def scaled_choice(self, q, choice):
        """The rows of :meth:`_choice_rows`, scaled and laid out for highspy's ``addRows``
        (flattened values, lower and upper bounds, row starts, column indices, owners),
        computed once per (piece, choice)."""
        key = (q, choice)
        out = self._scaled_choices.get(key)
        if out is None:
            A, b, owners = self._choice_rows(q, choice)
            A, b = self._scaled(A, b)
            n = A.shape[0]
            starts, index = self.rowwise_index(n)
            out = (np.ascontiguousarray(A.ravel()), np.full(n, -np.inf), np.ascontiguousarray(b, dtype=float),
                   starts[:-1], index, owners)
            self._scaled_choices[key] = out
        return out

    def rowwise_index(self, m: int):
        """Row starts and column indices of ``m`` dense rows of 7 columns (highspy row-wise), cached."""
        out = self._index_rows.get(m)
        if out is None:
            out = self._index_rows[m] = (np.arange(0, 7 * m + 1, 7, dtype=np.int32), np.tile(np.arange(7, dtype=np.int32), m))
        return out

    def _scaled(self, A, b):
        """Rows in the scaled variables z = ((dq - center) / half, t / S), divided by S (the
        reach): every quantity of order one, as HiGHS's absolute tolerances expect; in metres
        and radians margins of 1e-8 m would drown in them."""
        S = self.scale
        return A * (np.concatenate([self.half, [S]]) / S), (np.asarray(b, dtype=float) - A[:, :6] @ self.center) / S

    def _bounds(self):
        return [(-1.0, 1.0) if h > 0 else (0.0, 0.0) for h in self.half] + [(-self.cap / self.scale, self.cap / self.scale)]

    def _unscale(self, z):
        a, b = self._unscale_ab
        return a + b * np.asarray(z, dtype=float)

    def batch_roots(self, sets) -> list:
        """Root margins of many sets (their members closed, non-members ignored), from one
        program: the root programs of the sets (one per choice of the members' patch pieces)
        side by side, each in columns of its own, so the joint maximum of their sum is each
        one's maximum.

        A set whose members cannot close (an infeasible root) would make the joint program
        infeasible, so each gap equality gets two nonnegative slack columns costing
        ``BATCH_PENALTY`` per unit, and ``t`` has no lower bound. A block that ends with its
        slacks at zero is at its own maximum: any feasible point of its program is a point of
        the relaxed one with zero slack, so it cannot have a larger ``t``. A set with a block
        of nonzero slack is undecided (searched on its own).

        Parameters
        ----------
        sets : sequence of tuple of int

        Returns
        -------
        list of (float, dict or None)
            Per set: its root margin scaled by ``1 / self.scale`` (the largest over its piece
            choices) and the maximisers ``(dq, t)`` (shape (7,), metres and radians) by piece
            choice (a tuple, one piece index per member); ``(nan, None)`` when undecided.
        """
        out = [(np.nan, None)] * len(sets)
        owner, combos, parts, rows_of = [], [], [], []
        for k, members in enumerate(sets):
            pieces = [len(self.contacts[j].pieces) for j in members]
            for combo in (itertools.product(*map(range, pieces)) if max(pieces) > 1 else ((0,) * len(members),)):
                block = [self.scaled_member(j, q) for j, q in zip(members, combo)]
                owner.append(k)
                combos.append(combo)
                parts += block
                rows_of.append(sum(q[1].size for q in block))
        nb = len(owner)
        if not nb:
            return out
        rows_of = np.array(rows_of)
        m = int(rows_of.sum())
        values = np.concatenate([q[0] for q in parts]).reshape(m, 7)
        lower, upper = np.concatenate([q[1] for q in parts]), np.concatenate([q[2] for q in parts])
        block_of_row = np.repeat(np.arange(nb), rows_of)
        # Row-wise: each row's 7 entries in its block's z columns, then for a gap equality its
        # two slack columns (after all the z columns).
        eq = np.isfinite(lower)
        n_eq = int(eq.sum())
        ncol = 7 * nb + 2 * n_eq
        slack_col = np.full(m, -1)
        slack_col[eq] = 7 * nb + np.arange(n_eq)
        index = np.empty((m, 9), dtype=np.int32)
        index[:, :7] = (7 * block_of_row)[:, None] + np.arange(7)[None, :]
        index[:, 7], index[:, 8] = slack_col, slack_col + n_eq
        entries = np.empty((m, 9))
        entries[:, :7], entries[:, 7], entries[:, 8] = values, 1.0, -1.0
        used = np.ones((m, 9), dtype=bool)
        used[:, 7:] = eq[:, None]
        starts = np.concatenate([[0], np.cumsum(7 + 2 * eq)[:-1]]).astype(np.int32)
        index, entries = index[used], entries[used]
        cost0, lo0, hi0 = self.model_columns()
        cost = np.concatenate([np.tile(cost0, nb), np.full(2 * n_eq, BATCH_PENALTY)])
        lo = np.concatenate([np.tile(np.concatenate([lo0[:6], [-np.inf]]), nb), np.zeros(2 * n_eq)])
        hi = np.concatenate([np.tile(hi0, nb), np.full(2 * n_eq, np.inf)])
        highspy, h = self.incremental_solver()
        h.clearSolver()
        h.passModel(int(ncol), int(m), int(entries.size), int(highspy.MatrixFormat.kRowwise),
                    int(highspy.ObjSense.kMinimize), 0.0, cost, lo, hi, lower, upper, starts, index, entries,
                    np.zeros(ncol, dtype=np.int32))
        self.lps += 1
        h.run()
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return out
        x = np.asarray(h.getSolution().col_value, dtype=float)
        z = x[:7 * nb].reshape(nb, 7)
        slack = np.zeros(nb)
        np.add.at(slack, block_of_row[eq], x[7 * nb:7 * nb + n_eq] + x[7 * nb + n_eq:])  # per block
        X = self._unscale(z)
        decided = {}
        for b, k in enumerate(owner):
            if slack[b] > 1e-9:
                decided[k] = None
            elif decided.get(k, {}) is not None:
                decided.setdefault(k, {})[combos[b]] = b
        for k, blocks in decided.items():
            if blocks is not None:
                out[k] = (max(z[b, 6] for b in blocks.values()), {combo: X[b] for combo, b in blocks.items()})
        return out

    def model_columns(self):
        """Cost, lower and upper bounds of the scaled variables z = (dq, t), for highspy."""
        return self._columns

    def solve(self, members, member_piece, choices):
        """Max margin LP from scratch. ``choices``: sequence of (piece, options), the options a
        tuple of ``(how, patch row)`` (:meth:`_choice_rows`). Returns (LPResult in dq-space,
        non-members whose rows bound it)."""
        A_ub, b_ub, owners, A_eq, b_eq = self._rows(members, member_piece, list(choices))
        c = np.zeros(7)
        c[6] = -1.0
        self.lps += 1
        res = solve_lp(c, *self._scaled(A_ub, b_ub), *self._scaled(A_eq, b_eq), self._bounds(), backend=self.backend,
                       precise=self.backend == "highspy")
        if not res.optimal:
            return res, set(int(j) for j in owners[owners >= 0])
        keep = owners >= 0
        if res.ineq_duals is not None:
            keep &= res.ineq_duals > 1e-12
        x = self._unscale(res.x)
        return LPResult("optimal", x, -x[6]), set(int(j) for j in owners[keep])


    def best_margin(self, members, node_limit: int = NODE_LIMIT, *, maximise: bool = False, hint=None, roots=None):
        """Branch and bound over member pieces and the open-by-margin disjunctions.

        Nodes whose bound is not above ``self.tol`` are never branched, so a set is possible
        exactly when some leaf keeps every disjunction with ``t > self.tol``.

        ``maximise=False`` (the default) searches depth first, the most promising option first,
        and stops at the first such leaf: whether the set is possible is decided exactly, and the
        margin is the largest one within that leaf's convex cell of the free space (a lower
        bound on the set's largest margin). ``maximise=True`` searches best first and returns the
        largest margin over every cell, within the relative gap ``tol.margin_gap``; it costs
        many more programs (the relaxations know nothing of the non-members not yet branched on,
        so their bounds are loose).

        Returns ``(t, dq, root, branched, limited)``: the margin (``-inf`` when no leaf has a
        margin above ``self.tol``, or the members cannot close inside the box) and its witness;
        ``root``, the margin before any branching; ``branched``, the non-member contacts whose
        constraints took part (branched on, with a nonzero multiplier or in an infeasible
        program): a superset that adds none of them cannot have a larger margin; ``limited``,
        whether the node limit stopped the search.

        ``hint``: the choices of a leaf of a subset (``self.leaf`` after its search), tried as a
        dive from the root (depth first only). The leaf found is kept in ``self.leaf``.
        ``roots``: the root programs' maximisers ``(dq, t)``, shape (7,), by choice of the
        members' pieces, when they are known (from :meth:`batch_roots`), so that they are not
        solved again.
        """
        order = (hint or self.last_leaf) if ORDER_BY_LEAVES else None
        members = tuple(members)
        best_t, best_x = -np.inf, None
        self.leaf = None
        piece_sets = itertools.product(*(range(len(self.contacts[j].pieces)) for j in members))
        # Heap keys: best first, nodes ordered by their parent's margin (an upper bound on theirs),
        # so the first node whose solution keeps every disjunction is optimal; depth first, by
        # the push counter alone (last pushed, first popped).
        heap = [(-np.inf if maximise else 0.0, k, dict(zip(members, ps)), {}, False, False)
                for k, ps in enumerate(piece_sets)]
        counter = len(heap)
        diving, misses = DIVE and not maximise, 0
        is_member = np.zeros(self.K, dtype=bool)
        is_member[list(members)] = True
        skip = is_member[self.piece_owner] | self.always_open
        nodes, root, branched = 0, -np.inf, set()
        model_key, model = None, None  # one incremental model at a time, per member-piece choice

        def abandon_dives():
            nonlocal diving, heap
            diving = False
            heap = [e for e in heap if not e[4]]
            heapq.heapify(heap)

        while heap and nodes < node_limit:
            bound, _, member_piece, choices, dived, is_dive = heapq.heappop(heap)
            if maximise and -bound <= self.enough(best_t):
                heap = []
                break
            mkey = tuple(member_piece[j] for j in members)
            nodes += 1
            if roots is not None and not choices:
                xr = roots[mkey]
                res, active = LPResult("optimal", xr, -xr[6]), set()
            elif self.backend == "highspy":
                if mkey != model_key:
                    model_key, model = mkey, _IncrementalLP(self, members, member_piece)
                res, active = model.solve(choices.items())
            else:
                res, active = self.solve(members, member_piece, choices.items())
            failed = not res.optimal or res.x[6] <= max(self.tol, self.enough(best_t))
            if dived:
                if failed:
                    misses += 1
                    if is_dive or misses > DIVE_MISSES:
                        # A failed dive: back to the plain search, which never dives again here.
                        abandon_dives()
                    continue
            else:
                branched |= active
            if not res.optimal:
                continue
            t, dq = float(res.x[6]), res.x[:6]
            if not choices:
                root = max(root, t)
            if failed:
                continue
            # Branch first on the relaxation (open, or beside the patch at all: few options);
            # at its leaves, on the exact condition of a piece that is beside its patch by less
            # than t with its gap under t (off by t, or t under the plane; a point that close to
            # a patch's boundary is not open by t).
            q, refine, violation = -1, False, None
            for exact in (False, True):
                violation = t - self.openness(dq, exact) - self.tol * 1e-3
                violation[skip] = -np.inf
                if choices:
                    done = [k for k, c in choices.items() if not exact or any(h != "beside" for h, _ in c)]
                    violation[done] = -np.inf
                k = int(np.argmax(violation)) if violation.size else -1
                if k >= 0 and violation[k] > 0:
                    if nodes > FAIL_FIRST_AFTER and not exact:  # see FAIL_FIRST_AFTER
                        best = self.best_slack(dq, t)
                        cand = np.flatnonzero(violation > 0)
                        k = int(cand[np.argmin(best[cand])])
                    q, refine = k, exact
                    break
            if q < 0:
                best_t, best_x = t, dq
                self.leaf = self.last_leaf = choices
                if not maximise:
                    heap = []
                    break
                continue
            if not dived:
                branched.add(int(self.piece_owner[q]))
            # The branched piece's choice goes last (a refined one moves there), so the
            # incremental model keeps every other row of this node.
            rest = {k: c for k, c in choices.items() if k != q}
            options = self._options(q, dq, t, refine)
            if order and q in order:
                # The subset's leaf took an option here: try it first.
                have = choices.get(q, ())
                prefer = order[q][len(have):len(have) + 1] if order[q][:len(have)] == have else ()
                if prefer in options:
                    options.remove(prefer)
                    options.insert(0, prefer)
            for option in reversed(options):  # the most promising pops first
                counter += 1
                heapq.heappush(heap, (-t if maximise else 0.0, -counter, member_piece,
                                      {**rest, q: choices.get(q, ()) + option}, dived, False))
            group = self.group_of_piece[q] if diving else None
            many = group[violation[group] > 0] if group is not None else ()
            if diving and hint and not choices:
                dive = {k: c for k, c in hint.items() if not skip[k]}
                if dive:
                    counter += 1
                    heapq.heappush(heap, (0.0, -counter, member_piece, dive, True, True))
            elif len(many) > 1:
                # Dive: one node that takes the most promising option of every violated piece
                # at once, popped first. It restricts the first child above, so the plain
                # search it shortcuts is still there: when a dive fails, its nodes are dropped,
                # and the plain search (and the non-members it reports) is the one without dives.
                dive = dict(choices)
                for k in many.tolist():
                    dive[k] = choices.get(k, ()) + self._options(k, dq, t, refine)[0]
                counter += 1
                heapq.heappush(heap, (0.0, -counter, member_piece, dive, True, True))
        return best_t, best_x, root, branched, bool(heap)


_CONTINUOUS = np.zeros(7, dtype=np.int32)  # highspy's integrality codes of the 7 columns


class _IncrementalLP:
    """One set's margin LP in highspy, modified row by row between branch-and-bound nodes
    (depth-first nodes differ by a few rows) instead of built anew.

    Each node is solved from a fresh start (``clearSolver``), not from the last basis: on these
    seven-column programs HiGHS's fixed cost per run dominates, so warm starts saved nothing
    (3,933 cold against 4,028 warm programs on the square peg, in the same time), and on
    degenerate programs a warm start returned optima that were not (a margin of 8e-13 where the
    program's is 2e-7): the plain search then missed a three-contact set of the small square
    peg that scipy's from-scratch programs find."""

    def __init__(self, prob: "_Problem", members, member_piece):
        self.highspy, self.h = prob.incremental_solver()
        self.prob, self.members, self.member_piece = prob, members, member_piece
        parts = [prob.scaled_member(j, member_piece[j]) for j in members]
        if len(parts) == 1:
            values, lower, upper = parts[0]
        else:
            values, lower, upper = (np.concatenate([q[k] for q in parts]) for k in range(3))
        m = lower.size
        starts, index = prob.rowwise_index(m)
        cost, col_lower, col_upper = prob.model_columns()
        self.h.clearSolver()
        self.h.passModel(7, m, 7 * m, int(self.highspy.MatrixFormat.kRowwise), int(self.highspy.ObjSense.kMinimize),
                         0.0, cost, col_lower, col_upper, lower, upper, starts[:m], index, values,
                         _CONTINUOUS)
        self.base = m
        self.applied = []  # [(key, owners)] of the choice rows in the model, in order
        self.counts = [0]  # cumulative numbers of choice rows in the model, per applied key
        self.owners = []  # the owners of those rows

    def solve(self, choices):
        prob, h = self.prob, self.h
        choices = list(choices)
        applied, counts = self.applied, self.counts
        k, n = 0, min(len(choices), len(applied))
        while k < n and applied[k][0] == choices[k]:
            k += 1
        keep_rows, total = self.base + counts[k], self.base + counts[-1]
        if total > keep_rows:
            h.deleteRows(total - keep_rows, np.arange(keep_rows, total, dtype=np.int32))
            del self.owners[counts[k]:]
        del applied[k:], counts[k + 1:]
        new = [prob.scaled_choice(*key) for key in choices[k:]]
        if len(new) == 1:
            A, lower, b, starts, index, owners = new[0]
            h.addRows(b.size, lower, b, A.size, starts, index, A)
        elif new:  # one call for all of them
            A, lower, b = (np.concatenate([q[i] for q in new]) for i in range(3))
            starts, index = prob.rowwise_index(b.size)
            h.addRows(b.size, lower, b, A.size, starts[:-1], index, A)
        for key, q in zip(choices[k:], new):
            applied.append((key, q[5]))
            counts.append(counts[-1] + len(q[5]))
            self.owners += q[5]
        prob.lps += 1
        h.clearSolver()  # a fresh start: see the class docstring
        h.run()
        status = h.getModelStatus()
        if status != self.highspy.HighsModelStatus.kOptimal:
            if status == self.highspy.HighsModelStatus.kInfeasible:
                return LPResult("infeasible", None, np.inf), set(self.owners)
            # Anything else: solve this node from scratch through the checked path.
            return prob.solve(self.members, self.member_piece, choices)
        sol = h.getSolution()
        x = prob._unscale(sol.col_value)
        if not self.owners:
            return LPResult("optimal", x, -x[6]), set()
        duals = np.asarray(sol.row_dual, dtype=float)[self.base:]
        if duals.size != len(self.owners):
            return LPResult("optimal", x, -x[6]), set(self.owners)
        rows = np.nonzero(np.abs(duals) > 1e-12)[0]
        return LPResult("optimal", x, -x[6]), {self.owners[i] for i in rows.tolist()}


def enumerate_combinations(contacts, perturbation: Perturbation, *, max_size: int = 6, tol: Tolerances = DEFAULT,
                           backend: str = "highspy", guards=(), maximise: bool = False,
                           time_limit: float | None = None, symmetry: bool = True) -> tuple:
    """All possible combinations of the candidate contacts, up to ``max_size`` contacts.

    The search grows sets one contact at a time. Turning a non-member into a member only adds
    constraints to the programs of a set T unless that non-member's own constraints took part in
    them, so when T is not possible a superset can only be possible if it adds one of the
    non-members that T's branch and bound branched on; the others are
    not tried; and when T's margin is not positive even without any non-member constraint, no
    superset of T is tried at all. Every possible set is reached along a chain of tested sets,
    each adding one such contact, so the enumeration is complete up to ``max_size``.

    Parameters
    ----------
    contacts : sequence of Contact
    perturbation : Perturbation
    max_size : int
        Largest combination examined (default 6).
    backend : {"highspy", "scipy"}
        HiGHS interface for the LPs (:func:`pipeline.lp.solve_lp`).
    guards : sequence of Contact
        Non-penetration obstacles that are never members (see :func:`linearise_contacts`).
    maximise : bool
        Give every combination its largest margin (within ``tol.margin_gap``) instead of the
        largest margin in the first free-space cell found (:meth:`_Problem.best_margin`). The
        combinations found are the same; the search costs several times more programs.
    time_limit : float, optional
        Seconds after which no further set is examined. The combinations found by then are
        returned and ``stats["complete"]`` is False, with ``stats["stopped"]`` saying where
        (sets not examined: ``stats["unexamined"]``). None (the default): no limit.
    symmetry : bool
        Search one set per orbit of the problem's symmetries (:func:`problem_symmetries`) and
        map its answer onto the others: the image of a possible set is possible, with the
        mapped witness and the same margin; the image of an impossible or undecided one is
        too. The same sets as without (a test compares them); the counts in the stats are of
        all sets, ``searched`` of those searched.

    Returns
    -------
    (tuple of Combination, dict of stats)
    """
    if int(max_size) != max_size or max_size < 1:
        raise InputError(f"max_size must be a positive integer, got {max_size!r}")
    if time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise InputError(f"time_limit must be a positive number of seconds or None, got {time_limit!r}")
    start = time.perf_counter()
    stopped, unexamined = None, 0
    K = len(contacts)
    prob = _Problem(list(contacts) + list(guards), perturbation, tol, backend)
    group = problem_symmetries(contacts, perturbation, guards, tol) if symmetry and K else ()
    perms = [s.permutation[:K] for s in group[1:]]

    def orbit(members):
        """The distinct images of a set, with the symmetry that maps ``members`` onto each."""
        out = {members: None}
        for s, perm in zip(group[1:], perms):
            out.setdefault(tuple(sorted(perm[list(members)].tolist())), s)
        return out

    def canonical(members):
        """The orbit's representative (the least image) and whether it is ``members`` itself."""
        best = min(orbit(members))
        return best, best == members

    found = []
    dead = set()  # sets whose margin is not positive even without non-member constraints (representatives)
    level = {canonical((j,))[0] for j in range(K)}
    hints = {}  # set -> the leaf choices of a possible subset, tried first
    examined = closable = cut = batches = batched_dead = searched = 0
    batch = backend == "highspy" and BATCH_SIZE > 0
    undecided_sets = []
    for size in range(1, int(max_size) + 2):
        if size > max_size:
            cut = sum(len(orbit(m)) for m in level)
            break
        children = set()
        nxt_hints = {}
        # Sets with a subset that cannot close are never examined (the dead sets of this
        # size, added below, are no subsets of others of this size).
        sizes = sorted({len(d) for d in dead})  # only subsets of sizes some dead set has
        todo = [m for m in sorted(level) if not any(canonical(sub)[0] in dead for r in sizes if r < len(m)
                                                    for sub in itertools.combinations(m, r))]
        roots = {}
        for n_done, members in enumerate(todo):
            if time_limit is not None and time.perf_counter() - start > time_limit:
                unexamined = sum(len(orbit(m)) for m in todo[n_done:]) + sum(len(orbit(m)) for m in children)
                stopped = (f"time limit of {time_limit:g} s reached at size {size}, after {examined} sets; "
                           f"{len(todo) - n_done} sets of that size and every larger one not examined")
                break
            if batch and members not in roots:
                chunk = todo[n_done:n_done + BATCH_SIZE]
                roots.update(zip(chunk, prob.batch_roots(chunk)))
                batches += 1
            images = orbit(members) if perms else {members: None}
            examined += len(images)
            searched += 1
            r, x = roots.pop(members, (np.nan, None))
            if r <= 0.5 * prob.tol / prob.scale:  # NaN: undecided, searched below
                # The members cannot close with a positive margin even ignoring every other
                # candidate (decided in a batch, with room for the solver's tolerance).
                dead.add(members)
                batched_dead += len(images)
                continue
            t, dq, root, branched, limited = prob.best_margin(members, maximise=maximise, hint=hints.pop(members, None),
                                                              roots=x)
            if limited and t <= prob.tol:
                undecided_sets += list(images)
            if root <= prob.tol:  # no superset can do better than the members alone
                dead.add(members)
                continue
            closable += len(images)
            if t > prob.tol:
                for image, s in images.items():
                    found.append(Combination(image, dq, t) if s is None else
                                 Combination(image, s.twist @ dq, t, (members, s)))
                allowed = range(K)
            elif limited:
                allowed = range(K)
            else:
                allowed = branched
            # By the symmetry, the children of an image are the images of these children.
            new = [canonical(tuple(sorted(members + (j,)))) for j in allowed if j < K and j not in members]
            children.update(child for child, _ in new)
            if t > prob.tol and prob.leaf:
                for child, itself in new:
                    if itself:  # the leaf's choices are this set's own, not an image's
                        nxt_hints.setdefault(child, prob.leaf)
        if stopped:
            break
        level, hints = children, nxt_hints
        if not level:
            break
    found.sort(key=lambda c: (c.size, c.contacts))
    stats = {"candidates": K, "guards": len(guards), "symmetries": max(len(group), 1), "searched": searched,
             "examined": examined, "closable": closable, "possible": len(found),
             "cut": cut, "undecided": len(undecided_sets), "undecided_sets": [list(u) for u in undecided_sets],
             "lps": prob.lps, "batches": batches, "batched_dead": batched_dead, "reach": prob.reach,
             "complete": stopped is None, "stopped": stopped, "unexamined": unexamined, "seconds": time.perf_counter() - start}
    return tuple(found), stats


# ----------------------------------------------------------------------------------------------
# Symmetry


@dataclass(frozen=True, eq=False)
class Symmetry:
    """A symmetry of the linearised contact problem.

    Attributes
    ----------
    matrix : ndarray, shape (3, 3)
        An orthogonal matrix ``Q`` (a signed permutation of the container axes) acting about the
        insertor frame origin: a point ``x`` maps to ``p + Q (x - p)``.
    twist : ndarray, shape (6,6)
        Its action on perturbations: ``dq -> T dq`` with ``T = diag(Q, det(Q) Q)`` (``dw`` is
        an axial vector).
    permutation : ndarray of int, shape (K + guards,)
        Candidate ``i`` maps to candidate ``permutation[i]``; after the K candidates, the guards
        (numbered on from K) map onto guards.
    """

    matrix: np.ndarray
    twist: np.ndarray
    permutation: np.ndarray


def _signed_permutations():
    """The 48 signed permutation matrices of three axes, identity first."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            Q = np.zeros((3, 3))
            Q[np.arange(3), perm] = signs
            out.append(Q)
    return out


_ROW_KEY = np.array([0.5377, 1.8339, -2.2588, 0.8622, 0.3188, -1.3077, -0.4336])
"""Fixed generic weights: rows are put in a canonical order by their dot products with them."""


def _canonical_rows(R, row_seg, seg_contact, seg_app):
    """Rows grouped by contact, each contact's row sets (its patch pieces, then its applicability
    rows) in a canonical order and each set's rows in one: so that two contacts with the same
    sets in different orders give equal arrays. Returns (rows, set sizes), both in that order."""
    n_seg = seg_contact.size
    key = R @ _ROW_KEY
    seg_len = np.bincount(row_seg, minlength=n_seg)
    keysum = np.bincount(row_seg, weights=key, minlength=n_seg)
    seg_order = np.lexsort((keysum, seg_len, seg_app, seg_contact))
    rank = np.empty(n_seg, dtype=int)
    rank[seg_order] = np.arange(n_seg)
    return R[np.lexsort((key, rank[row_seg]))], seg_len[seg_order]


def _gather(starts, lengths, order):
    """Indices of the ranges ``[starts[k], starts[k] + lengths[k])`` for k in ``order``, concatenated."""
    n = lengths[order]
    return np.repeat(starts[order] - np.concatenate([[0], np.cumsum(n)[:-1]]), n) + np.arange(int(n.sum()))


def problem_symmetries(contacts, perturbation: Perturbation, guards=(), tol: Tolerances = DEFAULT) -> tuple:
    """The symmetries of the linearised problem: the signed permutations ``Q`` of the container
    axes, acting about the insertor frame origin, that map the perturbation box onto itself and
    every candidate's data (gap, gap row, patch pieces, applicability rows) onto another
    candidate's of the same kind, to within ``tol.symmetry`` of their scales.

    This checks the programs themselves, not the meshes: a set ``C`` is possible exactly when its
    image is, with the witness ``T dq`` and the same margin. Parts symmetric about an axis
    through the insertor frame origin, with a box of equal bounds on the permuted axes, have
    the symmetries they share with the box (all 8 of a square peg about z; 4 of a hexagonal one).

    Parameters
    ----------
    contacts : sequence of Contact
        The candidates.
    perturbation : Perturbation
    guards : sequence of Contact
        The guard points (obstacles only), which must map onto guards.

    Returns
    -------
    tuple of Symmetry
        The identity first; it alone when the problem has no other symmetry.
    """
    contacts = list(contacts) + list(guards)
    K = len(contacts)
    identity = Symmetry(np.eye(3), np.eye(6), np.arange(K))
    if K == 0:
        return (identity,)
    G = np.array([c.gap_row for c in contacts])
    g0 = np.array([c.gap for c in contacts])
    kinds = np.array([c.kind for c in contacts[:K - len(guards)]] + ["guard"] * len(guards))
    lever = max(float(np.abs(G[:, 3:]).max()), 1e-300)
    metres = max(float(np.abs(g0).max()), lever * 1e-6, 1e-300)
    eps = tol.symmetry
    # Every row set (patch piece, applicability) of every contact, scaled to order one.
    sets = [(j, app, V, v0) for j, c in enumerate(contacts)
            for app, group in ((0, c.pieces), (1, (c.applicability,))) for V, v0 in group]
    seg_contact = np.array([s[0] for s in sets])
    seg_app = np.array([s[1] for s in sets])
    row_seg = np.repeat(np.arange(len(sets)), [s[3].size for s in sets])
    scale = np.concatenate([np.ones(3), np.full(3, lever), [metres]])
    R = np.vstack([np.zeros((0, 7))] + [np.hstack([s[2], np.asarray(s[3], dtype=float)[:, None]]) for s in sets]) / scale
    rows_of = np.bincount(seg_contact[row_seg], minlength=K) if row_seg.size else np.zeros(K, dtype=int)
    row_start = np.concatenate([[0], np.cumsum(rows_of)[:-1]])
    sets_of = np.bincount(seg_contact, minlength=K)
    set_start = np.concatenate([[0], np.cumsum(sets_of)[:-1]])
    base_rows, base_sizes = _canonical_rows(R, row_seg, seg_contact, seg_app)
    # Candidates are matched on (gap, gap row), scaled to order one, within their kind.
    weights = np.concatenate([[1.0 / metres], np.ones(3), np.full(3, 1.0 / lever)])
    keys = np.hstack([g0[:, None], G]) * weights
    from scipy.spatial import cKDTree

    kind_index = {k: np.flatnonzero(kinds == k) for k in set(kinds.tolist())}
    trees = {k: cKDTree(keys[idx]) for k, idx in kind_index.items()}
    lo, hi = perturbation.lower, perturbation.upper
    span = max(float(np.abs(np.concatenate([lo, hi])).max()), 1e-300)
    out = [identity]
    for Q in _signed_permutations()[1:]:
        T = np.zeros((6, 6))
        T[:3, :3], T[3:, 3:] = Q, np.linalg.det(Q) * Q
        # The box onto itself: component i of T dq is sign * dq[k].
        k = np.argmax(np.abs(T), axis=1)
        s = T[np.arange(6), k]
        img_lo, img_hi = np.where(s > 0, lo[k], -hi[k]), np.where(s > 0, hi[k], -lo[k])
        if not (np.allclose(img_lo, lo, rtol=0, atol=eps * span) and np.allclose(img_hi, hi, rtol=0, atol=eps * span)):
            continue
        image = np.hstack([g0[:, None], G @ T.T]) * weights
        perm = np.full(K, -1)
        for kind, idx in kind_index.items():
            dist, hit = trees[kind].query(image[idx], k=min(2, idx.size))
            if idx.size > 1:
                # A match, and only one (two candidates with equal gap rows: no symmetry taken).
                if np.any(dist[:, 0] > eps) or np.any(dist[:, 1] <= eps):
                    break
                hit = hit[:, 0]
            elif np.any(dist > eps):
                break
            perm[idx] = idx[hit]
        else:
            if np.unique(perm).size != K or np.any(rows_of[perm] != rows_of) or np.any(sets_of[perm] != sets_of):
                continue
            mapped = R.copy()
            mapped[:, :6] = R[:, :6] @ T.T
            rows, sizes = _canonical_rows(mapped, row_seg, seg_contact, seg_app)
            want_rows = base_rows[_gather(row_start, rows_of, perm)]
            if not np.array_equal(sizes, base_sizes[_gather(set_start, sets_of, perm)]):
                continue
            if np.all(np.abs(rows - want_rows) <= eps * (1.0 + np.abs(want_rows))):
                out.append(Symmetry(Q, T, perm))
    return tuple(out)


def contact_graph(combinations) -> "networkx.Graph":
    """Combinations as nodes (index, with ``contacts``, ``size`` and ``margin``), an edge where two
    differ by one contact."""
    import networkx as nx

    g = nx.Graph()
    index = {}
    for k, c in enumerate(combinations):
        g.add_node(k, contacts=c.contacts, size=c.size, margin=c.margin)
        index[frozenset(c.contacts)] = k
    for k, c in enumerate(combinations):
        s = frozenset(c.contacts)
        for j in c.contacts:
            other = index.get(s - {j})
            if other is not None:
                g.add_edge(k, other, contact=j)
    return g


def reachable_obstacles(insertor: Part, container: Part, critical_point: CriticalPoint, trajectory: Trajectory,
                        perturbation: Perturbation, *, insertor_features: Features, container_features: Features,
                        tol: Tolerances = DEFAULT) -> tuple:
    """The feature pairs that the perturbation can bring into contact but that are not the
    critical point's (they are farther apart than the contact horizon), linearised as obstacles.

    The candidates are the critical point's pairs, within the contact horizon; the box can move
    an insertor point by up to its reach (:func:`_reach`, largest over the insertor's vertices),
    which is more than the horizon when the bounds default to it (Factory round peg: 0.35 mm
    against 0.1 mm). Pairs within that reach take part in the non-penetration constraints (never
    as members), with their own guard points; without them, witnesses of the Factory round peg's
    second critical point sank the hole's rim 45 um into the peg's chamfer, a pair 0.1 to 0.35 mm
    apart at the nominal pose.

    Returns
    -------
    tuple of Contact
    """
    pose = critical_point.pose
    reach = max(_reach(x, pose.translation, perturbation) for x in pose.apply(insertor.vertices))
    near = pairs_within(insertor, container, pose, reach, insertor_features, container_features)
    known = {(pr.kind, pr.insertor, pr.container) for pr in critical_point.pairs}
    extra = tuple(FeaturePair(kind, a, b, gap) for (kind, a, b), gap in sorted(near.items()) if (kind, a, b) not in known)
    if not extra:
        return ()
    obstacles, _, guards = linearise_contacts(insertor, container, replace(critical_point, pairs=extra), trajectory,
                                              perturbation, insertor_features=insertor_features,
                                              container_features=container_features, tol=tol)
    return obstacles + guards


def contact_states(insertor: Part, container: Part, critical_point: CriticalPoint, trajectory: Trajectory,
                   perturbation: Perturbation, *, max_size: int = 6, insertor_features: Features | None = None,
                   container_features: Features | None = None, tol: Tolerances = DEFAULT,
                   backend: str = "highspy", maximise: bool = False,
                   time_limit: float | None = None, symmetry: bool = True) -> ContactStates:
    """The possible contact combinations at one critical point, with their contact-state graph.

    ``container`` (and ``container_features``) are the container with its clearance
    (:func:`enlarge_cavity`); see the module docstring for the model. ``maximise``,
    ``time_limit`` (seconds, per critical point) and ``symmetry``: see
    :func:`enumerate_combinations`.

    Returns
    -------
    ContactStates
        Empty ``combinations`` with a ``reason`` when there are no candidates or the bounds admit
        no perturbation; never an exception from the LP solver for such input.
    """
    if not isinstance(perturbation, Perturbation):
        raise InputError(f"perturbation must be a Perturbation, got {type(perturbation).__name__}")
    base = dict(s=critical_point.s, pose=critical_point.pose, perturbation=perturbation,
                twist=trajectory.twist(critical_point.s))
    problem = perturbation.problem()
    empty_stats = {"candidates": 0, "guards": 0, "symmetries": 1, "searched": 0, "examined": 0, "closable": 0,
                   "possible": 0, "cut": 0, "undecided": 0, "undecided_sets": [], "complete": True, "stopped": None, "unexamined": 0,
                   "lps": 0, "batches": 0, "batched_dead": 0, "reach": 0.0, "seconds": 0.0, "by_type": {}}
    if problem:
        return ContactStates(candidates=(), excluded=(), combinations=(), stats=empty_stats, reason=problem,
                             **base)
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    contacts, excluded, guards = linearise_contacts(insertor, container, critical_point, trajectory, perturbation,
                                                    insertor_features=fi, container_features=fc, tol=tol)
    guards = guards + reachable_obstacles(insertor, container, critical_point, trajectory, perturbation,
                                          insertor_features=fi, container_features=fc, tol=tol)
    if not contacts:
        why = "no candidate contacts: no feature pair within the contact horizon" if not excluded else \
            f"no candidate contacts: all {len(excluded)} feature pairs were excluded (see excluded)"
        return ContactStates(candidates=(), excluded=excluded, combinations=(), stats={**empty_stats}, reason=why,
                             **base)
    combos, stats = enumerate_combinations(contacts, perturbation, max_size=max_size, tol=tol, backend=backend,
                                           guards=guards, maximise=maximise, time_limit=time_limit,
                                           symmetry=symmetry)
    by_type = {}
    for c in combos:
        key = _signature(contacts[i].kind for i in c.contacts)
        by_type[key] = by_type.get(key, 0) + 1
    stats["by_type"] = dict(sorted(by_type.items()))
    reason = None
    if not combos:
        reason = ("no combination closes inside the perturbation bounds with a positive margin "
                  f"(largest gap change over the bounds {stats['reach']:.3g} m)")
    return ContactStates(candidates=contacts, excluded=excluded, combinations=combos, stats=stats, reason=reason,
                         **base)


def contact_states_along(insertor: Part, container: Part, trajectory: Trajectory, points, perturbation: Perturbation, *,
                         clearance: float = 0.0, max_size: int = 6, insertor_features: Features | None = None,
                         container_features: Features | None = None, tol: Tolerances = DEFAULT,
                         backend: str = "highspy", maximise: bool = False,
                         time_limit: float | None = None, symmetry: bool = True) -> list:
    """:func:`contact_states` at every critical point of ``points``, on the container widened by
    ``clearance`` (metres) about the trajectory's direction (:func:`enlarge_cavity`).

    Returns
    -------
    list of ContactStates, one per critical point
    """
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    axis = trajectory.twist()[:3]
    if clearance and np.linalg.norm(axis) == 0:
        raise InputError("a clearance needs a trajectory that moves (its direction is the insertion axis)")
    widened, fw = enlarge_cavity(container, fc, axis if np.linalg.norm(axis) else np.array([0.0, 0.0, 1.0]), clearance)
    return [contact_states(insertor, widened, p, trajectory, perturbation, max_size=max_size, insertor_features=fi,
                           container_features=fw, tol=tol, backend=backend, maximise=maximise, time_limit=time_limit,
                           symmetry=symmetry)
            for p in points]
