"""The wrench schedule (paper, sections 4 to 6): per critical point, the wrenches the robot may
command, a recommended command wrench and what it guarantees.

Frames and units. Every wrench is ``[force (N), torque (N m)]`` in the **insertor frame**, torques
about ``ScheduleOptions.reference`` (insertor frame, metres; default its origin). Contact points,
normals and sliding directions come from :mod:`pipeline.contacts` in the same frame.

Stages, each callable alone:

1. :func:`combination_region`: a combination's contact force constraints
   (:mod:`pipeline.forceconstraints`) projected through the quasi-statics matrix of equation (4)
   (:func:`pipeline.projection.project`, ``method="auto"``, the block method for these separable
   constraints).
2. :func:`merge_regions`: the merge policy. ``"full-dimensional"`` (default) intersects the
   regions of the combinations whose image is 6-dimensional and reports the others (one or two
   contacts, or contacts on one line) as *transient*: they cannot hold a generic wrench in
   equilibrium, so the robot passes through them rather than commanding against them. ``"all"``
   intersects every region. An empty intersection is a result: a smallest conflicting set (a
   deletion filter: removing any one of them leaves a nonempty intersection) and a maximal
   consistent subset (greedy, in the combinations' order) are reported.
3. :func:`command_wrench`: the Chebyshev centre of the merged region inside the wrench bound, with
   torques scaled by ``torque_scale`` (metres): the metric ``|F|^2 + |M|^2 / l^2``. The most
   robust wrench in that metric: the largest ball of wrenches around it stays in the region.
   With ``nominal_wrench`` set: the wrench closest to it that keeps ``nominal_margin`` inside.
4. :func:`guarantee`: section 4. For the recommended wrench and each merged combination, an LP
   searches for contact forces that produce the wrench, lie in their friction cones (square
   pyramids aligned with the sliding direction, see :func:`physical_constraints`) and press, yet
   violate one of the constraints. Per combination: "guaranteed", "necessary only" (with the
   forces as witness) or "unrealisable" (no such forces produce the wrench: the state cannot hold
   in equilibrium). Overall: "necessary only" if any combination is, else "guaranteed" if any is,
   else "unrealisable".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import BackendError, InfeasibleError, InputError, UnboundedError
from .forceconstraints import ForceParameters, combination_force_constraints
from .polyhedron import Polyhedron, check_vector
from .processes import can_fork, worker_pool
from .projection import project
from .statics import quasi_statics_matrix
from .tolerances import DEFAULT, Tolerances

__all__ = ["SCHEMA_VERSION", "ScheduleOptions", "CombinationRegion", "ScheduledPoint", "combination_region",
           "wrench_scaling", "unscale_region", "intersect_regions", "merge_command_regions", "explain_conflict",
           "choose_command", "select_command",
           "physical_constraints", "merge_regions", "command_wrench", "guarantee", "combination_regions",
           "schedule_regions", "incompleteness", "qualify_guarantee", "schedule_point", "schedule_along",
           "partial_command", "canonical_or_stacked", "image_region", "schedule_to_dict", "point_to_dict", "blocked_states",
           "command_candidates"]

SCHEMA_VERSION = "2.12"


@dataclass(frozen=True)
class ScheduleOptions:
    """Options of the wrench schedule.

    Attributes
    ----------
    forces : ForceParameters
    reference : (3,) tuple
        Point the torques are taken about, insertor frame, metres (default the origin; set it to
        the compliance centre to command wrenches there).
    merge : {"command", "full-dimensional", "all"}
        ``"command"`` (the default): intersect the combinations' *command regions* (the wrenches
        under which, with the robot's admittance, each state persists as predicted:
        :mod:`pipeline.motion`). ``"full-dimensional"`` and ``"all"``: intersect their necessary
        (projected) regions, as before (6-D ones only, or all).
    torque_scale : float or None
        Characteristic length l, metres, of the metric ``|F|^2 + |M|^2 / l^2`` and of the robot's
        admittance ``diag(I, l^2 I)`` about the reference point (default 0.01; None: the
        insertor's radius about the reference point, :meth:`for_insertor`, what configurations
        get when they do not set it). A length well below the insertor's size makes rotations
        cheap to the admittance, and friction at a contact far from the reference point then
        turns the insertor away from the contact (friction pulling a contact apart).
    force_bound, torque_bound : float
        The commanded wrench stays within ``|F_i| <= force_bound`` (N) and ``|M_i| <=
        torque_bound`` (N m); defaults 100 N and 1 N m.
    point_merge : float
        Contact points of one combination closer than this (metres, default 1e-6) are one point.
    nominal_wrench : (6,) tuple or None
        When given, the command wrench is the one closest to it (Euclidean in the scaled
        coordinates ``(F, M / l)``) among the wrenches at least ``margin`` inside the region.
    nominal_force : float or None
        Newtons: the command closest to a push of this size along the insertion direction (no
        torque about the reference point); ignored when ``nominal_wrench`` is given.
    margin : float or None
        Newtons, in ``(F, M / l)``: how far inside the merged region the command stays (its
        robustness); None: ``max(1 N, 0.05 f_max)``. When the region is thinner, half its
        inscribed radius, and the schedule says so.
    slip_angle : float
        Radians (default 10 degrees): how far a sliding contact's velocity may turn from its
        sliding direction in a command region.
    nominal_margin : float
        Kept for configurations written before ``margin``: used as the margin when given.
    clearance : float or None
        Metres: the parts' lateral clearance (per side) at the opening, for the recoveries'
        levelling step (:mod:`pipeline.recovery`); None (the default): unknown, no levelling step.
        The CLI sets it (:func:`pipeline.config.build_schedule_options`).
    insertor_radius : float or None
        Metres: the insertor's radius about the insertion axis through the reference point (the
        lever of a press about a contact at its rim); resolved by :meth:`for_insertor` when it is
        given the insertion direction.
    """

    forces: ForceParameters = ForceParameters()
    reference: tuple = (0.0, 0.0, 0.0)
    merge: str = "command"
    torque_scale: float | None = 0.01
    force_bound: float = 100.0
    torque_bound: float = 1.0
    point_merge: float = 1e-6
    nominal_wrench: tuple | None = None
    nominal_margin: float = 0.0
    nominal_force: float | None = None
    margin: float | None = None
    slip_angle: float = float(np.radians(10.0))
    clearance: float | None = None
    insertor_radius: float | None = None

    def __post_init__(self):
        if self.nominal_wrench is not None:
            object.__setattr__(self, "nominal_wrench",
                               tuple(check_vector(self.nominal_wrench, "nominal_wrench", size=6).tolist()))
        if not (isinstance(self.nominal_margin, (int, float)) and np.isfinite(self.nominal_margin)
                and self.nominal_margin >= 0):
            raise InputError(f"nominal_margin must be a nonnegative number; got {self.nominal_margin!r}")
        if self.merge not in ("command", "full-dimensional", "all"):
            raise InputError(f"merge must be 'command', 'full-dimensional' or 'all'; got {self.merge!r}")
        for name in ("nominal_force", "margin"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be a nonnegative number of newtons or None; got {v!r}")
        for name in ("clearance", "insertor_radius"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be a nonnegative number of metres or None; got {v!r}")
        if not (isinstance(self.slip_angle, (int, float)) and 0 < self.slip_angle < np.pi / 2):
            raise InputError(f"slip_angle must be between 0 and pi/2 radians; got {self.slip_angle!r}")
        f = self.forces
        if self.nominal_force is not None and f.f_max is not None and self.nominal_force > 6 * f.f_max:
            raise InputError(f"nominal_force ({self.nominal_force} N) is more than six contacts at f_max "
                             f"({f.f_max} N) can carry")
        for name in ("torque_scale", "force_bound", "torque_bound"):
            v = getattr(self, name)
            if v is None and name == "torque_scale":
                continue
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number; got {v!r}")
        if self.nominal_force is not None and self.nominal_force > self.force_bound:
            raise InputError(f"nominal_force ({self.nominal_force} N) exceeds force_bound ({self.force_bound} N), "
                             f"the largest force the command may have")
        object.__setattr__(self, "reference", tuple(check_vector(self.reference, "reference", size=3).tolist()))

    def for_insertor(self, insertor, axis=None, clearance: float | None = None) -> "ScheduleOptions":
        """These options with ``torque_scale`` resolved (when None, the insertor's radius about
        the reference point: the largest distance of a vertex from it, metres); with ``axis`` (the
        insertion direction, insertor frame, shape (3,)) ``insertor_radius`` too (the largest
        distance of a vertex from the axis through the reference point), and ``clearance``
        (metres) when it is not set."""
        from dataclasses import replace

        out = self
        offsets = np.asarray(insertor.vertices, dtype=float) - np.asarray(self.reference)
        if out.torque_scale is None:
            out = replace(out, torque_scale=float(np.linalg.norm(offsets, axis=1).max()))
        if axis is not None and out.insertor_radius is None:
            u = check_vector(axis, "axis", size=3)
            u = u / max(float(np.linalg.norm(u)), 1e-300)
            across = offsets - np.outer(offsets @ u, u)
            out = replace(out, insertor_radius=float(np.linalg.norm(across, axis=1).max()))
        if clearance is not None and out.clearance is None:
            out = replace(out, clearance=float(clearance))
        return out

    @property
    def robustness(self) -> float:
        """The command's margin inside the merged region, newtons in ``(F, M / l)``."""
        if self.margin is not None:
            return float(self.margin)
        if self.nominal_margin:
            return float(self.nominal_margin)
        return max(1.0, 0.05 * (self.forces.f_max or 20.0))


@dataclass(frozen=True, eq=False)
class CombinationRegion:
    """One combination's contact data (insertor frame), its necessary region (the projection of
    its contact force constraints), its compatible motion and its command region."""

    index: int
    points: np.ndarray
    normals: np.ndarray
    slidings: tuple
    constraints: Polyhedron
    A: np.ndarray
    region: Polyhedron
    motion: object = None
    command: Polyhedron | None = None
    command_labels: tuple = ()

    @property
    def dim(self) -> int:
        """Dimension of the region's affine hull (6 minus its independent equalities)."""
        return 6 - int(np.linalg.matrix_rank(self.region.eq_normals)) if self.region.eq_normals.shape[0] else 6


def combination_region(points, normals, slidings, options: ScheduleOptions = ScheduleOptions(), index: int = 0,
                       tol: Tolerances = DEFAULT, motion=None) -> CombinationRegion:
    """Project one combination's contact force constraints into wrench space, and, given its
    compatible motion, its command region (:func:`pipeline.motion.command_region`).

    Parameters
    ----------
    points, normals : array-like, shape (n, 3)
        Contact points and normals (container into insertor), insertor frame.
    slidings : sequence of (3,) or None
        Sliding directions (None: a static contact, no jamming row).
    motion : pipeline.motion.StateMotion, optional
        The state's compatible motion (its ``slidings`` should be the ones given).

    Returns
    -------
    CombinationRegion
    """
    points, P, A = _contact_data(points, normals, slidings, options)
    # Project in dimensionless wrench coordinates (torques divided by the torque scale): with
    # millimetre lever arms in metres the torque rows are a thousandth of the force rows, and
    # the engine's absolute tolerances then leave loose facets (seen on the square peg).
    S = wrench_scaling(options)
    scaled = project(P, S[:, None] * A, method="auto", tol=tol).region
    normals = np.asarray(normals, dtype=float)
    command, labels = None, ()
    if motion is not None:
        from .motion import command_region as _command_region

        f = options.forces
        command, labels = _command_region(points, normals, slidings, options.reference, options.torque_scale,
                                          mu=f.mu, f_min=f.f_min, f_max=f.f_max, slip_angle=options.slip_angle,
                                          twist=motion.twist, scaling=S)
    return CombinationRegion(index, points, normals, tuple(slidings), P, A, unscale_region(scaled, S), motion,
                             command, tuple(labels))


def _contact_data(points, normals, slidings, options: ScheduleOptions):
    """A combination's merged contact points (shape (n, 3)), its force constraints and its
    quasi-statics matrix about the reference point."""
    points = _snap(np.asarray(points, dtype=float).reshape(-1, 3), options.point_merge)
    P = combination_force_constraints(normals, list(slidings), options.forces)
    return points, P, quasi_statics_matrix(points, np.asarray(options.reference))


def image_region(source: CombinationRegion, points, normals, slidings, Q, order,
                 options: ScheduleOptions = ScheduleOptions(), index: int = 0) -> CombinationRegion | None:
    """:func:`combination_region` of a combination that is the image of ``source``'s under a
    symmetry, without projecting again: the region is ``source``'s mapped by
    ``W = diag(Q, det(Q) Q)`` (forces are vectors, torques about a fixed point axial vectors).

    Parameters
    ----------
    source : CombinationRegion
    points, normals, slidings
        The image combination's contact data, as for :func:`combination_region`.
    Q : ndarray, shape (3, 3)
        The symmetry in the insertor frame (orthogonal).
    order : sequence of int
        Contact ``k`` of ``source`` maps to contact ``order[k]`` of the image.

    Returns
    -------
    CombinationRegion, or None when the data do not map (contact data, sliding directions or
    the reference point not carried onto the image's to within 1e-12 of their scale): then
    the region must be projected (:func:`combination_region`).
    """
    Q = np.asarray(Q, dtype=float)
    points, P, A = _contact_data(points, normals, slidings, options)
    normals = np.asarray(normals, dtype=float)
    order = np.asarray(order, dtype=int)
    if points.shape != source.points.shape or normals.shape != source.normals.shape:
        return None
    ref = np.asarray(options.reference, dtype=float)
    scale = max(1.0, float(np.abs(points).max()), float(np.abs(ref).max()))
    eps = 1e-12 * scale

    def close(a, b, tol_):
        return bool(np.all(np.abs(a - b) <= tol_))

    if not (close(Q @ ref, ref, eps) and close(points[order], source.points @ Q.T, eps)
            and close(normals[order], source.normals @ Q.T, 1e-12)):
        return None
    for k, m in enumerate(source.slidings):
        mine = slidings[order[k]]
        if (m is None) != (mine is None) or (m is not None and not close(np.asarray(mine), Q @ np.asarray(m), 1e-12)):
            return None
    W = np.zeros((6, 6))
    W[:3, :3], W[3:, 3:] = Q, np.linalg.det(Q) * Q

    def mapped(r):
        if r is None:
            return None
        return Polyhedron.empty_set(6) if r.empty else Polyhedron.trusted(r.normals @ W.T, r.offsets,
                                                                          r.eq_normals @ W.T, r.eq_offsets)

    motion = source.motion
    if motion is not None:
        from .motion import StateMotion

        motion = StateMotion(W @ motion.twist, motion.progress, motion.mode, tuple(slidings))
    labels = tuple((-1 if j < 0 else int(order[j]), kind) for j, kind in source.command_labels)
    return CombinationRegion(index, points, normals, tuple(slidings), P, A, mapped(source.region), motion,
                             mapped(source.command), labels)


def wrench_scaling(options: ScheduleOptions) -> np.ndarray:
    """``s``, shape (6,): dimensionless wrench ``s * w`` = (F, M / torque_scale)."""
    if options.torque_scale is None:
        raise InputError("torque_scale is not resolved: call ScheduleOptions.for_insertor(insertor) first")
    return np.r_[1.0, 1.0, 1.0, [1.0 / options.torque_scale] * 3]


def unscale_region(region: Polyhedron, s) -> Polyhedron:
    """The region ``{w : s * w in region}``, rows renormalised; ``s`` shape (dim,), finite and
    nonzero."""
    s = np.asarray(s, dtype=float)
    if s.shape != (region.dim,) or not np.all(np.isfinite(s)) or np.any(s == 0):
        raise InputError(f"the scaling must be {region.dim} finite nonzero numbers; got {s.tolist()}")
    if region.empty:
        return Polyhedron.empty_set(region.dim)
    N, E = region.normals * s, region.eq_normals * s
    nn = np.linalg.norm(N, axis=1) if N.shape[0] else np.ones(0)
    ne = np.linalg.norm(E, axis=1) if E.shape[0] else np.ones(0)
    return Polyhedron.trusted(N / nn[:, None], region.offsets / nn, E / ne[:, None], region.eq_offsets / ne)


def _snap(points, distance: float) -> np.ndarray:
    """Contact points closer than ``distance`` become their mean: one physical point. (At a
    critical point reported a horizon away from touching, a vertex-face and an edge-edge contact
    at one corner lie nanometres apart; kept apart, they make the quasi-statics map nearly
    rank-deficient and the projection ill-conditioned.)"""
    if points.shape[0] < 2 or distance <= 0:
        return points
    # A relative slack, so that distances equal but for round-off (a symmetry's images of one
    # state) merge alike: a threshold between them would make the images' data differ.
    distance = distance * (1.0 + 1e-9)
    diff = points[:, None, :] - points[None, :, :]
    gaps = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    np.fill_diagonal(gaps, np.inf)
    if gaps.min() > distance:
        return points  # the usual case: nothing to merge
    from scipy.cluster.hierarchy import fcluster, linkage

    labels = fcluster(linkage(points, method="single"), t=distance, criterion="distance")
    out = points.copy()
    for k in np.unique(labels):
        out[labels == k] = points[labels == k].mean(axis=0)
    return out


def physical_constraints(normals, slidings, mu: float) -> Polyhedron:
    """What every real contact force obeys: pressing (``n . f >= 0``) and inside the friction
    cone, as the square pyramid ``|m . f| <= mu n . f``, ``|(n x m) . f| <= mu n . f`` aligned with
    the sliding direction m (it contains the cone and shares its edge that opposes the motion,
    where a sliding contact's force lies; any tangent direction when there is no sliding)."""
    normals = np.asarray(normals, dtype=float)
    n_c = normals.shape[0]
    rows = []
    for i, n in enumerate(normals):
        m = slidings[i]
        if m is None:
            m = np.cross(n, [1.0, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1.0, 0])
        a = np.asarray(m, dtype=float) / np.linalg.norm(m)
        b = np.cross(n, a)
        for r in (-n, a - mu * n, -a - mu * n, b - mu * n, -b - mu * n):
            row = np.zeros(3 * n_c)
            row[3 * i:3 * i + 3] = r
            rows.append(row)
    return Polyhedron(np.array(rows), np.zeros(len(rows)))


def intersect_regions(regions, dim: int = 6) -> Polyhedron:
    """The intersection of polyhedra (rows stacked, not canonicalised); R^dim for none."""
    regions = list(regions)
    if not regions:
        return Polyhedron.whole_space(dim)
    bad = [r.dim for r in regions if r.dim != dim]
    if bad:
        raise InputError(f"cannot intersect polyhedra of dimension {bad[0]} in R^{dim}")
    return Polyhedron(np.vstack([r.normals for r in regions]), np.concatenate([r.offsets for r in regions]),
                      np.vstack([r.eq_normals for r in regions]), np.concatenate([r.eq_offsets for r in regions]),
                      any(r.empty for r in regions))


def canonical_or_stacked(region: Polyhedron, tol: Tolerances = DEFAULT) -> Polyhedron:
    """``region.canonical()``, or the region as given (the same set, with redundant rows) when
    HiGHS cannot finish a redundancy program on a badly conditioned intersection."""
    try:
        return region.canonical(tol)
    except BackendError:
        return region


def _dimensionless(regions, s) -> dict:
    """Combination index -> its region in the coordinates ``u = s * w``."""
    return {r.index: unscale_region(r.region, 1.0 / s) for r in regions}


def _greedy_consistent(regions, local: dict, tol: Tolerances, within: Polyhedron | None = None):
    """Regions kept in order while the kept ones (and ``within``) still intersect, and the
    first rejected one with the regions kept before it (a conflicting set; None if none was)."""
    extra = [] if within is None else [within]
    kept, first = [], None
    point = None  # a witness that the kept regions intersect
    for r in regions:
        # The last witness often lies in the next region too: then the intersection is nonempty
        # in the sense of is_empty (every row holds there within the tolerance), with no program.
        if point is not None and local[r.index].holds_at(point, tol):
            kept.append(r)
            continue
        found = intersect_regions(extra + [local[q.index] for q in kept + [r]]).witness(tol)
        if found is not None:
            kept.append(r)
            point = found
        elif first is None:
            first = kept + [r]
    return kept, first


def merge_regions(regions, policy: str = "full-dimensional", tol: Tolerances = DEFAULT, scaling=None) -> dict:
    """Merge a critical point's combination regions.

    Parameters
    ----------
    regions : sequence of CombinationRegion
    policy : {"full-dimensional", "all"}
    scaling : ndarray, shape (6,), optional
        Work in the dimensionless coordinates ``scaling * w`` (:func:`wrench_scaling`), where
        rows mixing newtons and newton-metres are far better conditioned; the merged region is
        returned in physical units either way.

    Returns
    -------
    dict
        ``region`` (Polyhedron, canonical, ``empty`` when the merged ones conflict), ``merged`` and
        ``transient`` (combination indices), and when empty ``conflict`` (a smallest conflicting
        set: dropping any one of them leaves a nonempty intersection) and ``consistent`` (a
        maximal consistent subset, greedy).
    """
    if policy not in ("full-dimensional", "all"):
        raise InputError(f"merge policy must be 'full-dimensional' or 'all'; got {policy!r}")
    merged = [r for r in regions if policy == "all" or r.dim == 6]
    transient = [r.index for r in regions if r not in merged]
    s = np.ones(6) if scaling is None else np.asarray(scaling, dtype=float)
    local = _dimensionless(merged, s)
    total = intersect_regions([local[r.index] for r in merged])
    out = {"merged": [r.index for r in merged], "transient": transient, "conflict": None, "consistent": None}
    if not total.is_empty(tol):
        out["region"] = unscale_region(canonical_or_stacked(total, tol), s)
        return out
    # Greedy consistent subset; the first region it rejects conflicts with the regions kept before
    # it, so a smallest conflicting set lies among those: a deletion filter over them (the
    # rejected one stays, since the others alone are consistent).
    consistent, first = _greedy_consistent(merged, local, tol)
    droppable = first[:-1] if first is not None else list(merged)
    if first is None:  # the stacked test and the greedy one disagree (a borderline case): all of them
        first = list(merged)
    conflict = list(first)
    for r in droppable:
        rest = [q for q in conflict if q is not r]
        if intersect_regions([local[q.index] for q in rest]).is_empty(tol):
            conflict = rest
    out.update(region=Polyhedron.empty_set(6), conflict=[r.index for r in conflict],
               consistent=[r.index for r in consistent])
    return out


def _bound(options: ScheduleOptions) -> Polyhedron:
    b = np.r_[[options.force_bound] * 3, [options.torque_bound] * 3]
    return Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.concatenate([b, b]))


def command_wrench(region: Polyhedron, options: ScheduleOptions = ScheduleOptions(), tol: Tolerances = DEFAULT):
    """The recommended command wrench: Chebyshev centre of ``region`` inside the wrench bound,
    metric ``diag(1, 1, 1, 1/l^2, 1/l^2, 1/l^2)``. Returns (wrench (6,) or None, radius)."""
    if region.empty:
        return None, 0.0
    if options.nominal_wrench is not None:
        return _closest_to_nominal(region.intersect(_bound(options)), options, tol)
    l2 = options.torque_scale ** 2
    try:
        return region.intersect(_bound(options)).chebyshev_center(np.r_[1, 1, 1, 1 / l2, 1 / l2, 1 / l2], tol)
    except (InfeasibleError, UnboundedError):
        return None, 0.0


def _closest_to_nominal(region: Polyhedron, options: ScheduleOptions, tol: Tolerances):
    """min |u - u0|_1 over u = s w with every row shrunk by the margin (a ball of that radius in
    u fits inside): one LP in (u, e), e >= |u - u0|."""
    from .lp import solve_lp

    s = wrench_scaling(options)
    u0 = s * np.asarray(options.nominal_wrench)
    N, E = region.normals / s, region.eq_normals / s
    d = region.offsets - options.nominal_margin * np.linalg.norm(N, axis=1)
    I = np.eye(6)
    A_ub = np.vstack([np.hstack([N, np.zeros((N.shape[0], 6))]), np.hstack([I, -I]), np.hstack([-I, -I])])
    b_ub = np.concatenate([d, u0, -u0])
    A_eq = np.hstack([E, np.zeros((E.shape[0], 6))]) if E.shape[0] else None
    res = solve_lp(np.r_[np.zeros(6), np.ones(6)], A_ub, b_ub, A_eq, region.eq_offsets if E.shape[0] else None)
    if not res.optimal:
        return None, 0.0
    return res.x[:6] / s, float(options.nominal_margin)


def guarantee(wrench, regions, options: ScheduleOptions = ScheduleOptions(), tol: Tolerances = DEFAULT) -> dict:
    """Section 4 for one command wrench over the merged combinations.

    Returns
    -------
    dict
        ``verdict`` ("guaranteed", "necessary only", or "none" without a wrench) and per
        combination ``{"index", "verdict", "witness"}`` (the violating contact forces, flattened
        ``(f_1, ..., f_n)`` in newtons, and which constraint row they violate).
    """
    from .guarantee import check_guarantee

    if wrench is None:
        return {"verdict": "none", "combinations": []}
    per = []
    for r in regions:
        phys = physical_constraints(r.normals, r.slidings, options.forces.mu)
        rep = check_guarantee(r.constraints, r.A, wrench, physical=phys, tol=tol)
        witness = None
        if rep.witnesses:
            row, pre = next(iter(rep.witnesses.items()))
            witness = {"row": int(row), "forces": np.asarray(pre.forces).tolist()}
        per.append({"index": r.index, "verdict": rep.verdict, "witness": witness})
    verdicts = [p["verdict"] for p in per]
    if "necessary only" in verdicts:
        verdict = "necessary only"
    elif "guaranteed" in verdicts:
        verdict = "guaranteed"  # no admissible forces violate anything; unrealisable states cannot hold
    else:
        verdict = "unrealisable"
    return {"verdict": verdict, "combinations": per}


@dataclass(frozen=True, eq=False)
class ScheduledPoint:
    """The schedule at one critical point."""

    s: float
    pose: object
    event: str
    states: object
    regions: tuple
    merge: dict
    command_wrench: np.ndarray | None
    radius: float
    guarantee: dict = field(default_factory=dict)
    partial: dict | None = None
    note: str | None = None


def _nominal_twist(states, options: ScheduleOptions) -> np.ndarray:
    """The trajectory's twist at the critical point as the motion of the reference point, in the
    insertor frame ``[v, w]`` (per unit s)."""
    R, t = states.pose.rotation, states.twist
    if t is None:
        raise InputError("the contact states carry no nominal twist (ContactStates.twist)")
    t = np.asarray(t, dtype=float)
    v = t[:3] + np.cross(t[3:], R @ np.asarray(options.reference, dtype=float))
    return np.r_[R.T @ v, R.T @ t[3:]]


def combination_regions(states, options: ScheduleOptions = ScheduleOptions(), progress=None,
                        tol: Tolerances = DEFAULT) -> list:
    """:func:`combination_region` for every combination of one critical point's contact states
    (:class:`pipeline.contacts.ContactStates`). ``progress``: called once per combination.

    Each combination's contacts slide along the motion its contacts permit
    (:func:`pipeline.motion.state_motion`: the nominal twist projected onto the twists that keep
    them all closed), or are static; a state that permits no insertion is a seating state.

    A combination that the enumeration mapped from another by a symmetry (``image``) gets that
    one's region mapped (:func:`image_region`) when its contact data map too; otherwise, and
    for the others, the region is projected."""
    from .motion import state_motion

    regions, by_contacts = [], {}
    R = states.pose.rotation
    nominal = _nominal_twist(states, options)
    for k, combo in enumerate(states.combinations):
        cs = states.contacts_of(combo)
        points = list(states.points_of(combo))  # a face state's: its overlap's vertices at its witness
        normals = [c.normal_insertor for c in cs]
        motion = state_motion(_snap(np.asarray(points, dtype=float).reshape(-1, 3), options.point_merge), normals,
                              nominal, options.reference, options.torque_scale)
        data = (points, normals, list(motion.slidings))
        region = None
        if combo.image is not None and combo.image[0] in by_contacts:
            members, sym = combo.image
            position = {j: i for i, j in enumerate(combo.contacts)}
            order = [position[int(sym.permutation[j])] for j in members]
            region = image_region(by_contacts[members], *data, R.T @ sym.matrix @ R, order, options, index=k)
        if region is None:
            region = combination_region(*data, options, index=k, tol=tol, motion=motion)
        regions.append(region)
        by_contacts[combo.contacts] = region
        if progress is not None:
            progress()
    return regions


def blocked_states(states, regions) -> list:
    """The seating states of a critical point short of the goal: indices of the regions whose
    state permits no further insertion (:mod:`pipeline.motion`) where the trajectory still goes on
    by more than twice the perturbation box's reach along it (so that no error in the box puts
    the goal there). Such a state rests on a face ahead of the insertor before the goal (the face
    beside the opening, :mod:`pipeline.contacts.faces`): a command can hold it within ``f_max``,
    not bring the part in."""
    twist = getattr(states, "twist", None)
    if twist is None or not regions:
        return []
    v = np.asarray(twist[:3], dtype=float)
    speed = float(np.linalg.norm(v))
    if speed == 0:
        return []
    axis = np.abs(v / speed)
    pert = states.perturbation
    box = float(axis @ np.maximum(np.abs(pert.lower[:3]), np.abs(pert.upper[:3])))
    if (1.0 - states.s) * speed <= 2.0 * box:
        return []
    return [r.index for r in regions if r.motion is not None and r.motion.mode == "seating"]


def schedule_regions(states, regions, event: str = "", options: ScheduleOptions = ScheduleOptions(),
                     tol: Tolerances = DEFAULT) -> ScheduledPoint:
    """Merge, command wrench and guarantee from a critical point's combination regions.

    With ``merge="command"`` (the default) the combinations' command regions are intersected
    (:func:`merge_command_regions`), the command wrench is the smallest one at least the
    schedule's margin inside (:func:`choose_command`), and when the states conflict it covers as
    many as one wrench can, saying which it leaves out and why. Otherwise the necessary regions
    are merged as before: no command wrench is recommended when nothing is merged (no
    combinations, or only transient ones under "full-dimensional"), and a partial one when they
    conflict."""
    missing = incompleteness(getattr(states, "stats", {}))
    if options.merge == "command":
        shared = {}  # the coverable regions, predictor and judged candidates, for the weighted calls below
        merge = merge_command_regions(regions, options, tol, shared=shared)
        wrench, radius, note, outcomes = select_command(states, regions, merge, options, tol, shared=shared)
        shares = weights = None
        if wrench is not None and not all(o.ok for o in outcomes.values()) and getattr(states, "candidates", ()):
            # No candidate covers every state: weigh them by how often the robot meets them
            # (their shares of the perturbation box), merge the most frequent first, and choose
            # the candidate covering the largest share.
            from .contacts.shares import state_shares

            shares = state_shares(states, length=options.torque_scale)
            weights = {r.index: shares.shares.get(r.index, 0.0) for r in regions}
            merge = merge_command_regions(regions, options, tol, weights=weights, shared=shared)
            wrench, radius, note, outcomes = select_command(states, regions, merge, options, tol, weights=weights,
                                                            shared=shared)
        # "merged": the states whose command regions the merged region intersects; "covers": the
        # states the chosen command is predicted to move on (or hold), whichever candidate it was.
        merge["covers"] = [r.index for r in regions if wrench is not None and outcomes[r.index].ok]
        merge["uncovered"] = [r.index for r in regions if r.index not in set(merge["covers"])]
        merge["blocked"] = blocked_states(states, regions)
        if merge["blocked"] and wrench is not None:
            # The command holds a blocked state where it rests; its recovery slides it off the
            # face ahead (the command sequence, pipeline.recovery).
            from .recovery import recoveries

            merge["recoveries"] = recoveries(states, merge["blocked"], options,
                                             float(states.stats.get("resolution") or 0.0))
        if wrench is not None and regions:
            merge["outcomes"] = {r.index: outcomes[r.index].to_dict() for r in regions}
        if shares is not None:
            covered = set(merge["covers"])
            merge["shares"] = weights
            merge["share_summary"] = {**shares.to_dict(),
                                      "covered": float(sum(v for i, v in merge["shares"].items() if i in covered)),
                                      "uncovered": float(sum(v for i, v in merge["shares"].items() if i not in covered))}
        return ScheduledPoint(states.s, states.pose, event, states, tuple(regions), merge, wrench, radius,
                              qualify_guarantee(model_guarantee(wrench, regions, merge, tol), missing), None, note)
    merge = merge_regions(regions, options.merge, tol, scaling=wrench_scaling(options))
    wrench, radius = command_wrench(merge["region"], options, tol) if merge["merged"] else (None, 0.0)
    merged = [r for r in regions if r.index in set(merge["merged"])]
    partial = partial_command(merged, merge, options, tol)
    if partial is not None:
        partial["guarantee"] = qualify_guarantee(partial["guarantee"], missing)
    return ScheduledPoint(states.s, states.pose, event, states, tuple(regions), merge, wrench, radius,
                          qualify_guarantee(guarantee(wrench, merged, options, tol), missing), partial)


def merge_command_regions(regions, options: ScheduleOptions = ScheduleOptions(), tol: Tolerances = DEFAULT,
                          weights: dict | None = None, shared: dict | None = None) -> dict:
    """Intersect the combinations' command regions inside the wrench bound.

    A combination whose command region does not meet the bound cannot be held by any wrench
    the robot may command (``uncoverable``). The others are taken in order of ``weights``
    (combination index -> weight, larger first; default all equal, in the given order), each
    kept while the kept ones' regions and the bound still intersect: when they all do, the
    command covers every anticipated state; otherwise it covers those kept, and the first one
    left out conflicts with them: a smallest conflicting set (deletion filter) and the
    constraints that clash (:func:`explain_conflict`) are reported. ``shared``: a dict kept
    between calls for the same regions and options, which then decide each region's
    coverability once.

    Returns
    -------
    dict
        ``region`` (Polyhedron, physical units: the kept regions and the bound; empty when
        nothing is kept), ``merged`` (the covered indices), ``uncovered``, ``uncoverable``,
        ``conflict`` (indices or None), ``explanation`` (list of dict, or None), ``consistent``
        (= ``merged``) and ``transient`` (empty: every command region is 6-dimensional).
    """
    s = wrench_scaling(options)
    bound = unscale_region(_bound(options), 1.0 / s)
    local = {r.index: unscale_region(r.command, 1.0 / s) for r in regions if r.command is not None}
    known = {} if shared is None else shared.setdefault("coverable", {})  # index -> a point inside with the bound
    coverable, uncoverable, found = [], [], []
    for r in regions:
        if r.index not in known:
            here = local.get(r.index)
            if here is None or here.empty:
                known[r.index] = None
            else:
                # A point found inside an earlier region and the bound (the programs' maximisers of
                # the least slack) often lies in this one too: then it meets the bound, no program.
                p = next((q for q in found[-8:] if here.holds_at(q, tol)), None)
                if p is None:
                    p = intersect_regions([here, bound]).witness(tol)
                    if p is not None:
                        found.append(p)
                known[r.index] = p
        if known[r.index] is not None:
            coverable.append(r)
        else:
            uncoverable.append(r.index)
    w = weights or {}
    order = sorted(coverable, key=lambda r: -w.get(r.index, 1.0))
    kept, first = _greedy_consistent(order, local, tol, within=bound)
    out = {"merged": [r.index for r in kept], "uncovered": [r.index for r in coverable if r not in kept],
           "uncoverable": uncoverable, "conflict": None, "explanation": None, "transient": []}
    out["consistent"] = list(out["merged"])
    if kept:
        # The rows stacked (no redundancy programs: on the nearly degenerate stacks of many
        # states they took minutes); the set is the same. What each row asks is kept beside it,
        # for the command's margin (force rows) and the explanations.
        stacked = intersect_regions([local[r.index] for r in kept] + [bound])
        kinds = [kind for r in kept for _, kind in r.command_labels] + ["bound"] * bound.normals.shape[0]
        out["region"] = unscale_region(stacked, s)
        out["row_kinds"] = kinds if len(kinds) == stacked.normals.shape[0] else None
    else:
        out["region"] = Polyhedron.empty_set(6)
        out["row_kinds"] = None
    if first is not None:
        conflict = list(first)
        for r in first[:-1]:
            rest = [q for q in conflict if q is not r]
            if intersect_regions([local[q.index] for q in rest] + [bound]).is_empty(tol):
                conflict = rest
        out["conflict"] = [r.index for r in conflict]
        out["explanation"] = explain_conflict(conflict, local, bound)
    return out


def _deduplicated(region: Polyhedron) -> Polyhedron:
    """The same set without repeated rows (rows unit; equal to 1e-12)."""
    if region.empty or region.normals.shape[0] < 2:
        return region
    key = np.round(np.hstack([region.normals, region.offsets[:, None]]), 12)
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    return Polyhedron.trusted(region.normals[first], region.offsets[first], region.eq_normals, region.eq_offsets)


def explain_conflict(conflict, local: dict, bound: Polyhedron) -> list:
    """The constraints that clash in a conflicting set of command regions: the rows with a
    positive multiplier in the program that finds the smallest uniform violation of all of
    them (within the bound). Returns a list of ``{"combination", "contact", "kind",
    "mode"}`` (contact -1 and kind "backwards" for the rows on the motion itself)."""
    from .lp import solve_lp

    rows, rhs, owner = [], [], []
    for r in conflict:
        reg = local[r.index]
        rows.append(reg.normals)
        rhs.append(reg.offsets)
        owner += [(r.index, k) for k in range(reg.normals.shape[0])]
    N, d = np.vstack(rows), np.concatenate(rhs)
    m = N.shape[0]
    A = np.vstack([np.hstack([N, -np.ones((m, 1))]), np.hstack([bound.normals, np.zeros((bound.normals.shape[0], 1))])])
    b = np.concatenate([d, bound.offsets])
    res = solve_lp(np.r_[np.zeros(6), 1.0], A, b, backend="scipy")
    if not res.optimal or res.ineq_duals is None:
        return []
    y = np.abs(res.ineq_duals[:m])
    out, seen = [], set()
    labels = {r.index: r.command_labels for r in conflict}
    modes = {r.index: (r.motion.mode if r.motion is not None else None) for r in conflict}
    for i in np.flatnonzero(y > 1e-9 * max(1.0, float(y.max()))):
        idx, k = owner[i]
        lab = labels[idx][k] if k < len(labels[idx]) else (-1, "?")
        key = (idx, lab)
        if key not in seen:
            seen.add(key)
            out.append({"combination": int(idx), "contact": int(lab[0]), "kind": lab[1], "mode": modes[idx]})
    return out


def command_candidates(states, regions, merge: dict, options: ScheduleOptions = ScheduleOptions(),
                       tol: Tolerances = DEFAULT, weights: dict | None = None) -> list:
    """:func:`select_command`'s candidates, as ``(wrench (6,), robustness, note, preference)``
    (preference 0: the merged region's, 1: a state's own, 2: a push)."""
    nominal = _nominal_twist(states, options)
    candidates = []  # (wrench, robustness, note, preference)
    if merge["merged"] and not merge["region"].empty:
        w, rob, note = choose_command(merge["region"], options, nominal, tol, merge.get("row_kinds"))
        if w is not None:
            candidates.append((w, rob, note, 0))
    s = wrench_scaling(options)
    bound = unscale_region(_bound(options), 1.0 / s)
    w_of = weights or {}
    ranked = sorted((r for r in regions if r.command is not None and not r.command.empty),
                    key=lambda r: (-w_of.get(r.index, 0.0), r.motion.mode != "seating", -len(r.points), r.index))
    for r in ranked[:CANDIDATE_STATES]:
        region = unscale_region(intersect_regions([unscale_region(r.command, 1.0 / s), bound]), s)
        if region.empty:
            continue
        kinds = [kind for _, kind in r.command_labels] + ["bound"] * bound.normals.shape[0]
        w, rob, note = choose_command(region, options, nominal, tol, kinds)
        if w is not None:
            candidates.append((w, 0.0, None, 1))
    v = nominal[:3] / np.linalg.norm(nominal[:3]) if np.linalg.norm(nominal[:3]) > 0 else np.zeros(3)
    forces = [options.nominal_force] if options.nominal_force else [1.0, 2.0, 5.0, 10.0, 20.0, 40.0]
    # The bound is a limit on every candidate, pushes included (a push along a tilted axis has
    # components of its size at most).
    forces = [f for f in forces if f <= options.force_bound] or [options.force_bound]
    for force in forces:
        candidates.append((np.r_[force * v, np.zeros(3)], 0.0, None, 2))
    return candidates


def select_command(states, regions, merge: dict, options: ScheduleOptions = ScheduleOptions(),
                   tol: Tolerances = DEFAULT, weights: dict | None = None, shared: dict | None = None):
    """The command wrench of a critical point under the ``"command"`` merge.

    Candidates: the smallest wrench with the schedule's margin inside the merged command
    region (every state it covers held as it is), the same inside each seating state's command
    region and the largest states', and plain pushes along the insertion direction (1, 2, 5, 10,
    20 and 40 N, those within ``force_bound``; or ``nominal_force``). Each is judged on every anticipated state by the admittance
    model, contacts allowed to release (:class:`pipeline.motion.StatePredictor`); the candidate
    under which most states progress (seating ones: are held) within ``f_max`` is chosen; among
    equals, the one whose worst covered prediction is furthest from failing (up to the
    schedule's margin: :attr:`pipeline.motion.Outcome.margin`), then the smallest. The
    robustness returned is that worst margin. With ``weights`` (combination index -> its share
    of the perturbation box, :mod:`pipeline.contacts.shares`), the largest covered share comes
    first, then the count. A candidate is dropped once it fails more states (or a larger share)
    than the best so far: it could not be chosen. ``shared``: a dict kept between calls for the
    same point and options (``schedule_regions`` calls this again with weights): the predictor
    and each fully judged candidate's outcomes, reused rather than judged again.

    Returns
    -------
    (wrench (6,) or None, robustness (N), note or None, dict of combination index -> Outcome)
    """
    from .motion import StatePredictor

    nominal = _nominal_twist(states, options)
    if not regions:
        # Nothing distinct to hold or to steer: the insertor passes this point touching no
        # contact state the model resolves (all are degenerate, or none is reachable).
        v = nominal[:3] / np.linalg.norm(nominal[:3]) if np.linalg.norm(nominal[:3]) > 0 else np.zeros(3)
        force = options.nominal_force or 10.0
        return (np.r_[force * v, np.zeros(3)], 0.0,
                f"no contact state above the resolution here: a plain push of {force:g} N along the insertion", {})
    f = options.forces
    shared = {} if shared is None else shared
    predictor = shared.get("predictor")
    if predictor is None:
        predictor = shared["predictor"] = StatePredictor(nominal, options.reference, options.torque_scale, mu=f.mu,
                                                         f_min=f.f_min, f_max=f.f_max, slip_angle=options.slip_angle)
    memo = shared.setdefault("outcomes", {})  # wrench bytes -> outcomes of every state
    data = {}
    for r, combo in zip(regions, states.combinations):
        cs = states.contacts_of(combo)
        data[r.index] = (combo.contacts, list(states.points_of(combo)), [c.normal_insertor for c in cs])
    candidates = command_candidates(states, regions, merge, options, tol, weights)
    s = wrench_scaling(options)
    best = None
    want = options.robustness
    # The merged region's candidate, then the pushes, then the states' own (the order most
    # likely to meet the winner early). A candidate is dropped as soon as the states it fails
    # are more than the best one's (with weights: weigh more), since it can then not be chosen.
    floor = None  # the best candidate's failures (or their weight)
    for w, rob, note, pref in sorted(candidates, key=lambda c: (0, 2, 1)[c[3]]):
        known = memo.get(np.asarray(w, dtype=float).tobytes())
        outcomes, failed = {}, 0.0
        for i in data:
            o = outcomes[i] = known[i] if known is not None else predictor.outcome(*data[i], w)
            if not o.ok:
                failed += weights.get(i, 0.0) if weights else 1.0
                if floor is not None and failed > floor + (1e-12 if weights else 0.0):
                    break
        else:
            memo[np.asarray(w, dtype=float).tobytes()] = outcomes
        if len(outcomes) < len(data):
            continue
        covered = [o for o in outcomes.values() if o.ok]
        worst = min((o.margin for o in covered), default=0.0)
        # Most states covered; then a prediction at least the margin away from failing in each of
        # them (up to the margin asked); then the smallest wrench.
        share = sum(weights.get(i, 0.0) for i, o in outcomes.items() if o.ok) if weights else 0.0
        key = (-share, -len(covered), -min(worst, want), float(np.linalg.norm(s * w)), pref)
        if best is None or key < best[0]:
            best = (key, w, min(worst, rob) if pref == 0 else worst, note, outcomes)
            floor = failed
    _, w, rob, note, outcomes = best
    if not any(o.ok for o in outcomes.values()):
        return None, 0.0, "no candidate wrench makes any anticipated state progress (or hold) within f_max", outcomes
    return w, rob, note, outcomes


CANDIDATE_STATES = 8
"""How many states' own command regions give candidate commands in :func:`select_command`
(seating states first, then those with the most contacts)."""


MARGIN_KINDS = ("breaking", "excess", "sticking", "sliding")
"""The rows of a command region that the command keeps its margin from (forces, and sliding
forward); the others (the slip angle, not moving backwards, the wrench bound) bound where the
model holds, and the command may come as close to them as it needs."""


def choose_command(region: Polyhedron, options: ScheduleOptions, nominal_twist=None, tol: Tolerances = DEFAULT,
                   row_kinds=None):
    """The command wrench inside ``region`` (physical units, the bound included): the smallest
    one (Euclidean in ``(F, M / l)``) at least ``options.robustness`` inside every facet whose
    kind (``row_kinds``, one per inequality row; default all) is in :data:`MARGIN_KINDS`, or,
    with ``options.nominal_wrench`` or ``options.nominal_force`` (along the direction of
    ``nominal_twist``'s translation, insertor frame), the closest one to it.

    Returns
    -------
    (wrench (6,) or None, margin (N), note or None)
        The margin achieved; when the region is thinner than the asked margin, half its
        inscribed radius, and a note saying so.
    """
    from .lp import solve_lp, solve_qp

    if region.empty:
        return None, 0.0, "the merged region is empty"
    s = wrench_scaling(options)
    loc = unscale_region(region, 1.0 / s)
    N, d = loc.normals, loc.offsets
    E, e = loc.eq_normals, loc.eq_offsets
    if E.shape[0]:
        N = np.vstack([N, E, -E])
        d = np.concatenate([d, e, -e])
        norms = np.linalg.norm(N, axis=1)
        N, d = N / norms[:, None], d / norms
    u0 = np.zeros(6)
    if options.nominal_wrench is not None:
        u0 = s * np.asarray(options.nominal_wrench, dtype=float)
    elif options.nominal_force is not None and nominal_twist is not None:
        v = np.asarray(nominal_twist, dtype=float)[:3]
        if np.linalg.norm(v) > 0:
            u0 = np.r_[options.nominal_force * v / np.linalg.norm(v), np.zeros(3)]
    want = options.robustness
    note = None
    ineq = N.shape[0] - 2 * E.shape[0]
    keep = np.ones(ineq) if row_kinds is None or len(row_kinds) != ineq else \
        np.array([1.0 if k in MARGIN_KINDS else 0.0 for k in row_kinds])
    which = np.concatenate([keep, np.zeros(2 * E.shape[0])])

    def closest(offsets):
        """The point of ``{N w <= offsets}`` closest to u0 (HiGHS's QP; where it ends with a solve
        error, SLSQP from the region's Chebyshev centre)."""
        try:
            return solve_qp(np.full(6, 2.0), -2.0 * u0, N, offsets)
        except BackendError:
            return _closest_by_slsqp(N, offsets, u0)

    res = closest(d - want * which)
    if not res.optimal:
        # Thinner than the margin: half the largest margin that fits instead.
        A = np.hstack([N, which[:, None]])
        lp = solve_lp(np.r_[np.zeros(6), -1.0], A, d, bounds=[(None, None)] * 6 + [(0.0, None)])
        radius = float(lp.x[6]) if lp.optimal else 0.0
        want = 0.5 * radius
        note = (f"the merged region is thinner than the margin asked ({options.robustness:.3g} N): the command is "
                f"{want:.3g} N inside it, half the largest margin that fits")
        res = closest(d - want * which)
        if not res.optimal:
            return None, 0.0, "no wrench inside the merged region was found"
    return res.x / s, float(want), note


def _closest_by_slsqp(N: np.ndarray, offsets: np.ndarray, u0: np.ndarray):
    """``argmin |w - u0|^2`` subject to ``N w <= offsets`` (scaled wrench space) by scipy's SLSQP,
    started at the region's Chebyshev centre: the fallback of :func:`choose_command` where HiGHS's
    QP solver ends with a solve error (met on a chamfered round peg in a hole off its block's
    centre). An LPResult: ``infeasible`` when the region is empty; when SLSQP's answer leaves the
    region by more than 1e-9 of its scale, the centre itself (inside it, though not the closest).
    The centre is one LP with the radius capped (:meth:`Polyhedron.chebyshev_center` refuses
    unbounded sets and first canonicalises the region, the step most likely to fail again on a
    region HiGHS could not solve)."""
    from scipy.optimize import minimize

    from .lp import LPResult, solve_lp

    norms = np.linalg.norm(N, axis=1)
    A = np.hstack([N, norms[:, None]])
    cap = max(1.0, float(np.abs(offsets).max()))  # the radius's bound, for an unbounded region
    lp = solve_lp(np.r_[np.zeros(6), -1.0], A, offsets, bounds=[(None, None)] * 6 + [(0.0, cap)])
    if not lp.optimal:
        return LPResult("infeasible", None, np.inf)
    out = minimize(lambda w: float((w - u0) @ (w - u0)), lp.x[:6], jac=lambda w: 2.0 * (w - u0), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda w: offsets - N @ w, "jac": lambda w: -N}],
                   options={"maxiter": 500, "ftol": 1e-14})
    w = np.asarray(out.x, dtype=float)
    scale = max(1.0, float(np.abs(offsets).max()), float(np.abs(u0).max()))
    if float((N @ w - offsets).max()) > 1e-9 * scale:
        w = lp.x[:6]  # SLSQP left the region: the centre, inside it, is still a command
    return LPResult("optimal", w, float((w - u0) @ (w - u0)))


def model_guarantee(wrench, regions, merge: dict, tol: Tolerances = DEFAULT) -> dict:
    """What the command of the ``"command"`` merge promises, per combination: ``predicted`` when
    the admittance model has the state progress (or hold) within ``f_max`` under it, with the
    contacts it keeps closed; ``not covered`` with the reason otherwise; and whether the
    wrench satisfies the paper's necessary conditions (it lies in the combination's projected
    region, for the contacts kept: ``necessary``). The point's verdict: ``predicted`` when
    every anticipated state is, ``partly predicted`` when some are, ``none`` without a wrench.
    A prediction is of the model, not a proof about the physical parts: ``pipeline simulate``
    checks it."""
    if wrench is None:
        return {"verdict": "none", "model": "admittance", "combinations": []}
    outcomes = merge.get("outcomes", {})
    blocked = set(merge.get("blocked", []))
    per = []
    for r in regions:
        o = outcomes.get(r.index)
        ok = o is not None and o["ok"]
        inside = bool(r.region.holds_at(np.asarray(wrench, dtype=float), tol)) if not r.region.empty else False
        per.append({"index": r.index, "verdict": "predicted" if ok else "not covered",
                    "reason": None if o is None else o["reason"], "necessary": inside,
                    "blocked": r.index in blocked})
    n_ok = sum(p["verdict"] == "predicted" for p in per)
    if not per:
        verdict = "no anticipated state"
    else:
        verdict = "predicted" if n_ok == len(per) else ("partly predicted" if n_ok else "none")
    # A blocked state is held where it rests, short of the goal (blocked_states): predicted as
    # far as a command can act on it, and counted apart so that nobody reads it as inserted.
    return {"verdict": verdict, "model": "admittance", "combinations": per, "blocked": len(blocked)}


def incompleteness(stats: dict) -> str | None:
    """Why a critical point's combinations may not be all the possible ones (None when the
    enumeration was complete): it stopped at its time limit, or some sets reached the node
    limit undecided (``pipeline.contacts.enumerate_combinations``), or the time limit stopped
    the refinement of failed witnesses, or a face pair's face states were not all found
    (``pipeline.contacts.coplanar``: its time limit or pool limit)."""
    if not stats.get("complete", True):
        return f"the contact-state enumeration stopped early ({stats.get('stopped')})"
    if stats.get("undecided"):
        return f"{stats['undecided']} sets reached the search's node limit undecided"
    if stats.get("unrefined"):
        return (f"the time limit was spent before {stats['unrefined']} witnesses that failed the exact check "
                f"were found again (contacts.resolution.refine_witness): they are dropped unchecked")
    stopped = [f for f in (stats.get("coplanar") or {}).get("faces", ()) if not f.get("complete", True)]
    if stopped:
        return (f"the face states of {len(stopped)} face pair(s) were not all found ({stopped[0].get('stopped')})")
    return None


def qualify_guarantee(report: dict, missing: str | None) -> dict:
    """The guarantee of :func:`guarantee` when combinations may be missing (``missing``, from
    :func:`incompleteness`).

    The check covers the combinations found only. A wrench in their merged region is still
    necessary for them, but a missing combination's constraints were never checked, so the
    verdict "guaranteed" becomes "necessary only". ``incomplete`` records the reason (None when
    nothing is missing)."""
    out = dict(report, incomplete=missing)
    if missing and out["verdict"] == "guaranteed":
        out["verdict"] = "necessary only"
    if missing and out["verdict"] == "predicted":
        out["verdict"] = "partly predicted"  # states may be missing: their outcome is unknown
    return out


def partial_command(merged, merge: dict, options: ScheduleOptions = ScheduleOptions(),
                    tol: Tolerances = DEFAULT) -> dict | None:
    """When the merged region is empty: a command wrench for as many merged combinations as
    one wrench inside the wrench bound can hold.

    No wrench holds every anticipated combination then. The combinations are taken greedily in
    order, each kept when the regions kept so far, that one and the wrench bound still
    intersect (so the subset is maximal, not necessarily largest; ``merge["consistent"]``
    ignores the bound, and its wrenches can lie far outside it). Returns None when the merged
    region is not empty or no merged region meets the bound; else ``{"covers", "uncovered",
    "region", "command_wrench" ((6,) or None), "robustness", "guarantee"}``, the guarantee over
    the covered combinations only.
    """
    if not merge["region"].empty or not merged:
        return None
    s = wrench_scaling(options)
    bound = unscale_region(_bound(options), 1.0 / s)
    local = _dimensionless(merged, s)
    covered, _ = _greedy_consistent(merged, local, tol, within=bound)
    if not covered:
        return None
    covers = {r.index for r in covered}
    region = unscale_region(canonical_or_stacked(intersect_regions([local[r.index] for r in covered]), tol), s)
    wrench, radius = command_wrench(region, options, tol)
    return {"covers": sorted(covers), "uncovered": [r.index for r in merged if r.index not in covers],
            "region": region, "command_wrench": wrench, "robustness": radius,
            "guarantee": guarantee(wrench, covered, options, tol)}


def schedule_point(states, event: str = "", options: ScheduleOptions = ScheduleOptions(), progress=None,
                   tol: Tolerances = DEFAULT) -> ScheduledPoint:
    """Regions, merge, command wrench and guarantee for one critical point's contact states."""
    return schedule_regions(states, combination_regions(states, options, progress, tol), event, options, tol)


def schedule_along(insertor, container, trajectory, points, perturbation, *, options: ScheduleOptions = ScheduleOptions(),
                   contacts: dict | None = None, insertor_features=None, container_features=None, workers: int = 1,
                   progress=None, finish=None, tol: Tolerances = DEFAULT) -> list:
    """Contact states and :func:`schedule_point` for every critical point, in ``workers``
    processes.

    The critical points are independent, so with ``workers > 1`` (and more than one point) they
    are shared among that many forked processes (``pipeline run`` uses two per core: the
    points' costs differ, and running them all at once balances the cores), each computing
    whole points; the results are the serial ones (a test compares them). Except on
    Linux, or with one worker, everything runs in this process. Forking
    copies this process as it is: its only threads should be ones that survive a fork, like
    OpenBLAS's (numpy's and scipy's pools re-form in the child). The project's HiGHS solvers run
    with one thread and start none; a caller that has run HiGHS with several threads in this
    process should pass ``workers=1``.

    Parameters
    ----------
    insertor, container : Part
        The parts (the container without its clearance: ``contacts["clearance"]`` widens it).
    trajectory : Trajectory
    points : sequence of CriticalPoint
    perturbation : Perturbation
    options : ScheduleOptions
    contacts : dict, optional
        Keyword arguments of :func:`pipeline.contacts.contact_states_along` (``clearance``,
        ``max_size``, ``maximise``, ``time_limit``, ...).
    insertor_features, container_features : Features, optional
    workers : int
        Processes, at least 1 (default 1: serial).
    progress : callable, optional
        Called as ``progress("combination")`` after each combination's region and
        ``progress("point", k, scheduled)`` when point ``k`` is done, with its ScheduledPoint
        (from this process in both cases, so it may start on a finished point's output while
        the workers go on); with ``finish``, as ``progress("point", k, scheduled, finished)``.
    finish : callable, optional
        Called as ``finish(k, scheduled)`` in the process that computed point ``k`` (a worker,
        or this one), its result passed on to ``progress``: the work a point's output needs
        next (``pipeline run`` makes the point's entry of schedule.json and its section of the
        report there, in parallel, instead of in this process after the last point). With
        workers it runs in a forked copy of this process (inherited, not pickled; what it
        changes there is not seen here) and its result must pickle.

    Returns
    -------
    list of ScheduledPoint, in the order of ``points``
    """
    import multiprocessing

    from .parts import extract_features

    if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise InputError(f"workers must be a positive integer; got {workers!r}")
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    options = options.for_insertor(insertor)
    job = dict(insertor=insertor, container=container, trajectory=trajectory, points=list(points),
               perturbation=perturbation, options=options, contacts=dict(contacts or {}), fi=fi, fc=fc, tol=tol,
               finish=finish)
    workers = min(workers, len(job["points"]))
    # Forking only on Linux: macOS offers fork, but its system libraries are not safe to fork
    # (Python itself spawns there by default), and spawning re-imports everything per worker.
    if workers <= 1 or not can_fork():
        out = []
        for k in range(len(job["points"])):
            out.append(_schedule_one(job, k, None if progress is None else (lambda: progress("combination"))))
            extra = () if finish is None else (finish(k, out[-1]),)
            if progress is not None:
                progress("point", k, out[-1], *extra)
        return out
    from concurrent.futures import FIRST_COMPLETED, wait

    _preload()
    ctx = multiprocessing.get_context("fork")
    queue = ctx.SimpleQueue() if progress is not None else None
    global _ALONG
    _ALONG = (job, queue)  # forked workers inherit it: nothing is pickled on the way in
    try:
        with worker_pool(workers) as pool:
            futures = {pool.submit(_schedule_forked, k): k for k in range(len(job["points"]))}
            pending, results = set(futures), {}
            while pending:
                done, pending = wait(pending, timeout=0.05, return_when=FIRST_COMPLETED)
                while queue is not None and not queue.empty():
                    queue.get()
                    progress("combination")
                for f in done:
                    results[futures[f]], extra = f.result()
                    if progress is not None:
                        progress("point", futures[f], results[futures[f]], *extra)
    finally:
        _ALONG = None
    return [results[k] for k in range(len(job["points"]))]


_ALONG = None  # (job, progress queue) of the schedule_along call whose workers are being forked


def _preload() -> None:
    """Import here what every worker would import on its first point, so that the forked
    workers inherit it instead of each importing it again (highspy alone takes about 0.1 s).
    Importing starts no solver and no thread."""
    import importlib

    for name in (f"{__package__}.contacts", f"{__package__}.motion", f"{__package__}.realisation", "highspy", "cdd"):
        try:
            importlib.import_module(name)
        except ImportError:  # said with its remedy where it is used
            pass


def _schedule_one(job, k, combination_done=None):
    from .contacts import contact_states_along

    c = job["contacts"]
    states = contact_states_along(job["insertor"], job["container"], job["trajectory"], [job["points"][k]],
                                  job["perturbation"], insertor_features=job["fi"], container_features=job["fc"],
                                  tol=job["tol"], **c)[0]
    return schedule_point(states, job["points"][k].event, job["options"], progress=combination_done, tol=job["tol"])


def _schedule_forked(k):
    """Point ``k`` in a forked worker: its ScheduledPoint and ``(finish's result,)`` (or ``()``)."""
    job, queue = _ALONG
    scheduled = _schedule_one(job, k, None if queue is None else (lambda: queue.put(1)))
    return scheduled, (() if job["finish"] is None else (job["finish"](k, scheduled),))


def _partial_dict(partial):
    if partial is None:
        return None
    w = partial["command_wrench"]
    return {"covers": partial["covers"], "uncovered": partial["uncovered"],
            "command_wrench": None if w is None else np.asarray(w).tolist(), "robustness": partial["robustness"],
            "guarantee": partial["guarantee"], "region": partial["region"].to_dict()}


def schedule_to_dict(points, *, config: str = "", options: ScheduleOptions = ScheduleOptions(),
                     parts: dict | None = None, point_dicts=None) -> dict:
    """The documented, versioned JSON form (see docs/schedule.md). ``parts``: what the schedule
    was computed for (:func:`pipeline.config.part_fingerprints`), so that a later stage can check
    that it is given the same parts. ``point_dicts``: the points' entries already made by
    :func:`point_to_dict` (one per point, in order), used instead of making them again (a
    seated point of hundreds of states takes a tenth of a second)."""
    out = {
        "schema": "pipeline.schedule", "version": SCHEMA_VERSION, "config": config, "parts": parts,
        "conventions": {"wrench": "[Fx, Fy, Fz, Mx, My, Mz] in newtons and newton metres",
                        "frame": "insertor frame; torques about 'reference'", "reference": list(options.reference),
                        "pose": "insertor2container: x_container = R x_insertor + p (metres)",
                        "region": "normals . w <= offsets and eq_normals . w == eq_offsets"},
        "options": {"mu": options.forces.mu, "f_min": options.forces.f_min, "f_max": options.forces.f_max,
                    "lateral_mu": options.forces.lateral_mu, "merge": options.merge,
                    "torque_scale": options.torque_scale, "force_bound": options.force_bound,
                    "torque_bound": options.torque_bound, "margin": options.robustness,
                    "nominal_force": options.nominal_force, "nominal_wrench": options.nominal_wrench,
                    "slip_angle": options.slip_angle, "clearance": options.clearance,
                    "insertor_radius": options.insertor_radius},
        "critical_points": [],
    }
    if point_dicts is not None and len(point_dicts) != len(points):
        raise ValueError(f"point_dicts: {len(point_dicts)} entries for {len(points)} points")
    out["critical_points"] = list(point_dicts) if point_dicts is not None else [point_to_dict(p) for p in points]
    return out


def _sequence(command, merge: dict):
    """The point's command sequence (docs/schedule.md, 2.5): the command, and per blocked state
    with a recovery the step that applies it when the insertor stalls with that state's
    signature (its slide, or its level where it has no slide); None when there is no recovery."""
    from .recovery import sequenced

    recs = [r for r in merge.get("recoveries", ()) if sequenced(r)]
    if command is None or not recs:
        return None
    steps = [{"step": "command", "wrench": np.asarray(command, dtype=float).tolist(),
              "until": "the goal, or a stall (no progress along the insertion)"}]
    for r in recs:
        # Without a slide (the error within the resolution: nothing to slide back) the level is
        # the state's first step.
        keyed = {"when": "stalled, the reaction wrench along this state's signature",
                 "signature": r.signature.tolist()}
        first = {} if r.wrench is not None else keyed
        if r.wrench is not None:
            steps.append({"step": "recovery", "combination": int(r.combination), **keyed,
                          "wrench": np.asarray(r.wrench, dtype=float).tolist(),
                          "until": "the reaction leaves this signature (the state's contacts have left their faces)",
                          "limit": {"distance": float(r.distance),
                                    "then": "level: still on the face after sliding back by the error this state's "
                                            "witness has, the error is not that one (the centring searches for the "
                                            "opening)" if r.centre is not None else
                                            "stop: still on the face after sliding back by the error this state's "
                                            "witness has, the error is not that one (a search is needed)"},
                          "then": "level" if r.level is not None else "command"})
        if r.level is not None:
            steps.append({"step": "level", "combination": int(r.combination), **first,
                          "wrench": list(r.level["wrench"]),
                          "stiffness": float(r.level["stiffness"]),
                          "hold": "the nominal orientation, with this rotational stiffness (N m / rad) about "
                                  "the reference point, compliant in translation",
                          "until": f"within {r.level['tilt']:.3g} rad of the nominal orientation, and advanced "
                                   f"along the insertion",
                          "then": "centre, if it ends without advancing; else command, and centre if that "
                                  "stalls" if r.centre is not None else "command"})
        if r.centre is not None:
            steps.append({"step": "centre", "combination": int(r.combination), "wrench": list(r.centre["wrench"]),
                          "drive": float(r.centre["drive"]), "stiffness": float(r.centre["stiffness"]),
                          "axes": [list(a) for a in r.centre["axes"]], "first_step": float(r.centre["step"]),
                          "band": float(r.centre["band"]),
                          "when": "the level ends without advancing, or the command after it stalls (resting "
                                  "on the face beside the opening)",
                          "hold": "the nominal orientation, with this rotational stiffness (N m / rad), and the "
                                  "press",
                          "direction": "read where it rests (the wrist sensor's moment over its force, the "
                                       "orientation held) under the press alone, then drive across the insertion "
                                       "away from it along each axis by that axis's step; an axis whose direction "
                                       "reverses halves its step, one whose reading is within the band of the "
                                       "reference point keeps its direction",
                          "until": "advanced along the insertion (dropped into the opening)",
                          "limit": {"distance": float(r.centre["limit"]), "floor": float(r.centre["floor"]),
                                    "then": "stop: no opening within the box's reach (a lateral travel of the "
                                            "distance, or every step below the floor)"},
                          "searches": int(r.centre.get("searches", 1)),
                          "then": "command, and search again from where it stalls if that stalls (at most "
                                  "'searches' searches in all)" if r.centre.get("searches", 1) > 1 else "command"})
    return steps


def point_to_dict(p) -> dict:
    """A ScheduledPoint's entry of ``critical_points`` in the JSON form (docs/schedule.md)."""
    combos = []
    for r, combo in zip(p.regions, p.states.combinations):
        cs = p.states.contacts_of(combo)
        contacts = []
        for c, m, x in zip(cs, r.slidings, p.states.points_of(combo)):
            d = c.to_dict()
            d["point"] = np.asarray(x, dtype=float).tolist()  # a face state's: at its witness
            d["sliding_direction"] = None if m is None else np.asarray(m, dtype=float).tolist()
            contacts.append(d)
        entry = {"index": r.index, "type": p.states.signature(combo), "contacts": contacts,
                 "witness": combo.witness.tolist(), "margin": combo.margin,
                 "exact_margin": getattr(combo, "exact_margin", None), "dim": r.dim, "region": r.region.to_dict()}
        if r.motion is not None:
            entry.update(mode=r.motion.mode, motion=r.motion.to_dict(),
                         command_region=None if r.command is None else r.command.to_dict(),
                         command_labels=[list(x) for x in r.command_labels])
        outcome = p.merge.get("outcomes", {}).get(r.index)
        if outcome is not None:
            entry["command_outcome"] = outcome
        entry["share"] = p.merge["shares"].get(r.index) if "shares" in p.merge else None
        combos.append(entry)
    m = p.merge
    stats = p.states.stats
    return {
        "s": p.s, "pose": p.pose.to_dict(), "event": p.event,
        "twist": None if p.states.twist is None else np.asarray(p.states.twist).tolist(),
        "perturbation": p.states.perturbation.to_dict(),
        "resolution": {"resolution": stats.get("resolution"), "linearisation_error": stats.get("linearisation_error"),
                       "geometric_tolerance": stats.get("geometric_tolerance")},
        "degenerate": {"count": stats.get("degenerate", 0), "unrealised": len(stats.get("unrealised", [])),
                       "sets": stats.get("degenerate_sets", [])[:50], "unrealised_sets": stats.get("unrealised", [])[:50]},
        "combinations": combos,
        "merged": m["merged"], "covers": m.get("covers", m["merged"]), "uncovered": m.get("uncovered", []),
        "uncoverable": m.get("uncoverable", []), "blocked": m.get("blocked", []),
        "recoveries": [r.to_dict() for r in m.get("recoveries", ())],
        "sequence": _sequence(p.command_wrench, m), "transient": m["transient"],
        "conflict": m["conflict"],
        "explanation": m.get("explanation"), "consistent": m["consistent"], "region": m["region"].to_dict(),
        "command_wrench": None if p.command_wrench is None else np.asarray(p.command_wrench).tolist(),
        "command_note": p.note, "robustness": p.radius, "guarantee": p.guarantee,
        "shares": m.get("share_summary"),
        "partial": _partial_dict(p.partial),
        "contact_stats": {k: v for k, v in stats.items() if k not in ("undecided_sets", "degenerate_sets",
                                                                      "unrealised")},
        "reason": p.states.reason,
    }
