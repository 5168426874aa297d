"""Numerical tolerances, gathered in one place.

Every function that compares floating-point quantities takes a ``tol: Tolerances`` argument,
defaulting to :data:`DEFAULT`. Values are absolute and apply to quantities that the code has
first normalised (unit normals, orthonormal bases), so they do not depend on the problem's units.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Tolerances", "DEFAULT"]


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of the numerical routines.

    Attributes
    ----------
    rank : float
        Relative singular-value threshold for rank decisions (independence of normals, of
        projected bases, dimension of affine hulls): a singular value ``s`` counts as zero when
        ``s <= rank * max(1, s_max)``.
    zero : float
        Absolute threshold below which a normalised coefficient or offset counts as zero
        (all-zero rows, degenerate directions).
    feasibility : float
        Constraint slack accepted by membership tests and LP-based checks, for unit normals.
    duplicate : float
        Two unit normals (and their offsets) closer than this are the same halfspace.
    redundancy : float
        A row is redundant when the LP maximum of its left-hand side over the other rows exceeds
        its offset by at most this.
    interior : float
        A set whose largest inscribed ball (Chebyshev radius, unit normals) is at most this is
        treated as lower-dimensional.
    side : float
        Threshold of the theorem 2 side test in the k-tuple procedure (``n' . A v_i``, with ``n'``
        and ``v_i`` normalised).
    margin : float
        Contact states: a combination is possible when its LP margin exceeds this times the
        perturbation's reach (the largest change of any candidate's gap over the bounds, metres);
        below minus this it is closed off, and so are its supersets.
    margin_gap : float
        Contact states: the branch and bound stops when no open node can raise the best margin
        by more than this fraction of it (a reported margin is then at least ``1 - margin_gap``
        of the maximum; possibility is decided exactly either way).
    parallel : float
        Two edges whose unit directions have a cross product shorter than this are parallel (a
        line contact, not an edge-edge point contact).
    edge_side : float
        Edge-edge contacts: the normal points into the insertor's faces and away from the
        container's (sums of unit directions); when that decides its sign by less than this, it
        points from the container edge's closest point to the insertor edge's instead, so that
        symmetric pairs get symmetric normals.
    symmetry : float
        Contact states: a signed permutation of the axes is a symmetry of the linearised problem
        when it maps every candidate's rows onto another's to within this, relative to their
        scales (well below the programs' own tolerances, so an image's answer is as good as a
        computed one).
    """

    rank: float = 1e-9
    zero: float = 1e-12
    feasibility: float = 1e-7
    duplicate: float = 1e-7
    redundancy: float = 1e-8
    interior: float = 1e-8
    side: float = 1e-9
    margin: float = 1e-8
    margin_gap: float = 0.01
    parallel: float = 1e-6
    edge_side: float = 1e-9
    symmetry: float = 1e-10


DEFAULT = Tolerances()
