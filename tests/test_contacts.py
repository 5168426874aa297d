"""Contact states: linearised gaps, witness realisation (FCL), symmetry, enumeration, bad input."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import contact_horizon
from pipeline.contacts import (Perturbation, contact_states, enlarge_cavity, enumerate_combinations,
                               linearise_contacts, offset_faces, perturbed_pose, problem_symmetries)
from pipeline.contacts.search import _Problem
from pipeline.criticalpoints import CriticalPoint, _bvh
from pipeline.distance import point_triangle_distance, segment_segment_distance
from pipeline.errors import InputError
from pipeline.parts import extract_features
from pipeline.testing import configured_pair
from pipeline.tolerances import DEFAULT

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
RAW = dict(geometric_tolerance=0.0, verify=False, coplanar=False)  # the enumeration alone, at the round-off floor


def _setup(name, clearance=None):
    s = configured_pair(CONFIGS / name, clearance)
    return s.cfg, s.ins, s.con, s.wide, s.fi, s.fw, s.traj, s.cps


@pytest.fixture(scope="module")
def square():
    """The paper's square peg at a tenth of the configured bounds, enumerated at the round-off
    floor (no geometric tolerance, witnesses not verified): the search's own semantics, which
    these tests check; the resolution has tests of its own."""
    cfg, ins, con, wide, fi, fw, traj, cps = _setup("square_peg.yaml", clearance=1e-7)
    pert = Perturbation.box(1e-5, 2e-3)
    states = [contact_states(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw,
                             **RAW) for cp in cps]
    return dict(ins=ins, con=con, wide=wide, fi=fi, fw=fw, traj=traj, cps=cps, pert=pert, states=states)


def _exact_gap(contact, fi, fw, pose):
    """Signed distance along the contact's (moved) normal between the features' planes or lines at
    a finite pose, recomputed from the geometry: the quantity the gap row linearises."""
    P = pose.apply(fi.vertices)
    kind, a, b = contact.pair.kind, contact.pair.insertor, contact.pair.container
    if kind == "vertex-face":
        return fw.face_normals[b] @ P[a] - fw.face_offsets[b]
    if kind == "face-vertex":
        nf = pose.rotation @ fi.face_normals[a]
        return nf @ (fw.vertices[b] - P[fi.face_boundaries[a][0, 0]])
    p1, q1 = P[fi.edges[a]]
    p2, q2 = fw.vertices[fw.edges[b]]
    n = np.cross(q1 - p1, q2 - p2)
    n /= np.linalg.norm(n)
    n *= np.sign(n @ contact.normal)
    return n @ (p1 - p2)


def test_gap_rows_match_finite_differences_of_the_exact_gap(square):
    st = square["states"][0]
    rng = np.random.default_rng(0)
    for contact in st.candidates:
        for _ in range(3):
            dq = rng.normal(size=6) * np.r_[1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4]
            eps = 1e-3
            plus = _exact_gap(contact, square["fi"], square["fw"], perturbed_pose(st.pose, eps * dq))
            minus = _exact_gap(contact, square["fi"], square["fw"], perturbed_pose(st.pose, -eps * dq))
            derivative = (plus - minus) / (2 * eps)
            assert derivative == pytest.approx(contact.gap_row @ dq, rel=1e-5, abs=1e-15)
        assert _exact_gap(contact, square["fi"], square["fw"], st.pose) == pytest.approx(contact.gap, abs=1e-15)


def test_gap_row_is_the_transpose_of_the_quasi_statics_block(square):
    """NOTES.md: [n, (x - p) x n] is minus the transpose of [-I; -[x - p]x] applied to n."""
    from pipeline.statics import quasi_statics_matrix

    st = square["states"][0]
    p = st.pose.translation
    for c in st.candidates:
        A = quasi_statics_matrix(c.point[None], p)  # (6, 3), container frame about p
        assert np.allclose(-A @ c.normal, c.gap_row, atol=1e-15)


def _feature_distance(contact, fi, wide, fw, pose, ins):
    P = pose.apply(fi.vertices)
    kind, a, b = contact.pair.kind, contact.pair.insertor, contact.pair.container
    if kind == "vertex-face":
        tris = wide.vertices[wide.faces[fw.triangle_face == b]]
        return point_triangle_distance(P[a], tris[:, 0], tris[:, 1], tris[:, 2]).min()
    if kind == "face-vertex":
        tris = P[ins.faces[fi.triangle_face == a]]
        return point_triangle_distance(fw.vertices[b], tris[:, 0], tris[:, 1], tris[:, 2]).min()
    return float(segment_segment_distance(*P[fi.edges[a]], *fw.vertices[fw.edges[b]]))


def _realises(ins, wide, fw, pose0, witness):
    """Whether the witness, applied as a finite pose (exponential map), keeps the insertor clear of
    the container eroded by the linearisation's error bound (second order in |dq|), by FCL; that
    bound; and the pose."""
    import fcl

    r = float(np.linalg.norm(ins.vertices, axis=1).max())
    dp, dw = np.linalg.norm(witness[:3]), np.linalg.norm(witness[3:])
    bound = 2.0 * dw * (dp + dw * r) + 1e-12
    pose = perturbed_pose(pose0, witness)
    eroded, _ = offset_faces(wide, fw, np.full(fw.face_normals.shape[0], bound))
    a = fcl.CollisionObject(_bvh(ins.vertices, ins.faces), fcl.Transform(pose.rotation, pose.translation))
    b = fcl.CollisionObject(_bvh(eroded.vertices, eroded.faces), fcl.Transform())
    return fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) == 0, bound, pose


def test_witnesses_realise_their_contacts_without_penetration(square):
    """Each witness applied as a finite pose (exponential map): the claimed contacts are closed to
    within the linearisation error, and FCL finds no collision with the container eroded by it."""
    ins, wide, fi, fw = square["ins"], square["wide"], square["fi"], square["fw"]
    checked = 0
    for st in square["states"]:
        for combo in st.combinations:
            clear, bound, pose = _realises(ins, wide, fw, st.pose, combo.witness)
            for c in st.contacts_of(combo):
                assert _feature_distance(c, fi, wide, fw, pose, ins) <= bound
            assert clear
            checked += 1
    assert checked > 100


@pytest.mark.parametrize("config, symmetry", [("agh_square.yaml", True), ("agh_hexagonal.yaml", True),
                                              ("agh_square.yaml", False), ("agh_hexagonal.yaml", False)])
def test_witnesses_realise_at_the_configured_bounds(config, symmetry):
    """The checks of the test above on every critical point of the AGH pairs at their own
    bounds (0.5 and 0.6 mm, larger than the clearance), with and without the symmetry reduction
    (whose searches find other witnesses). Before the container edges of parallel pairs had
    guard points of their own, seven witnesses at the hexagonal peg's exit sank its side into the
    hole's bottom rim; before the edges leaving a candidate's vertex towards its face had them,
    six witnesses of the plain search (five at the AGH square peg's exit, one at the hexagonal's)
    sank a peg edge through the bottom face with both its ends outside."""
    from pipeline.config import build_perturbation

    cfg, ins, con, wide, fi, fw, traj, cps = _setup(config)
    pert = build_perturbation(cfg, ins, con)
    checked = 0
    for cp in cps:
        st = contact_states(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw, symmetry=symmetry,
                            **RAW)
        for combo in st.combinations:
            clear, bound, pose = _realises(ins, wide, fw, cp.pose, combo.witness)
            assert clear, st.signature(combo)
            for c in st.contacts_of(combo):  # the claimed contacts are closed, to the same bound
                assert _feature_distance(c, fi, wide, fw, pose, ins) <= bound
            checked += 1
    assert checked > 300


def test_factory_witnesses_realise_with_the_pairs_the_box_can_reach():
    """The facet model of the Factory round peg's second critical point, single contacts for five seconds: every
    witness realises (FCL). Its bounds move a peg point by up to 0.35 mm, more than the 0.1 mm
    contact horizon that picks the candidates; before the pairs within that reach were
    obstacles, 147 of its 448 single-contact witnesses sank the hole's rim into the peg's
    chamfer, up to 45 um deep (clearance 57 um)."""
    from pipeline.config import build_perturbation

    cfg, ins, con, wide, fi, fw, traj, cps = _setup("factory_round.yaml")
    pert = build_perturbation(cfg, ins, con)
    cp = cps[1]
    st = contact_states(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw, max_size=1, **RAW,
                        time_limit=5.0, revolution=False)  # the facet model (the Factory peg's facets as features)
    assert st.stats["guards"] > 5 * len(st.candidates) // 2  # the reachable pairs are there
    for combo in st.combinations:
        assert _realises(ins, wide, fw, cp.pose, combo.witness)[0]
    assert len(st.combinations) >= 5  # 29 in five seconds on the development machine


@pytest.mark.parametrize("config, kept", [("agh_square.yaml", 8), ("agh_hexagonal.yaml", 4)])
def test_symmetric_edge_pairs_get_symmetric_normals(config, kept):
    """At the exits, a peg's bottom edges pass over the hole's bottom rim edges with both parts'
    faces leaving their edges upwards: the faces do not decide the normal's sign, and when
    rounding did, symmetric pairs got opposite normals (and the problem 2 and 1 symmetries
    instead of 8 and 4). The closest points decide it now."""
    from pipeline.config import build_perturbation

    cfg, ins, con, wide, fi, fw, traj, cps = _setup(config)
    pert = build_perturbation(cfg, ins, con)
    contacts, _, guards = linearise_contacts(ins, wide, cps[-1], traj, pert, insertor_features=fi,
                                             container_features=fw)
    assert len(problem_symmetries(contacts, pert, guards)) == kept
    ties = [c for c in contacts if c.pair.kind == "edge-edge" and abs(c.normal[2]) > 0.999]
    assert ties and all(c.gap > 0 for c in ties)  # from the container edge's closest point to the peg's


def test_realisation_check_can_fail():
    """The same FCL check flags a pose pushed into the wall (so the test above can fail)."""
    import fcl

    cfg, ins, con, wide, fi, fw, traj, cps = _setup("square_peg.yaml", clearance=1e-7)
    pose = perturbed_pose(traj.pose(0.5), [3e-7, 0, 0, 0, 0, 0])  # half-way down, 2e-7 into the wall
    eroded, _ = offset_faces(wide, fw, np.full(fw.face_normals.shape[0], 1e-7))
    a = fcl.CollisionObject(_bvh(ins.vertices, ins.faces), fcl.Transform(pose.rotation, pose.translation))
    b = fcl.CollisionObject(_bvh(eroded.vertices, eroded.faces), fcl.Transform())
    assert fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) > 0


def _symmetries(axis_index, order):
    """Rotations about a coordinate axis by multiples of 2 pi / order, and the mirrors."""
    from scipy.spatial.transform import Rotation

    e = np.eye(3)[axis_index]
    rots = [Rotation.from_rotvec(e * 2 * np.pi * k / order).as_matrix() for k in range(order)]
    mirror = np.eye(3)
    mirror[(axis_index + 1) % 3, (axis_index + 1) % 3] = -1  # a plane containing the axis
    return rots + [R @ mirror for R in rots]


def _combos(st, sets, origin):
    """Combinations as lists of (kind, point relative to the axis (um), normal), sorted by kind."""
    out = []
    for members in sets:
        out.append(sorted(((st.candidates[i].kind, (st.candidates[i].point - origin) * 1e6, st.candidates[i].normal)
                           for i in members), key=lambda c: c[0]))
    return out


def _same(a, b, tol_um=0.5, tol_n=1e-4):
    """Two combinations are equal up to a permutation of their contacts (within tolerances: the
    meshes' coordinates are rounded)."""
    if [c[0] for c in a] != [c[0] for c in b]:
        return False
    for perm in itertools.permutations(range(len(b))):
        if all(a[i][0] == b[k][0] and np.allclose(a[i][1], b[k][1], atol=tol_um) and np.allclose(a[i][2], b[k][2], atol=tol_n)
               for i, k in enumerate(perm)):
            return True
    return False


def _transform(T, combos):
    return [sorted(((k, T @ x, T @ n) for k, x, n in c), key=lambda c: c[0]) for c in combos]


def _covered(combos, pool):
    return all(any(_same(c, d) for d in pool) for c in combos)


@pytest.mark.parametrize("config, order, kept", [("square_peg.yaml", 4, 8), ("agh_hexagonal.yaml", 6, 4)])
def test_combinations_are_invariant_under_the_parts_symmetry(config, order, kept):
    """Under the symmetries shared by the parts and the perturbation box: the box is aligned
    with the container axes, so of the hexagon's 12 symmetries only the 4 that permute the
    coordinate axes (identity, half turn, two mirrors) leave the problem unchanged."""
    cfg, ins, con, wide, fi, fw, traj, cps = _setup(config)
    axis_index = int(np.argmax(np.abs(traj.twist()[:3])))
    cp = cps[0]
    h = contact_horizon(cfg, con)
    pert = Perturbation.box(1e-5 if h < 1e-6 else h, 2e-3)
    # Without the symmetry reduction, which would make the answer symmetric by construction.
    st = contact_states(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw, symmetry=False, **RAW)
    assert st.combinations and st.stats["searched"] == st.stats["examined"]
    origin = cp.pose.translation * (np.arange(3) != axis_index)  # on the insertion axis
    found = _combos(st, [c.contacts for c in st.combinations], origin)
    # Sets the branch and bound could not decide may be possible: a symmetric image of a found
    # combination must be found too, or be one of those.
    undecided = _combos(st, st.stats["undecided_sets"], origin)
    assert len(undecided) <= len(found) // 4
    group = [T for T in _symmetries(axis_index, order) if np.allclose(np.abs(T), np.round(np.abs(T)), atol=1e-12)]
    assert len(group) == kept
    for T in group:
        assert _covered(_transform(T, found), found + undecided)
    # Not vacuous: a rotation that is not a symmetry moves the set.
    from scipy.spatial.transform import Rotation

    odd = Rotation.from_rotvec(np.eye(3)[axis_index] * 2 * np.pi / (2 * order)).as_matrix()
    assert not _covered(_transform(odd, found), found + undecided)


@pytest.mark.parametrize("config, kept", [("square_peg.yaml", 8), ("agh_hexagonal.yaml", 4)])
def test_symmetry_reduction_finds_the_same_combinations_with_valid_witnesses(config, kept):
    """One set per orbit is searched and its answer mapped: the same sets as searching them all,
    and every mapped witness closes its members and keeps the others open on the actual rows."""
    cfg, ins, con, wide, fi, fw, traj, cps = _setup(config)
    from pipeline.config import build_perturbation

    pert = build_perturbation(cfg, ins, con)
    st = contact_states(ins, wide, cps[0], traj, pert, insertor_features=fi, container_features=fw, max_size=3, **RAW)
    guards = _guards(ins, wide, cps[0], traj, pert, fi, fw)
    plain, plain_stats = enumerate_combinations(st.candidates, pert, max_size=3, symmetry=False, guards=guards)
    assert st.stats["symmetries"] == kept and st.stats["searched"] < st.stats["examined"] / 2
    assert {c.contacts for c in st.combinations} == {c.contacts for c in plain}
    assert st.stats["undecided"] == plain_stats["undecided"] == 0 and len(plain) > 50
    prob = _Problem(list(st.candidates) + list(guards), pert, DEFAULT, "highspy")
    group = problem_symmetries(st.candidates, pert, guards)
    searched = mapped = 0
    for c in st.combinations:
        members = list(c.contacts)
        assert np.abs(prob.g0[members] + prob.G[members] @ c.witness).max() <= 1e-9 * prob.reach
        slack = 1e-3 * prob.tol
        for j in members:  # inside one of its patch pieces and applicable, with the margin
            cand = st.candidates[j]
            assert max((v0 + V @ c.witness).min(initial=np.inf) for V, v0 in cand.pieces) >= c.margin - slack
            A, a0 = cand.applicability
            assert (a0 + A @ c.witness).min(initial=np.inf) >= c.margin - slack
        others = ~np.isin(prob.piece_owner, members) & ~prob.always_open
        assert _open_by(prob, c.witness, c.margin, slack)[others].all()
        assert c.margin > prob.tol
        # Searched sets are their orbits' least images; the others' witnesses were mapped.
        least = min(tuple(sorted(s.permutation[members].tolist())) for s in group)
        if least == c.contacts:
            searched += 1
        else:
            mapped += 1
    assert mapped > searched > 0  # not vacuous: most witnesses are images


def _open_by(prob, dq, t, slack):
    """Per patch piece: open by ``t`` at dq (up to ``slack`` metres), by the definition (its gap
    ``>= t``, or outside its patch by ``t`` across a row, or ``t`` under its plane and outside
    across a row), from the rows themselves."""
    gap = (prob.g0 + prob.G @ dq)[prob.piece_owner]
    ok = gap >= t - slack
    outside = -(prob.pv0 + prob.PV @ dq)
    row_ok = (outside >= t - slack) | ((gap[prob.pown] <= -t + slack) & (outside >= -slack))
    ok[np.unique(prob.pown[row_ok])] = True
    return ok


def _guards(ins, wide, cp, traj, pert, fi, fw):
    return linearise_contacts(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw)[2]


def test_problem_symmetries_are_those_of_the_programs(square):
    """The symmetries are checked on the candidates' rows and the box: moving one candidate's gap
    keeps only the symmetries that fix it, and a box longer along one axis keeps only those
    that do not swap it with another."""
    from dataclasses import replace

    st = square["states"][0]
    group = problem_symmetries(st.candidates, square["pert"])
    assert len(group) == 8 and np.array_equal(group[0].matrix, np.eye(3))
    G = np.array([c.gap_row for c in st.candidates])
    for s in group:
        assert np.allclose(G[s.permutation], G @ s.twist.T, atol=1e-15)
        assert np.isclose(abs(np.linalg.det(s.matrix)), 1.0) and np.allclose(s.matrix @ s.matrix.T, np.eye(3))
    j = 0
    moved = list(st.candidates)
    moved[j] = replace(moved[j], gap=moved[j].gap + 1e-9)
    fixing = [s for s in group if s.permutation[j] == j]
    assert 1 < len(fixing) < len(group)
    assert sorted(s.matrix.tobytes() for s in problem_symmetries(moved, square["pert"])) == \
        sorted(s.matrix.tobytes() for s in fixing)
    # An axis that some symmetry swaps with another (one across the insertion axis).
    k = next(i for i in range(3) if any(abs(s.matrix[i, i]) != 1 for s in group))
    lower, upper = square["pert"].lower.copy(), square["pert"].upper.copy()
    lower[k], upper[k] = 2 * lower[k], 2 * upper[k]
    kept = problem_symmetries(st.candidates, Perturbation(lower, upper))
    assert len(kept) == 4 and all(abs(s.matrix[k, k]) == 1 for s in kept)


def test_square_peg_entry_has_the_papers_three_point_kind(square):
    st = square["states"][0]
    by_type = st.stats["by_type"]
    assert by_type.get("2 edge-edge + 1 vertex-face", 0) > 0  # the kind in the paper's figure 4
    assert any(k.startswith("1 ") and "+" not in k for k in by_type)  # one-point combinations
    assert any(sum(int(part.split()[0]) for part in k.split(" + ")) == 2 for k in by_type)  # two-point ones
    # Every combination's contacts are distinct feature pairs, and the graph links sizes.
    for combo in st.combinations:
        assert len(set(combo.contacts)) == combo.size
        assert combo.margin > 0
        assert np.all(combo.witness >= square["pert"].lower - 1e-15)
        assert np.all(combo.witness <= square["pert"].upper + 1e-15)
    g = st.graph
    assert g.number_of_nodes() == len(st.combinations)
    for u, v in g.edges:
        a, b = set(st.combinations[u].contacts), set(st.combinations[v].contacts)
        assert len(a ^ b) == 1


def test_margins_agree_with_scipy_highs(square):
    """The highspy path and scipy's linprog give the same margins (two interfaces, one solver)."""
    st = square["states"][0]
    a = _Problem(list(st.candidates), square["pert"], DEFAULT, "highspy")
    b = _Problem(list(st.candidates), square["pert"], DEFAULT, "scipy")
    compared = 0
    for combo in st.combinations[::5]:
        ta, _, _, _, limited_a = a.best_margin(combo.contacts, maximise=True)
        tb, _, _, _, limited_b = b.best_margin(combo.contacts, maximise=True)
        if limited_a or limited_b:  # a lower bound only: not comparable
            continue
        # Each is within the relative gap DEFAULT.margin_gap of the maximum, so of each other.
        assert ta == pytest.approx(tb, rel=2 * DEFAULT.margin_gap, abs=1e-3 * a.tol)
        # The enumeration's margin is the best in the first cell its depth-first search found:
        # a lower bound on the maximum.
        assert combo.margin <= ta + a.tol
        compared += 1
    assert compared >= 10


def test_both_highs_interfaces_enumerate_the_same_combinations(square):
    """The warm-started highspy models and scipy's from-scratch programs take different paths
    through degenerate programs; they must agree on which sets are possible. (Before the
    two-stage branching, the warm-started search missed three vertex-face pairs whose margin,
    7e-13 m, scipy found.)"""
    st = square["states"][0]
    warm, stats_w = enumerate_combinations(st.candidates, square["pert"], max_size=2)
    cold, stats_c = enumerate_combinations(st.candidates, square["pert"], max_size=2, backend="scipy")
    assert stats_w["undecided"] == stats_c["undecided"] == 0
    assert {c.contacts for c in warm} == {c.contacts for c in cold}
    assert len(warm) > 50


def test_depth_first_and_best_first_find_the_same_combinations(square):
    """Deciding possibility at the first positive leaf (the default) finds exactly the sets the
    margin-maximising search finds, with margins that never exceed the maxima."""
    st = square["states"][1]
    first, _ = enumerate_combinations(st.candidates, square["pert"], max_size=2)
    best, stats = enumerate_combinations(st.candidates, square["pert"], max_size=2, maximise=True)
    assert stats["undecided"] == 0
    assert {c.contacts for c in first} == {c.contacts for c in best}
    assert len(best) > 10
    tol = DEFAULT.margin * stats["reach"]
    maxima = {c.contacts: c.margin for c in best}
    # The maxima are within the relative gap tol.margin_gap of the true maxima.
    assert all(tol < c.margin <= maxima[c.contacts] * (1 + DEFAULT.margin_gap) + tol for c in first)
    # Not vacuous: on some sets the first cell found is not the best one.
    assert any(c.margin < (1 - 2 * DEFAULT.margin_gap) * maxima[c.contacts] for c in first)


def test_enumeration_matches_brute_force_up_to_three_contacts(square):
    """The pruned search finds exactly the sets that testing every subset finds."""
    st = square["states"][1]
    found, stats = enumerate_combinations(st.candidates, square["pert"], max_size=3)
    prob = _Problem(list(st.candidates), square["pert"], DEFAULT, "highspy")
    brute = set()
    for k in (1, 2, 3):
        for members in itertools.combinations(range(len(st.candidates)), k):
            if k == 3 and not all(m in brute for m in itertools.combinations(members, 2)):
                # a possible 3-set whose 2-subsets are not all possible is checked below instead
                continue
            if prob.best_margin(members)[0] > prob.tol:
                brute.add(members)
    assert brute <= {c.contacts for c in found}
    assert stats["examined"] < sum(len(list(itertools.combinations(range(len(st.candidates)), k))) for k in (1, 2, 3))


def test_time_limit_stops_early_and_says_so(square):
    """A time limit returns what was found by then, flagged incomplete: a subset of the full
    enumeration's combinations, with the same witnesses' validity."""
    st = square["states"][0]
    full = {c.contacts for c in st.combinations}
    assert st.stats["complete"] and st.stats["stopped"] is None
    part, stats = enumerate_combinations(st.candidates, square["pert"], time_limit=0.01)
    assert not stats["complete"] and "time limit of 0.01 s" in stats["stopped"] and stats["unexamined"] > 0
    assert {c.contacts for c in part} < full
    with pytest.raises(InputError, match="time_limit"):
        enumerate_combinations(st.candidates, square["pert"], time_limit=0)


def test_a_program_highs_cannot_solve_leaves_its_set_undecided_not_the_run_stopped(square, monkeypatch):
    """A BackendError (HiGHS without an answer on every retry: met on a peg entering a horizontal
    hole, in a witness's refinement, which stopped the whole run) in one node's program: that set
    is undecided (its supersets still examined), the others as without the failure; a witness's
    refinement whose program fails gives up (the state stays unrealised)."""
    import pipeline.contacts.search as C
    from pipeline.errors import BackendError

    st = square["states"][0]
    monkeypatch.setattr(C, "BATCH_SIZE", 0)  # every root through the per-set programs
    plain, _ = enumerate_combinations(st.candidates, square["pert"], max_size=2, backend="scipy", symmetry=False)
    target = min(plain, key=lambda c: (c.size, c.contacts)).contacts  # a possible set, made to fail
    solve = C._Problem.solve

    def failing(self, members, member_piece, choices):
        if tuple(members) == target:
            raise BackendError("HiGHS failed (scipy status 4): test")
        return solve(self, members, member_piece, choices)

    monkeypatch.setattr(C._Problem, "solve", failing)
    found, stats = enumerate_combinations(st.candidates, square["pert"], max_size=2, backend="scipy", symmetry=False)
    assert stats["undecided"] >= 1 and target in {tuple(u) for u in stats["undecided_sets"]}
    assert {c.contacts for c in found} == {c.contacts for c in plain} - {target}

    from pipeline.contacts.resolution import refine_witness

    def boom(self, *args, **kwargs):
        raise BackendError("HiGHS failed (scipy status 4): test")

    monkeypatch.setattr(C._Problem, "best_margin", boom)
    combo = st.combinations[0]
    got = refine_witness(square["ins"], square["wide"], square["cps"][0], square["traj"], square["pert"],
                         st.candidates, combo, insertor_features=square["fi"], container_features=square["fw"],
                         tol=DEFAULT, geometric_tolerance=0.0, obstacles=False)
    assert got == (None, 0.0)


def test_max_size_cuts_and_reports(square):
    st = square["states"][0]
    found, stats = enumerate_combinations(st.candidates, square["pert"], max_size=1)
    assert all(c.size == 1 for c in found)
    assert stats["cut"] > 0


def test_degenerate_inputs_give_reasons_not_solver_errors(square):
    ins, wide, fi, fw, traj = (square[k] for k in ("ins", "wide", "fi", "fw", "traj"))
    cp = square["cps"][0]
    zero = contact_states(ins, wide, cp, traj, Perturbation.box(0.0, 0.0), insertor_features=fi,
                          container_features=fw)
    assert zero.combinations == () and "zero perturbation" in zero.reason
    bad = contact_states(ins, wide, cp, traj, Perturbation(np.r_[1e-5, -1, -1, -1, -1, -1], np.r_[-1e-5, 1, 1, 1, 1, 1]),
                         insertor_features=fi, container_features=fw)
    assert bad.combinations == () and "conflicting bounds: dq[0]" in bad.reason
    lonely = CriticalPoint(cp.s, cp.s_range, cp.pose, cp.event, (), (), (), cp.fcl_distance)
    none = contact_states(ins, wide, lonely, traj, square["pert"], insertor_features=fi, container_features=fw)
    assert none.combinations == () and "no candidate contacts" in none.reason
    # Far from the hole nothing can close.
    far = CriticalPoint(0.0, (0.0, 0.0), traj.pose(0.0), "", cp.pairs, (), (), 0.0)
    st = contact_states(ins, wide, far, traj, square["pert"], insertor_features=fi, container_features=fw)
    assert st.combinations == () and st.reason


def test_bad_arguments():
    with pytest.raises(InputError, match="nonnegative"):
        Perturbation.box(-1.0, 0.0)
    with pytest.raises(InputError, match="perturbation lower"):
        Perturbation([0, 0, 0], np.zeros(6))
    with pytest.raises(InputError, match="max_size"):
        enumerate_combinations((), Perturbation.box(1.0, 1.0), max_size=0)
    cfg, ins, con, wide, fi, fw, traj, cps = _setup("square_peg.yaml", clearance=0.0)
    with pytest.raises(InputError, match="clearance"):
        enlarge_cavity(con, fi, [0, 1, 0], -1.0)


def test_enlarged_cavity_moves_walls_only(square):
    con = square["con"]
    fc = extract_features(con)
    fw = square["fw"]
    axis = square["traj"].twist()[:3]
    axis = axis / np.linalg.norm(axis)
    lateral = np.linalg.norm(fc.face_normals - np.outer(fc.face_normals @ axis, axis), axis=1)
    assert np.allclose(fc.face_offsets - fw.face_offsets, 1e-7 * lateral, atol=1e-15)
    assert np.allclose(fw.face_normals, fc.face_normals)


def test_contact_states_along_and_cli(tmp_path, capsys):
    from pipeline.cli import main

    cfg = tmp_path / "c.yaml"
    text = (CONFIGS / "square_peg.yaml").read_text().replace("../meshes", str(CONFIGS.parent / "meshes"))
    text = text.replace("translation: 1.0e-4", "translation: 1.0e-5").replace("rotation: 0.02", "rotation: 0.002")
    cfg.write_text(text.replace("clearance: 1.0e-6", "clearance: 1.0e-7"))
    assert main(["contacts", str(cfg), "--json", "--max-size", "2"]) == 0
    import json

    data = json.loads(capsys.readouterr().out)
    assert len(data["critical_points"]) == 3
    # At the entry every state of these bounds is below the resolution (the base lies in the
    # rim's plane): reported as degenerate; the seated point has states.
    assert data["critical_points"][0]["stats"]["degenerate"] > 0
    first = data["critical_points"][2]
    assert first["combinations"] and all(len(c["contacts"]) <= 2 for c in first["combinations"])
    assert all(c["margin"] > first["stats"]["geometric_tolerance"] for c in first["combinations"])
    assert {"witness", "margin", "contacts", "type"} <= set(first["combinations"][0])
    assert {"type", "point", "normal", "sliding_direction"} <= set(first["combinations"][0]["contacts"][0])
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("max_size: 6", "").replace("rotation: 0.002", "rotation: -1"))
    assert main(["contacts", str(bad)]) == 2
    assert "contacts.rotation must be nonnegative" in capsys.readouterr().err


def test_batched_roots_match_each_sets_own_root_programs(square):
    """One joint program for many sets' roots gives each set's own root margin: checked against
    scipy's programs of every piece choice, one at a time. Sets whose members cannot close come
    out undecided (NaN) or below the dead threshold, never as closable."""
    import pipeline.contacts.search as C

    st = square["states"][0]
    prob = _Problem(list(st.candidates), square["pert"], DEFAULT, "highspy")
    ref = _Problem(list(st.candidates), square["pert"], DEFAULT, "scipy")
    K = len(st.candidates)
    multi = [j for j in range(K) if len(st.candidates[j].pieces) > 1]
    assert multi, "the test needs members of several patch pieces"
    sets = [(j,) for j in range(K)] + list(itertools.combinations(range(K), 2))[::7] + \
        [tuple(sorted((multi[0], j))) for j in range(K) if j != multi[0]]
    got = []
    for k in range(0, len(sets), C.BATCH_SIZE):
        got += prob.batch_roots(sets[k:k + C.BATCH_SIZE])
    scale, dead = prob.scale, 0.5 * prob.tol / prob.scale
    compared = infeasible = 0
    for members, (t, maximisers) in zip(sets, got):
        combos = list(itertools.product(*(range(len(st.candidates[j].pieces)) for j in members)))
        roots = [ref.solve(members, dict(zip(members, combo)), [])[0] for combo in combos]
        best = max((r.x[6] / scale for r in roots if r.optimal), default=-np.inf)
        if np.isnan(t):
            continue
        assert set(maximisers) == set(combos)
        if best == -np.inf:  # no piece choice closes inside the bounds
            assert t <= dead
            infeasible += 1
            continue
        assert t == pytest.approx(best, abs=1e-8)
        for combo, x in maximisers.items():  # each maximiser is feasible for its own program
            A_ub, b_ub, _, A_eq, b_eq = ref._rows(members, dict(zip(members, combo)), [])
            if x[6] / scale > -1.0:  # above the individual programs' lower bound on t
                assert np.all(A_ub @ x <= b_ub + 1e-9 * scale) and np.allclose(A_eq @ x, b_eq, atol=1e-9 * scale)
        compared += 1
    assert compared > 100 and infeasible > 0


def test_dives_and_batched_roots_do_not_change_the_combinations(square, monkeypatch):
    """The shortcuts (dives through a parallel edge's guards and from a subset's leaf, batched
    root programs, options ordered by earlier leaves, fail-first branching) find exactly the
    sets that the plain search finds, with highspy's programs and with scipy's. (With warm-started highspy programs the
    plain search missed the three-contact set (13, 23, 31) of this fixture, margin 6e-12 m,
    that scipy finds: the programs are now solved from a fresh start.)"""
    import pipeline.contacts.search as C

    st = square["states"][0]
    fast, stats_fast = enumerate_combinations(st.candidates, square["pert"], max_size=3)
    monkeypatch.setattr(C, "FAIL_FIRST_AFTER", 0)  # every search branches fail first
    fail_first, _ = enumerate_combinations(st.candidates, square["pert"], max_size=3)
    monkeypatch.setattr(C, "FAIL_FIRST_AFTER", 10 ** 9)  # and none does
    monkeypatch.setattr(C, "DIVE", False)
    monkeypatch.setattr(C, "ORDER_BY_LEAVES", False)
    monkeypatch.setattr(C, "BATCH_SIZE", 0)
    plain, stats_plain = enumerate_combinations(st.candidates, square["pert"], max_size=3)
    cold, stats_cold = enumerate_combinations(st.candidates, square["pert"], max_size=3, backend="scipy")
    assert stats_plain["batches"] == stats_cold["batches"] == 0 and stats_fast["batches"] > 0
    assert stats_fast["undecided"] == stats_plain["undecided"] == stats_cold["undecided"] == 0
    assert {c.contacts for c in fast} == {c.contacts for c in plain} == {c.contacts for c in cold} == \
        {c.contacts for c in fail_first}
    assert (13, 23, 31) in {c.contacts for c in fast}
    assert stats_fast["lps"] < stats_plain["lps"]  # not vacuous: the shortcuts were taken


def test_edge_edge_levers_come_from_the_edges_not_the_far_crossing_of_their_lines():
    """Issue 16's reach bug: two nearly parallel edges (0.0005 rad apart) whose lines pass closest
    about a metre away from both segments. The gap's change over the box (the problem's reach,
    which scales the margin tolerance and is reported) must not exceed the box's own
    displacement of the insertor's points: before, it was set by the row whose lever is the
    lines' crossing, a metre off."""
    import trimesh

    from pipeline.contacts import Perturbation, linearise_contacts
    from pipeline.contacts.search import _Problem
    from pipeline.criticalpoints import CriticalPoint, FeaturePair
    from pipeline.parts import extract_features, part_from_arrays
    from pipeline.trajectory import Pose, Trajectory

    cube = trimesh.creation.box(extents=[0.01, 0.01, 0.01])  # the insertor, metres, centred at its origin
    slab = trimesh.creation.box(extents=[0.04, 0.01, 0.01])
    theta = 0.0005
    turn = trimesh.transformations.rotation_matrix(theta, [0, 0, 1])
    slab.apply_transform(turn)
    slab.apply_translation([0.0, -0.0105, -0.0101])  # below and beside the cube's bottom -y edge
    ins = part_from_arrays(cube.vertices, cube.faces, name="cube")
    con = part_from_arrays(slab.vertices, slab.faces, name="slab")
    fi, fc = extract_features(ins), extract_features(con)

    def edge(features, vertices, where):
        mids = vertices[features.edges].mean(axis=1)
        return int(np.argmin(np.linalg.norm(mids - where, axis=1)))

    E = edge(fi, ins.vertices, np.array([0.0, -0.005, -0.005]))
    top_front = slab.vertices[np.argsort(-(slab.vertices @ np.array([0, 1.0, 1.0])))[:2]].mean(axis=0)
    G = edge(fc, con.vertices, top_front)
    pose = Pose(np.eye(3), np.zeros(3))
    pair = FeaturePair("edge-edge", E, G, 0.0)
    cp = CriticalPoint(0.5, (0.5, 0.5), pose, "test", (pair,), (pair,), (), 0.0)
    traj = Trajectory(Pose(np.eye(3), np.array([0, 0, 0.001])), Pose(np.eye(3), np.array([0, 0, -0.001])))
    # A box that cannot turn the edges parallel (3e-4 rad about each axis, 5.2e-4 in all: more
    # would make them a parallel pair, test_nearly_parallel_edges_within_the_turn_are_parallel_pairs).
    pert = Perturbation.box(2e-6, 3e-4 / np.sqrt(3))
    contacts, excluded, guards = linearise_contacts(ins, con, cp, traj, pert, insertor_features=fi,
                                                    container_features=fc)
    ee = [c for c in contacts if c.pair.kind == "edge-edge"]
    assert ee, excluded
    size = 0.01
    from pipeline.contacts import enumerate_combinations
    from pipeline.contacts.linearisation import box_reach

    bound = box_reach(ins, pose, pert)
    by_hand = float(np.linalg.norm(pert.upper[:3]) + np.linalg.norm(pert.upper[3:]) * np.sqrt(3) * size / 2)
    assert bound == pytest.approx(by_hand, rel=1e-12)  # the cube's corners are the farthest points
    assert _Problem(ee, pert, DEFAULT, "highspy").reach > 10 * bound  # the lines' far crossing as lever (20 x)
    assert _Problem(ee, pert, DEFAULT, "highspy", 0.0, bound).reach <= bound
    _, stats = enumerate_combinations(ee, pert, reach_bound=bound)
    assert stats["reach"] <= bound


def _nearly_parallel_pair(theta: float, lift: float = 0.0001):
    """A 10 mm cube (insertor) over a slab whose top front edge is turned ``theta`` about z from
    the cube's bottom -y edge, 0.5 mm beside it and ``lift`` below: (parts, features, critical
    point with that edge-edge pair, trajectory)."""
    import trimesh

    from pipeline.criticalpoints import CriticalPoint, FeaturePair
    from pipeline.parts import extract_features, part_from_arrays
    from pipeline.trajectory import Pose, Trajectory

    cube = trimesh.creation.box(extents=[0.01, 0.01, 0.01])
    slab = trimesh.creation.box(extents=[0.04, 0.01, 0.01])
    slab.apply_transform(trimesh.transformations.rotation_matrix(theta, [0, 0, 1]))
    slab.apply_translation([0.0, -0.0105, -0.005 - lift - 0.005])
    ins = part_from_arrays(cube.vertices, cube.faces, name="cube")
    con = part_from_arrays(slab.vertices, slab.faces, name="slab")
    fi, fc = extract_features(ins), extract_features(con)
    mids_i = ins.vertices[fi.edges].mean(axis=1)
    E = int(np.argmin(np.linalg.norm(mids_i - np.array([0.0, -0.005, -0.005]), axis=1)))
    top_front = slab.vertices[np.argsort(-(slab.vertices @ np.array([0, 1.0, 1.0])))[:2]].mean(axis=0)
    G = int(np.argmin(np.linalg.norm(con.vertices[fc.edges].mean(axis=1) - top_front, axis=1)))
    pair = FeaturePair("edge-edge", E, G, lift)
    cp = CriticalPoint(0.5, (0.5, 0.5), Pose(np.eye(3), np.zeros(3)), "test", (pair,), (pair,), (), 0.0)
    traj = Trajectory(Pose(np.eye(3), np.array([0, 0, 0.001])), Pose(np.eye(3), np.array([0, 0, -0.001])))
    return ins, con, fi, fc, cp, traj


def test_nearly_parallel_edges_within_the_turn_are_parallel_pairs():
    """Two edges 0.005 rad apart, 0.5 mm beside each other: their lines pass closest 0.1 m off
    both segments. A box turning the insertor by up to 0.0173 rad can turn them parallel, where
    the edge-edge linearisation is singular: the pair is a parallel pair (excluded, with guard
    points along the edges), and the candidates' linearisation error (the model's resolution)
    stays at the box's second order. Before, it was a candidate whose lever was the far
    crossing (0.1 m x 0.0173 rad: an "error" of 1.7 mm; a tessellated rounded rectangular
    peg's arcs made it 0.26 m and every state of the part "below the resolution"). Edges 0.05
    rad apart stay a candidate."""
    from pipeline.contacts import Perturbation, linearise_contacts
    from pipeline.contacts.resolution import linearisation_error

    pert = Perturbation.box(1e-4, 0.01)
    ins, con, fi, fc, cp, traj = _nearly_parallel_pair(0.005)
    contacts, excluded, guards = linearise_contacts(ins, con, cp, traj, pert, insertor_features=fi,
                                                    container_features=fc)
    assert not [c for c in contacts if c.kind == "edge-edge"]
    assert [x for x in excluded if x.pair.kind == "edge-edge" and "nearly parallel edges" in x.reason]
    assert guards  # points along the edges stand guard
    err = linearisation_error(contacts, cp.pose, pert, fi, fc)  # the candidates, as contact_states does
    assert err < (np.sqrt(3) * 0.01) ** 2 * 0.0087  # |dw|^2 |x - p|: the box's second order
    ins, con, fi, fc, cp, traj = _nearly_parallel_pair(0.05)
    contacts, excluded, _ = linearise_contacts(ins, con, cp, traj, pert, insertor_features=fi, container_features=fc)
    assert [c for c in contacts if c.kind == "edge-edge"], excluded


def test_linearisation_error_counts_only_candidates_the_box_brings_inside_their_patches():
    """A candidate whose patch row cannot reach zero anywhere in the box (closed form: the row's
    largest value over the box's corners) is never applicable, so its rows are never used and
    its second-order error does not count; one whose patch the box reaches does."""
    from pipeline.contacts import Perturbation
    from pipeline.contacts.resolution import _reaches_patch, linearisation_error
    from pipeline.contacts.states import Contact
    from pipeline.criticalpoints import FeaturePair
    from pipeline.parts import extract_features, part_from_arrays
    from pipeline.trajectory import Pose
    import trimesh

    cube = trimesh.creation.box(extents=[0.01, 0.01, 0.01])
    part = part_from_arrays(cube.vertices, cube.faces, name="cube")
    fi = extract_features(part)
    pert = Perturbation.box(1e-4, 0.01)
    x, n = np.array([0.2, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])  # a lever of 0.2 m
    row = np.concatenate([n, np.cross(x, n)])

    def contact(offset):
        patch = (np.array([[1.0, 0, 0, 0, 0, 0]]), np.array([offset]))  # inside when offset + dx >= 0
        return Contact(FeaturePair("vertex-face", 0, 0, 0.0), x, n, x, n, None, 0.0, row, (patch,),
                       (np.zeros((0, 6)), np.zeros(0)))

    far, near = contact(-2e-4), contact(-5e-5)  # the box moves dx by 1e-4 at most
    assert not _reaches_patch(far, pert.lower, pert.upper) and _reaches_patch(near, pert.lower, pert.upper)
    pose = Pose(np.eye(3), np.zeros(3))
    assert linearisation_error([far], pose, pert, fi, fi) == 0.0
    err = linearisation_error([near], pose, pert, fi, fi)
    assert err == pytest.approx(linearisation_error([contact(0.0)], pose, pert, fi, fi))
    assert err > 0.5 * 0.2 * 0.01 ** 2  # the lever's second order: the error counts


def test_round_bounds_are_the_circumscribed_polygons():
    """Perturbation.rounded about an oblique axis: LP support values (scipy, over the box and the
    cuts) of the lateral offset and the tilt are the radius across a side, radius / cos(pi / 32)
    at a corner and between the two elsewhere; the sides' normals lie across the axis; an
    asymmetric box is refused."""
    from scipy.optimize import linprog

    box = Perturbation.box([1e-4, 2e-4, 3e-4], [0.01, 0.02, 0.03])
    a = np.array([0.3, -0.4, 0.866])
    a /= np.linalg.norm(a)
    pert = box.rounded(a)
    r, tilt = 1e-4, 0.01
    b1 = pert.cuts[0, :3]  # the first side's normal, across the axis
    b2 = np.cross(a, b1)
    bounds = list(zip(pert.lower, pert.upper))
    for k, (lin, val) in enumerate(((0, r), (3, tilt))):
        for angle, expect in ((0.0, val), (np.pi / 32, val / np.cos(np.pi / 32)), (np.pi / 5, None)):
            d = np.zeros(6)
            d[lin:lin + 3] = np.cos(angle) * b1 + np.sin(angle) * b2
            res = linprog(-d, A_ub=pert.cuts, b_ub=pert.cut_offsets, bounds=bounds, method="highs")
            got = -res.fun
            if expect is not None:
                assert got == pytest.approx(expect, rel=1e-9), (k, angle)
            else:
                assert val <= got <= val / np.cos(np.pi / 32) * (1 + 1e-12)
    assert abs(b1 @ a) < 1e-12
    with pytest.raises(InputError, match="symmetric"):
        Perturbation(-np.ones(6) * 1e-4, np.ones(6) * 2e-4).rounded([0, 0, 1])


def test_round_bounds_keep_a_subset_of_the_box_states():
    """AGH square peg, enumeration alone (verify=False): with the round bounds every possible set is
    one of the box's (a disc inside the box: margins can only shrink), some of the box's (corner
    states) are gone, every witness lies inside the circumscribed polygons, and the problem keeps
    its 8 symmetries (the polygons are checked onto themselves)."""
    from pipeline.contacts import contact_states_along

    s = configured_pair(CONFIGS / "agh_square.yaml")
    h = contact_horizon(s.cfg, s.con)
    axis = s.traj.twist()[:3] / np.linalg.norm(s.traj.twist()[:3])
    round_ = s.pert.rounded(axis)
    got = {}
    for name, pert in (("box", s.pert), ("round", round_)):
        got[name] = contact_states_along(s.ins, s.con, s.traj, s.cps, pert, clearance=s.cfg.contacts.clearance,
                                         insertor_features=s.fi, container_features=s.fc, horizon=h, verify=False)
    fewer = 0
    r, tilt = round_.cut_offsets[0], round_.cut_offsets[-1]
    for a, b in zip(got["box"], got["round"]):
        A, B = {c.contacts for c in a.combinations}, {c.contacts for c in b.combinations}
        assert B <= A
        fewer += len(A - B)
        assert b.stats["symmetries"] == a.stats["symmetries"] == 8
        for c in b.combinations:
            w = np.asarray(c.witness)
            lat, tw = w[:3] - (w[:3] @ axis) * axis, w[3:] - (w[3:] @ axis) * axis
            assert np.linalg.norm(lat) <= r / np.cos(np.pi / 32) * (1 + 1e-9)
            assert np.linalg.norm(tw) <= tilt / np.cos(np.pi / 32) * (1 + 1e-9)
    assert fewer > 0


def test_cross_helper_is_numpys_cross():
    """The contacts' cross product (a fast path for two vectors, broadcast otherwise) against
    np.cross, real and complex (the complex-step rows use it)."""
    from pipeline.contacts.states import _cross

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(_cross(a, b), np.cross(a, b), rtol=0, atol=1e-15)
    A = rng.normal(size=(4, 3)) + 1j * rng.normal(size=(4, 3))
    np.testing.assert_allclose(_cross(A, b), np.cross(A, b), rtol=0, atol=1e-14)
    z = a + 1e-20j * b
    np.testing.assert_allclose(_cross(z, b).imag, 1e-20 * np.cross(b, b), atol=1e-35)
    np.testing.assert_allclose(_cross(z, a).imag, 1e-20 * np.cross(b, a), rtol=1e-12)


def test_features_behind_a_face_beside_a_corner_are_no_obstacles_of_it(tmp_path):
    """A triangular peg (5 mm circumradius, 30 um clearance) seated in a blind hole: the hole's
    rim runs past each of the peg's corners, so points of it lie within reach of a peg face,
    over the face and behind its plane, yet outside the peg (the corner's other face is between
    them). Read as obstacles of that face they penetrated it by about 0.1 mm at the nominal
    pose and left the seated point no contact state at all (0 combinations). They are excluded
    (each one checked outside the peg by its distance to the mesh and the ray test), and the
    seated peg's states on the floor are found."""
    import trimesh

    from pipeline.distance import point_mesh_distance

    peg = trimesh.creation.cylinder(5.0, 20.0, sections=3)
    peg.apply_translation([0, 0, 10.0])
    hole = trimesh.creation.cylinder(5.06, 10.01, sections=3)
    hole.apply_translation([0, 0, 10.005])
    block = trimesh.creation.box([30, 30, 15])
    block.apply_translation([0, 0, 7.5])
    block = block.difference(hole)
    peg.export(tmp_path / "peg.stl")
    block.export(tmp_path / "block.stl")
    cfg = tmp_path / "tri.yaml"
    cfg.write_text(f"name: triangular peg\ninsertor: {{mesh: {(tmp_path / 'peg.stl').as_posix()}, unit: mm}}\n"
                   f"container: {{mesh: {(tmp_path / 'block.stl').as_posix()}, unit: mm}}\ntrajectory: {{mode: auto}}\n")
    s = configured_pair(cfg)
    cp = s.cps[-1]
    assert cp.pose.translation[2] == pytest.approx(5.05e-3, abs=5e-6)  # the floor within the horizon
    states = contact_states(s.ins, s.wide, cp, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                            horizon=contact_horizon(s.cfg, s.con))
    assert len(states.combinations) > 0 and states.stats["complete"]
    floor = [c for c in states.candidates if c.kind == "vertex-face" and abs(c.normal[2]) > 0.99]
    on_floor = {k for k, c in enumerate(states.candidates) if c in floor}
    assert floor and any(set(combo.contacts) <= on_floor for combo in states.combinations)
    # The exclusion, as the reachable obstacles see it: every feature point left out for lying
    # behind a face is outside the peg at the pose (not a penetration the pose has).
    from pipeline.contacts import reachable_obstacles

    kept = reachable_obstacles(s.ins, s.wide, cp, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                               behind=None)
    cut = reachable_obstacles(s.ins, s.wide, cp, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                              behind=states.stats["geometric_tolerance"])
    left = {(c.pair, tuple(np.round(c.point, 12))) for c in cut}
    behind = [c for c in kept if (c.pair, tuple(np.round(c.point, 12))) not in left]
    assert behind and len(cut) == len(kept) - len(behind)
    assert all(c.gap < -1e-5 for c in behind)  # read as penetrating by more than 10 um
    points = np.array([cp.pose.rotation.T @ (c.point - cp.pose.translation) for c in behind])  # insertor frame
    mesh = s.ins.trimesh()
    assert not np.any(mesh.contains(points))
    assert np.all(point_mesh_distance(points, mesh.triangles) > 1e-5)  # outside by more than 10 um
