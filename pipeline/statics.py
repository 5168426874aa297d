r"""Quasi-statics of point contacts: the wrench and twist convention, and equation (4) of the paper.

Convention (used by every module of the project)
-------------------------------------------------
- A **wrench** is ``w = [force, torque]`` (6 numbers, force first), in 3-D; in the plane it is
  ``[Fx, Fy, M]``. The **applied wrench** is the one the robot exerts on the insertor, expressed in
  the insertor frame (``insertor``) and taken about a reference point ``c`` given in that frame
  (the frame origin by default; a compliance centre if the user says so).
- A **twist** is ``t = [translation, rotation]`` (force-first's dual: linear part first).
- A **contact force** ``f_i`` is the reaction the container exerts on the insertor at the contact
  point ``r_i`` (insertor frame). Quasi-static equilibrium of the insertor reads
  ``w + sum_i [f_i, (r_i - c) x f_i] = 0``, that is

  .. math::

      w = \begin{pmatrix} -I & \cdots & -I \\ -[r_1 - c]_\times & \cdots & -[r_n - c]_\times \end{pmatrix}
          \begin{pmatrix} f_1 \\ \vdots \\ f_n \end{pmatrix},

  the paper's equation (4) (with ``c = 0``).
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .polyhedron import check_matrix, check_vector

__all__ = ["skew", "quasi_statics_matrix", "planar_quasi_statics_matrix"]


def skew(v) -> np.ndarray:
    """Cross-product matrix ``[v]_x`` with ``[v]_x u = v x u``.

    Parameters
    ----------
    v : array-like, shape (3,)

    Returns
    -------
    ndarray, shape (3, 3)
    """
    x, y, z = check_vector(v, "v", size=3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quasi_statics_matrix(points, reference=None) -> np.ndarray:
    """The 6 x 3n matrix of equation (4), mapping contact forces to the applied wrench.

    Parameters
    ----------
    points : array-like, shape (n, 3)
        Contact points ``r_i`` in the insertor frame (length unit of the model).
    reference : array-like, shape (3,), optional
        Point about which torques are taken, in the insertor frame; default the frame origin.

    Returns
    -------
    ndarray, shape (6, 3n)
        Columns ``3i:3i+3`` are ``[-I; -[r_i - c]_x]``; rows are ``[force; torque]``.
    """
    pts = check_matrix(points, "points", cols=3)
    if pts.shape[0] == 0:
        raise InputError("points must hold at least one contact point; got shape (0, 3)")
    c = np.zeros(3) if reference is None else check_vector(reference, "reference", size=3)
    blocks = [np.vstack([-np.eye(3), -skew(r - c)]) for r in pts]
    return np.hstack(blocks)


def planar_quasi_statics_matrix(points, reference=None) -> np.ndarray:
    """The planar analogue: 3 x 2n, wrench ``[Fx, Fy, M]`` from contact forces ``(fx, fy)``.

    Parameters
    ----------
    points : array-like, shape (n, 2)
        Contact points in the insertor frame.
    reference : array-like, shape (2,), optional

    Returns
    -------
    ndarray, shape (3, 2n)
        Columns ``2i:2i+2`` are ``[[-1, 0], [0, -1], [(r_y - c_y), -(r_x - c_x)]]``, i.e. the
        moment row is ``-(r - c) x f``.
    """
    pts = check_matrix(points, "points", cols=2)
    if pts.shape[0] == 0:
        raise InputError("points must hold at least one contact point; got shape (0, 2)")
    c = np.zeros(2) if reference is None else check_vector(reference, "reference", size=2)
    cols = []
    for r in pts - c:
        cols.append(np.array([[-1.0, 0.0], [0.0, -1.0], [r[1], -r[0]]]))
    return np.hstack(cols)
