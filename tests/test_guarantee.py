import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.guarantee import check_guarantee, find_violating_preimage
from pipeline.paper import WHITNEY_COUNTEREXAMPLE as CE
from pipeline.paper import whitney_halfspace, whitney_two_point
from pipeline.polyhedron import Polyhedron


def test_section2_counterexample_reproduces():
    P, A = whitney_two_point(CE["mu"], CE["L"], CE["r"])
    w = CE["wrench"]
    # The paper's forces produce the wrench, violate constraint (2) and satisfy (3).
    np.testing.assert_allclose(A @ CE["forces"], w)
    slack = P.normals @ CE["forces"] - P.offsets
    assert slack[0] > 0 and slack[1] <= 0
    # The wrench satisfies the projected constraint 3/8 Fx + Fy + 1/2 M <= 0.
    assert whitney_halfspace(CE["mu"], CE["L"], CE["r"]).contains(w)
    assert 3 / 8 * w[0] + w[1] + 0.5 * w[2] <= 0
    # The LP finds a preimage violating (2), and one violating (3).
    for row in (0, 1):
        pre = find_violating_preimage(P, A, w, row)
        assert pre.found and pre.violation > 0
        np.testing.assert_allclose(A @ pre.forces, w, atol=1e-9)
        assert P.normals[row] @ pre.forces > P.offsets[row]


def test_theorem3_corollary_no_preimage_violates_the_whole_tuple():
    P, A = whitney_two_point(CE["mu"], CE["L"], CE["r"])
    pre = find_violating_preimage(P, A, CE["wrench"], [0, 1])
    assert not pre.found and pre.violation <= 1e-9
    # Outside the projected halfspace, a preimage violating both exists (theorem 3's contrapositive).
    outside = CE["wrench"] + np.array([0.0, 5.0, 0.0])
    assert not whitney_halfspace(CE["mu"], CE["L"], CE["r"]).contains(outside)
    assert find_violating_preimage(P, A, outside, [0, 1]).found


def test_check_guarantee_verdicts():
    P, A = whitney_two_point(CE["mu"], CE["L"], CE["r"])
    report = check_guarantee(P, A, CE["wrench"])
    assert report.verdict == "necessary only" and set(report.witnesses) == {0, 1}
    # One contact alone: A is injective on R^2, so a wrench in the image has one preimage, and if
    # that preimage satisfies the constraint the wrench is guaranteed.
    P1 = Polyhedron(P.normals[:1, :2], P.offsets[:1])
    A1 = A[:, :2]
    f = np.array([1.0, 1.0])  # mu f1x - f1y = -0.75 <= 0
    assert check_guarantee(P1, A1, A1 @ f).verdict == "guaranteed"
    assert check_guarantee(P1, A1, A1 @ np.array([1.0, -1.0])).verdict == "necessary only"
    # A wrench outside range(A) has no preimage at all.
    assert check_guarantee(P1, A1, np.array([1.0, 0.0, 5.0])).verdict == "unrealisable"


def test_physical_constraints_restrict_the_search():
    P, A = whitney_two_point(CE["mu"], CE["L"], CE["r"])
    # Require contact 1 to push with f1y >= 10 (far inside constraint (2)'s side for small f1x).
    physical = Polyhedron(np.array([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]]),
                          np.array([-10.0, 1.0, 1.0]))
    w = A @ np.array([0.0, 10.0, 0.5, 1.0])
    pre = find_violating_preimage(P, A, w, 0, physical=physical)
    assert not pre.found  # mu f1x - f1y <= 0.25 - 10 < 0 for every admissible force


def test_bad_arguments():
    P, A = whitney_two_point(0.25, 1.0, 1.0)
    with pytest.raises(InputError, match="wrench must have length 3"):
        find_violating_preimage(P, A, [1.0, 2.0], 0)
    with pytest.raises(InputError, match="violate must name rows 0..1"):
        find_violating_preimage(P, A, [1.0, 2.0, 3.0], 5)
