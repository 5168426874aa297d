import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InfeasibleError, InputError, UnboundedError
from pipeline.polyhedron import Polyhedron
from pipeline.testing import assert_same_region


def test_bad_input_names_the_argument():
    with pytest.raises(InputError, match=r"normals has a non-finite entry nan at \(0, 1\)"):
        Polyhedron([[1.0, np.nan]], [1.0])
    with pytest.raises(InputError, match=r"offsets must have length 2; got shape \(3,\)"):
        Polyhedron(np.eye(2), [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="normals row 1 is all zeros"):
        Polyhedron([[1.0, 0.0], [0.0, 0.0]], [1.0, 1.0])
    with pytest.raises(InputError, match="eq_normals must have 2 columns"):
        Polyhedron(np.eye(2), [1.0, 1.0], [[1.0, 0.0, 0.0]], [0.0])
    with pytest.raises(InputError, match="must be a 2-D array"):
        Polyhedron([1.0, 2.0], [1.0])


def test_contains_and_support(unit_box):
    assert unit_box.contains([0.5, 0.5])
    assert not unit_box.contains([1.5, 0.5])
    np.testing.assert_array_equal(unit_box.contains([[0, 0], [2, 0], [1, 1]]), [True, False, True])
    assert unit_box.support([1.0, 2.0]) == pytest.approx(3.0)
    assert Polyhedron(np.array([[1.0, 0.0]]), np.array([1.0])).support([0.0, 1.0]) == np.inf


def test_emptiness():
    P = Polyhedron(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.0, -1.0]))  # x <= 0 and x >= 1
    assert P.is_empty()
    assert P.canonical().empty
    assert not Polyhedron(np.array([[1.0, 0.0]]), np.array([0.0])).is_empty()
    with pytest.raises(InfeasibleError):
        P.chebyshev_center()
    with pytest.raises(InfeasibleError):
        P.support([1.0, 0.0])


def test_implicit_equalities_and_canonical_form_do_not_depend_on_the_rows():
    # The segment x = 1, 0 <= y <= 2, described twice: once with x <= 1 and x >= 1 as inequalities,
    # once with a skewed equality and extra redundant rows.
    P = Polyhedron(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), np.array([1.0, -1.0, 2.0, 0.0]))
    Q = Polyhedron(np.array([[0.0, 2.0], [0.0, -1.0], [1.0, 1.0], [3.0, 3.0]]), np.array([4.0, 0.0, 10.0, 30.0]),
                   np.array([[-2.0, 0.0]]), np.array([-2.0]))
    cp, cq = P.canonical(), Q.canonical()
    assert cp.eq_normals.shape == (1, 2) and cp.normals.shape == (2, 2)
    np.testing.assert_allclose(cp.eq_normals, [[1.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(cp.eq_offsets, [1.0], atol=1e-12)
    assert_same_region(cp, cq, 1e-9)
    # Every canonical inequality normal is a unit vector orthogonal to the equality normals.
    np.testing.assert_allclose(np.linalg.norm(cp.normals, axis=1), 1.0)
    np.testing.assert_allclose(cp.normals @ cp.eq_normals.T, 0.0, atol=1e-12)


def test_redundant_and_duplicate_rows_are_removed(unit_box):
    N = np.vstack([unit_box.normals, [[1.0, 1.0]], [[3.0, 0.0]], [[2.0, 0.0]]])
    d = np.concatenate([unit_box.offsets, [5.0], [3.0], [2.5]])
    c = Polyhedron(N, d).canonical()
    assert c.normals.shape[0] == 4
    assert_same_region(c, unit_box.canonical(), 1e-9)


def test_intersection(unit_box):
    shifted = Polyhedron(unit_box.normals, unit_box.offsets + np.array([0.5, 0.0, -0.5, 0.0]))
    both = unit_box.intersect(shifted).canonical()
    assert both.contains([0.75, 0.5]) and not both.contains([0.25, 0.5])
    with pytest.raises(InputError, match="dimensions 2 and 3"):
        unit_box.intersect(Polyhedron.whole_space(3))


def test_chebyshev_center_under_a_metric():
    box = Polyhedron(np.vstack([np.eye(2), -np.eye(2)]), np.array([2.0, 1.0, 0.0, 0.0]))  # [0,2] x [0,1]
    c, r = box.chebyshev_center()
    assert r == pytest.approx(0.5)
    # Metric |x|_M with M = diag(1, 4): the ball reaches r in x and r/2 in y, so r = 1, centre (1, 0.5).
    c, r = box.chebyshev_center(metric=[1.0, 4.0])
    assert r == pytest.approx(1.0)
    np.testing.assert_allclose(c, [1.0, 0.5], atol=1e-9)
    with pytest.raises(InputError, match="positive definite"):
        box.chebyshev_center(metric=[1.0, -1.0])


def test_chebyshev_center_of_a_lower_dimensional_set():
    seg = Polyhedron(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([2.0, 0.0]), np.array([[1.0, 0.0]]), np.array([1.0]))
    c, r = seg.chebyshev_center()
    np.testing.assert_allclose(c, [1.0, 1.0], atol=1e-9)
    assert r == pytest.approx(1.0)
    with pytest.raises(UnboundedError):
        Polyhedron(np.array([[1.0, 0.0]]), np.array([0.0])).chebyshev_center()


def test_boundedness(unit_box):
    assert unit_box.is_bounded()
    assert not Polyhedron(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), np.zeros(3)).is_bounded()
    assert Polyhedron(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.0, -1.0])).is_bounded()  # empty
    # A bounded segment inside a line: bounded although its inequalities alone do not span R^2.
    seg = Polyhedron(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([2.0, 0.0]), np.array([[1.0, 0.0]]), np.array([1.0]))
    assert seg.is_bounded()


def test_affine_hull():
    flat = Polyhedron(np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0],
                                [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]), np.array([1.0, 1.0, 1.0, 1.0, 2.0, -2.0]))
    hull = flat.affine_hull()
    np.testing.assert_allclose(hull.eq_normals, [[0.0, 0.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(hull.eq_offsets, [2.0], atol=1e-12)
    assert hull.normals.shape[0] == 0


def test_dict_round_trip(unit_box):
    data = json.loads(json.dumps(unit_box.to_dict()))
    back = Polyhedron.from_dict(data)
    np.testing.assert_array_equal(back.normals, unit_box.normals)
    assert back.empty is False and back.dim == 2
    with pytest.raises(InputError, match="region has no field 'offsets'"):
        Polyhedron.from_dict({"dim": 2, "normals": []}, name="region")
    with pytest.raises(InputError, match=r"region.normals must have 2 columns"):
        Polyhedron.from_dict({"dim": 2, "normals": [[1, 2, 3]], "offsets": [1]}, name="region")


def test_emptiness_of_nearly_empty_cones_is_decided_by_the_largest_slack():
    """Sixteen merged wrench regions of the small square peg and one more (tests/data): empty by
    3.5e-4 in the largest slack of their unit rows, yet HiGHS's plain feasibility program (both
    interfaces) and cddlib in floating point return a "point" near 1e13 whose rows hold only by
    cancellation. is_empty must say empty, and a Farkas certificate (y >= 0, N^T y = 0,
    d^T y < 0, solved as its own program by scipy) must agree."""
    from pipeline.doubledescription import generators_from_halfspaces
    from pipeline.lp import solve_lp

    data = np.load(Path(__file__).with_name("data") / "nearly_empty_cones.npz")
    N, d = data["N"], data["d"]
    assert Polyhedron(N, d).is_empty()
    m = N.shape[0]
    cert = solve_lp(d, None, None, np.vstack([N.T, np.ones((1, m))]), np.r_[np.zeros(N.shape[1]), 1.0],
                    [(0.0, None)] * m, backend="scipy")
    assert cert.optimal and cert.value < -1e-4
    assert np.abs(N.T @ cert.x).max() < 1e-9
    # The trap: a floating-point "generator" far away that does not satisfy the rows.
    gen = generators_from_halfspaces(N, d)
    if gen.points.shape[0]:
        assert np.abs(gen.points).max() > 1e9 and (gen.points @ N.T - d).max() > 1e-5
    # Not vacuous: dropping the rows the certificate uses leaves a nonempty set.
    keep = cert.x < 1e-12
    assert not Polyhedron(N[keep], d[keep]).is_empty()


def test_clarkson_irredundant_rows_match_one_program_per_row():
    """The output-sensitive redundancy removal keeps exactly the rows the plain method keeps, on
    bounded and unbounded sets, with equalities, and with many redundant rows."""
    from pipeline.polyhedron import _irredundant_rows_plain, irredundant_rows

    rng = np.random.default_rng(3)
    fewer = 0
    for trial in range(40):
        n = int(rng.integers(2, 6))
        m = int(rng.integers(20, 80))
        N = rng.standard_normal((m, n))
        if trial % 3 == 0:
            N[:, 0] = np.abs(N[:, 0]) + 0.1  # recedes along -e_0: unbounded
        N /= np.linalg.norm(N, axis=1)[:, None]
        d = rng.uniform(0.5, 2.0, m) * (1 + 3 * (rng.random(m) < 0.5))  # half pushed far out: redundant
        if trial % 4 == 1:  # in the hyperplane x_0 = 0.1 (rows orthogonal to it, as canonical() leaves them)
            E, e = np.eye(n)[:1], np.array([0.1])
            N[:, 0] = 0.0
            keep = np.linalg.norm(N, axis=1) > 1e-6
            N, d = N[keep] / np.linalg.norm(N[keep], axis=1)[:, None], d[keep]
        else:
            E, e = np.zeros((0, n)), np.zeros(0)
        a = irredundant_rows(N, d, E, e)
        assert set(a.tolist()) == set(_irredundant_rows_plain(N, d, E, e).tolist())
        fewer += len(a) < N.shape[0]
    assert fewer > 30  # not vacuous: most inputs had redundant rows


@pytest.mark.parametrize("seed", range(5))
def test_merge_duplicates_small_path_matches_the_k_d_tree_path(seed, monkeypatch):
    import pipeline.polyhedron as poly

    rng = np.random.default_rng(seed)
    base = rng.standard_normal((12, 4))
    base /= np.linalg.norm(base, axis=1)[:, None]
    # Clusters of near-copies (within the tolerance, chained), in shuffled order.
    rows = np.vstack([base] + [base[:5] + 3e-8 * k * rng.uniform(-1, 1, (5, 4)) for k in (1, 2)])
    d = rng.uniform(0, 1, rows.shape[0])
    order = rng.permutation(rows.shape[0])
    rows, d = rows[order], d[order]
    small = poly.merge_duplicates(rows, d)
    monkeypatch.setattr(poly, "_SMALL_MERGE", 0)
    large = poly.merge_duplicates(rows, d)
    assert small[0].shape[0] == large[0].shape[0] == 12
    assert np.array_equal(small[0], large[0]) and np.array_equal(small[1], large[1])


def test_support_where_every_presolving_highs_solver_stopped():
    """A region of the AGH hexagonal peg (edge route) with two rows 1e-7 from parallel, asked
    for its support along one of them: HiGHS's simplex and interior point solvers with presolve
    all stopped with status "Not Set" (a BackendError before); without presolve the interior
    point method solves it. The support is that row's offset: an upper bound by the row itself,
    and attained, since the row is a facet."""
    data = np.load(Path(__file__).resolve().parent / "data" / "support_not_set.npz")
    region = Polyhedron(data["N"], data["d"])
    c = data["c"]
    row = int(np.argmin(np.abs(region.normals - c).max(axis=1)))
    assert np.abs(region.normals[row] - c).max() < 1e-12
    assert region.support(c) == pytest.approx(region.offsets[row], abs=1e-6)


def test_trusted_construction_is_the_checked_one_without_the_checks():
    """Polyhedron.trusted (the stages' own results) gives what the constructor gives, read-only
    and copied, and the force rows built with it equal rows built the checked way."""
    from pipeline.forceconstraints import combination_force_constraints, contact_force_constraints

    rng = np.random.default_rng(3)
    N, d, E, e = rng.normal(size=(5, 3)), rng.random(5), rng.normal(size=(1, 3)), rng.random(1)
    a, b = Polyhedron(N, d, E, e), Polyhedron.trusted(N, d, E, e)
    for name in ("normals", "offsets", "eq_normals", "eq_offsets"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
        assert not getattr(b, name).flags.writeable
    N[0, 0] = 99.0  # copied, not a view of the caller's array
    assert b.normals[0, 0] != 99.0 and not b.empty and b.dim == 3
    n = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    m = [np.array([1.0, 0.0, 0.0]), None]
    P = combination_force_constraints(n, m)
    G0, h0 = contact_force_constraints(n[0], m[0])
    G1, h1 = contact_force_constraints(n[1], m[1])
    checked = Polyhedron(np.block([[G0, np.zeros_like(G0)], [np.zeros_like(G1), G1]]), np.concatenate([h0, h1]))
    assert np.array_equal(P.normals, checked.normals) and np.array_equal(P.offsets, checked.offsets)
    assert combination_force_constraints(n, m).normals.tobytes() == P.normals.tobytes()  # from the cache
