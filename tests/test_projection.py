import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.errors import InputError, ProjectionError
from pipeline.paper import whitney_halfspace
from pipeline.polyhedron import Polyhedron
from pipeline.projection import ktuple_candidates, project, separable_blocks, verify_projection
from pipeline.testing import (assert_same_region, random_contact_problem, random_dense_polytope,
                              region_difference)

SETTINGS = dict(derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def check_against_dd_and_lp(P, A, methods, *, lp_limit=400):
    """Every method agrees with dd; the agreed region is valid, tight, irredundant and complete by LP."""
    ref = project(P, A, method="dd").region
    results = {m: project(P, A, method=m).region for m in methods}
    for m, region in results.items():
        assert_same_region(region, ref, 1e-6, what=f"{m} vs dd")
    if ref.normals.shape[0] <= lp_limit:
        rng = np.random.default_rng(0)
        dirs = np.vstack([ref.normals, rng.standard_normal((20, A.shape[0]))]) if not ref.empty else None
        report = verify_projection(P, None, A, ref, directions=dirs)
        assert report["ok"], report["messages"]
    return ref


# ------------------------------------------------------------------ the paper's section 2
def test_whitney_two_point_matches_closed_form(whitney):
    mu, L, r, P, A = whitney
    expected = whitney_halfspace(mu, L, r)
    for method in ("ktuple", "dd", "block", "auto"):
        region = project(P, A, method=method).region
        assert_same_region(region, expected.canonical(), 1e-9, what=method)
    # The regime boundary is L = 2 mu r: one facet above it, none (all of R^3) below.
    assert region.normals.shape[0] == (1 if L >= 2 * mu * r else 0)


# ------------------------------------------------------------------ property tests against dd
@settings(max_examples=25, **SETTINGS)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), m=st.integers(3, 5), kind=st.sampled_from(["peg", "random"]))
def test_separable_contact_polyhedra(seed, n, m, kind):
    P, A = random_contact_problem(np.random.default_rng(seed), n, m, kind)
    ref = check_against_dd_and_lp(P, A, ["block", "auto"])
    # One contact's wrenches span range(A_i) (3-D); two contacts' a 5-D set (no torque about the
    # line through the two points); three or more, generically 6-D.
    expected_eqs = {1: 3, 2: 1}.get(n, 0)
    assert ref.eq_normals.shape[0] == expected_eqs


@settings(max_examples=6, **SETTINGS)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(5, 8), m=st.integers(3, 4))
def test_separable_contact_polyhedra_many_contacts(seed, n, m):
    P, A = random_contact_problem(np.random.default_rng(seed), n, m, "peg")
    check_against_dd_and_lp(P, A, ["block"], lp_limit=150)


@settings(max_examples=15, **SETTINGS)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(6, 10), n1=st.integers(4, 6), bounded=st.booleans())
def test_dense_polyhedra(seed, m, n1, bounded):
    rng = np.random.default_rng(seed)
    P = random_dense_polytope(rng, m, n1, bounded=bounded)
    A = rng.standard_normal((3, n1))
    methods = ["auto", "block"]
    if bounded or project(P, A, method="dd").region.normals.shape[0]:
        methods.append("ktuple")  # dense random inputs are full-dimensional with trivial lineality
    check_against_dd_and_lp(P, A, methods)
    assert project(P, A, method="auto").stats["method"] == "dd"


def test_duplicated_and_parallel_rows_do_not_change_the_image(rng):
    P, A = random_contact_problem(rng, 3, 4, "peg")
    N = np.vstack([P.normals, 3.0 * P.normals[:4], P.normals[:2]])
    d = np.concatenate([P.offsets, 3.0 * P.offsets[:4], P.offsets[:2] + 1.0])  # parallel, looser
    base = project(P, A).region
    for method in ("dd", "block", "auto"):
        assert_same_region(project(N, d, A, method=method).region, base, 1e-6, what=method)


def test_rank_deficient_map_gives_a_lower_dimensional_image(rng):
    P = random_dense_polytope(rng, 10, 5)
    A = rng.standard_normal((3, 2)) @ rng.standard_normal((2, 5))  # rank 2
    region = check_against_dd_and_lp(P, A, ["auto"])
    assert region.eq_normals.shape[0] == 1
    np.testing.assert_allclose(region.eq_normals @ A, 0.0, atol=1e-9)  # orthogonal to range(A)
    with pytest.raises(ProjectionError, match="rank below 3"):
        project(P, A, method="ktuple")


def test_unbounded_block_with_free_variables():
    # Block 1: f0 >= 1 ; block 2: nothing constrains f1 (a free variable); A sums them.
    N = np.array([[-1.0, 0.0]])
    region = project(N, [-1.0], np.array([[1.0, 0.0], [0.0, 1.0]]), method="block").region
    assert_same_region(region, Polyhedron(np.array([[-1.0, 0.0]]), np.array([-1.0])), 1e-9)


def test_empty_input(rng):
    P, A = random_contact_problem(rng, 3, 4, "peg")
    # Contact 0: n . f >= f_min and n . f <= f_max; add n . f <= f_min - 1: empty.
    N = np.vstack([P.normals, P.normals[0]])
    d = np.concatenate([P.offsets, [-P.offsets[0] - 1.0]])
    N[-1] = -N[-1]
    for method in ("dd", "block", "auto"):
        region = project(N, d, A, method=method).region
        assert region.empty and region.normals.shape[0] == 0
    assert verify_projection(N, d, A, project(N, d, A).region)["ok"]
    with pytest.raises(ProjectionError, match="empty"):
        project(N, d, A, method="ktuple")


def test_ktuple_refuses_where_it_is_not_exact():
    # NOTES.md: x1 <= 0 in R^3 onto x1 has image x1 <= 0, but no 3-tuple exists.
    with pytest.raises(ProjectionError, match="fewer than k"):
        project([[1.0, 0.0, 0.0]], [0.0], [[1.0, 0.0, 0.0]], method="ktuple")
    assert_same_region(project([[1.0, 0.0, 0.0]], [0.0], [[1.0, 0.0, 0.0]]).region,
                       Polyhedron(np.array([[1.0]]), np.array([0.0])), 1e-9)
    # -1 <= x1 <= 0 in R^3 onto (x1, x2): the lineality span(e2, e3) meets ker A = span(e3).
    with pytest.raises(ProjectionError, match="lineality space"):
        project([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], [0.0, 1.0], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], method="ktuple")
    with pytest.raises(ProjectionError, match="lower-dimensional"):
        project(Polyhedron(np.eye(3), np.ones(3), np.array([[1.0, 1.0, 1.0]]), np.array([0.0])),
                np.eye(2, 3), method="ktuple")


def test_vectorised_ktuple_matches_the_per_tuple_loop(section5, rng):
    cases = [section5, (random_dense_polytope(rng, 9, 6), rng.standard_normal((3, 6)))]
    for P, A in cases:
        nv, ov, cv = ktuple_candidates(P.normals, P.offsets, A)
        nl, ol, cl = ktuple_candidates(P.normals, P.offsets, A, vectorized=False)
        assert cv == cl
        rows_v, rows_l = np.c_[nv, ov], np.c_[nl, ol]
        rows_v = rows_v[np.lexsort(np.round(rows_v, 8).T[::-1])]
        rows_l = rows_l[np.lexsort(np.round(rows_l, 8).T[::-1])]
        np.testing.assert_allclose(rows_v, rows_l, atol=1e-9)


def test_ktuple_candidates_are_valid_halfspaces(section5):
    # Theorem 2: every halfspace passing the side test contains the image.
    P, A = section5
    normals, offsets, counters = ktuple_candidates(P.normals, P.offsets, A)
    assert normals.shape[0] == counters["boundary"] > 0
    image = project(P, A, method="dd").region
    for a, b in zip(normals, offsets):
        assert image.support(a) <= b + 1e-9


def test_separable_blocks_finds_contacts(section5):
    P, _ = section5
    blocks = separable_blocks(P)
    # Contact 1 constrains f1y, f1z (f1x is free), contact 2 f2x, f2y (f2z free), contact 3 f3x, f3z.
    cols = sorted(tuple(c.tolist()) for c, _, _ in blocks)
    assert cols == [(0,), (1, 2), (3, 4), (5,), (6, 8), (7,)]


def test_auto_picks_block_for_separable_input(section5):
    P, A = section5
    assert project(P, A).stats["method"] == "block"


@pytest.mark.parametrize("args, message", [
    (([[1.0, np.inf]], [1.0], [[1.0, 0.0]]), r"N has a non-finite entry inf"),
    (([[1.0, 0.0]], [1.0, 2.0], [[1.0, 0.0]]), r"d must have length 1; got shape \(2,\)"),
    (([[1.0, 0.0]], [1.0], [[1.0, 0.0, 0.0]]), r"A must have 2 columns .* got shape \(1, 3\)"),
    (([[1.0, 0.0]], [1.0], [1.0, 0.0]), r"A must be a 2-D array; got an array of shape \(2,\)"),
    (([[1.0, 0.0], [0.0, 0.0]], [1.0, 1.0], [[1.0, 0.0]]), r"N row 1 is all zeros"),
    (([1.0, 0.0], [1.0], [[1.0, 0.0]]), r"N must be a 2-D array"),
])
def test_bad_input(args, message):
    with pytest.raises(InputError, match=message):
        project(*args)


def test_unknown_method():
    with pytest.raises(InputError, match="method must be one of"):
        project([[1.0, 0.0]], [1.0], [[1.0, 0.0]], method="fourier")


def test_region_difference_detects_a_missing_facet(section5):
    P, A = section5
    region = project(P, A).region
    fewer = Polyhedron(region.normals[1:], region.offsets[1:])
    assert region_difference(region, fewer) == np.inf
    report = verify_projection(P, None, A, fewer, directions=region.normals)
    assert not report["ok"] and report["incomplete"] == [0]


def test_cddlib_numerical_inconsistency_is_retried_and_right():
    """Five halfspaces in R^3 from a filleted peg's seated state on which cddlib's floating-point
    double description stops with 'Numerical inconsistency' (this build has no exact arithmetic):
    generators_from_halfspaces retries at 12 significant digits, and the generators' support
    values equal the LP's (HiGHS) in every direction where the set is bounded."""
    from scipy.optimize import linprog

    from pipeline.doubledescription import _cdd, _cdd_generators, generators_from_halfspaces

    array = np.array([[-1.0000000000000002, -0.8314696123025267, -0.5555702330196022, 1.762789766773558e-07],
                      [50.00000000000001, 0.8314696123025267, 0.5555702330196022, -1.762789766773558e-07],
                      [0.0, 0.20166120717733194, 0.1347455746449534, 0.9701424573913785],
                      [0.0, -0.7406432969864604, 0.6718984347570708, 1.559069357541874e-07],
                      [0.0, 0.3373212927494388, -0.9413895821910515, -7.03990721757721e-08]])
    try:
        _cdd_generators(_cdd(), array, set())
        plain_fails = False
    except RuntimeError:
        plain_fails = True
    N, d = -array[:, 1:], array[:, 0]
    gen = generators_from_halfspaces(N, d)
    assert gen.points.shape[0] >= 1
    rng = np.random.default_rng(0)
    checked = 0
    for c in rng.normal(size=(40, 3)):
        res = linprog(-c, A_ub=N, b_ub=d, bounds=[(None, None)] * 3, method="highs")
        unbounded_gen = gen.rays.shape[0] and (gen.rays @ c).max() > 1e-9 or gen.lines.shape[0] and \
            np.abs(gen.lines @ c).max() > 1e-9
        if res.status == 3:
            assert unbounded_gen
            continue
        assert res.status == 0 and not unbounded_gen
        assert float((gen.points @ c).max()) == pytest.approx(-res.fun, abs=1e-7 * (1 + abs(res.fun)))
        checked += 1
    assert checked > 0
    assert plain_fails  # the input still trips cddlib's floating point (else this test checks nothing new)
