"""What the linearised contact model can resolve, and witnesses checked as finite poses.

The candidates' gaps are linearised at the nominal pose (:mod:`.linearisation`); over the
perturbation box the exact gaps differ from the linear ones by the linearisation's second-order
error. A combination whose margin (the distance by which every other contact stays open, and
every closed one inside its patch) is not larger than that error, plus a geometric tolerance for
the meshes' own precision, is not a distinct physical state of the parts: its witness, as a
finite pose, need not close its contacts nor keep the others open. So a combination is
*possible* when its margin exceeds the **resolution** (:func:`resolution`); the ones that close
with a smaller positive margin are reported as *degenerate* and never merged.

- :func:`linearisation_error`: the largest difference between a candidate's exact gap and its
  linearised gap over the box's 64 corners (the error is a quadratic form in the rotation and
  bilinear in rotation and translation, so its largest values over a box lie at corners), in
  metres.
- :func:`verify_witnesses`: each combination's witness realised as the finite pose that closes
  its contacts exactly (:func:`pipeline.realisation.realise_witness`), then checked with
  python-fcl against the container eroded by the geometric tolerance: the insertor must not be
  inside it anywhere else.
"""

from __future__ import annotations

import numpy as np

from ..parts import Features, Part
from ..trajectory import Pose
from .states import Contact, Perturbation

__all__ = ["linearisation_error", "resolution", "default_geometric_tolerance", "exact_margin", "verify_witnesses"]


def default_geometric_tolerance(container: Part) -> float:
    """The default geometric tolerance: 1e-6 of the container's largest extent, metres (the
    precision of the coordinates of meshes exported with six or seven significant digits)."""
    return 1e-6 * float(np.ptp(container.vertices, axis=0).max())


def _corners(perturbation: Perturbation) -> np.ndarray:
    """The box's 64 corners, shape (64, 6)."""
    lo, hi = perturbation.lower, perturbation.upper
    bits = (np.arange(64)[:, None] >> np.arange(6)[None, :]) & 1
    return np.where(bits == 1, hi[None, :], lo[None, :])


_REACH_SLACK = 1e-12
"""Metres: a patch row reaching zero to within this counts as reached (round-off of rows whose
box extreme is exactly zero, as of a vertex one box bound off its face, must not decide)."""


def _reaches_patch(contact: Contact, lower: np.ndarray, upper: np.ndarray) -> bool:
    """Whether the box can bring ``contact`` inside its patch: some piece (and the applicability)
    each of whose rows reaches zero somewhere in the box (a necessary condition, closed form)."""

    def can(rows, offsets) -> bool:
        rows = np.asarray(rows, float).reshape(-1, 6)
        top = np.asarray(offsets, float) + np.maximum(rows * lower, rows * upper).sum(axis=1)
        return bool(np.all(top >= -_REACH_SLACK))

    return can(*contact.applicability) and any(can(A, b) for A, b in contact.pieces)


def linearisation_error(contacts, pose: Pose, perturbation: Perturbation, insertor_features: Features,
                        container_features: Features) -> float:
    """Largest ``|exact gap - linearised gap|`` of the candidates over the box's corners, metres.

    Only candidates the box can bring inside their patches count (:func:`_reaches_patch`): the
    rows of one that stays off its features everywhere in the box are never used. Such are two
    nearly parallel edges, as of two tessellated arcs, whose lines' closest point lies metres off
    both segments: its lever made a 0.26 m "error" on an 8 mm rounded rectangular peg, and so
    every state of the part "below the resolution".

    Parameters
    ----------
    contacts : sequence of Contact
        Candidates of one critical point (container frame, at the nominal ``pose``).
    pose : Pose
        The nominal insertor2container.
    perturbation : Perturbation
    insertor_features, container_features : Features
        For the edge directions of edge-edge candidates.
    """
    from scipy.spatial.transform import Rotation

    contacts = [c for c in contacts if _reaches_patch(c, perturbation.lower, perturbation.upper)]
    if not contacts:
        return 0.0
    dq = _corners(perturbation)
    dp, dw = dq[:, :3], dq[:, 3:]
    Rk = Rotation.from_rotvec(dw).as_matrix()  # (64, 3, 3)
    D = Rk - np.eye(3)[None]
    p = pose.translation
    worst = 0.0
    kinds = np.array([c.kind for c in contacts])
    X = np.array([c.point for c in contacts]) - p  # levers, container frame
    N = np.array([c.normal for c in contacts])
    G = np.array([c.gap_row for c in contacts])
    g0 = np.array([c.gap for c in contacts])
    linear = g0[:, None] + G @ dq.T  # (K, 64)
    # vertex-face: the insertor point moves, the container normal stays.
    vf = kinds == "vertex-face"
    if vf.any():
        moved = np.einsum("kij,nj->nki", D, X[vf])  # (n, 64, 3): (R_k - I)(x - p)
        exact = g0[vf, None] + N[vf] @ dp.T + np.einsum("ni,nki->nk", N[vf], moved)
        worst = max(worst, float(np.abs(exact - linear[vf]).max()))
    # face-vertex: the container point stays, the insertor face (normal -n) turns and moves.
    fv = kinds == "face-vertex"
    if fv.any():
        nf = -N[fv]
        turned = np.einsum("kij,nj->nki", Rk, nf)  # (n, 64, 3)
        exact = (g0[fv, None] + np.einsum("nki,ni->nk", turned - nf[:, None], X[fv])
                 - np.einsum("nki,ki->nk", turned, dp))
        worst = max(worst, float(np.abs(exact - linear[fv]).max()))
    # edge-edge: the insertor edge turns; the normal is the turned edges' cross product.
    ee = kinds == "edge-edge"
    if ee.any():
        fi, fc = insertor_features, container_features
        idx = np.flatnonzero(ee)
        E = np.array([fi.edges[contacts[i].pair.insertor] for i in idx])
        F = np.array([fc.edges[contacts[i].pair.container] for i in idx])
        e = (fi.vertices[E[:, 1]] - fi.vertices[E[:, 0]]) @ pose.rotation.T
        f = fc.vertices[F[:, 1]] - fc.vertices[F[:, 0]]
        ek = np.einsum("kij,nj->nki", Rk, e)  # (n, 64, 3)
        nk = np.cross(ek, f[:, None, :])
        nk /= np.linalg.norm(nk, axis=2, keepdims=True)
        nk *= np.sign(np.einsum("nki,ni->nk", nk, N[ee]))[:, :, None]
        moved = np.einsum("kij,nj->nki", D, X[ee]) + dp[None]
        exact = np.einsum("nki,nki->nk", nk, moved) + g0[ee, None] * np.einsum("nki,ni->nk", nk, N[ee])
        worst = max(worst, float(np.abs(exact - linear[ee]).max()))
    return worst


def resolution(contacts, pose: Pose, perturbation: Perturbation, insertor_features: Features,
               container_features: Features, geometric_tolerance: float) -> tuple[float, float]:
    """``(resolution, linearisation error)`` in metres: the error over the box plus the
    geometric tolerance."""
    err = linearisation_error(contacts, pose, perturbation, insertor_features, container_features)
    return err + float(geometric_tolerance), err


def exact_margin(insertor: Part, container: Part, pose: Pose, claimed, *, insertor_features: Features,
                 container_features: Features, within: float, tol=None) -> float:
    """The exact margin of a finite pose: the smallest Euclidean distance between any two
    features of the parts (vertex-face, face-vertex and edge-edge pairs, as the critical points
    see them) other than the claimed pairs, or ``within`` when none is closer.

    A claimed contact at the boundary of its feature (a vertex on a face's edge, an edge-edge
    crossing at an end) has another pair at nearly no distance, so this also measures how far
    inside their patches the claimed contacts are. Parallel edge pairs (line contacts, which
    their ends' contacts represent) are left out.

    Parameters
    ----------
    claimed : iterable of (kind, insertor feature, container feature)
    within : float
        Metres: pairs farther apart are not looked at.
    """
    from ..criticalpoints import pairs_within
    from ..tolerances import DEFAULT

    tol = tol or DEFAULT
    fi, fc = insertor_features, container_features
    near = pairs_within(insertor, container, pose, within, fi, fc)
    skip = set(claimed)
    best = float(within)
    R = pose.rotation
    for (kind, a, b), gap in near.items():
        if (kind, a, b) in skip or gap >= best:
            continue
        if kind == "edge-edge":
            e = R @ (fi.vertices[fi.edges[a][1]] - fi.vertices[fi.edges[a][0]])
            f = fc.vertices[fc.edges[b][1]] - fc.vertices[fc.edges[b][0]]
            if np.linalg.norm(np.cross(e, f)) < tol.parallel * np.linalg.norm(e) * np.linalg.norm(f):
                continue
        best = float(gap)
    return best


def collision_objects(insertor: Part, container: Part, container_features: Features, geometric_tolerance: float):
    """python-fcl objects of the insertor and of the container eroded by the geometric tolerance
    (:func:`verify_witnesses`' penetration check), both at the identity."""
    import fcl

    from ..criticalpoints import _bvh
    from .linearisation import offset_faces

    fc = container_features
    eroded, _ = offset_faces(container, fc, np.full(fc.face_normals.shape[0], float(geometric_tolerance)))
    return (fcl.CollisionObject(_bvh(insertor.vertices, insertor.faces), fcl.Transform()),
            fcl.CollisionObject(_bvh(eroded.vertices, eroded.faces), fcl.Transform()))


def verify_witnesses(insertor: Part, container: Part, pose: Pose, contacts, combinations, *,
                     insertor_features: Features, container_features: Features, length: float,
                     geometric_tolerance: float, objects=None) -> dict:
    """Check each searched combination's witness as a finite pose.

    The witness is realised by Newton steps that close its contacts' exact gaps
    (:func:`pipeline.realisation.realise_witness`); each claimed contact's features must then
    touch (Euclidean distance within the geometric tolerance: a vertex on its face's polygon,
    not only on its plane), the insertor must not be inside the container (eroded by the
    geometric tolerance) anywhere (python-fcl), and its *exact margin* (:func:`exact_margin`)
    must exceed the geometric tolerance.

    Parameters
    ----------
    insertor, container : Part
        The container with its clearance.
    pose : Pose
        The critical point's nominal pose.
    contacts : sequence of Contact
        The candidates (the combinations index them).
    combinations : sequence of Combination
        Those with ``image`` None are checked (an image's witness is a symmetry's copy).
    length : float
        Metres, the metric of the Newton steps.
    geometric_tolerance : float
        Metres.
    objects : tuple, optional
        :func:`collision_objects` of the same parts and tolerance, made once for many calls.

    Returns
    -------
    dict
        Combination contacts (tuple) -> ``(exact margin or None, None when it realises, else the
        reason)``.
    """
    import fcl

    from ..realisation import ContactSpec, feature_distance, realise_witness
    from .states import perturbed_pose

    fi, fc = insertor_features, container_features
    geo = float(geometric_tolerance)
    body, walls = objects or collision_objects(insertor, container, fc, geo)
    out = {}
    for combo in combinations:
        if combo.image is not None:
            continue
        specs = [ContactSpec(contacts[i].kind, contacts[i].pair.insertor, contacts[i].pair.container,
                             tuple(contacts[i].normal.tolist())) for i in combo.contacts]
        dq, residual = realise_witness(pose, combo.witness, specs, fi, fc, length=length, tol=1e-3 * geo)
        if not np.isfinite(residual) or residual > geo:
            out[combo.contacts] = (None, f"its contacts do not close as a finite pose (a gap of {residual:.3g} m is left)")
            continue
        P = perturbed_pose(pose, dq)
        # The claimed contacts' features must touch, not only their planes or lines.
        off = max(feature_distance(c, P, insertor, fi, container, fc) for c in specs)
        if off > geo:
            out[combo.contacts] = (None, f"as a finite pose a claimed contact's point lies {off:.3g} m off its "
                                         f"feature (outside its face or edge)")
            continue
        body.setTransform(fcl.Transform(P.rotation, P.translation))
        if fcl.collide(body, walls, fcl.CollisionRequest(), fcl.CollisionResult()):
            out[combo.contacts] = (None, f"as a finite pose the insertor is more than {geo:.3g} m inside the "
                                         f"container elsewhere")
            continue
        claimed = [(contacts[i].kind, contacts[i].pair.insertor, contacts[i].pair.container) for i in combo.contacts]
        m = exact_margin(insertor, container, P, claimed, insertor_features=fi, container_features=fc,
                         within=max(2.0 * combo.margin, 10.0 * geo))
        out[combo.contacts] = (m, None if m > geo else
                               f"as a finite pose another pair of features is {m:.3g} m away, within the "
                               f"geometric tolerance")
    return out


REFINE_STEPS = 3
"""Sequential linearisation steps of :func:`refine_witness` at most (full steps)."""

SHORT_STEPS = 8
"""At most this many shortest steps (``shortest=True``): each keeps half the margin, so more are
needed."""

REFINE_KEEP = 0.5
"""A refinement step is the shortest (in the box's scaled max norm) that keeps this fraction of
the margin the relinearised program allows."""

_TRUST_HALVINGS = 5


def _shortest_step(cands, guards, box, half, members, t, step, geometric, reach, tol, backend):
    """The shortest step of a refinement: the margin program solved again inside ever smaller
    boxes about the current witness (bisection on the step's largest component in units of the
    box's half-widths ``half``), keeping the smallest whose margin is at least ``REFINE_KEEP``
    of ``t``. Returns ``(margin, step)``.

    Why: the relinearised rows are exact at the witness and their error grows with the square of
    the step, but the margin program's optimum is a vertex anywhere in its (often wide) optimal
    face, so a full step may land where the rows no longer hold (the square peg's entry: a
    corner's rotation about x jumped by 15 mrad between iterates, and whether a thin state was
    realised depended on the frame the parts were modelled in). Short steps keep the iterates
    where the linearisation is good, and the shortest one is the same in every frame that maps
    the box onto itself.
    """
    from .search import _Problem
    from .states import Perturbation as _Box

    need = REFINE_KEEP * t
    lo, hi = 0.0, float(np.max(np.abs(step) / np.maximum(half, 1e-300)))
    best = (t, step)
    for _ in range(_TRUST_HALVINGS):
        r = 0.5 * (lo + hi)
        small = _Box(np.maximum(box.lower, -r * half), np.minimum(box.upper, r * half), box.cuts, box.cut_offsets)
        sub = _Problem(list(cands) + list(guards), small, tol, backend, geometric, reach)
        ts, s, _, _, _ = sub.best_margin(members)
        if s is not None and ts >= need and ts > sub.tol:
            hi, best = r, (ts, s)
        else:
            lo = r
    return float(best[0]), np.asarray(best[1], dtype=float)


def refine_witness(insertor: Part, container: Part, critical_point, trajectory, perturbation: Perturbation,
                   contacts, combination, *, insertor_features: Features, container_features: Features, tol,
                   geometric_tolerance: float, backend: str = "highspy", iterations: int | None = None, accept=None,
                   obstacles: bool = True, record=None, earlier=None, shortest: bool = False):
    """A witness of the combination found again by sequential linearisation: the candidates
    (and obstacles) linearised at the finite pose of the current witness, the margin program of
    the combination solved there within the original box, and the step added, until the
    realised pose passes :func:`verify_witnesses`' checks. ``accept``: called with each
    iterate ``(dq, margin)``, returns True to stop there (the caller's exact check; by default
    the iteration runs until its steps are small). ``obstacles``: whether the feature pairs
    beyond the contact horizon within the box's reach (:func:`.linearisation.reachable_obstacles`)
    constrain the programs; without them each step is several times cheaper, and the exact check
    still refuses a witness that penetrates elsewhere. ``record``: a list this call appends its
    iterates to. ``earlier``: such a list from an earlier call (without the obstacles); this call
    gives up (returns None) as soon as an iterate equals that call's at the same step: the
    iteration is deterministic, so the obstacles did not bind and the rest would repeat the
    earlier failure (the square peg's entry spent a tenth of a second per point on such repeats).
    ``shortest``: each step the shortest that keeps half the margin (:func:`_shortest_step`), up
    to :data:`SHORT_STEPS` of them; by default full steps, up to :data:`REFINE_STEPS`.
    ``iterations`` overrides either count.

    Near a degenerate configuration (a corner at a rim, where the critical point of an entry
    sits) the linear model at the nominal pose misplaces a contact by its second-order error;
    relinearised at the witness, the error is that of the small step, and a real state with a
    small margin is found where it exists.

    Returns
    -------
    (ndarray (6,) or None, float)
        The refined witness (``dq`` from the nominal pose) and its linear margin, or (None, 0.0).
    """
    from dataclasses import replace

    from ..errors import BackendError
    from .linearisation import box_reach, linearise_contacts, reachable_obstacles
    from .search import _Problem
    from .states import Perturbation as _Box
    from .states import perturbed_pose

    fi, fc = insertor_features, container_features
    pose0 = critical_point.pose
    members_pairs = [(contacts[i].kind, contacts[i].pair.insertor, contacts[i].pair.container)
                     for i in combination.contacts]
    dq = np.asarray(combination.witness, dtype=float).copy()
    half = 0.5 * (perturbation.upper - perturbation.lower)
    if iterations is None:
        iterations = SHORT_STEPS if shortest else REFINE_STEPS
    for step_index in range(iterations):
        P = perturbed_pose(pose0, dq)
        cp = replace(critical_point, pose=P)
        box = _Box(np.minimum(perturbation.lower - dq, 0.0), np.maximum(perturbation.upper - dq, 0.0),
                   perturbation.cuts, np.maximum(perturbation.cut_offsets - perturbation.cuts @ dq, 0.0))
        cands, _, guards = linearise_contacts(insertor, container, cp, trajectory, box, insertor_features=fi,
                                              container_features=fc, tol=tol, behind=geometric_tolerance,
                                              members=set(members_pairs), within_turn=False)
        if obstacles:
            guards = guards + reachable_obstacles(insertor, container, cp, trajectory, box, insertor_features=fi,
                                                  container_features=fc, tol=tol, behind=geometric_tolerance,
                                                  within_turn=False)
        where = {(c.kind, c.pair.insertor, c.pair.container): k for k, c in enumerate(cands)}
        if any(key not in where for key in members_pairs):
            return None, 0.0
        members = tuple(sorted(where[key] for key in members_pairs))
        reach = box_reach(insertor, P, box)
        prob = _Problem(list(cands) + list(guards), box, tol, backend, geometric_tolerance, reach)
        try:
            t, step, _, _, _ = prob.best_margin(members)
            if shortest and step is not None and t > prob.tol:
                t, step = _shortest_step(cands, guards, box, half, members, t, step, geometric_tolerance, reach, tol,
                                         backend)
        except BackendError:
            # HiGHS gave no answer on every retry (a program of the relinearised rows at a witness
            # of a peg entering a horizontal hole: "model status Unknown, primal Infeasible"):
            # the refinement gives up and the state stays unrealised, as when a step fails,
            # instead of the whole run stopping.
            return None, 0.0
        if step is None or not t > prob.tol:
            return None, 0.0
        dq = dq + np.asarray(step, dtype=float)
        if earlier is not None and len(earlier) > step_index and np.array_equal(earlier[step_index], dq):
            return None, 0.0  # the earlier call's iterate again: so would the rest be
        if record is not None:
            record.append(dq)
        if accept is not None and accept(dq, float(t)):
            return dq, float(t)
        if float(np.abs(step).max()) <= 1e-3 * float(np.abs(dq).max() + 1e-300):
            return dq, float(t)
    return dq, float(t)
