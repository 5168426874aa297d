"""Vectorised Euclidean distances between point-contact features (points, triangles, segments).

All functions broadcast over a leading batch axis and return distances in the input's units. The
closest-point formulas are Ericson's ("Real-Time Collision Detection", 5.1.5 and 5.1.9), written
for numpy arrays; the contact tests check what they give against python-fcl, and
``tests/test_distance.py`` checks :func:`point_mesh_distance` against the minimum over every
triangle.
"""

from __future__ import annotations

import numpy as np

__all__ = ["point_triangle_distance", "segment_segment_distance", "point_mesh_distance"]


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def point_triangle_distance(p, a, b, c) -> np.ndarray:
    """Distance from points to triangles.

    Parameters
    ----------
    p, a, b, c : array-like, shape (..., 3)
        Points and triangle corners, broadcast together.

    Returns
    -------
    ndarray, shape (...)
    """
    p, a, b, c = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (p, a, b, c)))
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    # Default: the projection inside the face.
    denom = va + vb + vc
    safe = np.where(np.abs(denom) > 0, denom, 1.0)
    v = vb / safe
    w = vc / safe
    q = a + ab * v[..., None] + ac * w[..., None]

    def put(mask, value):
        nonlocal q
        q = np.where(mask[..., None], value, q)

    # Edge regions (later assignments override earlier ones in the vertex regions below).
    m_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    t_bc = (d4 - d3) / np.where(m_bc, (d4 - d3) + (d5 - d6), 1.0)
    put(m_bc, b + (c - b) * t_bc[..., None])
    m_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    t_ac = d2 / np.where(m_ac, d2 - d6, 1.0)
    put(m_ac, a + ac * t_ac[..., None])
    m_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    t_ab = d1 / np.where(m_ab, d1 - d3, 1.0)
    put(m_ab, a + ab * t_ab[..., None])
    put((d6 >= 0) & (d5 <= d6), c)
    put((d3 >= 0) & (d4 <= d3), b)
    put((d1 <= 0) & (d2 <= 0), a)
    # Degenerate triangles (zero area): fall back to the nearest of the three edges' closest points.
    degenerate = np.abs(denom) <= 1e-300
    if np.any(degenerate):
        e = np.minimum(np.minimum(_point_segment(p, a, b), _point_segment(p, b, c)), _point_segment(p, c, a))
        return np.where(degenerate, e, np.linalg.norm(p - q, axis=-1))
    return np.linalg.norm(p - q, axis=-1)


def _point_segment(p, a, b):
    ab = b - a
    t = np.clip(_dot(p - a, ab) / np.maximum(_dot(ab, ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + ab * t[..., None]), axis=-1)


def segment_segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Distance between segments ``[p1, q1]`` and ``[p2, q2]``.

    Parameters
    ----------
    p1, q1, p2, q2 : array-like, shape (..., 3)

    Returns
    -------
    ndarray, shape (...)
    """
    p1, q1, p2, q2 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (p1, q1, p2, q2)))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    tiny = 1e-300
    denom = a * e - b * b
    s = np.where(denom > 1e-12 * np.maximum(a * e, tiny), np.clip((b * f - c * e) / np.maximum(denom, tiny), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, tiny)
    # Clamp t and recompute s where t leaves [0, 1].
    low, high = t < 0, t > 1
    t = np.clip(t, 0.0, 1.0)
    s = np.where(low, np.clip(-c / np.maximum(a, tiny), 0.0, 1.0), s)
    s = np.where(high, np.clip((b - c) / np.maximum(a, tiny), 0.0, 1.0), s)
    # Point-like segments.
    s = np.where(a <= tiny, 0.0, s)
    t = np.where(e <= tiny, 0.0, np.where(a <= tiny, np.clip(f / np.maximum(e, tiny), 0.0, 1.0), t))
    c1 = p1 + d1 * s[..., None]
    c2 = p2 + d2 * t[..., None]
    return np.linalg.norm(c1 - c2, axis=-1)


def point_mesh_distance(points, triangles, *, chunk: int = 2_000_000) -> np.ndarray:
    """Exact distance from each point to the nearest of ``triangles``, shape (n,).

    Each triangle's axis-aligned box bounds its distance from below: the exact distance
    (:func:`point_triangle_distance`) is taken to the few triangles whose boxes are nearest,
    which bounds the answer from above, and then to every triangle whose box is nearer than
    that bound; the others cannot be nearer. The same minimum as over all triangles, in a
    fraction of the time when the triangles are many.

    Parameters
    ----------
    points : array-like, shape (n, 3)
    triangles : array-like, shape (m, 3, 3)
        Corners.
    chunk : int
        Point-triangle pairs per step (memory).
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    T = np.asarray(triangles, dtype=float).reshape(-1, 3, 3)
    out = np.full(P.shape[0], np.inf)
    if P.shape[0] == 0 or T.shape[0] == 0:
        return out
    lo, hi = T.min(axis=1), T.max(axis=1)
    near = min(4, T.shape[0])
    step = max(1, chunk // T.shape[0])
    for i in range(0, P.shape[0], step):
        p = P[i:i + step]
        gap = np.linalg.norm(p[:, None, :] - np.clip(p[:, None, :], lo[None], hi[None]), axis=-1)  # (k, m)
        first = np.argpartition(gap, near - 1, axis=1)[:, :near]
        ub = point_triangle_distance(p[:, None, :], T[first, 0], T[first, 1], T[first, 2]).min(axis=1)
        rows, cols = np.nonzero(gap <= ub[:, None])
        d = point_triangle_distance(p[rows], T[cols, 0], T[cols, 1], T[cols, 2])
        np.minimum.at(ub, rows, d)
        out[i:i + step] = ub
    return out

