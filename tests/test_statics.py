import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.paper import whitney_two_point
from pipeline.statics import quasi_statics_matrix, skew


def test_skew_is_the_cross_product(rng):
    v, u = rng.standard_normal(3), rng.standard_normal(3)
    np.testing.assert_allclose(skew(v) @ u, np.cross(v, u))


def test_quasi_statics_matrix_is_equilibrium(rng):
    points = rng.standard_normal((4, 3))
    forces = rng.standard_normal((4, 3))
    c = rng.standard_normal(3)
    w = quasi_statics_matrix(points, reference=c) @ forces.reshape(-1)
    np.testing.assert_allclose(w[:3], -forces.sum(axis=0))
    np.testing.assert_allclose(w[3:], -np.cross(points - c, forces).sum(axis=0))


def test_planar_matrix_reproduces_equation_1():
    L, r = 1.7, 0.6
    _, A = whitney_two_point(0.3, L, r)
    np.testing.assert_allclose(A, [[-1, 0, -1, 0], [0, -1, 0, -1], [L, r, 0, -r]])


def test_contact_row_is_the_transpose_of_the_column_block(rng):
    # NOTES.md: the first-order gap row [n, (x - p) x n] is minus the transpose of [-I; -[x - p]x] n.
    x, n = rng.standard_normal(3), rng.standard_normal(3)
    block = quasi_statics_matrix(x[None, :])
    np.testing.assert_allclose(-(block @ n), np.concatenate([n, np.cross(x, n)]))


def test_bad_points():
    with pytest.raises(InputError, match=r"points must have 3 columns; got shape \(2, 2\)"):
        quasi_statics_matrix(np.zeros((2, 2)))
    with pytest.raises(InputError, match="at least one contact"):
        quasi_statics_matrix(np.zeros((0, 3)))
