"""The admittance model (pipeline.motion): compatible motion and modes, the command region against
closed forms, and the predicted outcome against an independent quadratic program."""

import math

import numpy as np
import pytest
from scipy.optimize import nnls

from pipeline.errors import InputError
from pipeline.motion import StatePredictor, admittance_solution, command_region, state_motion

DOWN = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])  # the nominal twist: insertion along -z
ORIGIN = np.zeros(3)


def test_a_floor_contact_is_seating_and_a_wall_contact_slides_along_the_insertion():
    floor = state_motion([[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]], DOWN, ORIGIN, 0.01)
    assert floor.mode == "seating" and floor.slidings == (None,) and floor.progress < 1e-9
    wall = state_motion([[0.01, 0.0, 0.0]], [[-1.0, 0.0, 0.0]], DOWN, ORIGIN, 0.01)
    assert wall.mode == "sliding" and wall.progress == pytest.approx(1.0)
    assert wall.slidings[0] == pytest.approx([0.0, 0.0, -1.0])
    # A 45-degree chamfer: the translations that keep it closed keep half the insertion speed.
    n = np.array([-1.0, 0.0, 1.0]) / math.sqrt(2.0)
    chamfer = state_motion([[0.01, 0.0, 0.0]], [n], DOWN, ORIGIN, 0.01)
    assert chamfer.mode == "sliding" and chamfer.progress == pytest.approx(0.5)
    v = chamfer.twist[:3] + np.cross(chamfer.twist[3:], [0.01, 0.0, 0.0])
    assert v @ n == pytest.approx(0.0, abs=1e-12)  # the contact stays closed under the compatible motion
    with pytest.raises(InputError, match="nominal twist is zero"):
        state_motion([[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]], np.zeros(6), ORIGIN, 0.01)


def test_one_sliding_contact_region_is_the_closed_form():
    """A wall contact at the reference point (normal +x, sliding -z): the normal force is -Fx, and
    the insertor slides down when Fz < -mu lam; with no torque about the point the rest is free
    but for the slip angle: the friction turned to the slip angle on the slip facets makes them
    exact (the tangential force (Fy, -Fz) within the angle)."""
    mu, f_min, f_max, slip = 0.3, 1.0, 20.0, math.radians(10.0)
    region, labels = command_region([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [[0.0, 0.0, -1.0]], ORIGIN, 0.01, mu=mu,
                                    f_min=f_min, f_max=f_max, slip_angle=slip)
    assert {k for _, k in labels} == {"breaking", "excess", "sliding", "slip"}
    rng = np.random.default_rng(0)
    agree = 0
    for W in rng.uniform([-30, -5, -30, -0.1, -0.1, -0.1], [5, 5, 10, 0.1, 0.1, 0.1], size=(2000, 6)):
        lam = -W[0]
        down = -(W[2] + mu * lam)  # speed along the sliding direction per unit damping
        # Friction opposes the velocity, so a point slides along the applied tangential force
        # (Fy, -Fz): within the slip angle of -z when |Fy| <= tan(slip) (-Fz).
        expected = f_min <= lam <= f_max and down > 0 and abs(W[1]) <= math.tan(slip) * -W[2]
        agree += region.contains(W) == expected
    assert agree == 2000


def test_a_static_contact_pair_holds_a_wrench_by_the_elastic_law():
    """Two floor contacts, seating: a symmetric push shares its force equally; the tangential
    force of a static contact is what keeps it in place (sum of the two equals the lateral push)."""
    pts, ns = [[0.01, 0.0, 0.0], [-0.01, 0.0, 0.0]], [[0.0, 0.0, 1.0]] * 2
    sol = admittance_solution(pts, ns, [None, None], ORIGIN, 0.01, 0.5)
    W = np.array([0.2, 0.0, -10.0, 0.0, 0.0, 0.0])
    assert sol.L @ W == pytest.approx([5.0, 5.0])
    tangential = sol.Q @ W  # per static contact, its two tangent multipliers
    assert np.linalg.norm(sol.T @ W) < 1e-9  # held: no motion
    # The tangential multipliers balance the lateral push (tangent frames as in the module).
    from pipeline.motion import _tangents

    total = sum(t[0] * _tangents(np.array(n), None)[0] + t[1] * _tangents(np.array(n), None)[1]
                for t, n in zip(tangential.reshape(2, 2), ns))
    assert total[:2] == pytest.approx([-0.2, 0.0], abs=1e-9)


def _frictionless_reference(points, normals, W, length):
    """The quasi-static admittance motion without friction by a general solver: ``t`` minimises
    ``0.5 t C t - W t`` with every contact's normal velocity nonnegative. Its dual is a
    nonnegative least-squares problem (Lawson-Hanson, scipy): the forces ``lam >= 0`` minimise
    ``|C^-1/2 (W + J^T lam)|``, and ``t = C^-1 (W + J^T lam)``."""
    C = np.r_[1.0, 1.0, 1.0, [length ** 2] * 3]
    r = np.asarray(points) - ORIGIN
    J = np.hstack([normals, np.cross(r, normals)])
    root = np.sqrt(C)
    lam, _ = nnls(J.T / root[:, None], -W / root)
    t = (W + J.T @ lam) / C
    assert np.all(J @ t >= -1e-9 * np.linalg.norm(W))  # primal feasible: no contact penetrates
    return t, lam


def test_predicted_contacts_and_forces_match_the_frictionless_quadratic_program():
    """Without friction the predictor's choice of closed contacts (the largest subset that
    presses while the others separate) is the solution of the admittance's quadratic program:
    the same contacts press, with the same forces."""
    length = 0.01
    # A peg in a slot, two wall contacts at different heights and one on the chamfer.
    points = np.array([[0.01, 0.0, 0.0], [-0.01, 0.0, 0.02], [0.0, 0.01, 0.01]])
    normals = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -0.6, 0.8]])
    predictor = StatePredictor(DOWN, ORIGIN, length, mu=0.0, f_min=1e-6, f_max=None, slip_angle=math.radians(89.0))
    rng = np.random.default_rng(1)
    checked, sizes = 0, set()
    for W in rng.normal(0.0, [5, 5, 5, 0.05, 0.05, 0.05], size=(60, 6)):
        t, lam = _frictionless_reference(points, normals, W, length)
        out = predictor.outcome((0, 1, 2), points, normals, W)
        pressing = tuple(i for i in range(3) if lam[i] > 1e-5)
        if any(1e-7 < x < 1e-4 for x in lam):
            continue  # at a switch of the active set: either answer is right to round-off
        assert set(out.active) == set(pressing), (W, lam, out)
        assert len(out.forces) == len(out.active)  # the closed subset: every contact in it presses
        for i, f in zip(sorted(out.active), out.forces):
            assert f == pytest.approx(lam[i], rel=1e-4, abs=1e-6)
        checked += 1
        sizes.add(len(pressing))
    assert checked >= 40 and {0, 1, 2} <= sizes  # free, one and two pressing contacts all met


def test_the_predictor_shares_the_closed_subset_among_pushes_of_one_direction():
    """Which contacts stay closed depends on the wrench's direction only (the predictor searches
    once per direction and state): outcomes of scaled wrenches, asked of one predictor in any
    order, equal those of a fresh predictor per wrench, forces scaling with the wrench and the
    f_max verdict changing with its size."""
    points = np.array([[0.01, 0.0, 0.0], [-0.01, 0.0, 0.02], [0.0, 0.01, 0.01]])
    normals = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -0.6, 0.8]])
    kw = dict(mu=0.25, f_min=0.5, f_max=30.0, slip_angle=math.radians(10.0))
    shared = StatePredictor(DOWN, ORIGIN, 0.01, **kw)
    rng = np.random.default_rng(2)
    directions = np.vstack([[[0.0, 0.0, -1.0, 0.0, 0.0, 0.0], [0.05, 0.1, -1.0, 0.0, 0.0, 0.0]],
                            rng.normal(0.0, [5, 5, 5, 0.05, 0.05, 0.05], size=(12, 6))])
    verdicts = set()
    for scale in (1.0, 40.0, 0.1, 7.0):
        for W in directions:
            a = shared.outcome((0, 1, 2), points, normals, scale * W)
            b = StatePredictor(DOWN, ORIGIN, 0.01, **kw).outcome((0, 1, 2), points, normals, scale * W)
            assert a == b
            verdicts.add((a.ok, a.reason is not None and "f_max" in a.reason))
    assert (False, True) in verdicts and (True, False) in verdicts  # some sizes exceed f_max, some pass


def test_a_seating_state_whose_contacts_cannot_all_stick_settles_with_one_sliding():
    """A chamfered round peg (5 mm radius, 0.4 mm chamfer) tilted in a blind hole: its bottom rim
    on the floor at x = 4.6 mm, its side against the bore beside it, pushed down with 20 N at its
    bottom centre, mu = 0.25. Every subset with its contacts static is inconsistent (both: the
    bore contact would pull; the floor alone: the peg turns into the bore), which the predictor
    used to report as "no consistent set of closed contacts". The peg tips about its rim, the
    bore contact sliding: the predictor finds that, and its normal forces solve the rigid
    quasi-static equations (least squares: the admittance C t = W + contact wrenches, the floor
    contact fixed, the bore contact's normal velocity zero, its friction mu lambda against its
    own tangential velocity), with both forces pressing."""
    x = np.array([[4.6e-3, 0.0, 0.0], [-0.9755e-3, 4.9039e-3, 0.4e-3]])
    n = np.array([[0.0, 0.0, 1.0], [0.195, -0.981, 0.0]])
    n[1] /= np.linalg.norm(n[1])
    ref, L, mu = np.zeros(3), 0.0206, 0.25
    W = np.array([0.0, 0.0, -20.0, 0.0, 0.0, 0.0])
    nominal = np.array([0.0, 0.0, -0.01, 0.0, 0.0, 0.0])
    assert state_motion(x, n, nominal, ref, L).mode == "seating"
    for A in ([0, 1], [0], [1]):  # the all-static (or, alone, the wall's sliding) subsets fail
        m = state_motion(x[A], n[A], nominal, ref, L)
        sol = admittance_solution(x[A], n[A], m.slidings, ref, L, mu)
        t = sol.T @ W
        rest = [i for i in range(2) if i not in A]
        rows = np.c_[n, np.cross(x - ref, n)]
        assert (sol.L @ W).min() < 0 or (rows[rest] @ t).min() < -1e-12
    out = StatePredictor(nominal, ref, L, mu=mu, f_min=1.0, f_max=50.0, slip_angle=math.radians(10)).outcome(
        [0, 1], x, n, W)
    assert out.ok and out.mode == "seating" and min(out.forces) > 0
    # Rigid quasi-static solution of that mode, by least squares, iterating the bore contact's
    # sliding direction to its velocity's: unknowns t (6), floor force (normal + 2 tangential),
    # bore normal force.
    C = np.diag([1, 1, 1, L ** 2, L ** 2, L ** 2])
    a = np.cross(n[0], [1.0, 0, 0]); a /= np.linalg.norm(a)
    b = np.cross(n[0], a)

    def row(p, d):
        return np.r_[d, np.cross(p - ref, d)]

    m1 = np.cross(n[1], [0, 0, 1.0]); m1 /= np.linalg.norm(m1)
    for _ in range(50):
        M = np.zeros((10, 10))
        rhs = np.zeros(10)
        M[:6, :6] = C
        M[:6, 6] = -row(x[0], n[0])
        M[:6, 7] = -row(x[0], a)
        M[:6, 8] = -row(x[0], b)
        M[:6, 9] = -row(x[1], n[1] - mu * m1)
        rhs[:6] = W
        M[6, :6], M[7, :6], M[8, :6] = row(x[0], n[0]), row(x[0], a), row(x[0], b)  # floor point fixed
        M[9, :6] = row(x[1], n[1])  # the bore contact stays closed
        z = np.linalg.lstsq(M, rhs, rcond=None)[0]
        t = z[:6]
        v = t[:3] + np.cross(t[3:], x[1] - ref)
        v -= (v @ n[1]) * n[1]
        new = v / np.linalg.norm(v)
        if np.linalg.norm(new - m1) < 1e-12:
            break
        m1 = new
    assert np.linalg.norm(M @ z - rhs) < 1e-9 * np.linalg.norm(rhs)
    assert z[6] > 0 and z[9] > 0
    assert out.forces == pytest.approx([z[6], z[9]], rel=1e-3)
