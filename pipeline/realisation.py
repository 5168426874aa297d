"""Witnesses as finite poses: the exact gaps of point contacts, and poses that close them.

A combination's witness ``dq`` (:mod:`pipeline.contacts`) closes its contacts to first order.
Applied as a finite pose (:func:`pipeline.contacts.perturbed_pose`) the contacts are closed only
up to the linearisation's second-order error. :func:`realise_witness` moves the pose by Newton
steps on the exact gaps until they are zero (to round-off), the smallest move in the metric
``|dp|^2 + l^2 |dw|^2``; :func:`penetration` then says whether anything else of the insertor is
inside the container at that pose (python-fcl).

Gaps (:func:`exact_gap`), metres, positive when open, in the container frame of the parts:

- vertex-face: ``n_F . x - offset_F`` for the posed insertor vertex ``x``;
- face-vertex: the container vertex's height over the posed insertor face's plane;
- edge-edge: the signed distance between the two edge lines along ``+-(e x f)``, signed like the
  nominal normal.

:func:`feature_distance` is the unsigned Euclidean distance between the two features (a point
off its face's polygon is that far from it), what an observer of the parts would measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .parts import Features, Part
from .trajectory import Pose

__all__ = ["ContactSpec", "exact_gap", "feature_distance", "realise_witness", "penetration"]


@dataclass(frozen=True)
class ContactSpec:
    """A claimed point contact between two features.

    Attributes
    ----------
    kind : {"vertex-face", "face-vertex", "edge-edge"}
    insertor, container : int
        Feature ids (insertor vertex, face or edge; container face, vertex or edge).
    normal : tuple of 3 floats
        The nominal unit normal, container into insertor, container frame (signs edge-edge gaps).
    geometry : dict or None
        The sampled contacts of surfaces of revolution (``circle-surface``, ``surface-circle``,
        :mod:`pipeline.contacts.revolution`): the circle's material point and the other part's
        meridian line (:func:`pipeline.contacts.revolution.geometry`); None for the others.
    """

    kind: str
    insertor: int
    container: int
    normal: tuple
    geometry: dict | None = None

    @classmethod
    def from_dict(cls, contact: dict, rotation) -> "ContactSpec":
        """From a schedule.json contact (normal in the insertor frame) and the nominal pose's
        rotation (insertor to container)."""
        n = np.asarray(rotation, dtype=float) @ np.asarray(contact["normal"], dtype=float)
        return cls(contact["type"], int(contact["insertor_feature"]), int(contact["container_feature"]),
                   tuple(n.tolist()), contact.get("surface"))


def exact_gap(contact: ContactSpec, pose: Pose, fi: Features, fc: Features) -> float:
    """The gap of one contact at a finite pose (insertor2container), metres (module docstring)."""
    R, p = pose.rotation, pose.translation
    a, b = contact.insertor, contact.container
    if contact.geometry is not None:
        from .contacts.revolution import exact_gap as revolution_gap

        return revolution_gap(contact.kind, contact.geometry, R, p)
    if contact.kind == "vertex-face":
        return float(fc.face_normals[b] @ (R @ fi.vertices[a] + p) - fc.face_offsets[b])
    if contact.kind == "face-vertex":
        nf = R @ fi.face_normals[a]
        return float(nf @ (fc.vertices[b] - (R @ fi.vertices[fi.face_boundaries[a][0, 0]] + p)))
    if contact.kind == "edge-edge":
        p1, q1 = fi.vertices[fi.edges[a]] @ R.T + p
        p2, q2 = fc.vertices[fc.edges[b]]
        n = np.cross(q1 - p1, q2 - p2)
        norm = np.linalg.norm(n)
        if norm == 0:
            return float(np.linalg.norm(np.cross(p1 - p2, q2 - p2)) / np.linalg.norm(q2 - p2))
        n = n / norm
        if n @ np.asarray(contact.normal) < 0:
            n = -n
        return float(n @ (p1 - p2))
    raise InputError(f"unknown contact kind {contact.kind!r}")


def feature_distance(contact: ContactSpec, pose: Pose, insertor: Part, fi: Features, container: Part,
                     fc: Features) -> float:
    """Euclidean distance between the contact's two features at a pose, metres."""
    from .distance import point_triangle_distance, segment_segment_distance

    a, b = contact.insertor, contact.container
    if contact.geometry is not None:  # a point against a surface of revolution: the gap is the distance
        return abs(exact_gap(contact, pose, fi, fc))
    if contact.kind == "vertex-face":
        tris = container.vertices[container.faces[fc.triangle_face == b]]
        return float(point_triangle_distance(pose.apply(fi.vertices[a]), tris[:, 0], tris[:, 1], tris[:, 2]).min())
    if contact.kind == "face-vertex":
        tris = pose.apply(insertor.vertices[insertor.faces[fi.triangle_face == a]])
        return float(point_triangle_distance(fc.vertices[b], tris[:, 0], tris[:, 1], tris[:, 2]).min())
    p1, q1 = pose.apply(fi.vertices[fi.edges[a]])
    p2, q2 = fc.vertices[fc.edges[b]]
    return float(segment_segment_distance(p1, q1, p2, q2))


def realise_witness(pose: Pose, dq, contacts, fi: Features, fc: Features, *, length: float,
                    iterations: int = 30, tol: float = 1e-13):
    """The finite pose nearest to ``perturbed_pose(pose, dq)`` at which every claimed contact's
    exact gap is zero.

    Parameters
    ----------
    pose : Pose
        The critical point's nominal pose.
    dq : array-like, shape (6,)
        The witness (container frame, about the insertor frame origin).
    contacts : sequence of ContactSpec
    length : float
        Metres: the metric ``|dp|^2 + length^2 |dw|^2`` of the Newton steps.
    tol : float
        Metres: the gaps' accepted size.

    Returns
    -------
    (ndarray (6,), float)
        The realised ``dq`` and the largest remaining gap (``inf`` when the iteration diverged).
    """
    from .contacts import perturbed_pose

    q = np.asarray(dq, dtype=float).reshape(6).copy()
    if not contacts:
        return q, 0.0
    W = np.r_[1.0, 1.0, 1.0, [1.0 / length] * 3]  # dq = W z, z in the metric's unit ball

    def gaps(x):
        P = perturbed_pose(pose, x)
        return np.array([exact_gap(c, P, fi, fc) for c in contacts])

    g = gaps(q)
    for _ in range(iterations):
        if np.abs(g).max() <= tol:
            break
        h = 1e-9 * max(1.0, length)
        J = np.empty((len(contacts), 6))
        for k in range(6):
            e = np.zeros(6)
            e[k] = h * W[k]
            J[:, k] = (gaps(q + e) - gaps(q - e)) / (2 * h)  # per unit of z_k
        step = np.linalg.lstsq(J, -g, rcond=1e-10)[0]
        q = q + W * step
        g = gaps(q)
        if not np.all(np.isfinite(g)):
            return q, float("inf")
    return q, float(np.abs(g).max())


def penetration(insertor: Part, container: Part, pose: Pose, depth: float) -> bool:
    """Whether the insertor at ``pose`` reaches more than ``depth`` metres into the container:
    FCL collision with the container eroded by ``depth`` (every face plane moved into the
    material, :func:`pipeline.contacts.offset_faces`)."""
    import fcl

    from .contacts import offset_faces
    from .criticalpoints import _bvh
    from .parts import extract_features

    fc = extract_features(container)
    eroded, _ = offset_faces(container, fc, np.full(fc.face_normals.shape[0], float(depth)))
    a = fcl.CollisionObject(_bvh(insertor.vertices, insertor.faces), fcl.Transform(pose.rotation, pose.translation))
    b = fcl.CollisionObject(_bvh(eroded.vertices, eroded.faces), fcl.Transform())
    return fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
