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
from .projection import project
from .statics import quasi_statics_matrix
from .tolerances import DEFAULT, Tolerances

__all__ = ["SCHEMA_VERSION", "ScheduleOptions", "CombinationRegion", "ScheduledPoint", "combination_region",
           "wrench_scaling", "unscale_region", "intersect_regions",
           "physical_constraints", "merge_regions", "command_wrench", "guarantee", "combination_regions",
           "schedule_regions", "incompleteness", "qualify_guarantee", "schedule_point", "schedule_along",
           "partial_command", "canonical_or_stacked", "image_region", "schedule_to_dict"]

SCHEMA_VERSION = "1.3"


@dataclass(frozen=True)
class ScheduleOptions:
    """Options of the wrench schedule.

    Attributes
    ----------
    forces : ForceParameters
    reference : (3,) tuple
        Point the torques are taken about, insertor frame, metres (default the origin; set it to
        the compliance centre to command wrenches there).
    merge : {"full-dimensional", "all"}
    torque_scale : float
        Characteristic length l, metres, of the metric ``|F|^2 + |M|^2 / l^2`` (default 0.01).
    force_bound, torque_bound : float
        The commanded wrench stays within ``|F_i| <= force_bound`` (N) and ``|M_i| <=
        torque_bound`` (N m); defaults 100 N and 1 N m.
    point_merge : float
        Contact points of one combination closer than this (metres, default 1e-6) are one point.
    nominal_wrench : (6,) tuple or None
        When given, the command wrench is the one closest to it (L1 distance in the scaled
        coordinates ``(F, M / l)``) among the wrenches at least ``nominal_margin`` (same metric,
        Euclidean) inside the region, instead of the Chebyshev centre.
    nominal_margin : float
    """

    forces: ForceParameters = ForceParameters()
    reference: tuple = (0.0, 0.0, 0.0)
    merge: str = "full-dimensional"
    torque_scale: float = 0.01
    force_bound: float = 100.0
    torque_bound: float = 1.0
    point_merge: float = 1e-6
    nominal_wrench: tuple | None = None
    nominal_margin: float = 0.0

    def __post_init__(self):
        if self.nominal_wrench is not None:
            object.__setattr__(self, "nominal_wrench",
                               tuple(check_vector(self.nominal_wrench, "nominal_wrench", size=6).tolist()))
        if not (isinstance(self.nominal_margin, (int, float)) and np.isfinite(self.nominal_margin)
                and self.nominal_margin >= 0):
            raise InputError(f"nominal_margin must be a nonnegative number; got {self.nominal_margin!r}")
        if self.merge not in ("full-dimensional", "all"):
            raise InputError(f"merge must be 'full-dimensional' or 'all'; got {self.merge!r}")
        for name in ("torque_scale", "force_bound", "torque_bound"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number; got {v!r}")
        object.__setattr__(self, "reference", tuple(check_vector(self.reference, "reference", size=3).tolist()))


@dataclass(frozen=True, eq=False)
class CombinationRegion:
    """One combination's contact data (insertor frame) and its wrench region."""

    index: int
    points: np.ndarray
    normals: np.ndarray
    slidings: tuple
    constraints: Polyhedron
    A: np.ndarray
    region: Polyhedron

    @property
    def dim(self) -> int:
        """Dimension of the region's affine hull (6 minus its independent equalities)."""
        return 6 - int(np.linalg.matrix_rank(self.region.eq_normals)) if self.region.eq_normals.shape[0] else 6


def combination_region(points, normals, slidings, options: ScheduleOptions = ScheduleOptions(), index: int = 0,
                       tol: Tolerances = DEFAULT) -> CombinationRegion:
    """Project one combination's contact force constraints into wrench space.

    Parameters
    ----------
    points, normals : array-like, shape (n, 3)
        Contact points and normals (container into insertor), insertor frame.
    slidings : sequence of (3,) or None
        Sliding directions (None: no jamming rows for that contact).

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
    return CombinationRegion(index, points, np.asarray(normals, dtype=float), tuple(slidings), P, A,
                             unscale_region(scaled, S))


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
    r = source.region
    region = Polyhedron.empty_set(6) if r.empty else Polyhedron.trusted(r.normals @ W.T, r.offsets, r.eq_normals @ W.T,
                                                                       r.eq_offsets)
    return CombinationRegion(index, points, normals, tuple(slidings), P, A, region)


def wrench_scaling(options: ScheduleOptions) -> np.ndarray:
    """``s``, shape (6,): dimensionless wrench ``s * w`` = (F, M / torque_scale)."""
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


def combination_regions(states, options: ScheduleOptions = ScheduleOptions(), progress=None,
                        tol: Tolerances = DEFAULT) -> list:
    """:func:`combination_region` for every combination of one critical point's contact states
    (:class:`pipeline.contacts.ContactStates`). ``progress``: called once per combination.

    A combination that the enumeration mapped from another by a symmetry (``image``) gets that
    one's region mapped (:func:`image_region`) when its contact data map too; otherwise, and
    for the others, the region is projected."""
    regions, by_contacts = [], {}
    R = states.pose.rotation
    for k, combo in enumerate(states.combinations):
        cs = states.contacts_of(combo)
        data = ([c.point_insertor for c in cs], [c.normal_insertor for c in cs], [c.sliding_direction for c in cs])
        region = None
        if combo.image is not None and combo.image[0] in by_contacts:
            members, sym = combo.image
            position = {j: i for i, j in enumerate(combo.contacts)}
            order = [position[int(sym.permutation[j])] for j in members]
            region = image_region(by_contacts[members], *data, R.T @ sym.matrix @ R, order, options, index=k)
        if region is None:
            region = combination_region(*data, options, index=k, tol=tol)
        regions.append(region)
        by_contacts[combo.contacts] = region
        if progress is not None:
            progress()
    return regions


def schedule_regions(states, regions, event: str = "", options: ScheduleOptions = ScheduleOptions(),
                     tol: Tolerances = DEFAULT) -> ScheduledPoint:
    """Merge, command wrench and guarantee from a critical point's combination regions.

    No command wrench is recommended when nothing is merged (no combinations, or only transient
    ones under the "full-dimensional" policy): the merged region would be all of R^6 and its
    centre, the zero wrench, would say nothing about any contact state."""
    merge = merge_regions(regions, options.merge, tol, scaling=wrench_scaling(options))
    wrench, radius = command_wrench(merge["region"], options, tol) if merge["merged"] else (None, 0.0)
    merged = [r for r in regions if r.index in set(merge["merged"])]
    missing = incompleteness(getattr(states, "stats", {}))
    partial = partial_command(merged, merge, options, tol)
    if partial is not None:
        partial["guarantee"] = qualify_guarantee(partial["guarantee"], missing)
    return ScheduledPoint(states.s, states.pose, event, states, tuple(regions), merge, wrench, radius,
                          qualify_guarantee(guarantee(wrench, merged, options, tol), missing), partial)


def incompleteness(stats: dict) -> str | None:
    """Why a critical point's combinations may not be all the possible ones (None when the
    enumeration was complete): it stopped at its time limit, or some sets reached the node
    limit undecided (``pipeline.contacts.enumerate_combinations``)."""
    if not stats.get("complete", True):
        return f"the contact-state enumeration stopped early ({stats.get('stopped')})"
    if stats.get("undecided"):
        return f"{stats['undecided']} sets reached the search's node limit undecided"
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
                   progress=None, tol: Tolerances = DEFAULT) -> list:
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
        the workers go on).

    Returns
    -------
    list of ScheduledPoint, in the order of ``points``
    """
    import multiprocessing
    import sys

    from .parts import extract_features

    if not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise InputError(f"workers must be a positive integer; got {workers!r}")
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    job = dict(insertor=insertor, container=container, trajectory=trajectory, points=list(points),
               perturbation=perturbation, options=options, contacts=dict(contacts or {}), fi=fi, fc=fc, tol=tol)
    workers = min(workers, len(job["points"]))
    # Forking only on Linux: macOS offers fork, but its system libraries are not safe to fork
    # (Python itself spawns there by default), and spawning re-imports everything per worker.
    if workers <= 1 or not sys.platform.startswith("linux") or "fork" not in multiprocessing.get_all_start_methods():
        out = []
        for k in range(len(job["points"])):
            out.append(_schedule_one(job, k, None if progress is None else (lambda: progress("combination"))))
            if progress is not None:
                progress("point", k, out[-1])
        return out
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = multiprocessing.get_context("fork")
    queue = ctx.SimpleQueue() if progress is not None else None
    global _ALONG
    _ALONG = (job, queue)  # forked workers inherit it: nothing is pickled on the way in
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {pool.submit(_schedule_forked, k): k for k in range(len(job["points"]))}
            pending, results = set(futures), {}
            while pending:
                done, pending = wait(pending, timeout=0.05, return_when=FIRST_COMPLETED)
                while queue is not None and not queue.empty():
                    queue.get()
                    progress("combination")
                for f in done:
                    results[futures[f]] = f.result()
                    if progress is not None:
                        progress("point", futures[f], results[futures[f]])
    finally:
        _ALONG = None
    return [results[k] for k in range(len(job["points"]))]


_ALONG = None  # (job, progress queue) of the schedule_along call whose workers are being forked


def _schedule_one(job, k, combination_done=None):
    from .contacts import contact_states_along

    c = job["contacts"]
    states = contact_states_along(job["insertor"], job["container"], job["trajectory"], [job["points"][k]],
                                  job["perturbation"], insertor_features=job["fi"], container_features=job["fc"],
                                  tol=job["tol"], **c)[0]
    return schedule_point(states, job["points"][k].event, job["options"], progress=combination_done, tol=job["tol"])


def _schedule_forked(k):
    job, queue = _ALONG
    return _schedule_one(job, k, None if queue is None else (lambda: queue.put(1)))


def _partial_dict(partial):
    if partial is None:
        return None
    w = partial["command_wrench"]
    return {"covers": partial["covers"], "uncovered": partial["uncovered"],
            "command_wrench": None if w is None else np.asarray(w).tolist(), "robustness": partial["robustness"],
            "guarantee": partial["guarantee"], "region": partial["region"].to_dict()}


def schedule_to_dict(points, *, config: str = "", options: ScheduleOptions = ScheduleOptions(),
                     parts: dict | None = None) -> dict:
    """The documented, versioned JSON form (see docs/schedule.md). ``parts``: what the schedule
    was computed for (:func:`pipeline.config.part_fingerprints`), so that a later stage can check
    that it is given the same parts."""
    out = {
        "schema": "pipeline.schedule", "version": SCHEMA_VERSION, "config": config, "parts": parts,
        "conventions": {"wrench": "[Fx, Fy, Fz, Mx, My, Mz] in newtons and newton metres",
                        "frame": "insertor frame; torques about 'reference'", "reference": list(options.reference),
                        "pose": "insertor2container: x_container = R x_insertor + p (metres)",
                        "region": "normals . w <= offsets and eq_normals . w == eq_offsets"},
        "options": {"mu": options.forces.mu, "f_min": options.forces.f_min, "f_max": options.forces.f_max,
                    "lateral_mu": options.forces.lateral_mu, "merge": options.merge,
                    "torque_scale": options.torque_scale, "force_bound": options.force_bound,
                    "torque_bound": options.torque_bound},
        "critical_points": [],
    }
    for p in points:
        combos = []
        for r, combo in zip(p.regions, p.states.combinations):
            cs = p.states.contacts_of(combo)
            combos.append({"index": r.index, "type": p.states.signature(combo),
                           "contacts": [c.to_dict() for c in cs], "witness": combo.witness.tolist(),
                           "margin": combo.margin, "dim": r.dim, "region": r.region.to_dict()})
        m = p.merge
        out["critical_points"].append({
            "s": p.s, "pose": p.pose.to_dict(), "event": p.event,
            "twist": None if p.states.twist is None else np.asarray(p.states.twist).tolist(),
            "perturbation": p.states.perturbation.to_dict(), "combinations": combos,
            "merged": m["merged"], "transient": m["transient"], "conflict": m["conflict"],
            "consistent": m["consistent"], "region": m["region"].to_dict(),
            "command_wrench": None if p.command_wrench is None else np.asarray(p.command_wrench).tolist(),
            "robustness": p.radius, "guarantee": p.guarantee, "partial": _partial_dict(p.partial),
            "contact_stats": {k: v for k, v in p.states.stats.items() if k != "undecided_sets"},
            "reason": p.states.reason,
        })
    return out
