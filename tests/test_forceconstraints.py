"""Contact force constraints: the paper's section 2 and 5 rows, Whitney's jamming diagram, bad input."""

import math

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.forceconstraints import (ForceParameters, combination_force_constraints, contact_force_constraints,
                                       planar_contact_force_constraints)
from pipeline.paper import square_peg_three_point, whitney_halfspace
from pipeline.projection import project
from pipeline.statics import planar_quasi_statics_matrix
from pipeline.testing import assert_same_region

JAMMING_ONLY = dict(f_min=None, f_max=None, lateral_mu=None)


def _canonical_rows(P):
    rows = np.hstack([P.normals, P.offsets[:, None]])
    rows /= np.linalg.norm(P.normals, axis=1)[:, None]
    return sorted(map(tuple, np.round(rows, 12)))


def test_section5_rows_are_the_papers_constraints_as_stated():
    mu, f_min, f_max = 0.3, 0.2, 2.0
    P = combination_force_constraints([[0, 0, -1], [-1, 0, 0], [1, 0, 0]], [[0, -1, 0], [0, -1, 0], [0, 0, -1]],
                                      ForceParameters(mu, f_min, f_max, lateral_mu=None))
    paper, _ = square_peg_three_point(mu, f_min, f_max, "text")
    assert _canonical_rows(P) == _canonical_rows(paper)


def _slot(mu, L, r):
    """Whitney's peg in a slot, two-point contact (paper section 2): the hole's vertex on the peg's
    left wall at (-r, L), the peg's right vertex on the hole's wall at (r, 0); insertion along -y."""
    params = ForceParameters(mu, **JAMMING_ONLY)
    P = combination_force_constraints([[1, 0], [-1, 0]], [[0, -1], [0, -1]], params)
    return P, planar_quasi_statics_matrix([[-r, L], [r, 0]])


@pytest.mark.parametrize("mu, L, r", [(0.25, 1.0, 1.0), (0.5, 3.0, 1.0), (0.1, 0.5, 2.0), (0.8, 4.0, 0.5)])
def test_two_point_region_is_the_slanted_edge_of_whitneys_parallelogram(mu, L, r):
    P, A = _slot(mu, L, r)
    region = project(P, A, method="dd").region
    assert_same_region(region, whitney_halfspace(mu, L, r))
    assert_same_region(project(P, A, method="block").region, region)
    # In Whitney's coordinates (X = Fx / Fz, Y = M / (r Fz), Fz = -Fy > 0) the facet is the line
    # Y = lam - mu (1 + lam) X, lam = L / (2 mu r).
    (a, b, c), = region.normals
    lam = L / (2 * mu * r)
    # a X Fz - b Fz + c r Y Fz = 0  ->  Y = (b - a X) / (c r)
    assert b / (c * r) == pytest.approx(lam, rel=1e-9)
    assert -a / (c * r) == pytest.approx(-mu * (1 + lam), rel=1e-9)


def test_two_point_region_is_everything_when_wedging_is_possible():
    P, A = _slot(0.5, 0.5, 1.0)  # L < 2 mu r
    region = project(P, A, method="dd").region
    assert region.normals.shape[0] == 0 and region.eq_normals.shape[0] == 0 and not region.empty


@pytest.mark.parametrize("mu", [0.1, 0.25, 0.6])
def test_one_point_regions_are_the_vertical_edges_x_equals_plus_minus_one_over_mu(mu):
    r, L = 1.0, 2.0
    params = ForceParameters(mu, **JAMMING_ONLY)
    for point, normal, edge in (([-r, L], [1, 0], -1 / mu), ([r, 0], [-1, 0], 1 / mu)):
        G, h = planar_contact_force_constraints(normal, [0, -1], params)
        A = planar_quasi_statics_matrix([point])
        region = project(G, h, A, method="dd").region
        assert region.eq_normals.shape[0] == 1  # one contact: a 2-D image in (Fx, Fy, M)

        def wrench(X, Fz=1.0):  # Whitney's X = Fx / Fz with Fz = -Fy; M from the contact's lever
            Fx, Fy = X * Fz, -Fz
            return np.array([Fx, Fy, -point[1] * Fx + point[0] * Fy])

        inside = edge + (0.01 if edge < 0 else -0.01)
        outside = edge - (0.01 if edge < 0 else -0.01)
        assert region.contains(wrench(inside))
        assert not region.contains(wrench(outside))
        assert region.contains(wrench(edge))


def test_jamming_row_is_zero_on_the_cone_edge_opposing_motion_and_violated_inside():
    mu = 0.4
    n, m = np.array([0, 0, 1.0]), np.array([1.0, 0, 0])
    G, h = contact_force_constraints(n, m, ForceParameters(mu, **JAMMING_ONLY))
    edge = n - mu * m  # reaction on the cone's edge, friction opposing the motion
    sticking = n - 0.5 * mu * m  # inside the cone: the contact sticks (jams)
    assert G @ edge == pytest.approx([0.0], abs=1e-12)
    assert (G @ sticking)[0] > 0
    assert (G @ (2 * n - 3 * mu * m))[0] < 0  # beyond the edge is allowed (the paper's halfspace)


def test_rows_and_lateral_faces():
    p = ForceParameters(0.3, 1.0, 10.0, lateral_mu=0.5)
    G, h = contact_force_constraints([0, 0, 1], [1, 0, 0], p)
    assert G.shape == (5, 3) and h.tolist() == [-1.0, 10.0, 0.0, 0.0, 0.0]
    f = np.array([-0.6, 0.1, 2.0])  # on the motion-opposing edge (f_t = -mu f_n), small lateral part
    assert np.all(G @ f <= h + 1e-12)
    assert not np.all(G @ np.array([-0.6, 1.5, 2.0]) <= h)  # too much lateral force
    G2, h2 = contact_force_constraints([0, 0, 1], None, p)  # static: no jamming row, the cone's pyramid
    assert G2.shape == (6, 3) and h2.tolist() == [-1.0, 10.0, 0.0, 0.0, 0.0, 0.0]
    inside = np.array([0.3, -0.3, 1.0])  # |f_t| per axis below 0.5 f_n
    assert np.all(G2 @ inside <= h2 + 1e-12)
    a = G2[2] + G2[3]  # opposite faces: their sum is -2 sin(t) n
    assert a == pytest.approx(-2 * math.sin(math.atan(0.5)) * np.array([0, 0, 1.0]))
    tangents = G2[2:] + math.sin(math.atan(0.5)) * np.array([0, 0, 1.0])
    for d in tangents:  # a force at 0.6 f_n along a face's tangent violates that face; 0.4 f_n does not
        d = d / np.linalg.norm(d)
        assert not np.all(G2 @ (np.array([0, 0, 2.0]) + 1.2 * d) <= h2)
        assert np.all(G2 @ (np.array([0, 0, 2.0]) + 0.8 * d) <= h2 + 1e-12)
    G3, _ = contact_force_constraints([0, 0, 1], None, ForceParameters(0.3, 1.0, 10.0, lateral_mu=None))
    assert G3.shape == (2, 3)
    assert ForceParameters(0.3).lateral_mu == 0.3  # the default "mu": the full cone
    t = math.atan(0.3)
    assert G[2] == pytest.approx([math.cos(t), 0, math.sin(t)])


def test_bad_input():
    with pytest.raises(InputError, match="unit vector"):
        contact_force_constraints([0, 0, 2], [1, 0, 0])
    with pytest.raises(InputError, match="orthogonal"):
        contact_force_constraints([0, 0, 1], [0, 0.6, 0.8])
    with pytest.raises(InputError, match="f_min"):
        ForceParameters(f_min=5.0, f_max=1.0)
    with pytest.raises(InputError, match="mu"):
        ForceParameters(mu=-0.1)
    with pytest.raises(InputError, match="normal"):
        contact_force_constraints([0, np.nan, 1], None)
    with pytest.raises(InputError, match="slidings"):
        combination_force_constraints([[0, 0, 1]], [])
