"""The reference paper's worked examples, as data (sections 2 and 5).

Used by the tests, by ``docs/paper_reproduction.md`` and by ``pipeline paper``. Where the printed
paper is wrong or silent (``../shared/reference/NOTES.md``), the choice made here is documented on
the function.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .polyhedron import Polyhedron
from .statics import planar_quasi_statics_matrix, quasi_statics_matrix

__all__ = [
    "whitney_two_point",
    "whitney_halfspace",
    "WHITNEY_COUNTEREXAMPLE",
    "square_peg_three_point",
    "SQUARE_PEG_POINTS",
    "PAPER_SECTION5_FACETS",
]


def _positive(value, name):
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a positive finite number; got {value!r}")
    return float(value)


def whitney_two_point(mu: float, L: float, r: float):
    """Section 2: Whitney's two-point contact of a 2-D peg, as (polyhedron, A).

    Contact 1 (hole vertex on peg wall) at ``(-r, L)``, contact 2 (hole wall on peg vertex) at
    ``(r, 0)`` in the peg frame, which reproduces the matrix of equation (1). Constraints (2), (3):
    ``mu f1x - f1y <= 0`` and ``-mu f2x - f2y <= 0``.

    Returns
    -------
    P : Polyhedron
        In R^4, coordinates ``(f1x, f1y, f2x, f2y)``.
    A : ndarray, shape (3, 4)
        Wrench ``(Fx, Fy, M)``.
    """
    mu, L, r = _positive(mu, "mu"), _positive(L, "L"), _positive(r, "r")
    N = np.array([[mu, -1.0, 0.0, 0.0], [0.0, 0.0, -mu, -1.0]])
    A = planar_quasi_statics_matrix([[-r, L], [r, 0.0]])
    return Polyhedron(N, np.zeros(2)), A


def whitney_halfspace(mu: float, L: float, r: float) -> Polyhedron:
    """The closed-form image of :func:`whitney_two_point` (NOTES.md, section 2).

    ``(2 mu^2 r + mu L) Fx + L Fy + 2 mu M <= 0`` when ``L >= 2 mu r``; all of R^3 when
    ``L < 2 mu r`` (the kernel direction of A then satisfies both constraints without limit).
    """
    mu, L, r = _positive(mu, "mu"), _positive(L, "L"), _positive(r, "r")
    if L < 2 * mu * r:
        return Polyhedron.whole_space(3)
    n = np.array([2 * mu**2 * r + mu * L, L, 2 * mu])
    return Polyhedron((n / np.linalg.norm(n))[None, :], np.zeros(1))


#: Section 2's counterexample: mu = 0.25, L = r = 1; forces f1 = (3, 0), f2 = (-1, 1) give the
#: wrench (-2, -1, 2), which satisfies the projected constraint while f1 violates constraint (2).
WHITNEY_COUNTEREXAMPLE = {
    "mu": 0.25,
    "L": 1.0,
    "r": 1.0,
    "forces": np.array([3.0, 0.0, -1.0, 1.0]),
    "wrench": np.array([-2.0, -1.0, 2.0]),
}

#: Section 5's contact points r1, r2, r3 in the peg frame (origin 4 above the peg's base).
SQUARE_PEG_POINTS = np.array([[-1.0, -4.0, 1.0], [1.0, -4.0, 1.0], [1.0, -4.0, -1.0]])

#: The two facets the paper prints for section 5 (rows ``normal . w <= 0``).
PAPER_SECTION5_FACETS = np.array([
    [-0.9428, 0.2357, 0.0, 0.0, 0.0, -0.2357],
    [0.6860, 0.0, 0.6860, -0.1715, 0.0, 0.1715],
])


def square_peg_three_point(mu: float = 0.25, f_min: float = 0.0, f_max: float = 1.0,
                           variant: str = "text"):
    """Section 5: the square peg's three-point contact, as (polyhedron, A).

    Parameters
    ----------
    mu : float
        Friction coefficient; the cone half-angle is ``theta = atan(mu)`` (NOTES.md: the paper's
        "sin theta is the coefficient of friction" contradicts its own 2-D form). The paper does not
        give mu; 0.25 is its section 2 value.
    f_min, f_max : float
        Bias and maximum normal force. The paper gives neither; its printed facets have offset 0,
        which happens for ``f_min = 0``.
    variant : {"text", "printed"}
        ``"text"``: the nine constraints as stated in the text (the referee's choice). ``"printed"``:
        the printed matrix (5), whose rows 6 and 9 disagree with the text (NOTES.md).

    Returns
    -------
    P : Polyhedron
        In R^9, coordinates ``(f1x, f1y, f1z, f2x, f2y, f2z, f3x, f3y, f3z)``, nine inequalities.
    A : ndarray, shape (6, 9)
        Built from equation (4) and :data:`SQUARE_PEG_POINTS` (not the printed A, which differs
        in sign in several moment entries).
    """
    mu = _positive(mu, "mu")
    if not (math.isfinite(f_min) and math.isfinite(f_max) and 0 <= f_min < f_max):
        raise InputError(f"need 0 <= f_min < f_max; got f_min={f_min!r}, f_max={f_max!r}")
    if variant not in ("text", "printed"):
        raise InputError(f"variant must be 'text' or 'printed'; got {variant!r}")
    th = math.atan(mu)
    s, c = math.sin(th), math.cos(th)
    N = np.zeros((9, 9))
    N[0, 2] = 1.0  # (1) -f1z >= f_min
    N[1, 3] = 1.0  # (2) -f2x >= f_min
    N[2, 6] = -1.0  # (3) f3x >= f_min
    N[3, 2] = -1.0  # (4) -f1z <= f_max
    N[4, 3] = -1.0  # (5) -f2x <= f_max
    N[5, 6] = 1.0  # (6) f3x <= f_max
    N[6, [1, 2]] = [-c, -s]  # (7) f1y cos + f1z sin >= 0
    N[7, [3, 4]] = [-s, -c]  # (8) f2x sin + f2y cos >= 0
    N[8, [6, 8]] = [s, -c]  # (9) -f3x sin + f3z cos >= 0
    if variant == "printed":
        N[5] = 0.0
        N[5, 7] = 1.0
        N[8] = 0.0
        N[8, [5, 6]] = [s, -c]
    d = np.array([-f_min, -f_min, -f_min, f_max, f_max, f_max, 0.0, 0.0, 0.0])
    return Polyhedron(N, d), quasi_statics_matrix(SQUARE_PEG_POINTS)


def reproduce(mu: float = 0.25, L: float = 1.0, r: float = 1.0) -> dict:
    """Recompute the paper's worked examples; plain data for the CLI and the docs.

    Returns
    -------
    dict
        ``section2``: the projected halfspace(s) for (mu, L, r) by every method, the closed form,
        and the counterexample's guarantee check. ``section5``: the k-tuple counters for the text
        and printed constraint matrices, and the exact image (mu = 0.25, f_min = 0, f_max = 1).
    """
    from .guarantee import check_guarantee
    from .projection import ktuple_candidates, project

    P, A = whitney_two_point(mu, L, r)
    methods = {m: project(P, A, method=m) for m in ("ktuple", "dd", "block")}
    ce_P, ce_A = whitney_two_point(WHITNEY_COUNTEREXAMPLE["mu"], WHITNEY_COUNTEREXAMPLE["L"], WHITNEY_COUNTEREXAMPLE["r"])
    report = check_guarantee(ce_P, ce_A, WHITNEY_COUNTEREXAMPLE["wrench"])
    section2 = {
        "mu": mu, "L": L, "r": r,
        "regime": "facet (L >= 2 mu r)" if L >= 2 * mu * r else "all of R^3 (L < 2 mu r)",
        "closed_form": whitney_halfspace(mu, L, r).to_dict(),
        "methods": {m: res.region.to_dict() for m, res in methods.items()},
        "counterexample": {
            "wrench": WHITNEY_COUNTEREXAMPLE["wrench"].tolist(),
            "verdict": report.verdict,
            "witnesses": {int(i): p.forces.tolist() for i, p in report.witnesses.items()},
        },
    }
    counters = {}
    for variant in ("text", "printed"):
        Pv, Av = square_peg_three_point(variant=variant)
        counters[variant] = ktuple_candidates(Pv.normals, Pv.offsets, Av)[2]
    P5, A5 = square_peg_three_point()
    res5 = project(P5, A5, method="ktuple")
    section5 = {
        "counters": counters,
        "ktuple_stats": {k: v for k, v in res5.stats.items() if k != "seconds"},
        "exact_image": project(P5, A5, method="dd").region.to_dict(),
        "paper_facets": PAPER_SECTION5_FACETS.tolist(),
    }
    return {"section2": section2, "section5": section5}


def square_peg_meshes(side: float = 2.0, peg_length: float = 8.0, frame_height: float = 4.0,
                      block_side: float = 6.0, block_height: float = 4.0, hole_depth: float = 3.0,
                      clearance: float = 0.0):
    """The paper's figure-4 square peg and its blind hole, as triangle meshes (model units).

    Peg: cross-section ``side`` x ``side``, axis y (the paper's frame: contact points at y = -4),
    its frame origin ``frame_height`` above its base, so the base is the plane y = -frame_height.
    Block: ``block_side`` x ``block_side`` x ``block_height`` (height along y), top face y = 0, with a
    blind hole of cross-section ``side + 2 clearance`` and depth ``hole_depth``, centred on the y axis.
    Both in one frame: the assembled nominal pose has the peg's base at the hole's rim when the peg
    frame sits at y = frame_height.

    Returns
    -------
    (peg_vertices, peg_faces), (block_vertices, block_faces)
        Vertices (n, 3), triangles (t, 3) with outward normals.
    """
    h = side / 2
    peg_v = np.array([[x, y, z] for y in (-frame_height, peg_length - frame_height) for x in (-h, h) for z in (-h, h)])
    # Vertex k = 4 * (y index) + 2 * (x index) + (z index).
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    peg_f = _triangulate(quads)
    H, g = block_side / 2, h + clearance
    top, bottom, floor = 0.0, -block_height, -hole_depth
    outer_top = [(-H, top, -H), (H, top, -H), (H, top, H), (-H, top, H)]
    outer_bot = [(x, bottom, z) for x, _, z in outer_top]
    rim = [(-g, top, -g), (g, top, -g), (g, top, g), (-g, top, g)]
    hole_bot = [(x, floor, z) for x, _, z in rim]
    blk_v = np.array(outer_top + outer_bot + rim + hole_bot, dtype=float)
    OT, OB, R, HB = 0, 4, 8, 12
    quads = [
        (OB + 0, OB + 1, OB + 2, OB + 3),  # bottom (normal -y)
        *[(OT + i, OT + (i + 1) % 4, OB + (i + 1) % 4, OB + i) for i in range(4)],  # outer sides
        *[(OT + i, R + i, R + (i + 1) % 4, OT + (i + 1) % 4) for i in range(4)],  # top ring (normal +y)
        *[(R + i, HB + i, HB + (i + 1) % 4, R + (i + 1) % 4) for i in range(4)],  # hole walls (inward)
        (HB + 3, HB + 2, HB + 1, HB + 0),  # hole floor (normal +y)
    ]
    blk_f = _triangulate(quads)
    return (peg_v, _outward(peg_v, peg_f)), (blk_v, _outward(blk_v, blk_f))


def _triangulate(quads):
    return np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))], dtype=np.int64)


def _outward(V, F):
    """Flip the whole mesh if its signed volume is negative (keeps the hand-written winding honest)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    return F if volume > 0 else F[:, ::-1].copy()
