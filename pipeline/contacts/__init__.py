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

Layout: :mod:`.states` (the data: perturbations, contacts, combinations, contact states),
:mod:`.linearisation` (candidates, their rows, guards and obstacles), :mod:`.search` (the
margin programs and the enumeration), :mod:`.symmetry` (the problem's symmetries),
:mod:`.resolution` (what the linearised model can resolve, and witnesses checked as finite
poses); this module holds the stage's entry points.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..parts import Features, Part, extract_features
from ..criticalpoints import CriticalPoint
from ..tolerances import DEFAULT, Tolerances
from ..trajectory import Trajectory
from .linearisation import box_reach, enlarge_cavity, linearise_contacts, offset_faces, reachable_obstacles
from .search import enumerate_combinations
from .states import (Combination, Contact, ContactStates, Excluded, Perturbation, _signature, contact_graph,
                     perturbed_pose)
from .symmetry import Symmetry, problem_symmetries

__all__ = ["Perturbation", "Contact", "Excluded", "Combination", "ContactStates", "enlarge_cavity", "offset_faces",
           "linearise_contacts", "enumerate_combinations", "contact_states", "contact_states_along", "perturbed_pose",
           "contact_graph", "Symmetry", "problem_symmetries", "reachable_obstacles"]


def contact_states(insertor: Part, container: Part, critical_point: CriticalPoint, trajectory: Trajectory,
                   perturbation: Perturbation, *, max_size: int = 6, insertor_features: Features | None = None,
                   container_features: Features | None = None, tol: Tolerances = DEFAULT,
                   backend: str = "highspy", maximise: bool = False,
                   time_limit: float | None = None, symmetry: bool = True, geometric_tolerance: float | None = None,
                   verify: bool = True, clearance: float = 0.0, revolution: bool = True,
                   horizon: float | None = None, profiles=None, coplanar: bool = True) -> ContactStates:
    """The possible contact combinations at one critical point, with their contact-state graph.

    ``container`` (and ``container_features``) are the container with its clearance
    (:func:`enlarge_cavity`); see the module docstring for the model. ``maximise``,
    ``time_limit`` (seconds, per critical point) and ``symmetry``: see
    :func:`enumerate_combinations`.

    What counts as a state (:mod:`.resolution`): a combination whose linear margin exceeds
    ``geometric_tolerance`` (metres; default 1e-6 of the container's size) and, with ``verify``
    (the default), whose witness realised as a finite pose closes its contacts, leaves the
    insertor nowhere inside the container, and keeps every other pair of features more than the
    geometric tolerance apart (its *exact margin*, ``Combination.exact_margin``). Combinations
    that close with smaller linear margins are *degenerate* (``stats["degenerate"]``,
    ``stats["degenerate_sets"]``); those whose witnesses fail the exact check are dropped and
    listed in ``stats["unrealised"]`` with the reason. ``stats["resolution"]`` is the
    linearisation's second-order error over the box plus the geometric tolerance: the linear
    margins are trusted beyond it, and checked exactly below it. ``clearance`` (metres, the one
    the container was widened by): when positive and smaller than the geometric tolerance, an
    InputError says so.

    Surfaces of revolution (:mod:`.revolution`): with ``revolution`` (the default), when both
    parts have cylinders or cones on one axis and the insertor is coaxial with the container at
    the critical point, their rims and surfaces are contacts of smooth elements with the contact
    direction sampled, in place of their facets' pairs; ``stats["revolution"]`` then lists the
    states of smooth elements (each with its combinations and range of directions).
    ``horizon`` (metres): the contact horizon of the critical points (default: the largest gap
    among the critical point's pairs); ``profiles``: the parts' :func:`.revolution.coaxial_profiles`
    when the caller has them.

    Face-on-face states (:mod:`.coplanar`): with ``coplanar`` (the default), an insertor face
    landing flat on a container face beside the opening is a state whose members are the
    vertices of the faces' overlap; ``stats["coplanar"]`` lists the face pairs examined and
    their states (the time limit covers them too; a pair with more candidates than
    :data:`.coplanar.COPLANAR_POOL_LIMIT` is not enumerated, and is said to be incomplete).

    Returns
    -------
    ContactStates
        Empty ``combinations`` with a ``reason`` when there are no candidates or the bounds admit
        no perturbation; never an exception from the LP solver for such input.
    """
    if not isinstance(perturbation, Perturbation):
        raise InputError(f"perturbation must be a Perturbation, got {type(perturbation).__name__}")
    started = time.process_time()  # the time limit's clock (the enumeration's, CPU time)
    base = dict(s=critical_point.s, pose=critical_point.pose, perturbation=perturbation,
                twist=trajectory.twist(critical_point.s))
    problem = perturbation.problem()
    empty_stats = {"candidates": 0, "guards": 0, "symmetries": 1, "searched": 0, "examined": 0, "closable": 0,
                   "possible": 0, "cut": 0, "undecided": 0, "undecided_sets": [], "complete": True, "stopped": None, "unexamined": 0,
                   "lps": 0, "batches": 0, "batched_dead": 0, "reach": 0.0, "seconds": 0.0, "by_type": {},
                   "resolution": 0.0, "linearisation_error": 0.0, "geometric_tolerance": 0.0, "degenerate": 0,
                   "degenerate_sets": [], "degenerate_unchecked": 0, "unrealised": []}
    if problem:
        return ContactStates(candidates=(), excluded=(), combinations=(), stats=empty_stats, reason=problem,
                             **base)
    fi = insertor_features or extract_features(insertor)
    fc = container_features or extract_features(container)
    from .resolution import default_geometric_tolerance

    geometric = default_geometric_tolerance(container) if geometric_tolerance is None else float(geometric_tolerance)
    reach = box_reach(insertor, critical_point.pose, perturbation)
    rev = None  # (insertor profile, container profile, samples, candidates, guards)
    keep = None
    point = critical_point
    h = horizon if horizon is not None else max((q.gap for q in critical_point.pairs), default=0.0)
    if revolution:
        from .revolution import coaxial_profiles, facet_filter, revolution_contacts

        prof = profiles if profiles is not None else coaxial_profiles(insertor, container, trajectory)
        if prof:
            got = revolution_contacts(prof[0], prof[1], critical_point, trajectory, perturbation, horizon=h,
                                      reach=reach, geometric=geometric)
            if got is not None:
                rev = (prof[0], prof[1], got[2], got[0], got[1])
                keep = facet_filter(prof[0], prof[1], fi, fc)
                point = replace(critical_point, pairs=tuple(q for q in critical_point.pairs
                                                            if keep(q.kind, q.insertor, q.container)))
    contacts, excluded, guards = linearise_contacts(insertor, container, point, trajectory, perturbation,
                                                    insertor_features=fi, container_features=fc, tol=tol,
                                                    behind=geometric)
    guards = guards + reachable_obstacles(insertor, container, point, trajectory, perturbation,
                                          insertor_features=fi, container_features=fc, tol=tol, keep=keep,
                                          behind=geometric)
    if rev is not None:
        contacts, guards = contacts + rev[3], guards + rev[4]
    if not contacts:
        why = "no candidate contacts: no feature pair within the contact horizon" if not excluded else \
            f"no candidate contacts: all {len(excluded)} feature pairs were excluded (see excluded)"
        return ContactStates(candidates=(), excluded=excluded, combinations=(), stats={**empty_stats}, reason=why,
                             **base)
    from .resolution import resolution, verify_witnesses

    if not (np.isfinite(geometric) and geometric >= 0):
        raise InputError(f"geometric_tolerance must be a nonnegative number of metres; got {geometric_tolerance!r}")
    facet = [c for c in contacts if c.geometry is None]
    limit, error = resolution(facet, critical_point.pose, perturbation, fi, fc, geometric)
    if rev is not None:
        from .resolution import _corners
        from .revolution import exact_revolution_gaps

        smooth = [c for c in contacts if c.geometry is not None]
        corners = _corners(perturbation)
        exact = exact_revolution_gaps(smooth, critical_point.pose, corners)
        linear = np.array([c.gap for c in smooth])[:, None] + np.array([c.gap_row for c in smooth]) @ corners.T
        error = max(error, float(np.abs(exact - linear).max()) if smooth else 0.0)
        # The sampled directions' chord error belongs to the model's resolution too.
        from .revolution import chord_error

        chord = chord_error(reach, rev[2]) + max(rev[0].sagitta, rev[1].sagitta)
        limit = error + chord + geometric
        rev = rev + (chord,)
    if clearance > 0 and geometric > clearance:
        raise InputError(f"the geometric tolerance ({geometric:.3g} m, contacts.geometric_tolerance) exceeds the "
                         f"clearance ({clearance:.3g} m, contacts.clearance): no contact state inside the cavity "
                         f"could be told apart")
    combos, stats = enumerate_combinations(contacts, perturbation, max_size=max_size, tol=tol, backend=backend,
                                           guards=guards, maximise=maximise, time_limit=time_limit,
                                           symmetry=symmetry, resolution=geometric,
                                           reach_bound=reach)
    stats.update(resolution=limit, linearisation_error=error, geometric_tolerance=geometric, unrealised=[])
    # Face-on-face states of planar facets beside the opening (:mod:`.coplanar`).
    flats = ()
    if coplanar:
        from .coplanar import coplanar_combinations

        left = None if time_limit is None else max(time_limit - (time.process_time() - started), 0.0)
        flats, flat_pairs = coplanar_combinations(contacts, guards, perturbation, critical_point.pose, fi, fc,
                                                  tol=tol, backend=backend, resolution=geometric, reach=reach,
                                                  symmetry=symmetry, time_limit=left)
        stats["coplanar"] = {"pairs": len(flat_pairs), "combinations": len(flats), "faces": flat_pairs,
                             "complete": all(f["complete"] for f in flat_pairs)}
    flat_sets = {c.contacts for c in flats}
    if flats:
        have = {c.contacts for c in combos}
        flats = tuple(c for c in flats if c.contacts not in have)
        searched = {c.contacts for c in flats if c.image is None}
        flats = tuple(c if c.image is None or c.image[0] in searched else replace(c, image=None) for c in flats)
        combos = tuple(sorted(tuple(combos) + flats, key=lambda c: (c.size, c.contacts)))
    if rev is not None:
        # Face-on-face states of coaxial planes beside the opening (:mod:`.faces`).
        from .faces import face_combinations
        from .revolution import placed

        pl = placed(rev[0], rev[1], critical_point.pose, geometric)
        faces, face_pairs, roles = face_combinations(contacts, guards, perturbation, rev[0], rev[1], pl, rev[2],
                                                     horizon=h, tol=tol, backend=backend, resolution=geometric,
                                                     reach=reach)
        stats["faces"] = {"pairs": len(face_pairs), "combinations": len(faces), "roles": roles}
        if faces:
            combos = tuple(sorted(tuple(combos) + faces, key=lambda c: (c.size, c.contacts)))
    smooth_done = ()
    if verify and combos and rev is not None:
        # Combinations of sampled contacts are checked, and so are those that mix them with facet
        # contacts (a D-shaped shaft's flat: most of its states are mixed): "mixed_unchecked" is
        # 0 (before 2026-12-21 such combinations were kept unchecked, and counted there).
        combos = _verify_revolution(insertor, container, critical_point, contacts, combos, rev, geometric, stats, fc,
                                    reach, fi=fi)
        smooth_done = tuple(c for c in combos if any(contacts[i].geometry is not None for i in c.contacts))
        stats["mixed_unchecked"] = 0
        combos = tuple(c for c in combos if all(contacts[i].geometry is None for i in c.contacts))
    if verify and combos:
        from .resolution import collision_objects

        size = float(np.ptp(insertor.vertices, axis=0).max())
        objects = collision_objects(insertor, container, fc, geometric)
        checked = verify_witnesses(insertor, container, critical_point.pose, contacts, combos,
                                   insertor_features=fi, container_features=fc, length=size,
                                   geometric_tolerance=geometric, objects=objects)

        def source(c):
            return c.contacts if c.image is None else c.image[0]

        from .resolution import refine_witness

        # Witnesses that fail as finite poses: found again by sequential linearisation at their
        # own poses, then checked once more (their orbit images follow their representative).
        refined = {}
        stats["unrefined"] = 0  # failed witnesses left unrefined when the time limit was spent
        for c in combos:
            # (A face state's members are not point contacts at their own witness: not refined.)
            if c.image is None and checked[c.contacts][1] is not None and c.contacts not in flat_sets:
                if time_limit is not None and time.process_time() - started > time_limit:
                    stats["unrefined"] += 1
                    continue
                last = [None]

                def passes(dq, t, c=c):
                    again = verify_witnesses(insertor, container, critical_point.pose, contacts,
                                             [replace(c, witness=dq, margin=t)], insertor_features=fi,
                                             container_features=fc, length=size, geometric_tolerance=geometric,
                                             objects=objects)
                    last[0] = again[c.contacts][1]
                    if again[c.contacts][1] is None:
                        checked[c.contacts] = again[c.contacts]
                        refined[c.contacts] = (dq, t)
                        return True
                    return False

                # First without the far obstacles (cheap), then with them when the witness found
                # penetrates, or comes too close to, the container elsewhere (given up where its
                # iterates repeat the first call's: the obstacles do not bind). Every iterate is
                # checked by ``passes``. Full steps first; where they fail, the shortest steps
                # (slower, and found in every frame that maps the box onto itself: full steps
                # jump between vertices of the program's optimal face, and which thin states
                # they realised depended on the frame the parts were modelled in).
                for shortest in (False, True):
                    first = []
                    last[0] = None
                    for obstacles in (False, True):
                        if obstacles and not (last[0] and ("elsewhere" in last[0] or "another pair" in last[0])):
                            break
                        refine_witness(insertor, container, critical_point, trajectory, perturbation, contacts, c,
                                       insertor_features=fi, container_features=fc, tol=tol,
                                       geometric_tolerance=geometric, backend=backend, accept=passes,
                                       obstacles=obstacles, record=None if obstacles else first,
                                       earlier=first if obstacles else None, shortest=shortest)
                        if c.contacts in refined:
                            break
                    if c.contacts in refined:
                        break
        kept = []
        for c in combos:
            m, why = checked[source(c)]
            if why is None:
                if source(c) in refined:
                    dq, t = refined[source(c)]
                    witness = dq if c.image is None else c.image[1].twist @ dq
                    c = replace(c, witness=witness, margin=t)
                kept.append(replace(c, exact_margin=m))
            else:
                stats["unrealised"].append([list(c.contacts), why])
        combos = tuple(kept)
    if smooth_done:
        combos = tuple(sorted(combos + smooth_done, key=lambda c: (c.size, c.contacts)))
    if verify:
        stats["possible"] = len(combos)
    by_type = {}
    for c in combos:
        key = _signature(contacts[i].kind for i in c.contacts)
        by_type[key] = by_type.get(key, 0) + 1
    stats["by_type"] = dict(sorted(by_type.items()))
    if rev is not None:
        from .revolution import revolution_states

        stats["revolution"] = {"sectors": rev[2], "chord_error": rev[5],
                               "deviation": max(rev[0].deviation, rev[1].deviation),
                               "candidates": len(rev[3]), "states": revolution_states(contacts, combos, rev[2])}
    reason = None
    if not combos:
        reason = ("no combination closes inside the perturbation bounds with a positive margin "
                  f"(largest gap change over the bounds {stats['reach']:.3g} m)")
    return ContactStates(candidates=contacts, excluded=excluded, combinations=combos, stats=stats, reason=reason,
                         **base)


def _verify_revolution(insertor, container, critical_point, contacts, combos, rev, geometric, stats, fc, reach,
                       fi=None):
    """The combinations of sampled contacts checked on the exact surfaces
    (:func:`.revolution.verify_revolution_witnesses`); with ``fi`` (insertor features) those that
    mix sampled and facet contacts too; the others pass unchanged (to the facet checks). Returns
    the combinations kept, realised witnesses in place."""
    from .revolution import verify_revolution_witnesses

    pi, pc, K = rev[0], rev[1], rev[2]
    size = float(np.ptp(insertor.vertices, axis=0).max())
    smooth = [c for c in combos if c.contacts and (all(contacts[i].geometry is not None for i in c.contacts) or
                                                   (fi is not None and any(contacts[i].geometry is not None
                                                                           for i in c.contacts)))]
    checked = verify_revolution_witnesses(insertor, container, critical_point.pose, contacts, smooth, pi, pc, K,
                                          length=size, geometric_tolerance=geometric, chord=rev[5],
                                          container_features=fc, insertor_features=fi,
                                          window=reach + geometric)
    kept, unrealised = [], stats.setdefault("unrealised", [])
    smooth_ids = {id(c) for c in smooth}
    for c in combos:
        if id(c) not in smooth_ids:
            kept.append(c)
            continue
        source = c.contacts if c.image is None else c.image[0]
        dq, m, why = checked[source]
        if why is not None:
            unrealised.append([list(c.contacts), why])
            continue
        witness = dq if c.image is None else c.image[1].twist @ dq
        kept.append(replace(c, witness=witness, exact_margin=m))
    return tuple(kept)


def contact_states_along(insertor: Part, container: Part, trajectory: Trajectory, points, perturbation: Perturbation, *,
                         clearance: float = 0.0, max_size: int = 6, insertor_features: Features | None = None,
                         container_features: Features | None = None, tol: Tolerances = DEFAULT,
                         backend: str = "highspy", maximise: bool = False,
                         time_limit: float | None = None, symmetry: bool = True,
                         geometric_tolerance: float | None = None, verify: bool = True, revolution: bool = True,
                         horizon: float | None = None, coplanar: bool = True) -> list:
    """:func:`contact_states` at every critical point of ``points``, on the container widened by
    ``clearance`` (metres) about the trajectory's direction (:func:`enlarge_cavity`); the
    resolution must not exceed that clearance (:func:`contact_states`). ``revolution`` and
    ``horizon`` and ``coplanar``: see :func:`contact_states` (the parts' profiles are found once
    here).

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
    profiles = None
    if revolution and points:
        from .revolution import coaxial_profiles

        profiles = coaxial_profiles(insertor, widened, trajectory)
    return [contact_states(insertor, widened, p, trajectory, perturbation, max_size=max_size, insertor_features=fi,
                           container_features=fw, tol=tol, backend=backend, maximise=maximise, time_limit=time_limit,
                           symmetry=symmetry, geometric_tolerance=geometric_tolerance, verify=verify,
                           clearance=clearance, revolution=revolution, horizon=horizon, profiles=profiles,
                           coplanar=coplanar)
            for p in points]
