import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.doubledescription import Generators, generators_from_halfspaces
from pipeline.minkowski import minkowski_halfspaces, polyhedron_edges
from pipeline.polyhedron import Polyhedron
from pipeline.projection import _project_block, project, separable_blocks, verify_projection
from pipeline.testing import assert_same_region, random_contact_problem
from pipeline.tolerances import DEFAULT

SETTINGS = dict(derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _edges_of(N, d):
    N, d = np.asarray(N, float), np.asarray(d, float)
    gen = generators_from_halfspaces(N, d)
    return gen, polyhedron_edges(N, d, np.zeros((0, N.shape[1])), np.zeros(0), gen)


def test_cube_has_twelve_edges_each_along_an_axis():
    N = np.vstack([np.eye(3), -np.eye(3)])
    gen, edges = _edges_of(N, np.ones(6))
    assert gen.points.shape[0] == 8 and edges.shape[0] == 12
    steps = np.abs(gen.points[edges[:, 1]] - gen.points[edges[:, 0]])
    # An edge changes exactly one coordinate, by the side length 2; the diagonals are not edges.
    assert np.allclose(np.sort(steps, axis=1), [0.0, 0.0, 2.0])


def test_slab_cut_by_a_halfspace_has_one_edge_modulo_its_line():
    # 1 <= z <= 3, x + z <= 4 in R^3: lineality along y; two minimal faces (lines), joined by the
    # segment of the face x + z = 4, and a ray along -x from each.
    N = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    gen, edges = _edges_of(N, [-1.0, 3.0, 4.0])
    assert gen.lines.shape[0] == 1 and gen.points.shape[0] == 2
    assert edges.tolist() == [[0, 1]]


def _explicit_sum(images):
    """The sum's generators formed explicitly: every combination of the summands' points."""
    pts = np.array([sum(c) for c in itertools.product(*[g.points for g in images])])
    return Generators(pts, np.vstack([g.rays for g in images]), np.vstack([g.lines for g in images]))


@settings(max_examples=30, **SETTINGS)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), m=st.integers(2, 5),
       kind=st.sampled_from(["peg", "random"]))
def test_facets_from_edges_match_the_hull_of_the_explicit_sum_and_dd(seed, n, m, kind):
    P, A = random_contact_problem(np.random.default_rng(seed), n, m, kind)
    edges_region, stats = _project_block(P, A, DEFAULT, facets="edges")
    hull_region, _ = _project_block(P, A, DEFAULT, facets="hull")
    dd_region = project(P, A, method="dd").region
    assert_same_region(edges_region, hull_region, 1e-6, what="edges vs hull")
    assert_same_region(edges_region, dd_region, 1e-6, what="edges vs dd")


def test_edges_are_used_and_the_hull_is_the_fallback():
    P, A = random_contact_problem(np.random.default_rng(3), 5, 4, "peg")
    region, stats = _project_block(P, A, DEFAULT)
    assert stats["facets"] == "edges"
    # Forced over the limit, the edge enumeration declines and the hull gives the same region.
    blocks = []
    for i in range(5):
        G, h = P.normals[4 * i:4 * i + 4, 3 * i:3 * i + 3], P.offsets[4 * i:4 * i + 4]
        gen, edges = _edges_of(G, h)
        blocks.append((gen.mapped(A[:, 3 * i:3 * i + 3]), edges))
    assert minkowski_halfspaces(blocks, limit=10) is None
    assert_same_region(minkowski_halfspaces(blocks), region, 1e-9, what="direct call")
    hull, hull_stats = _project_block(P, A, DEFAULT, facets="hull")
    assert hull_stats["facets"] == "hull"
    assert_same_region(region, hull, 1e-6, what="edges vs hull")


def test_degenerate_sums_repeated_and_parallel_summands():
    # The same contact three times, plus one whose force set is a scaled copy: many parallel edge
    # directions across summands, and facets spanned by far more than r - 1 directions.
    P1, A1 = random_contact_problem(np.random.default_rng(11), 2, 4, "peg")
    G, h = P1.normals[:4, :3], P1.offsets[:4]
    N = np.zeros((16, 12))
    d = np.zeros(16)
    for i, scale in enumerate([1.0, 1.0, 1.0, 2.0]):
        N[4 * i:4 * i + 4, 3 * i:3 * i + 3] = G
        d[4 * i:4 * i + 4] = h * scale
    A = np.hstack([A1[:, :3]] * 3 + [A1[:, 3:6]])
    P = Polyhedron(N, d)
    region, stats = _project_block(P, A, DEFAULT)
    assert stats["facets"] == "edges"
    assert_same_region(region, project(P, A, method="dd").region, 1e-6, what="edges vs dd")
    report = verify_projection(P, None, A, region)
    assert report["ok"], report["messages"]


def test_facets_the_hull_route_missed():
    """Eight peg-like contacts, five constraints each (the benchmark's seed): the hull route
    (point sums, then joggled qhull) returned 10,338 facets and reached beyond the
    image (by 1e-5 to 0.17) in 67 directions; the edge enumeration's 10,405 facets include those 67, each tight."""
    P, A = random_contact_problem(np.random.default_rng(7 * 1000 + 10 * 8 + 5), 8, 5, "peg")
    region, stats = _project_block(P, A, DEFAULT)
    assert stats["facets"] == "edges"
    missed = np.load(__file__.replace("test_minkowski.py", "data/hull_missed_facets.npy"))
    for a in missed:
        support = -project_support(P, A, a)
        reach = np.max(region.normals @ a)  # the region has a facet with this normal ...
        assert reach == pytest.approx(1.0, abs=1e-9)
        row = np.argmax(region.normals @ a)
        assert region.offsets[row] == pytest.approx(support, abs=1e-7)  # ... tight on the image


def project_support(P, A, a):
    from pipeline.lp import solve_lp

    res = solve_lp(-(A.T @ a), P.normals, P.offsets)
    assert res.optimal
    return res.value


def test_an_interval_is_one_edge():
    # The common tight set of the two endpoints is empty (rank 0 = n - 1): still an edge. Missing
    # it once dropped a facet of two-contact regions of the square peg (golden file).
    gen, edges = _edges_of([[1.0], [-1.0]], [50.0, -1.0])
    assert gen.points.shape[0] == 2 and edges.tolist() == [[0, 1]]


def test_hull_route_refuses_a_sum_too_large_with_a_clear_error(monkeypatch):
    import pipeline.projection as projection
    from pipeline.errors import ProjectionError

    P, A = random_contact_problem(np.random.default_rng(4), 4, 5, "peg")
    monkeypatch.setattr(projection, "_HULL_POINT_LIMIT", 20)
    pattern = r"too large for the hull route: \d+ extreme points after \d of 4 contacts, times \d+ \(limit 20 points\); split"
    with pytest.raises(ProjectionError, match=pattern):
        _project_block(P, A, DEFAULT, facets="hull")
    region, stats = _project_block(P, A, DEFAULT)  # the edge enumeration does not need the points
    assert stats["facets"] == "edges" and region.normals.shape[0] > 0


def test_a_facet_of_a_real_two_contact_region_that_the_hull_routes_missed():
    """AGH hexagonal peg, two contacts (saved from configs/agh_hexagonal.yaml, in the merge's
    dimensionless coordinates). The edge route finds 7 facets; the hull route and lifted dd, 6.
    The seventh is checked here by its definition, with neither route: its offset is the support
    of the image (the sum over contacts of the largest value on cddlib's generators), and the
    generators of the explicit sum that attain it span a 4-dimensional face of the 5-dimensional
    region. Of 66 regions of the square and hexagonal pegs where the routes differed, 56 were such
    missed facets; in one the edge route added a valid, tight but redundant row instead (docs)."""
    data = np.load(__file__.replace("test_minkowski.py", "data/agh_hexagonal_two_contacts.npz"))
    P = Polyhedron(data["N"], data["d"], data["E"], data["e"])
    A = data["A"]
    a, b = data["facet"][:6], data["facet"][6]
    region, stats = _project_block(P, A, DEFAULT)
    assert stats["facets"] == "edges" and region.eq_normals.shape[0] == 1
    assert np.min(np.abs(region.normals - a).max(axis=1)) < 1e-9  # the facet is in the region
    # The referee: each contact's generators from cddlib, then the explicit sum.
    gens = []
    for cols, rows, eq_rows in separable_blocks(P):
        if rows.size == 0 and eq_rows.size == 0:
            gens.append(Generators(np.zeros((1, 6)), np.zeros((0, 6)), A[:, cols].T))
            continue
        g = generators_from_halfspaces(P.normals[np.ix_(rows, cols)], P.offsets[rows],
                                       P.eq_normals[np.ix_(eq_rows, cols)], P.eq_offsets[eq_rows])
        gens.append(g.mapped(A[:, cols]))
    for g in gens:  # the normal is bounded on every contact's set
        assert np.all(np.abs(g.lines @ a) < 1e-9) and np.all(g.rays @ a < 1e-9)
    support = sum(np.max(g.points @ a) for g in gens)
    assert b == pytest.approx(support, abs=1e-9)
    points = np.array([sum(c) for c in itertools.product(*[g.points for g in gens])])
    on = points[np.abs(points @ a - support) <= 1e-9]
    rays = np.vstack([g.rays for g in gens])
    face = np.vstack([on - on[0], rays[np.abs(rays @ a) <= 1e-9], np.vstack([g.lines for g in gens])])
    assert np.linalg.matrix_rank(face, 1e-7) == 4  # a facet of the 5-dimensional region
