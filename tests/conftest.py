"""Shared fixtures: the paper's examples and seeded random problems."""

import numpy as np
import pytest

from pipeline.paper import square_peg_three_point, whitney_two_point


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(params=[(0.25, 1.0, 1.0), (0.5, 2.0, 1.0), (0.3, 1.5, 0.5), (0.25, 0.4, 1.0), (0.8, 1.0, 1.0)],
                ids=lambda p: f"mu{p[0]}-L{p[1]}-r{p[2]}")
def whitney(request):
    mu, L, r = request.param
    P, A = whitney_two_point(mu, L, r)
    return mu, L, r, P, A


@pytest.fixture
def section5():
    return square_peg_three_point(mu=0.25, f_min=0.0, f_max=1.0)


@pytest.fixture
def unit_box():
    from pipeline.polyhedron import Polyhedron

    return Polyhedron(np.vstack([np.eye(2), -np.eye(2)]), np.array([1.0, 1.0, 0.0, 0.0]))
