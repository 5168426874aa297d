"""Contacts between coaxial surfaces of revolution: rims against cylinders, cones and planes (issue 16).

Why. A tessellated round peg has a facet per few degrees, and every facet pair becomes a candidate
whose states differ by the tessellation's sagitta, below the model's resolution
(../shared/reference/curved_contacts.md). Here the parts' smooth patches
(:func:`pipeline.surfaces.smooth_patches`) that are surfaces of revolution about one axis
(cylinders and cones on it, planes across it) are read as a *meridian profile* per part: segments
in the ``(rho, z)`` half-plane (distance from the axis, height along it), meeting at *circles*.
The elements of a state are those segments (smooth faces) and circles (smooth edges), so a state
does not depend on the mesher (Tang and Xiao's definition).

Model. At a critical point whose insertor is coaxial with the container (a straight insertion
along the axis), a convex circle of one part and a segment of the other within the contact horizon
are a candidate: the circle's point at azimuth ``theta`` touches the surface of revolution in the
meridian plane of ``theta``, with the exact normal of the surface there. The contact direction is a
parameter of the state; it is sampled at ``K`` azimuths (:func:`sectors`: a multiple of 8, so the
box's signed permutations map samples onto samples, fine enough that the samples' chord error,
``reach (1 - cos(pi / K))``, stays within ``REVOLUTION_CHORD`` of the reach). Each sample is an
ordinary point contact (rows as in :mod:`.linearisation`) of kind

- ``circle-surface``: an insertor circle on a container surface (vertex-face's analogue); feature
  ids: insertor ``circle * K + k``, container ``segment``;
- ``surface-circle``: a container circle on an insertor surface (face-vertex's analogue); ids:
  insertor ``segment``, container ``circle * K + k``.

Its patch rows keep the contact point inside the segment's extent along the meridian and inside
the sample's *sector*: the sample is the lowest of its neighbours (``g_k <= g_{k +- 1}``, linear in
dq), scaled to metres of travel of the contact point along the circle, so that a contact sliding
round the circle leaves one sample for the next rather than closing a second contact: two samples
of one pair are never closed together, and the samples of one pair are one state (reported once,
with the range of directions, ``stats["revolution"]``). Applicability rows: the circle's
neighbouring profile points (at the same azimuth) must stay on its own side of the surface.
Circle-circle pairs (normal undefined) and segment-segment pairs (line and surface contacts) are
represented by their circles' contacts, as parallel edges are by their ends'.

Facet features on the profile's patches take no part; the parts' other features keep the facet
model. The samples' chord error (:func:`chord_error`) is part of the model's resolution.
Witnesses are checked on the exact surfaces (:func:`verify_revolution_witnesses`): the claimed
contacts closed by Newton steps on the exact gaps of the circle points, no rim passing through
a surface by more than the chord error (at four times the sampled azimuths), every other pair
of elements farther than the chord error plus the geometric tolerance (else the two states are
not told apart), and the tessellated parts overlapping by FCL no more than the chord error,
the tessellation's own deviation from the surfaces and the geometric tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..criticalpoints import FeaturePair
from ..parts import Part
from .states import Contact, Perturbation, _cross

__all__ = ["Profile", "profile", "coaxial_profiles", "sectors", "revolution_contacts", "REVOLUTION_CHORD", "placed",
           "point_and_normal", "line_contacts", "facet_filter", "chord_error", "smooth_critical_points",
           "REVOLUTION_KINDS", "exact_revolution_gaps", "verify_revolution_witnesses", "revolution_states"]

REVOLUTION_KINDS = ("circle-surface", "surface-circle")

ARC_SAGITTA = 5e-7
"""Metres: a torus's meridian arc is read as chords at most this far inside it (a 0.5 mm fillet:
5.7 degree pieces), their ends circles; the sagitta joins the samples' chord error in the model's
resolution."""
ARC_PIECES = 64
"""At most this many chords per arc."""

REVOLUTION_CHORD = 5e-3
"""The samples' chord error as a fraction of the box's reach: ``1 - cos(pi / K) <= this``
(K = 32 at the default)."""

SECTOR_OVERLAP = 1e-3
"""Neighbouring sectors overlap by this fraction of a sector's half-width (metres of the rim)."""

COVER_BINS = 720
"""Bins of azimuth (half a degree) in which a profile's partial surfaces are recorded."""

_PARALLEL = 1e-6  # |a x b| below this: parallel axes
_CONVEX = 1e-9


@dataclass(frozen=True, eq=False)
class Profile:
    """A part's coaxial surfaces of revolution as a meridian profile (part frame).

    Attributes
    ----------
    origin, axis : ndarray, shape (3,)
        A point on the axis and its unit direction (metres).
    segments : ndarray, shape (S, 2, 2)
        Each segment's two ends ``(rho, z)``, metres.
    normals : ndarray, shape (S, 2)
        Each segment's unit normal ``(n_rho, n_z)``, out of the part's material.
    kinds : tuple of str
        ``"cylinder"``, ``"cone"`` or ``"plane"`` per segment.
    circles : ndarray, shape (C, 2)
        ``(rho, z)`` of the convex circles where two segments meet.
    circle_segments : ndarray of int, shape (C, 2)
        The two segments that meet at each circle.
    vertex_mask : ndarray of bool, shape (n,)
        The part's mesh vertices on the profile's patches.
    triangle_mask : ndarray of bool, shape (t,)
        The part's mesh triangles on them.
    deviation : float
        Metres: how far the mesh's facets leave the surfaces (edge midpoints and centroids).
    segment_element, circle_element : ndarray of int, shapes (S,) and (C,)
        The smooth element each segment and circle belongs to: its own index, or ``-(m + 1)``
        for the pieces and circles of arc ``m`` (a torus, a fillet, is read as the chords of its
        meridian arc, :data:`ARC_SAGITTA`; its samples are one element, one state).
    sagitta : float
        Metres: how far the arcs' chords are inside the exact arcs, at most (0 without arcs).
    segment_cover, circle_cover : ndarray of bool, shapes (S, M) and (C, M), or None
        Where round the axis each segment's surface and each circle exist, in :data:`COVER_BINS`
        bins of azimuth (from ``_basis(axis)``'s first vector); None: all round. A D-shaped
        shaft's cylinder and the circles on it stop at its flat (:func:`profile`).
    plane_triangles : ndarray of bool, shape (t,), or None
        With partial surfaces, the mesh triangles on the planar segments (:func:`facet_filter`).
    """

    origin: np.ndarray
    axis: np.ndarray
    segments: np.ndarray
    normals: np.ndarray
    kinds: tuple
    circles: np.ndarray
    circle_segments: np.ndarray
    vertex_mask: np.ndarray
    triangle_mask: np.ndarray
    deviation: float
    segment_element: np.ndarray | None = None
    circle_element: np.ndarray | None = None
    sagitta: float = 0.0
    segment_cover: np.ndarray | None = None
    circle_cover: np.ndarray | None = None
    plane_triangles: np.ndarray | None = None  # partial profiles: the triangles on planar segments

    @property
    def partial(self) -> bool:
        """Whether some segment goes only partway round the axis."""
        return self.segment_cover is not None and not bool(self.segment_cover.all())

    def covers(self, which: str, index: int, X) -> np.ndarray:
        """Whether ``which`` (``"segment"`` or ``"circle"``) ``index`` exists at the azimuths of
        the points ``X`` (m, 3), this part's frame."""
        cover = self.segment_cover if which == "segment" else self.circle_cover
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if cover is None:
            return np.ones(len(X), dtype=bool)
        return cover[index][azimuth_bins(X, self.origin, self.axis)]

    def family(self, circle: int | None = None, segment: int | None = None):
        """The smooth element of a circle or a segment (see ``circle_element``)."""
        if circle is not None:
            return int(self.circle_element[circle]) if self.circle_element is not None else int(circle)
        return int(self.segment_element[segment]) if self.segment_element is not None else int(segment)

    def neighbours(self, c: int) -> np.ndarray:
        """The other ends of circle ``c``'s two segments, shape (2, 2)."""
        out = []
        for s in self.circle_segments[c]:
            a, b = self.segments[s]
            out.append(b if np.linalg.norm(a - self.circles[c]) <= np.linalg.norm(b - self.circles[c]) else a)
        return np.array(out)


def _meridian(X, origin, axis):
    d = X - origin
    z = d @ axis
    rho = np.linalg.norm(d - np.outer(z, axis), axis=1)
    return rho, z


def azimuth_bins(X, origin, axis) -> np.ndarray:
    """The :data:`COVER_BINS` bin of each point's azimuth about the axis (``_basis(axis)``)."""
    b1, b2 = _basis(axis)
    D = np.atleast_2d(X) - origin
    ang = np.arctan2(D @ b2, D @ b1) % (2 * np.pi)
    return np.minimum((ang * (COVER_BINS / (2 * np.pi))).astype(int), COVER_BINS - 1)


def _triangle_cover(V, tri_faces, o, a) -> np.ndarray:
    """The azimuth bins a patch's triangles span (each triangle from its vertices' smallest to
    largest azimuth, unwrapped about its first vertex's)."""
    b1, b2 = _basis(a)
    D = V - o
    ang = np.arctan2(D @ b2, D @ b1)[tri_faces]  # (t, 3)
    ang = ang[:, :1] + (ang - ang[:, :1] + np.pi) % (2 * np.pi) - np.pi
    lo = np.floor(ang.min(axis=1) * COVER_BINS / (2 * np.pi)).astype(int)
    hi = np.floor(ang.max(axis=1) * COVER_BINS / (2 * np.pi)).astype(int)
    # Each triangle's bins lo..hi, marked at once on a doubled circle (a span wraps at most once).
    start = lo % COVER_BINS
    end = np.minimum(start + (hi - lo), 2 * COVER_BINS - 1)
    marks = np.zeros(2 * COVER_BINS + 1, dtype=int)
    np.add.at(marks, start, 1)
    np.add.at(marks, end + 1, -1)
    covered = np.cumsum(marks)[:2 * COVER_BINS] > 0
    return covered[:COVER_BINS] | covered[COVER_BINS:]


def _segment_distance(P, A, B):
    """2-D distance of points P (n, 2) from segment AB, and the foot's parameter (unclipped)."""
    t = B - A
    L2 = float(t @ t)
    lam = ((P - A) @ t) / L2 if L2 > 0 else np.zeros(len(P))
    foot = A + np.clip(lam, 0.0, 1.0)[:, None] * t
    return np.linalg.norm(P - foot, axis=1), lam


_PROFILES = None  # a weakref.WeakKeyDictionary: Part -> its default profile (read once per part)


def profile(part: Part, patches=None, *, tolerance: float | None = None) -> Profile | None:
    """The part's meridian profile, or None when it has no cylinder or cone (with the default
    patches and tolerance, read once per part and kept while the part lives).

    The axis is the largest curved patch's; curved patches on it (parallel within 1e-6, their axis
    lines within ``tolerance``, default the surfaces' fit tolerance) and planar patches across it
    are kept. A segment's ends are its patch's extreme points along the meridian; a planar patch's
    outer end is the largest circle about the axis inside it (the distance to its outer boundary).
    """
    global _PROFILES
    if patches is None and tolerance is None:
        import weakref

        if _PROFILES is None:
            _PROFILES = weakref.WeakKeyDictionary()
        if part not in _PROFILES:
            _PROFILES[part] = (_profile(part, None, tolerance=None),)
        return _PROFILES[part][0]
    return _profile(part, patches, tolerance=tolerance)


def _profile(part: Part, patches=None, *, tolerance: float | None = None) -> Profile | None:
    from ..surfaces import FIT_TOLERANCE, brep_patches, smooth_patches

    mesh = part.trimesh()
    if patches is None:
        patches = brep_patches(part) or smooth_patches(part)
    size = float(np.ptp(part.vertices, axis=0).max())
    tol = FIT_TOLERANCE * size if tolerance is None else float(tolerance)
    curved = [p for p in patches if p.kind in ("cylinder", "cone")]
    if not curved:
        return None
    ref = max(curved, key=lambda p: p.area)
    a, o = ref.axis / np.linalg.norm(ref.axis), ref.point
    if a[int(np.argmax(np.abs(a)))] < 0:  # one sign for every reader of the part (fits, B-rep)
        a = -a

    def on_axis(p):
        if np.linalg.norm(np.cross(p.axis, a)) > _PARALLEL:
            return False
        d = p.point - o
        return np.linalg.norm(d - (d @ a) * a) <= tol

    keep = [p for p in patches if (p.kind in ("cylinder", "cone", "torus") and on_axis(p)) or
            (p.kind == "plane" and np.linalg.norm(np.cross(p.axis, a)) <= _PARALLEL)]
    faces = np.asarray(mesh.faces)
    fn = np.asarray(mesh.face_normals)
    V = np.asarray(part.vertices)
    # Planar patches across the axis at one height with one side are one face (a mesh may cut a
    # flat annulus into pieces): merged before their extent is read.
    from dataclasses import replace as _replace

    merged, planes = [], {}
    for p in keep:
        if p.kind != "plane":
            merged.append(p)
            continue
        h = float((p.point - o) @ a)
        planes.setdefault(int(np.round(h / tol)), []).append(p)  # flipped pieces (folds) join their face
    for group in planes.values():
        main = max(group, key=lambda q: q.area)  # the face's side: its largest piece's
        merged.append(_replace(main, triangles=np.concatenate([q.triangles for q in group]),
                               area=float(sum(q.area for q in group))))
    keep = merged
    segments, normals, kinds, owner_tris, elements = [], [], [], [], []
    arcs, sagitta, arc_turn = 0, 0.0, {}
    for p in keep:
        tris = p.triangles
        ids = np.unique(faces[tris])
        rho, z = _meridian(V[ids], o, a)
        if p.kind == "torus":
            got = _arc_pieces(p, V, faces, fn, o, a, rho, z)
            if got is None:
                continue
            arcs += 1
            for ends, nrm, t in zip(*got[:3]):
                segments.append(ends)
                normals.append(nrm)
                kinds.append("torus")
                owner_tris.append(t)
                elements.append(-arcs)
            sagitta = max(sagitta, got[3])
            arc_turn[-arcs] = got[4]
            continue
        # The patch's mean normal in the meridian frame: its side.
        n_rho, n_z = _facet_meridian(V, faces, fn, tris, o, a)[1].mean(axis=0)
        if p.kind == "plane":
            z0 = float(np.mean(z))
            span = _plane_span(V, faces[tris], o, a, tol)
            if span is None:
                continue
            inner, outer = span
            ends = np.array([[inner, z0], [outer, z0]])
            nrm = np.array([0.0, 1.0 if n_z > 0 else -1.0])
        else:
            lo, hi = int(np.argmin(z)), int(np.argmax(z))
            if p.kind == "cylinder":
                ends = np.array([[p.radius, z[lo]], [p.radius, z[hi]]])
            else:
                apex_z = float((p.point - o) @ a)
                t = np.tan(p.half_angle)
                ends = np.array([[abs(z[lo] - apex_z) * t, z[lo]], [abs(z[hi] - apex_z) * t, z[hi]]])
            d = ends[1] - ends[0]
            nrm = np.array([d[1], -d[0]]) / np.linalg.norm(d)
            if nrm @ [n_rho, n_z] < 0:
                nrm = -nrm
        segments.append(ends)
        normals.append(nrm)
        kinds.append(p.kind)
        owner_tris.append(tris)
        elements.append(None)
    if not any(k != "plane" for k in kinds):
        return None
    # Partial surfaces (a D-shaped shaft: a cylinder stopped by a flat, an end face that reaches
    # the cylinder only beside the flat): where round the axis each segment exists.
    covers = []
    for j, (kind, tris) in enumerate(zip(kinds, owner_tris)):
        if kind != "plane":
            covers.append(_triangle_cover(V, faces[tris], o, a))
            continue
        tri_faces = faces[tris]
        inner, outer = segments[j][:, 0]
        z0 = float(segments[j][0, 1])
        top = float(np.linalg.norm(_plane_points(V, tri_faces, o, a)[0][np.unique(tri_faces)], axis=1).max())
        # A face that reaches a cylinder or cone partway round ends at that surface (with its
        # circle there), not at the largest circle it covers all round (which it covers by
        # construction, :func:`_plane_span`): it exists where it covers a circle a quarter of
        # the way in from that end, and at least 5 % of its radius in (clear of the
        # tessellation's chords along the end).
        cover = np.ones(COVER_BINS, dtype=bool)
        if top > outer + tol:
            ends = [e for q, k in enumerate(kinds) if k != "plane" for e in segments[q]
                    if abs(e[1] - z0) <= tol and outer + tol < e[0] <= top + tol]
            if ends:
                reach = float(max(e[0] for e in ends))
                cover = _plane_cover(V, tri_faces, o, a, reach - max(2 * tol, 0.25 * (reach - outer), 0.05 * reach))
                segments[j] = np.array([[inner, z0], [reach, z0]])
        covers.append(cover)
    # A canonical order (by height, then radius, of the segments' middles), so that the elements'
    # numbers do not depend on the mesh.
    mid = np.array([e.mean(axis=0) for e in segments])
    order = np.lexsort((np.round(mid[:, 0] / tol), np.round(mid[:, 1] / tol)))
    segments = [segments[k] for k in order]
    normals = [normals[k] for k in order]
    kinds = [kinds[k] for k in order]
    owner_tris = [owner_tris[k] for k in order]
    elements = [elements[k] for k in order]
    covers = [covers[k] for k in order]
    seg_element = np.array([j if e is None else e for j, e in enumerate(elements)], dtype=int)
    segments, normals = np.array(segments), np.array(normals)
    # Circles: segment ends that coincide, where the material corner is convex.
    circles, pairs = [], []
    S = len(segments)
    for i in range(S):
        for j in range(i + 1, S):
            for ei in range(2):
                for ej in range(2):
                    P, Q = segments[i, ei], segments[j, ej]
                    if np.linalg.norm(P - Q) > max(tol, 1e-9):
                        continue
                    di = segments[i, 1 - ei] - P
                    dj = segments[j, 1 - ej] - Q
                    di, dj = di / np.linalg.norm(di), dj / np.linalg.norm(dj)
                    convex = di @ normals[j] < -_CONVEX and dj @ normals[i] < -_CONVEX
                    if convex and P[0] > tol:
                        circles.append(0.5 * (P + Q))
                        pairs.append((i, j))
    if circles:
        order = np.lexsort((np.round(np.array(circles)[:, 0] / tol), np.round(np.array(circles)[:, 1] / tol)))
        circles = [circles[k] for k in order]
        pairs = [pairs[k] for k in order]
    # A circle on an arc (between two of its chords, or where it joins a surface tangentially,
    # within the chords' own turn) is the arc's element; the others are their own.
    circle_element = []
    for c, (i, j) in enumerate(pairs):
        arc = [seg_element[q] for q in (i, j) if seg_element[q] < 0]
        turn = float(np.arccos(np.clip(normals[i] @ normals[j], -1.0, 1.0)))
        step = max((arc_turn[int(seg_element[q])] for q in (i, j) if seg_element[q] < 0), default=0.0)
        circle_element.append(int(arc[0]) if arc and turn <= 1.01 * step + 1e-9 else c)
    tris = np.concatenate(owner_tris) if owner_tris else np.zeros(0, dtype=int)
    mask = np.zeros(len(V), dtype=bool)
    mask[np.unique(faces[tris])] = True
    tmask = np.zeros(len(faces), dtype=bool)
    tmask[tris] = True
    segment_cover = np.array(covers, dtype=bool).reshape(len(segments), COVER_BINS)
    circle_cover = np.array([segment_cover[i] & segment_cover[j] for i, j in pairs],
                            dtype=bool).reshape(len(circles), COVER_BINS)
    if segment_cover.all():
        segment_cover = circle_cover = None
    else:
        # The facet features where the surfaces stop (the flat of a D-shaped shaft, its end
        # face's straight edge, the corner lines where the flat meets the cylinder) keep the
        # facet model: a vertex is a smooth element's only where its own segments cover it and
        # no triangle off the profile meets it.
        bins = azimuth_bins(V, o, a)
        own = np.zeros(len(V), dtype=bool)
        for j, t in enumerate(owner_tris):
            ids = np.unique(faces[t])
            own[ids[segment_cover[j][bins[ids]]]] = True
        off = np.zeros(len(V), dtype=bool)
        off[np.unique(faces[~tmask])] = True
        mask = mask & own & ~off
        plane_tris = np.zeros(len(faces), dtype=bool)
        for kind, t in zip(kinds, owner_tris):
            if kind == "plane":
                plane_tris[t] = True
    deviation = _deviation(V, faces, tris, o, a, segments, kinds, owner_tris, seg_element)
    return Profile(o, a, segments, normals, tuple(kinds), np.array(circles).reshape(-1, 2),
                   np.array(pairs, dtype=int).reshape(-1, 2), mask, tmask, deviation, seg_element,
                   np.array(circle_element, dtype=int), sagitta, segment_cover, circle_cover,
                   None if segment_cover is None else plane_tris)


def _facet_meridian(V, faces, fn, tris, o, a):
    """Triangles ``tris``' centroids as ``(rho, z)`` and their unit normals' meridian components
    ``(n_rho, n_z)``, shape (t, 2), about the axis ``(o, a)``."""
    c = V[faces[tris]].mean(axis=1)
    radial = (c - o) - np.outer((c - o) @ a, a)
    radial /= np.maximum(np.linalg.norm(radial, axis=1), 1e-300)[:, None]
    return _meridian(c, o, a), np.column_stack([np.einsum("ij,ij->i", fn[tris], radial), fn[tris] @ a])


def _arc_pieces(p, V, faces, fn, o, a, rho, z):
    """A torus patch about the axis as chords of its meridian arc: ``(ends (M, 2, 2), normals
    (M, 2), triangles per chord, sagitta (m), turn between chords (rad))``, or None when its
    vertices do not span an arc."""
    r = float(p.minor_radius or 0.0)
    if r <= 0:
        return None
    centre = np.array([float(p.radius), float((p.point - o) @ a)])
    phi = np.arctan2(z - centre[1], rho - centre[0])
    mean = np.arctan2(np.sin(phi).mean(), np.cos(phi).mean())
    phi = mean + (phi - mean + np.pi) % (2 * np.pi) - np.pi
    lo, hi = float(phi.min()), float(phi.max())
    if hi - lo <= 1e-9:
        return None
    step = 2.0 * np.arccos(max(-1.0, 1.0 - ARC_SAGITTA / r))
    M = int(np.clip(np.ceil((hi - lo) / step), 1, ARC_PIECES))
    angles = np.linspace(lo, hi, M + 1)
    P = centre + r * np.column_stack([np.cos(angles), np.sin(angles)])
    # The material side: the facets' outward normals point away from the arc's centre (a convex
    # fillet, material inside the tube) or towards it (a concave one).
    tris = p.triangles
    (rc, zc), n2 = _facet_meridian(V, faces, fn, tris, o, a)
    d2 = np.column_stack([rc - centre[0], zc - centre[1]])
    convex = float(np.mean(np.einsum("ij,ij->i", n2, d2))) > 0
    ends, normals, owners = [], [], []
    tphi = np.arctan2(zc - centre[1], rc - centre[0])
    tphi = mean + (tphi - mean + np.pi) % (2 * np.pi) - np.pi
    which = np.clip(np.searchsorted(angles, tphi) - 1, 0, M - 1)
    for m in range(M):
        A, B = P[m], P[m + 1]
        d = (B - A) / np.linalg.norm(B - A)
        nrm = np.array([d[1], -d[0]])
        mid = 0.5 * (A + B) - centre
        if (nrm @ mid > 0) != convex:
            nrm = -nrm
        ends.append(np.array([A, B]))
        normals.append(nrm)
        owners.append(tris[which == m])
    half = 0.5 * (hi - lo) / M
    return ends, normals, owners, r * (1.0 - np.cos(half)), 2.0 * half


def facet_filter(pi: Profile, pc: Profile, fi, fc):
    """A predicate on facet feature pairs ``(kind, insertor id, container id)``: True for the pairs
    that keep the facet model (neither feature on a profile's patches)."""
    face_on_i = np.zeros(len(fi.face_normals), dtype=bool)
    face_on_c = np.zeros(len(fc.face_normals), dtype=bool)
    np.logical_or.at(face_on_i, fi.triangle_face, pi.triangle_mask)
    np.logical_or.at(face_on_c, fc.triangle_face, pc.triangle_mask)
    # Partial surfaces (a D-shaped shaft): the facet vertices where they stop (the flat's) keep
    # their pairs with the other part's planar faces across the axis, which are exact as facets
    # (the end face's straight edge landing on the top face beside the hole, or on the floor).
    for on, prof, feats in ((face_on_i, pi, fi), (face_on_c, pc, fc)):
        if prof.plane_triangles is not None:
            plane = np.zeros(len(on), dtype=bool)
            np.logical_or.at(plane, feats.triangle_face, prof.plane_triangles)
            on &= ~plane

    def keep(kind, a, b) -> bool:
        if kind == "vertex-face":
            return not (pi.vertex_mask[a] or face_on_c[b])
        if kind == "face-vertex":
            return not (face_on_i[a] or pc.vertex_mask[b])
        ea, eb = fi.edges[a], fc.edges[b]
        return not (pi.vertex_mask[ea].all() or pc.vertex_mask[eb].all())

    return keep


def _plane_points(V, tri_faces, o, a):
    """The face's vertices in the plane across the axis (``_basis(a)`` coordinates, (n, 2)) and a
    test of 2-D points ``Q`` (m, 2) for lying on its triangles."""
    b1, b2 = _basis(a)
    P = np.stack([(V - o) @ b1, (V - o) @ b2], axis=1)
    T = P[tri_faces]  # (t, 3, 2)
    e = [T[:, (i + 1) % 3] - T[:, i] for i in range(3)]

    def covered(Q):
        out = np.zeros(len(Q), dtype=bool)
        for lo in range(0, len(Q), 256):
            q = Q[lo:lo + 256, None, :]
            d = [e[i][None, :, 0] * (q[..., 1] - T[None, :, i, 1]) - e[i][None, :, 1] * (q[..., 0] - T[None, :, i, 0])
                 for i in range(3)]
            inside = ((d[0] >= -1e-15) & (d[1] >= -1e-15) & (d[2] >= -1e-15)) | \
                     ((d[0] <= 1e-15) & (d[1] <= 1e-15) & (d[2] <= 1e-15))
            out[lo:lo + 256] = inside.any(axis=1)
        return out

    return P, covered


def _plane_cover(V, tri_faces, o, a, rho: float) -> np.ndarray:
    """The azimuth bins at whose centres the planar face covers the circle of radius ``rho``."""
    _, covered = _plane_points(V, tri_faces, o, a)
    ang = 2 * np.pi * (np.arange(COVER_BINS) + 0.5) / COVER_BINS
    return covered(rho * np.stack([np.cos(ang), np.sin(ang)], axis=1))


def _plane_span(V, tri_faces, o, a, tol, samples: int = 720):
    """``(inner, outer)`` radii of a planar face across the axis: inner 0 for a disc the axis
    pierces, else the smallest radius of its vertices (a round hole's rim); outer the largest
    circle about the axis that the face covers all round (bisection). None when the face does not
    go round the axis (a piece of a face, or a face beside the axis). Coverage is tested at
    ``samples`` azimuths, so that folds and cracks of a mesh's boundary do not matter."""
    P, covered = _plane_points(V, tri_faces, o, a)
    ang = 2 * np.pi * (np.arange(samples) + 0.5) / samples
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    rho = np.linalg.norm(P[np.unique(tri_faces)], axis=1)
    top = float(rho.max())
    inner = 0.0 if covered(np.zeros((1, 2)))[0] else float(rho.min())
    step = max(tol, 1e-3 * (top - inner))
    if top - inner <= 2 * step or not covered(ring * (inner + step)).all():
        return None
    lo, hi = inner + step, top
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if covered(ring * mid).all():
            lo = mid
        else:
            hi = mid
        if hi - lo <= 0.1 * tol:
            break
    # An outer boundary that is a tessellated circle (its vertices at one radius, all round):
    # its radius, not the polygon's inscribed one.
    ids = np.unique(_boundary_edges(tri_faces))
    r_b = np.linalg.norm(P[ids], axis=1)
    rim = ids[r_b >= lo - tol]
    if len(rim) >= 12:
        r_rim = np.linalg.norm(P[rim], axis=1)
        ang = np.sort(np.arctan2(P[rim, 1], P[rim, 0]))
        if np.ptp(r_rim) <= tol and np.diff(np.r_[ang, ang[0] + 2 * np.pi]).max() < 0.5:
            lo = float(r_rim.mean())
    return inner, lo


def _boundary_edges(tri_faces):
    e = np.sort(np.concatenate([tri_faces[:, [0, 1]], tri_faces[:, [1, 2]], tri_faces[:, [2, 0]]]), axis=1)
    u, count = np.unique(e, axis=0, return_counts=True)
    return u[count == 1]


def _deviation(V, faces, tris, o, a, segments, kinds, owner_tris, elements=None) -> float:
    """How far the patches' facets (edge midpoints and centroids) leave their segments' surfaces
    (an arc's: the nearest of its chords)."""
    worst = 0.0
    elements = np.arange(len(segments)) if elements is None else np.asarray(elements)
    for k, (kind, t) in enumerate(zip(kinds, owner_tris)):
        if kind == "plane" or t.size == 0:
            continue
        T = V[faces[t]]
        pts = np.concatenate([T.mean(axis=1)] + [(T[:, i] + T[:, (i + 1) % 3]) / 2 for i in range(3)])
        rho, z = _meridian(pts, o, a)
        P = np.column_stack([rho, z])
        mine = np.flatnonzero(elements == elements[k]) if elements[k] < 0 else [k]
        d = np.min([_segment_distance(P, segments[q][0], segments[q][1])[0] for q in mine], axis=0)
        worst = max(worst, float(d.max()))
    return worst


def coaxial_profiles(insertor: Part, container: Part, trajectory):
    """``(insertor profile, container profile)`` when both parts have surfaces of revolution about
    one axis along a straight, non-rotating trajectory; else None."""
    twist = trajectory.twist()
    if np.linalg.norm(twist[3:]) > 0 or np.linalg.norm(twist[:3]) == 0:
        return None
    pi, pc = profile(insertor), profile(container)
    if pi is None or pc is None:
        return None
    return pi, pc


SMOOTH_MERGE = 1e-5
"""Metres of travel: smooth elements' events nearer than this are one critical point (reported at
the last): the model's resolution is a few micrometres (the linearisation's error over the
bounds, :mod:`.resolution`), so states this close along the path are not told apart."""


def smooth_critical_points(insertor: Part, container: Part, trajectory, horizon: float, points, *, fi, fc,
                           profiles=None, merge_distance: float | None = None) -> list:
    """The critical points of a coaxial insertion from the smooth elements' own events.

    The facets of a tessellated or filleted round enter the horizon one after another, so that
    their events chain into one critical point far past the first touch (a filleted peg's
    chamfer entry was lost that way). Here each pair of smooth elements (a circle, or an arc's
    circles together, against a segment of the other profile, both ways) is within the horizon
    on one interval of s (the 2-D distance of a point moving along the axis from a convex
    segment is convex); its ends are the events, grouped as :func:`pipeline.criticalpoints.
    critical_points` groups the facets' (within ``merge_distance`` of travel, reported at the
    last), but over ten micrometres by default (:data:`SMOOTH_MERGE`), not the horizon: the
    exact events are few and each is a change of the state. Facet critical points whose events
    all involve the profiles' features are replaced by these; the others (other features of the
    parts) are kept.
    Each new point carries the facet pairs within the horizon there (for the facet model of the
    parts' other features).

    Returns
    -------
    list of CriticalPoint, by increasing s (``points`` itself when the parts are not coaxial
    surfaces of revolution).
    """
    from ..criticalpoints import CriticalPoint, FeaturePair, _group_events, _intervals, fcl_distance, pairs_within

    prof = profiles if profiles is not None else coaxial_profiles(insertor, container, trajectory)
    if not prof:
        return list(points)
    pi, pc = prof
    h = float(horizon)
    coaxial = max(1e-9, 1e-6 * float(np.abs(pc.segments).max()))
    start, end = (_place(pi, pc, trajectory.pose(x), coaxial) for x in (0.0, 1.0))
    if start is None or end is None:
        return list(points)
    # Heights move linearly with s: the insertor's circles and segments at s = 0 plus s * shift.
    shift = float(end.ins_circles[0, 1] - start.ins_circles[0, 1]) if len(pi.circles) else \
        float(end.ins_segments[0, 0, 1] - start.ins_segments[0, 0, 1])
    pairs = []  # (description, point (2,) at s = 0, moving sign, segment (2, 2))

    def meet(circle_cover, segment_cover) -> bool:  # partial surfaces: somewhere round the axis both
        return circle_cover is None or segment_cover is None or bool((circle_cover & segment_cover).any())

    for i, c in enumerate(start.ins_circles):
        for j, seg in enumerate(pc.segments):
            if meet(None if start.ins_circle_cover is None else start.ins_circle_cover[i],
                    None if pc.segment_cover is None else pc.segment_cover[j]):
                pairs.append(((f"insertor circle {pi.family(circle=i)}", f"container surface {pc.family(segment=j)}"),
                              c, 1.0, seg))
    for w, c in enumerate(pc.circles):
        for j, seg in enumerate(start.ins_segments):
            if meet(None if pc.circle_cover is None else pc.circle_cover[w],
                    None if start.ins_segment_cover is None else start.ins_segment_cover[j]):
                pairs.append(((f"container circle {pc.family(circle=w)}", f"insertor surface {pi.family(segment=j)}"),
                              c, -1.0, seg))
    travel = float(np.linalg.norm(trajectory.goal.translation - trajectory.start.translation))
    s_tol = 1e-9 if travel == 0 else max(1e-9, 1e-12 / travel)
    events, labels = [], {}
    if pairs:
        P0 = np.array([q[1] for q in pairs])
        sign = np.array([q[2] for q in pairs])
        A = np.array([q[3][0] for q in pairs])
        B = np.array([q[3][1] for q in pairs])

        def phi(s_, k):
            P = P0[k].copy()
            P[:, 1] += sign[k] * np.asarray(s_) * shift
            t = B[k] - A[k]
            lam = np.clip(np.einsum("ij,ij->i", P - A[k], t) / np.maximum(np.einsum("ij,ij->i", t, t), 1e-300), 0, 1)
            return np.linalg.norm(P - (A[k] + lam[:, None] * t), axis=1)

        s_in, s_out, ok = _intervals(phi, len(pairs), h)
        spans = {}
        for k in np.flatnonzero(ok):
            lo, hi = spans.get(pairs[k][0], (np.inf, -np.inf))
            spans[pairs[k][0]] = (min(lo, float(s_in[k])), max(hi, float(s_out[k])))
        for key, (lo, hi) in spans.items():
            for x, what in ((lo, "enter"), (hi, "leave")):
                if s_tol < x < 1 - s_tol:
                    events.append(round(x, 12))
                    labels.setdefault(round(x, 12), []).append((what, key))
            if lo >= 1 - s_tol:  # entering at the goal: the part seats there
                events.append(1.0)
                labels.setdefault(1.0, []).append(("enter at the goal", key))
    keep = facet_filter(pi, pc, fi, fc)
    other = [p for p in points if any(keep(q.kind, q.insertor, q.container) for q in p.entering + p.leaving)]
    merge = float(SMOOTH_MERGE if merge_distance is None else merge_distance)
    groups = _group_events(sorted(set(events)), lambda a, b: (b - a) * travel, max(merge, s_tol * travel))
    out = list(other)
    for group in groups:
        s_ = group[-1]
        if any(abs(p.s - s_) * travel <= max(merge, h) for p in other):
            continue  # the facet model's point there (the parts' other features) stands for it
        pose = trajectory.pose(s_)
        within = pairs_within(insertor, container, pose, h, fi, fc)
        fps = tuple(FeaturePair(k, a, b, g) for (k, a, b), g in sorted(within.items()))
        said = [f"{what} {x} - {y}" for e in group for what, (x, y) in labels.get(e, [])]
        out.append(CriticalPoint(s_, (group[0], group[-1]), pose, "smooth elements: " + "; ".join(said[:6]) +
                                 (f"; and {len(said) - 6} more" if len(said) > 6 else ""), fps, (), (),
                                 fcl_distance(insertor, container, pose)))
    out.sort(key=lambda p: p.s)
    return out


def sectors(reach: float, tolerance: float = REVOLUTION_CHORD) -> int:
    """Samples of the contact direction: the smallest multiple of 8 with ``1 - cos(pi / K) <=
    tolerance`` (the chord error relative to the reach)."""
    k = int(np.ceil(np.pi / np.arccos(1.0 - tolerance)))
    return max(8, 8 * int(np.ceil(k / 8)))


def chord_error(reach: float, K: int) -> float:
    """Metres: how far a rim may pass into a surface between two of K sampled directions, at most."""
    return float(reach) * (1.0 - np.cos(np.pi / K))


def _basis(axis):
    """Two unit vectors across ``axis``: the container axis most across it first, so that the
    azimuth 0 lies on a container axis (the box's signed permutations map samples to samples)."""
    k = int(np.argmin(np.abs(axis)))
    b1 = np.zeros(3)
    b1[k] = 1.0
    b1 -= (b1 @ axis) * axis
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(axis, b1)


@dataclass(frozen=True, eq=False)
class _Placed:
    """Both profiles in the container frame at one pose: meridian coordinates on the container's
    axis (the insertor's heights and normals mapped)."""

    o: np.ndarray
    a: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    ins_segments: np.ndarray
    ins_normals: np.ndarray
    ins_circles: np.ndarray
    ins_neighbours: list
    con: object
    ins_segment_cover: np.ndarray | None = None  # the insertor's covers in the container's bins
    ins_circle_cover: np.ndarray | None = None

    def sample_covered(self, which: str, owner: str, index: int, k: int, K: int) -> bool:
        """Whether the insertor's or the container's (``owner``) segment or circle (``which``)
        exists at the ``k``-th of ``K`` sampled azimuths (the container's)."""
        if owner == "insertor":
            cover = self.ins_segment_cover if which == "segment" else self.ins_circle_cover
        else:
            cover = self.con.segment_cover if which == "segment" else self.con.circle_cover
        if cover is None:
            return True
        return bool(cover[index][int(np.floor(k * COVER_BINS / K + 1e-9)) % COVER_BINS])


def _place(pi: Profile, pc: Profile, pose, tol: float):
    R, p = pose.rotation, pose.translation
    a = pc.axis
    ai = R @ pi.axis
    oi = R @ pi.origin + p
    if np.linalg.norm(np.cross(ai, a)) > _PARALLEL:
        return None
    d = oi - pc.origin
    if np.linalg.norm(d - (d @ a) * a) > tol:
        return None
    sign = 1.0 if ai @ a > 0 else -1.0
    shift = float(d @ a)

    def mapped(P):
        P = np.asarray(P, dtype=float)
        out = P.copy()
        out[..., 1] = shift + sign * P[..., 1]
        return out

    nrm = pi.normals.copy()
    nrm[:, 1] *= sign
    b1, b2 = _basis(a)
    seg_cover = circ_cover = None
    if pi.segment_cover is not None:
        # Each container bin's centre direction, in the insertor frame: the insertor's bin there.
        ang = 2 * np.pi * (np.arange(COVER_BINS) + 0.5) / COVER_BINS
        U = np.outer(np.cos(ang), b1) + np.outer(np.sin(ang), b2)
        where = azimuth_bins((U @ R) + pi.origin, pi.origin, pi.axis)
        seg_cover, circ_cover = pi.segment_cover[:, where], pi.circle_cover[:, where]
    return _Placed(pc.origin, a, b1, b2, mapped(pi.segments), nrm, mapped(pi.circles),
                   [mapped(pi.neighbours(c)) for c in range(len(pi.circles))], pc, seg_cover, circ_cover)


def placed(pi: Profile, pc: Profile, pose, geometric: float):
    """Both profiles in the container frame at ``pose`` (:func:`_place`), the insertor's axis
    within ten geometric tolerances (or 1e-6 of the container's profile) of the container's;
    None when they are not coaxial there."""
    return _place(pi, pc, pose, max(1e-9, 10 * geometric, 1e-6 * float(np.abs(pc.segments).max())))


def _point(pl, rho, z, u):
    return pl.o + rho * u + z * pl.a


def revolution_contacts(pi: Profile, pc: Profile, critical_point, trajectory, perturbation: Perturbation, *,
                        horizon: float, reach: float, geometric: float):
    """Sampled contacts between the profiles at a critical point.

    Returns
    -------
    (tuple of Contact, tuple of Contact, int) or None
        Candidates (pairs within ``horizon``), guards (pairs within ``reach``, the box's largest
        displacement, beyond the horizon) and the number of samples ``K``; None when the insertor
        is not coaxial with the container at this pose.
    """
    pose = critical_point.pose
    R, p = pose.rotation, pose.translation
    size_tol = max(1e-9, 10 * geometric)
    pl = placed(pi, pc, pose, geometric)
    if pl is None:
        return None
    K = sectors(reach)
    theta = 2 * np.pi * np.arange(K) / K
    U = np.outer(np.cos(theta), pl.b1) + np.outer(np.sin(theta), pl.b2)  # (K, 3)
    twist = trajectory.twist(critical_point.s)
    candidates, guards = [], []

    from .linearisation import sliding_direction

    def sliding(x, n):
        return sliding_direction(twist, pose, x, n)

    def family(kind, circle, neighbours, seg, nrm2, moving_circle, ids, surface, elements):
        """The K samples of one circle against one segment (meridian data in the container's
        coordinates). ``moving_circle``: the circle is the insertor's (circle-surface)."""
        A, B = seg
        dist, lam = _segment_distance(circle[None], A, B)
        dist, lam = float(dist[0]), float(lam[0])
        g0 = float(nrm2 @ (circle - A))
        if dist > reach or g0 < -size_tol:
            return
        L = float(np.linalg.norm(B - A))
        if not -reach / L <= lam <= 1 + reach / L:
            return
        # The circle's own material beside it must be on its side of the surface.
        for Q in neighbours:
            if nrm2 @ (Q - circle) < -size_tol * 10:
                return
        t2 = (B - A) / L
        sign_n = 1.0 if moving_circle else -1.0  # the contact normal, container into insertor
        rows = []
        for k in range(K):
            u = U[k]
            x = _point(pl, circle[0], circle[1], u)
            n = sign_n * (nrm2[0] * u + nrm2[1] * pl.a)
            rows.append((x, n, np.concatenate([n, _cross(x - p, n)])))
        gap_rows = np.array([r[2] for r in rows])
        scale_d = max(abs(g0), 0.5 * float(np.abs(gap_rows).max(axis=0) @ np.maximum(
            np.abs(perturbation.lower), np.abs(perturbation.upper))), geometric, 1e-300)
        scale = circle[0] * K / (2 * np.pi * scale_d)
        overlap = SECTOR_OVERLAP * circle[0] * np.pi / K
        circle_owner, surface_owner = ("insertor", "container") if moving_circle else ("container", "insertor")
        for k in range(K):
            # Partial surfaces (a D-shaped shaft): no sample where the circle or the surface stops.
            if not (pl.sample_covered("circle", circle_owner, elements[0], k, K)
                    and pl.sample_covered("segment", surface_owner, elements[1], k, K)):
                continue
            x, n, G = rows[k]
            u = U[k]
            t = t2[0] * u + t2[1] * pl.a
            ext = np.concatenate([t, _cross(x - p, t)])
            start = float((circle - A) @ t2)
            end = float((B - circle) @ t2)
            if moving_circle:
                ext_rows, ext_off = np.array([ext, -ext]), np.array([start, end])
            else:  # the surface moves under the container's circle
                ext_rows, ext_off = np.array([-ext, ext]), np.array([start, end])
            sec = np.array([gap_rows[(k + 1) % K] - G, gap_rows[(k - 1) % K] - G]) * scale
            # Neighbouring sectors overlap by a sliver: at their common boundary a direction is
            # inside both, so the two samples cannot both be "beside their patch" there while
            # under their planes (which would let the rim through the surface between them).
            piece = (np.vstack([ext_rows, sec]), np.concatenate([ext_off, np.full(2, overlap)]))
            app_rows, app_off = [], []
            for Q in neighbours:
                xq = _point(pl, Q[0], Q[1], u)
                v = xq - x
                # The neighbour on its own part's side of the surface: n_s . v >= 0 with n_s the
                # surface's outward normal (the container's, n; the insertor's, -n, which turns
                # with the insertor).
                if moving_circle:
                    app_rows.append(np.concatenate([np.zeros(3), _cross(v, n)]))
                    app_off.append(float(n @ v))
                else:
                    app_rows.append(np.concatenate([np.zeros(3), _cross(-n, v)]))
                    app_off.append(float(-n @ v))
            app = (np.array(app_rows).reshape(-1, 6), np.array(app_off))
            pair = FeaturePair(kind, *ids(k), dist)
            # The exact gap's data: the circle's material point in its own part's frame, the
            # surface as its part's meridian line.
            prof, seg_id = surface
            own, c_id = (pi, elements[0]) if moving_circle else (pc, elements[0])
            fam = (own.family(circle=c_id), prof.family(segment=seg_id))
            geo = {"elements": list(elements), "family": list(fam),
                   "circle": {"origin": own.origin.tolist(), "axis": own.axis.tolist(),
                              "rho": float(own.circles[c_id][0]), "z": float(own.circles[c_id][1])},
                   "point": (R.T @ (x - p) if moving_circle else x).tolist(), "origin": prof.origin.tolist(),
                   "axis": prof.axis.tolist(), "line": prof.segments[seg_id].tolist(),
                   "normal2": prof.normals[seg_id].tolist()}
            c = Contact(pair, x, n, R.T @ (x - p), R.T @ n, sliding(x, n), g0, G, (piece,), app, geo)
            # A pair entering at this critical point is at the horizon to round-off.
            (candidates if dist <= horizon * (1 + 1e-9) else guards).append(c)

    for i, circle in enumerate(pl.ins_circles):
        for j, seg in enumerate(pc.segments):
            family("circle-surface", circle, pl.ins_neighbours[i], seg, pc.normals[j], True,
                   lambda k, i=i, j=j: (i * K + k, j), (pc, j), (i, j))
    for w, circle in enumerate(pc.circles):
        for j, seg in enumerate(pl.ins_segments):
            family("surface-circle", circle, pc.neighbours(w), seg, pl.ins_normals[j], False,
                   lambda k, w=w, j=j: (j, w * K + k), (pi, j), (w, j))
    return tuple(candidates), tuple(guards), K


def exact_gap(kind: str, geo: dict, R, p) -> float:
    """The exact gap (metres) of a sampled contact's material point against the other part's surface
    of revolution, the insertor at ``(R, p)`` (insertor2container)."""
    point = np.asarray(geo["point"], dtype=float)
    if kind == "circle-surface":
        X = R @ point + p  # container frame
    else:
        X = R.T @ (point - p)  # the container point in the insertor frame
    rho, z = _meridian(X[None], np.asarray(geo["origin"]), np.asarray(geo["axis"]))
    A = np.asarray(geo["line"])[0]
    return float(np.asarray(geo["normal2"]) @ (np.array([rho[0], z[0]]) - A))


def point_and_normal(kind: str, geo: dict, R, p):
    """The sampled contact's point and unit normal (container into insertor), container frame,
    the insertor at ``(R, p)``: the circle's material point, the surface's normal in its meridian."""
    point = np.asarray(geo["point"], dtype=float)
    origin, axis = np.asarray(geo["origin"]), np.asarray(geo["axis"])
    n_rho, n_z = geo["normal2"]
    if kind == "circle-surface":
        X = R @ point + p
        radial = (X - origin) - ((X - origin) @ axis) * axis
        u = radial / max(np.linalg.norm(radial), 1e-300)
        return X, n_rho * u + n_z * axis
    Y = R.T @ (point - p)  # in the insertor frame
    radial = (Y - origin) - ((Y - origin) @ axis) * axis
    u = radial / max(np.linalg.norm(radial), 1e-300)
    return point, -(R @ (n_rho * u + n_z * axis))


LINE_NORMAL_TOL = 1e-2
"""Largest difference of two sampled contacts' meridian normals (unit, in the (rho, z) plane)
for :func:`line_contacts` to take them for ends of one line: parallel meridian lines (the
insertor's tilt within the bounds turns them by a few milliradians)."""


def line_contacts(kinds, geometries, R, p, sectors: int) -> list:
    """The sampled contacts of one state that are the two ends of one line contact.

    Two smooth elements whose meridian lines are parallel (a chamfer lying on a chamfer, a
    cylinder along a bore) touch along a segment, which the model represents by the circles at
    its ends (like parallel edges by their ends). Two sampled contacts are ends of one line
    when, the insertor at ``(R, p)``, their meridian normals agree within
    :data:`LINE_NORMAL_TOL`, their points lie on one meridian line of the container (within 2 %
    of their distance and a micrometre) and their azimuths are within one and a half sectors
    (``3 pi / sectors``) of each other: adjacent samples of the same direction round the axis
    (the half sector allows for the pose's lateral offset turning a circle's point about the
    container's axis). How the load is shared along
    the segment is not a property of point contacts: a point-contact simulator puts it where
    the meshes' chords meet (:mod:`pipeline.simulation.campaign`).

    Parameters
    ----------
    kinds : sequence of str
        Per contact, its kind; those not in :data:`REVOLUTION_KINDS` are never grouped.
    geometries : sequence of dict or None
        Per contact, its ``geometry`` (:class:`pipeline.contacts.Contact`).
    R : ndarray, shape (3, 3)
    p : ndarray, shape (3,)
        The pose, insertor2container.
    sectors : int
        The samples per circle (``contact_stats.revolution.sectors``).

    Returns
    -------
    list of tuple of int
        Every contact's group (its own index alone when it is no end of a line), in index order.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(kinds)
    if n == 0:
        return []
    links = []
    smooth = [j for j in range(n) if kinds[j] in REVOLUTION_KINDS and geometries[j] is not None]
    info = {}
    for j in smooth:
        geo = geometries[j]
        X, nrm = point_and_normal(kinds[j], geo, R, p)
        axis, origin = np.asarray(geo["axis"], dtype=float), np.asarray(geo["origin"], dtype=float)
        if kinds[j] == "surface-circle":  # the insertor's surface: its axis in the container frame
            axis, origin = R @ axis, R @ origin + p
        radial = (X - origin) - ((X - origin) @ axis) * axis
        u = radial / max(float(np.linalg.norm(radial)), 1e-300)
        info[j] = (X, np.array([nrm @ u, nrm @ axis]), u, axis, origin)
    width = 3.0 * np.pi / max(int(sectors), 1)
    for a, j in enumerate(smooth):
        Xj, mj, uj, axis, origin = info[j]
        for k in smooth[a + 1:]:
            Xk, mk, uk, _, _ = info[k]
            if np.linalg.norm(mj - mk) > LINE_NORMAL_TOL:
                continue
            if np.arccos(np.clip(uj @ uk, -1.0, 1.0)) > width:
                continue
            rho, z = _meridian(np.array([Xj, Xk]), origin, axis)
            d2 = np.array([rho[1] - rho[0], z[1] - z[0]])
            if abs(d2 @ mj) > 0.02 * np.linalg.norm(d2) + 1e-6:
                continue
            links.append((j, k))
    a = np.array(links, dtype=int).reshape(-1, 2)
    _, label = connected_components(coo_matrix((np.ones(len(a)), (a[:, 0], a[:, 1])), shape=(n, n)), directed=False)
    return [tuple(int(k) for k in np.flatnonzero(label == label[j])) for j in range(n)]


def nearest_on_circle(kind: str, geo: dict, R, p, X) -> tuple:
    """For points ``X`` (m, 3, container frame), the nearest points of the contact's circle and the
    contact normals there (container into insertor), the insertor at ``(R, p)``: where a rim
    contact is, wherever round its circle it has moved. Returns ``(points (m, 3), normals (m, 3))``."""
    c = geo["circle"]
    o, a = np.asarray(c["origin"], dtype=float), np.asarray(c["axis"], dtype=float)
    if kind == "circle-surface":  # the insertor's circle
        o, a = R @ o + p, R @ a
    centre = o + c["z"] * a
    v = np.atleast_2d(X) - centre
    v = v - np.outer(v @ a, a)
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    v = np.where(norm > 0, v / np.maximum(norm, 1e-300), np.array([1.0, 0.0, 0.0]))  # a point on the axis: any
    pts = centre + c["rho"] * v
    normals = np.array([point_and_normal(kind, {**geo, "point": (R.T @ (x - p) if kind == "circle-surface" else x)
                                                .tolist()}, R, p)[1] for x in pts])
    return pts, normals


def exact_revolution_gaps(contacts, pose, dq) -> np.ndarray:
    """Exact gaps of sampled contacts at perturbations ``dq`` (m, 6): shape (len(contacts), m)."""
    from scipy.spatial.transform import Rotation

    dq = np.atleast_2d(dq)
    Rk = Rotation.from_rotvec(dq[:, 3:]).as_matrix()
    out = np.empty((len(contacts), len(dq)))
    for m in range(len(dq)):
        R = Rk[m] @ pose.rotation
        p = pose.translation + dq[m, :3]
        for i, c in enumerate(contacts):
            out[i, m] = exact_gap(c.kind, c.geometry, R, p)
    return out


def _all_pair_gaps(pi: Profile, pc: Profile, R, p, samples: int, skip=frozenset(), window: float = np.inf,
                   band: float = 0.0):
    """The smallest 2-D distance of every circle-segment pair (both ways) at the finite pose
    ``(R, p)`` over ``samples`` azimuths offset from the K samples, with the signed gap where the
    point is over its segment, more than ``band`` metres from its ends, and within ``window``
    metres of it: ``(smallest distance of the unskipped pairs, smallest signed gap of all pairs
    over their segments)``. (A point on a face next to a corner is level with the corner's other
    face: over it at its very end, and "under" it by its distance from the corner; a point
    inside the material by more than ``band`` is over one of the corner's faces farther than
    ``band`` from its end.)"""
    theta = 2 * np.pi * (np.arange(samples) + 0.5) / samples
    best, deepest = np.inf, np.inf
    for which, (circ_prof, surf_prof) in enumerate(((pi, pc), (pc, pi))):
        corners = reflex_corners(surf_prof)
        b1, b2 = _basis(circ_prof.axis)
        for i, circle in enumerate(circ_prof.circles):
            pts = (circ_prof.origin + circle[0] * (np.outer(np.cos(theta), b1) + np.outer(np.sin(theta), b2))
                   + circle[1] * circ_prof.axis)
            if circ_prof.circle_cover is not None:  # a partial circle: where it exists
                pts = pts[circ_prof.covers("circle", i, pts)]
                if not len(pts):
                    continue
            X = pts @ R.T + p if which == 0 else (pts - p) @ R  # into the surface's part frame
            rho, z = _meridian(X, surf_prof.origin, surf_prof.axis)
            P = np.column_stack([rho, z])
            for j, (A, B) in enumerate(surf_prof.segments):
                d, lam = _segment_distance(P, A, B)
                if surf_prof.segment_cover is not None:  # nothing of a partial surface where it stops
                    d = np.where(surf_prof.covers("segment", j, X), d, np.inf)
                L = float(np.linalg.norm(B - A))
                over = (lam * L >= band) & ((1 - lam) * L >= band) & np.isfinite(d)
                near = over & (d <= window)
                if near.any():
                    deepest = min(deepest, float(((P[near] - A) @ surf_prof.normals[j]).min()))
                if (which, circ_prof.family(circle=i), surf_prof.family(segment=j)) not in skip:
                    best = min(best, float(d.min()))
            for C, d1, d2, (j1, j2) in corners:  # beyond a reflex corner, over neither of its segments
                v = P - C
                dist = np.linalg.norm(v, axis=1)
                inside = (v @ d1 < 0) & (v @ d2 < 0) & (dist > band) & (dist <= window)
                if surf_prof.segment_cover is not None:  # the corner only where both surfaces are
                    inside &= surf_prof.covers("segment", j1, X) & surf_prof.covers("segment", j2, X)
                if inside.any():
                    deepest = min(deepest, -float(dist[inside].max()))
    return best, deepest


def reflex_corners(prof: Profile, tol: float = 1e-9) -> list:
    """The profile's reflex corners (two segments meeting with more than 180 degrees of material
    between them, as a blind hole's floor meets its wall): ``(corner (2,), d1, d2, (j1, j2))`` with the
    segments' unit directions away from it, and the two segments. A point near such a corner beyond
    both segments' extents (``(x - C) . d1 < 0`` and ``(x - C) . d2 < 0``) is inside the material,
    over neither."""
    scale = max(1.0, float(np.abs(prof.segments).max()))
    ends = [(j, e) for j in range(len(prof.segments)) for e in (0, 1)]
    out = []
    for a in range(len(ends)):
        for b in range(a + 1, len(ends)):
            (j1, e1), (j2, e2) = ends[a], ends[b]
            if j1 == j2:
                continue
            C = prof.segments[j1][e1]
            if np.linalg.norm(prof.segments[j2][e2] - C) > tol * scale:
                continue
            d1 = prof.segments[j1][1 - e1] - C
            d2 = prof.segments[j2][1 - e2] - C
            d1, d2 = d1 / np.linalg.norm(d1), d2 / np.linalg.norm(d2)
            if d2 @ prof.normals[j1] > 1e-9 and d1 @ prof.normals[j2] > 1e-9:
                out.append((C.copy(), d1, d2, (j1, j2)))
    return out


def verify_revolution_witnesses(insertor: Part, container: Part, pose, contacts, combinations, pi: Profile,
                                pc: Profile, K: int, *, length: float, geometric_tolerance: float,
                                window: float, chord: float = 0.0, container_features=None,
                                insertor_features=None) -> dict:
    """Each searched combination's witness checked on the exact surfaces (module docstring).

    With ``insertor_features``, combinations that mix sampled contacts with facet contacts (the
    parts' other features: a D-shaped shaft's flat) are checked too: every contact closed at the
    realised pose (the facet ones by their exact gaps), each facet contact's two features within
    the resolution of each other there (its point on its feature), and the rest as for sampled
    contacts alone. Without it they are skipped (not in the result).

    Returns
    -------
    dict
        Combination contacts -> ``(realised dq or None, exact margin or None, reason or None)``.
    """
    import fcl

    from ..criticalpoints import _bvh
    from ..realisation import ContactSpec, realise_witness
    from .linearisation import offset_faces
    from .faces import face_skips, is_face_combination
    from .states import perturbed_pose

    geo = float(geometric_tolerance)
    out = {}
    from ..parts import extract_features

    fc = container_features if container_features is not None else extract_features(container)
    # The meshes may overlap by the sampling's chord error (the model's) plus their own deviation
    # from the surfaces (the mesher's), and the geometric tolerance.
    erosion = geo + chord + max(pi.deviation, pc.deviation)
    eroded, _ = offset_faces(container, fc, np.full(fc.face_normals.shape[0], erosion))
    # The profiles against each other are checked exactly (every rim of one against every surface
    # of the other, within the box's reach, reflex corners included); FCL checks the rest: the
    # insertor's triangles off its profile against the whole container, and those on it against
    # the container's triangles off its profile. (Along a bore a micrometre apart, FCL of the
    # whole meshes costs 8 ms a witness at 288 sides against 0.5 ms at 36.)
    checks = []
    off_i, off_c = ~np.asarray(pi.triangle_mask, dtype=bool), ~np.asarray(pc.triangle_mask, dtype=bool)
    for ins_tris, con_tris in ((off_i, np.ones(len(eroded.faces), dtype=bool)), (~off_i, off_c)):
        if ins_tris.any() and con_tris.any():
            checks.append((fcl.CollisionObject(_bvh(insertor.vertices, insertor.faces[ins_tris]), fcl.Transform()),
                           fcl.CollisionObject(_bvh(eroded.vertices, eroded.faces[con_tris]), fcl.Transform())))
    for combo in combinations:
        if combo.image is not None:
            continue
        members = [contacts[i] for i in combo.contacts]
        facet = [c for c in members if c.kind not in REVOLUTION_KINDS]
        if facet and insertor_features is None:
            continue
        specs = [ContactSpec(c.kind, c.pair.insertor, c.pair.container, tuple(c.normal.tolist()), c.geometry)
                 for c in members]
        dq, residual = realise_witness(pose, combo.witness, specs, insertor_features, fc, length=length,
                                       tol=1e-3 * geo)
        if not np.isfinite(residual) or residual > geo:
            out[combo.contacts] = (None, None, f"its contacts do not close as a finite pose (a gap of {residual:.3g} m "
                                               f"is left)")
            continue
        P = perturbed_pose(pose, dq)
        if facet:
            from ..realisation import feature_distance

            off = max(feature_distance(spec, P, insertor, insertor_features, container, fc)
                      for spec in specs if spec.geometry is None)
            if off > geo + chord:
                out[combo.contacts] = (None, None, f"as a finite pose a claimed facet contact's point lies {off:.3g} m "
                                                   f"off its feature")
                continue
        skip = set()
        for c in members:
            if c.geometry is None:
                continue
            fam = tuple(c.geometry.get("family", c.geometry["elements"]))
            skip.add((0 if c.kind == "circle-surface" else 1,) + fam)
        if is_face_combination(members):  # the face contact's own boundary too (:mod:`.faces`)
            skip |= face_skips(members, pi, pc)
        margin, deepest = _all_pair_gaps(pi, pc, P.rotation, P.translation, 4 * K, frozenset(skip), window,
                                         band=geo + chord)
        if deepest < -(geo + chord):
            out[combo.contacts] = (None, None, f"as a finite pose a rim is {-deepest:.3g} m inside a surface "
                                               f"between the sampled directions")
            continue
        hit = False
        for body, walls in checks:
            body.setTransform(fcl.Transform(P.rotation, P.translation))
            hit = hit or bool(fcl.collide(body, walls, fcl.CollisionRequest(), fcl.CollisionResult()))
        if hit:
            out[combo.contacts] = (None, None, f"as a finite pose the insertor's mesh is more than {erosion:.3g} m "
                                               f"inside the container's elsewhere")
            continue
        # Another pair of elements nearer than the samples' chord error (plus the geometric
        # tolerance) is not told apart from this state by the model: not a distinct state.
        out[combo.contacts] = (dq, margin, None if margin > geo + chord else
                               f"as a finite pose another rim and surface are {margin:.3g} m apart, within the "
                               f"model's resolution ({geo + chord:.3g} m: the samples' chord error and the "
                               f"geometric tolerance)")
    return out


def revolution_states(contacts, combinations, K: int) -> list:
    """The combinations grouped into states of smooth elements: per state its pairs (kind, circle,
    segment), its combinations' indices and the range of contact directions (degrees, per pair)."""
    groups = {}
    for idx, combo in enumerate(combinations):
        key, dirs = [], []
        for i in combo.contacts:
            c = contacts[i]
            if c.kind in REVOLUTION_KINDS:
                key.append((c.kind,) + tuple(int(x) for x in c.geometry.get("family", c.geometry["elements"])))
                dirs.append((c.pair.insertor if c.kind == "circle-surface" else c.pair.container) % K)
            else:
                key.append((c.kind, c.pair.insertor, c.pair.container))
                dirs.append(None)
        order = sorted(range(len(key)), key=lambda m: key[m])
        k = tuple(key[m] for m in order)
        g = groups.setdefault(k, {"pairs": [list(x) for x in k], "combinations": [], "directions": [set() for _ in k]})
        g["combinations"].append(idx)
        for slot, m in enumerate(order):
            if dirs[m] is not None:
                g["directions"][slot].add(dirs[m])
    out = []
    for g in groups.values():
        g["directions_deg"] = [sorted(360.0 * d / K for d in s) for s in g.pop("directions")]
        out.append(g)
    return out
