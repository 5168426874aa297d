"""Symmetries of the linearised contact problem (see :mod:`pipeline.contacts`)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..tolerances import DEFAULT, Tolerances
from .states import Perturbation

__all__ = ["Symmetry", "problem_symmetries"]


@dataclass(frozen=True, eq=False)
class Symmetry:
    """A symmetry of the linearised contact problem.

    Attributes
    ----------
    matrix : ndarray, shape (3, 3)
        An orthogonal matrix ``Q`` (a signed permutation of the container axes) acting about the
        insertor frame origin: a point ``x`` maps to ``p + Q (x - p)``.
    twist : ndarray, shape (6,6)
        Its action on perturbations: ``dq -> T dq`` with ``T = diag(Q, det(Q) Q)`` (``dw`` is
        an axial vector).
    permutation : ndarray of int, shape (K + guards,)
        Candidate ``i`` maps to candidate ``permutation[i]``; after the K candidates, the guards
        (numbered on from K) map onto guards.
    """

    matrix: np.ndarray
    twist: np.ndarray
    permutation: np.ndarray


def _signed_permutations():
    """The 48 signed permutation matrices of three axes, identity first."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            Q = np.zeros((3, 3))
            Q[np.arange(3), perm] = signs
            out.append(Q)
    return out


_ROW_KEY = np.array([0.5377, 1.8339, -2.2588, 0.8622, 0.3188, -1.3077, -0.4336])
"""Fixed generic weights: rows are put in a canonical order by their dot products with them."""


def _canonical_rows(R, row_seg, seg_contact, seg_app):
    """Rows grouped by contact, each contact's row sets (its patch pieces, then its applicability
    rows) in a canonical order and each set's rows in one: so that two contacts with the same
    sets in different orders give equal arrays. Returns (rows, set sizes), both in that order."""
    n_seg = seg_contact.size
    key = R @ _ROW_KEY
    seg_len = np.bincount(row_seg, minlength=n_seg)
    keysum = np.bincount(row_seg, weights=key, minlength=n_seg)
    seg_order = np.lexsort((keysum, seg_len, seg_app, seg_contact))
    rank = np.empty(n_seg, dtype=int)
    rank[seg_order] = np.arange(n_seg)
    return R[np.lexsort((key, rank[row_seg]))], seg_len[seg_order]


def _gather(starts, lengths, order):
    """Indices of the ranges ``[starts[k], starts[k] + lengths[k])`` for k in ``order``, concatenated."""
    n = lengths[order]
    return np.repeat(starts[order] - np.concatenate([[0], np.cumsum(n)[:-1]]), n) + np.arange(int(n.sum()))


def problem_symmetries(contacts, perturbation: Perturbation, guards=(), tol: Tolerances = DEFAULT) -> tuple:
    """The symmetries of the linearised problem: the signed permutations ``Q`` of the container
    axes, acting about the insertor frame origin, that map the perturbation box (and its round
    bounds' polygons, :meth:`Perturbation.rounded`) onto itself and
    every candidate's data (gap, gap row, patch pieces, applicability rows) onto another
    candidate's of the same kind, to within ``tol.symmetry`` of their scales.

    This checks the programs themselves, not the meshes: a set ``C`` is possible exactly when its
    image is, with the witness ``T dq`` and the same margin. Parts symmetric about an axis
    through the insertor frame origin, with a box of equal bounds on the permuted axes, have
    the symmetries they share with the box (all 8 of a square peg about z; 4 of a hexagonal one).

    Parameters
    ----------
    contacts : sequence of Contact
        The candidates.
    perturbation : Perturbation
    guards : sequence of Contact
        The guard points (obstacles only), which must map onto guards.

    Returns
    -------
    tuple of Symmetry
        The identity first; it alone when the problem has no other symmetry.
    """
    contacts = list(contacts) + list(guards)
    K = len(contacts)
    identity = Symmetry(np.eye(3), np.eye(6), np.arange(K))
    if K == 0:
        return (identity,)
    G = np.array([c.gap_row for c in contacts])
    g0 = np.array([c.gap for c in contacts])
    kinds = np.array([c.kind for c in contacts[:K - len(guards)]] + ["guard"] * len(guards))
    lever = max(float(np.abs(G[:, 3:]).max()), 1e-300)
    metres = max(float(np.abs(g0).max()), lever * 1e-6, 1e-300)
    eps = tol.symmetry
    # Every row set (patch piece, applicability) of every contact, scaled to order one.
    sets = [(j, app, V, v0) for j, c in enumerate(contacts)
            for app, group in ((0, c.pieces), (1, (c.applicability,))) for V, v0 in group]
    seg_contact = np.array([s[0] for s in sets])
    seg_app = np.array([s[1] for s in sets])
    row_seg = np.repeat(np.arange(len(sets)), [s[3].size for s in sets])
    scale = np.concatenate([np.ones(3), np.full(3, lever), [metres]])
    R = np.vstack([np.zeros((0, 7))] + [np.hstack([s[2], np.asarray(s[3], dtype=float)[:, None]]) for s in sets]) / scale
    rows_of = np.bincount(seg_contact[row_seg], minlength=K) if row_seg.size else np.zeros(K, dtype=int)
    row_start = np.concatenate([[0], np.cumsum(rows_of)[:-1]])
    sets_of = np.bincount(seg_contact, minlength=K)
    set_start = np.concatenate([[0], np.cumsum(sets_of)[:-1]])
    base_rows, base_sizes = _canonical_rows(R, row_seg, seg_contact, seg_app)
    # Candidates are matched on (gap, gap row), scaled to order one, within their kind.
    weights = np.concatenate([[1.0 / metres], np.ones(3), np.full(3, 1.0 / lever)])
    keys = np.hstack([g0[:, None], G]) * weights
    from scipy.spatial import cKDTree

    kind_index = {k: np.flatnonzero(kinds == k) for k in set(kinds.tolist())}
    trees = {k: cKDTree(keys[idx]) for k, idx in kind_index.items()}
    lo, hi = perturbation.lower, perturbation.upper
    span = max(float(np.abs(np.concatenate([lo, hi])).max()), 1e-300)
    cut_keys = cut_tree = None
    if perturbation.cuts.shape[0]:
        cut_keys = np.hstack([perturbation.cuts, perturbation.cut_offsets[:, None] / span])
        cut_tree = cKDTree(cut_keys)
    out = [identity]
    for Q in _signed_permutations()[1:]:
        T = np.zeros((6, 6))
        T[:3, :3], T[3:, 3:] = Q, np.linalg.det(Q) * Q
        # The box onto itself: component i of T dq is sign * dq[k].
        k = np.argmax(np.abs(T), axis=1)
        s = T[np.arange(6), k]
        img_lo, img_hi = np.where(s > 0, lo[k], -hi[k]), np.where(s > 0, hi[k], -lo[k])
        if not (np.allclose(img_lo, lo, rtol=0, atol=eps * span) and np.allclose(img_hi, hi, rtol=0, atol=eps * span)):
            continue
        if cut_keys is not None:  # the round bounds' polygons onto themselves: {C T^T y <= c} = {C y <= c}
            dist, _ = cut_tree.query(np.hstack([perturbation.cuts @ T.T, cut_keys[:, 6:]]))
            if np.any(dist > eps):
                continue
        image = np.hstack([g0[:, None], G @ T.T]) * weights
        perm = np.full(K, -1)
        for kind, idx in kind_index.items():
            dist, hit = trees[kind].query(image[idx], k=min(2, idx.size))
            if idx.size > 1:
                # A match, and only one (two candidates with equal gap rows: no symmetry taken).
                if np.any(dist[:, 0] > eps) or np.any(dist[:, 1] <= eps):
                    break
                hit = hit[:, 0]
            elif np.any(dist > eps):
                break
            perm[idx] = idx[hit]
        else:
            if np.unique(perm).size != K or np.any(rows_of[perm] != rows_of) or np.any(sets_of[perm] != sets_of):
                continue
            mapped = R.copy()
            mapped[:, :6] = R[:, :6] @ T.T
            rows, sizes = _canonical_rows(mapped, row_seg, seg_contact, seg_app)
            want_rows = base_rows[_gather(row_start, rows_of, perm)]
            if not np.array_equal(sizes, base_sizes[_gather(set_start, sets_of, perm)]):
                continue
            if np.all(np.abs(rows - want_rows) <= eps * (1.0 + np.abs(want_rows))):
                out.append(Symmetry(Q, T, perm))
    return tuple(out)
