"""Face-on-face states of coaxial planes: an insertor's end face landing on a container face beside
the opening (issue 16, sharp rims).

Why. A sharp-rimmed round peg whose lateral error exceeds the clearance lands its end face on the
container's face around the hole. The point-contact states of those faces are not states of the
model: tilted so that one point of the peg's rim touches the face, the peg's face stands above
the hole's rim, which now lies under it, by only the tilt times the overlap, ``theta (e - c)``
(0.45 um at the generated sharp peg's bounds, below the model's resolution), and the
linearisation, which drops that product, even has the rim pierce the face. Within the resolution
the rim-on-face and rim-under-face contacts are one contact of the two faces, over the crescent
where the shifted end face overlaps the face beside the opening; no enumerated set of sampled
contacts can close it (the samples of one circle are never closed together).

Model. For a plane of the insertor across the axis (its end face, rho in ``[a_i, b_i]``) facing a
plane of the container across the axis (rho in ``[a_j, b_j]``) that lies beyond it
(``a_j > b_i``: the faces meet only after a lateral error of ``a_j - b_i``, the clearance at the
rim), within the contact horizon, the face contact in direction ``k`` is three samples of the
insertor's outer circle ``P`` on the container's plane: ``k`` (the crescent's outermost point) and
``k +- m`` (``m`` about a quarter of the crescent's angle at the middle of the reachable errors),
closed together. Their three gaps fix the height and the tilt (the faces coincide); their patch
rows keep the three points on the plane; their sector rows (one lowest sample) and the
applicability row of ``P``'s neighbour along the end face (on the plane, in the contact) are
dropped. Every other candidate and obstacle must be open by the margin, except the pairs that
are the face contact itself or its boundary: the other samples of ``P`` on the plane, the
container circle ``H`` bounding the plane (the hole's rim) on the end face, and ``P`` against
the surfaces beside ``H`` and ``H`` against those beside ``P``, which touch where the two circles
cross at the crescent's tips. The margin program is the enumeration's
(:class:`.search._Problem`), one per direction; the witness is then checked on the exact
surfaces like every state of smooth elements, with those pairs skipped (:func:`face_skips`).

The three points are an inner approximation of the crescent's reaction forces (the hull of its
outer arc). Such a state permits no further insertion (the face is ahead of the insertor): it is
a *seating* state of :mod:`pipeline.motion`, held, not driven in. Faces whose annuli overlap at
the nominal pose (an end face over the floor, a shoulder over the top face) are not face states:
there the tilted point contacts have the whole face as their lever and are distinct states.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .states import Combination

__all__ = ["FacePair", "face_pairs", "face_combinations", "face_roles", "face_skips", "is_face_combination"]

_ACROSS = 1e-9  # |n_rho| below this: a plane across the axis


@dataclass(frozen=True)
class FacePair:
    """An insertor plane across the axis and a container plane beyond it that it faces.

    Attributes
    ----------
    insertor_segment, container_segment : int
        The planes (profile segments).
    insertor_circle, container_circle : int
        ``P``, the insertor plane's outer circle, and ``H``, the container plane's inner one.
    clearance : float
        Metres: ``a_j - b_i``, the lateral error at which the faces begin to overlap.
    """

    insertor_segment: int
    container_segment: int
    insertor_circle: int
    container_circle: int
    clearance: float


def _across(normal) -> bool:
    return abs(float(normal[0])) < _ACROSS


def face_pairs(pi, pc, pl, horizon: float) -> list:
    """The face pairs of the profiles placed at a pose (``pl``, :func:`.revolution._place`) whose
    planes are within ``horizon`` (metres) of each other, both their separation along the axis
    and the clearance across it."""
    out = []
    for i, (seg, n_i) in enumerate(zip(pl.ins_segments, pl.ins_normals)):
        if pi.kinds[i] != "plane" or not _across(n_i):
            continue
        a_i, b_i = sorted(seg[:, 0])
        z_i = float(seg[0, 1])
        for j, (cseg, n_j) in enumerate(zip(pc.segments, pc.normals)):
            if pc.kinds[j] != "plane" or not _across(n_j) or n_i[1] * n_j[1] >= 0:
                continue  # not a plane across the axis facing the insertor's
            if any(p.segment_cover is not None and not p.segment_cover[q].all() for p, q in ((pi, i), (pc, j))):
                continue  # a face partway round (a D-shaped shaft's): its crescent is not a ring's (not modelled)
            a_j, _ = sorted(cseg[:, 0])
            z_j = float(cseg[0, 1])
            if a_j <= b_i:
                continue  # overlapping at the nominal pose: the tilted point states are distinct
            if (z_i - z_j) * n_j[1] < -1e-12 or np.hypot(a_j - b_i, z_i - z_j) > horizon * (1 + 1e-9):
                continue
            P = [c for c in range(len(pi.circles)) if i in pi.circle_segments[c]
                 and abs(pl.ins_circles[c][0] - b_i) <= 1e-9 * max(1.0, b_i)]
            H = [w for w in range(len(pc.circles)) if j in pc.circle_segments[w]
                 and abs(pc.circles[w][0] - a_j) <= 1e-9 * max(1.0, a_j)]
            if P and H:
                out.append(FacePair(i, j, P[0], H[0], float(a_j - b_i)))
    return out


def _sample(c, K: int) -> int:
    return (c.pair.insertor if c.kind == "circle-surface" else c.pair.container) % K


def _role(c, fp: FacePair, pi, pc) -> str | None:
    """How a sampled contact relates to the face pair: "plane" (P on the container plane),
    "boundary" (H on the end face, P beside H, H beside P), or None."""
    if c.geometry is None:
        return None
    circle, seg = (int(x) for x in c.geometry["elements"])
    if c.kind == "circle-surface" and circle == fp.insertor_circle:
        if seg == fp.container_segment:
            return "plane"
        if seg in pc.circle_segments[fp.container_circle]:
            return "boundary"
    if c.kind == "surface-circle" and circle == fp.container_circle:
        if seg == fp.insertor_segment or seg in pi.circle_segments[fp.insertor_circle]:
            return "boundary"
    return None


def _face_member(c, fp: FacePair, pi):
    """A sample of P on the plane as a member of the face contact: its patch without the sector
    rows, its applicability without the neighbour along the end face."""
    V, v0 = c.pieces[0]
    piece = (V[:2], v0[:2])
    A, a0 = c.applicability
    keep = [r for r, s in enumerate(pi.circle_segments[fp.insertor_circle]) if s != fp.insertor_segment]
    return replace(c, pieces=(piece,), applicability=(A[keep], a0[keep]))


def face_combinations(contacts, guards, perturbation, pi, pc, pl, K: int, *, horizon: float, tol, backend: str,
                      resolution: float, reach: float) -> tuple:
    """The face states at a critical point: per face pair (:func:`face_pairs`) and direction k
    of the K samples, the combination of P's samples ``k - m, k, k + m`` on the plane with its
    margin and witness (the enumeration's margin program, module docstring).

    Returns
    -------
    (tuple of Combination, list of FacePair, list of dict)
        The combinations (indices into ``contacts``) whose margin exceeds ``resolution``, the
        face pairs examined, and per pair which candidates are its face contact and its boundary
        (:func:`face_roles`).
    """
    from .search import _Problem

    pairs = face_pairs(pi, pc, pl, horizon)
    out, all_roles = [], []
    for fp in pairs:
        roles = [_role(c, fp, pi, pc) for c in contacts]
        all_roles.append(_roles_dict(roles))
        plane = {_sample(c, K): idx for idx, (c, r) in enumerate(zip(contacts, roles)) if r == "plane"}
        if len(plane) < 3:
            continue
        others = [c for c, r in zip(contacts, roles) if r is None]
        others_g = [g for g in guards if _role(g, fp, pi, pc) is None]
        # The crescent's half-angle at the middle of the reachable lateral errors.
        r = float(pl.ins_circles[fp.insertor_circle][0])
        R = r + fp.clearance
        # The box's smallest reach across the axis (its translation bounds along two directions
        # across it).
        half = np.maximum(np.abs(perturbation.lower[:3]), np.abs(perturbation.upper[:3]))
        lateral = float(min(np.abs(pl.b1) @ half, np.abs(pl.b2) @ half))
        e = 0.5 * (fp.clearance + max(lateral, fp.clearance))
        cos_phi = np.clip((R * R - r * r - e * e) / max(2 * e * r, 1e-300), -1.0, 1.0)
        m = max(1, int(np.floor(0.5 * np.arccos(cos_phi) / (2 * np.pi / K))))
        for k in range(K):
            ks = [(k - m) % K, k, (k + m) % K]
            if any(x not in plane for x in ks):
                continue
            idx = [plane[x] for x in ks]
            members = [_face_member(contacts[x], fp, pi) for x in idx]
            prob = _Problem(members + others + others_g, perturbation, tol, backend, resolution, reach)
            t, dq, *_ = prob.best_margin((0, 1, 2))
            if dq is None or not t > prob.tol:
                continue
            out.append(Combination(tuple(sorted(idx)), np.asarray(dq, dtype=float), float(t)))
    return tuple(out), pairs, all_roles


def face_roles(contacts, pairs, pi, pc) -> list:
    """Per face pair, the indices of the candidates that are its face contact (``"plane"``: P's
    samples on the container's plane) and its boundary (``"boundary"``), as two lists."""
    return [_roles_dict([_role(c, fp, pi, pc) for c in contacts]) for fp in pairs]


def _roles_dict(roles) -> dict:
    return {"plane": [k for k, r in enumerate(roles) if r == "plane"],
            "boundary": [k for k, r in enumerate(roles) if r == "boundary"]}


def is_face_combination(members) -> bool:
    """Whether sampled contacts are a face state: several samples of one circle on one surface."""
    keys = [(c.kind, tuple(c.geometry["elements"])) for c in members if c.geometry is not None]
    return len(keys) == len(members) and len(keys) >= 3 and len(set(keys)) == 1 and keys[0][0] == "circle-surface"


def face_skips(members, pi, pc) -> set:
    """The pairs of elements a face state's exact check skips besides its members' (module
    docstring): ``(which, circle family, segment family)`` as :func:`.revolution._all_pair_gaps`."""
    c = members[0]
    P, j = (int(x) for x in c.geometry["elements"])
    out = set()
    for w in range(len(pc.circles)):
        if j in pc.circle_segments[w]:  # H, and the container's surfaces beside it
            for s in pc.circle_segments[w]:
                out.add((0, pi.family(circle=P), pc.family(segment=int(s))))
            for s in range(len(pi.segments)):
                if s in pi.circle_segments[P]:
                    out.add((1, pc.family(circle=w), pi.family(segment=int(s))))
    return out
