"""The data of contact states (see :mod:`pipeline.contacts`): the perturbation box, candidate
contacts, combinations and the contact states of a critical point, with their graph."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..criticalpoints import FeaturePair
from ..errors import InputError
from ..polyhedron import check_vector
from ..trajectory import Pose

if TYPE_CHECKING:  # only for the annotation of contact_graph
    import networkx

__all__ = ["Perturbation", "Contact", "Excluded", "Combination", "ContactStates", "perturbed_pose", "contact_graph"]


def _cross(a, b):
    """``np.cross`` over the last axis (length 3), broadcast, without its axis bookkeeping
    (which costs more than the product on the small arrays here)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim == 1 and b.ndim == 1:  # two vectors (most calls): Python floats, ten times faster
        a0, a1, a2 = a.tolist()
        b0, b1, b2 = b.tolist()
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


ROUND_SIDES = 32
"""Sides of the polygons of :meth:`Perturbation.rounded` (the disc's radius overshoots by
``1 / cos(pi / 32) - 1``, half a percent)."""


@dataclass(frozen=True, eq=False)
class Perturbation:
    """Bounds on the perturbation twist ``dq = (dp, dw)`` (container frame, about the insertor
    frame origin): ``lower <= dq <= upper``, shape (6,), metres then radians, and optionally
    ``cuts @ dq <= cut_offsets`` (shapes (m, 6) and (m,)): the round bounds of :meth:`rounded`.

    Attributes
    ----------
    lower, upper : ndarray, shape (6,)
    cuts : ndarray, shape (m, 6)
    cut_offsets : ndarray, shape (m,)
    axis : ndarray, shape (3,) or None
        The insertion axis (container frame) the round bounds are about; None for a box.
    """

    lower: np.ndarray
    upper: np.ndarray
    cuts: np.ndarray | None = None
    cut_offsets: np.ndarray | None = None
    axis: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "lower", check_vector(self.lower, "perturbation lower", size=6))
        object.__setattr__(self, "upper", check_vector(self.upper, "perturbation upper", size=6))
        cuts = np.zeros((0, 6)) if self.cuts is None else np.asarray(self.cuts, dtype=float).reshape(-1, 6)
        offs = np.zeros(0) if self.cut_offsets is None else np.asarray(self.cut_offsets, dtype=float).reshape(-1)
        if offs.shape[0] != cuts.shape[0]:
            raise InputError(f"perturbation cuts: {cuts.shape[0]} rows but {offs.shape[0]} offsets")
        object.__setattr__(self, "cuts", cuts)
        object.__setattr__(self, "cut_offsets", offs)

    def rounded(self, axis, sides: int = ROUND_SIDES) -> "Perturbation":
        """The rotation-invariant bounds about ``axis`` (the insertion direction, container frame):
        the lateral offset in a disc of radius ``r`` and the tilt in a cone of half-angle
        ``theta`` (``r``, ``theta``: the smallest translation and rotation bounds of the box,
        which must be symmetric), each as the regular polygon of ``sides`` sides (a multiple of 8,
        azimuth 0 on the container axis most across ``axis``, so the box's signed permutations
        that keep the axis keep it) circumscribed about the disc; the offset along the axis and
        the turn about it keep the box's bounds."""
        if not np.allclose(self.lower, -self.upper, rtol=0, atol=1e-15):
            raise InputError("round perturbation bounds need a box symmetric about zero; got lower "
                             f"{self.lower.tolist()}, upper {self.upper.tolist()}")
        if sides < 8 or sides % 8:
            raise InputError(f"round perturbation bounds need a multiple of 8 sides; got {sides!r}")
        a = np.asarray(axis, dtype=float)
        a = a / np.linalg.norm(a)
        k = int(np.argmin(np.abs(a)))
        b1 = np.zeros(3)
        b1[k] = 1.0
        b1 -= (b1 @ a) * a
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(a, b1)
        theta = 2 * np.pi * np.arange(sides) / sides
        U = np.outer(np.cos(theta), b1) + np.outer(np.sin(theta), b2)  # (sides, 3)
        r, tilt = float(self.upper[:3].min()), float(self.upper[3:].min())
        cuts = np.vstack([np.hstack([U, np.zeros_like(U)]), np.hstack([np.zeros_like(U), U])])
        offs = np.concatenate([np.full(sides, r), np.full(sides, tilt)])
        return Perturbation(self.lower, self.upper, cuts, offs, a)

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
        out = {"lower": self.lower.tolist(), "upper": self.upper.tolist()}
        if self.axis is not None:
            out.update(shape="round", axis=self.axis.tolist(), sides=int(self.cuts.shape[0] // 2),
                       radius=float(self.cut_offsets[0]), tilt=float(self.cut_offsets[-1]))
        return out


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
    geometry : dict or None
        Sampled contacts of surfaces of revolution (:mod:`.revolution`): the circle's material
        point and the other part's meridian line, for the exact gap
        (:class:`pipeline.realisation.ContactSpec`); None for facet contacts.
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
    geometry: dict | None = None

    @property
    def kind(self) -> str:
        return self.pair.kind

    def to_dict(self) -> dict:
        """Contact data in the insertor frame (metres)."""
        out = {"type": self.kind, "insertor_feature": self.pair.insertor, "container_feature": self.pair.container,
               "point": self.point_insertor.tolist(), "normal": self.normal_insertor.tolist(),
               "sliding_direction": None if self.sliding_direction is None else self.sliding_direction.tolist(),
               "gap": self.gap}
        if self.geometry is not None:
            out["surface"] = self.geometry
        return out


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
    exact_margin : float or None
        Metres: at the witness realised as a finite pose, the smallest distance between two
        features other than the claimed ones (:func:`pipeline.contacts.resolution.exact_margin`);
        None when not checked.
    points : ndarray, shape (n, 3), or None
        The contact points, insertor frame, where they are not the candidates' nominal points:
        a face state's members at its witness, the vertices of the faces' overlap there
        (:mod:`.coplanar`: the overlap's extent is of the order of the error itself, so the
        nominal points would lose it). None: the candidates' ``point_insertor``.
    """

    contacts: tuple
    witness: np.ndarray
    margin: float
    image: tuple | None = None
    exact_margin: float | None = None
    points: np.ndarray | None = None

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

    def points_of(self, combination: Combination) -> np.ndarray:
        """The combination's contact points, insertor frame, shape (n, 3): its own
        (:attr:`Combination.points`, a face state's) or the candidates' nominal ones."""
        if combination.points is not None:
            return np.asarray(combination.points, dtype=float)
        return np.array([self.candidates[i].point_insertor for i in combination.contacts], dtype=float).reshape(-1, 3)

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
