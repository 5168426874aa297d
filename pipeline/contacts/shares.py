"""Each contact state's share of the perturbation box.

Which states a command must cover depends on how often the robot meets them. At a critical
point, a configuration error ``dq`` drawn uniformly from the perturbation box places the insertor
where it may overlap the container; a compliant robot is pushed out by the contacts it presses
into, to the nearest configuration that overlaps nothing, and the contacts it is pressed onto
there are the state it meets. The *share* of a state is the fraction of the box's errors that
settle into it.

The model is the contact states' own linearised one (:class:`~pipeline.contacts.states.Contact`):
candidate ``j`` overlaps at ``dq`` when its gap ``gap + gap_row @ dq`` is negative inside one of
its patch pieces (and its applicability rows hold). Settling (:func:`_settle`) collects, for each
overlap met, its nearest exit as a halfspace (across the contact plane, the gap opening, or out of
the patch across its nearest row) and moves the error to the nearest point of their intersection
(a least-distance program), until nothing overlaps; when the nearest exits exclude each other,
every overlap is left across its contact plane instead. Distances are measured with rotations
weighted by a length ``l`` (``|dp|^2 + l^2 |dw|^2``: a turn moves points at ``l`` from the
reference by ``l dw``), the schedule's torque scale. An error that settles touching nothing is
then carried along the insertion direction (the nominal twist) until a candidate closes, at
most to the box's bound (:func:`_advance`): the robot pushes on. The state an error meets is the
set of candidates it is pressed onto (the positive multipliers of its last projection), or the
one it closes on the way; it is one of the enumerated combinations (a set of a face state's
samples, :mod:`.faces`, counts for the face state), no contact at all (``free``: the error passes
this point without touching), or another set (``other``: below the resolution, outside the box,
beyond the enumeration's size, or not settled; or carried on without closing a sampled contact
but with a rim through a surface within its extent, a first contact the samples do not resolve,
as a tilted peg's rim on a sharp hole's rim). A rim carried through a face state's plane only,
between its samples (the end face beside the opening, tilted lower over the opening, meets the
face where the rims cross) counts as that face state: under the push the insertor tips onto the
face (in MuJoCo, 32 of 40 random errors at the generated sharp round pair's entry, pushed from
50 um back, ended resting on the face, 8 went in, none hung on the rim; those errors were 56 % of
the box, counted as ``other`` before).

Limits, stated: the obstacles are the candidates only (the search's guards, which keep features
beyond the horizon from penetrating, are not in the settling); the projection onto the nearest
exits of the overlaps met is not the exact projection onto the free space, which is not convex;
the model is linear, so with a box large against the clearance many errors end in sets that are
not distinct states (``other``). The shares are Monte Carlo estimates: with ``n`` samples a share
``p`` has a standard error of ``sqrt(p (1 - p) / n)`` (:meth:`StateShares.standard_error`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["StateShares", "state_shares", "SHARE_SAMPLES", "SETTLE_ITERATIONS", "MAX_EXITS"]


SHARE_SAMPLES = 2000
"""Errors drawn from the box per critical point (a share's standard error is at most 1.1 %)."""
SETTLE_ITERATIONS = 50
"""Rounds of :func:`_settle` per sample before it is counted as not settled (``other``)."""
MAX_EXITS = 60
"""Overlaps met by one sample before it is counted as not settled."""


@dataclass(frozen=True)
class StateShares:
    """Shares of one critical point's contact states.

    Attributes
    ----------
    shares : dict
        Combination position (in ``ContactStates.combinations``) -> fraction of the samples that
        settle into it.
    free : float
        Fraction that settle touching nothing.
    other : float
        Fraction that settle into a set that is not an enumerated state, or do not settle.
    unsettled : float
        Part of ``other`` that did not settle (within ``SETTLE_ITERATIONS`` rounds and
        ``MAX_EXITS`` overlaps, or whose exits had no common point).
    samples : int
    length : float
        Metres: the weight of rotations in the distance.
    resolution : float
        Metres: the model's resolution (each exit overshoots by a thousandth of it; the
        insertion push closes a contact within it of its patch).
    """

    shares: dict
    free: float
    other: float
    unsettled: float
    samples: int
    length: float
    resolution: float

    def standard_error(self, share: float) -> float:
        """The Monte Carlo standard error of a share."""
        return float(np.sqrt(max(share * (1.0 - share), 0.0) / max(self.samples, 1)))

    def to_dict(self) -> dict:
        return {"samples": self.samples, "free": self.free, "other": self.other, "unsettled": self.unsettled,
                "length": self.length, "resolution": self.resolution,
                "method": "uniform errors in the perturbation box, settled to the nearest non-overlapping "
                          "configuration of the linearised candidates"}


def _sample_box(perturbation, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` errors uniform in the box and its round bounds' cuts (by rejection), shape (n, 6)."""
    lo, hi = np.asarray(perturbation.lower, dtype=float), np.asarray(perturbation.upper, dtype=float)
    cuts, offs = perturbation.cuts, perturbation.cut_offsets
    out, have = [], 0
    for _ in range(100):
        q = lo + (hi - lo) * rng.random((max(2 * (n - have), 16), 6))
        if cuts.shape[0]:
            q = q[np.all(q @ cuts.T <= offs + 1e-15, axis=1)]
        out.append(q)
        have += q.shape[0]
        if have >= n:
            break
    q = np.vstack(out)
    if q.shape[0] < n:
        raise InputError("perturbation: its round bounds leave almost none of the box to sample")
    return q[:n]


class _Obstacles:
    """The candidates' overlap regions, stacked: per (candidate, piece), the plane row and the
    piece's and applicability's rows, all in the form ``value = offset + row @ dq``."""

    def __init__(self, candidates, metric):
        self.K = len(candidates)
        self.G = np.array([c.gap_row for c in candidates], dtype=float).reshape(-1, 6)
        self.g0 = np.array([c.gap for c in candidates], dtype=float)
        rows, offs, piece_of_row = [], [], []
        piece_candidate = []
        for j, c in enumerate(candidates):
            A, a0 = c.applicability
            for V, v0 in c.pieces:
                p = len(piece_candidate)
                piece_candidate.append(j)
                for M, m0 in ((V, v0), (A, a0)):
                    M = np.asarray(M, dtype=float).reshape(-1, 6)
                    rows.append(M)
                    offs.append(np.asarray(m0, dtype=float).reshape(-1))
                    piece_of_row.append(np.full(M.shape[0], p))
        self.piece_candidate = np.array(piece_candidate, dtype=int)
        self.P = len(piece_candidate)
        self.R = np.vstack(rows) if rows else np.zeros((0, 6))
        self.r0 = np.concatenate(offs) if offs else np.zeros(0)
        self.row_piece = np.concatenate(piece_of_row) if piece_of_row else np.zeros(0, dtype=int)
        # Metric lengths of the gradients: moving dq by W^-1 a t / (a' W^-1 a) changes a @ dq by t.
        winv = 1.0 / metric
        self.winv = winv
        self.gnorm = np.sqrt(np.maximum((self.G * self.G) @ winv, 1e-300))
        self.rnorm = np.sqrt(np.maximum((self.R * self.R) @ winv, 1e-300))
        order = np.argsort(self.row_piece, kind="stable")
        self.R, self.r0, self.row_piece, self.rnorm = self.R[order], self.r0[order], self.row_piece[order], self.rnorm[order]
        self.starts = np.searchsorted(self.row_piece, np.arange(self.P))
        self.has_rows = np.bincount(self.row_piece, minlength=self.P) > 0

    def inside(self, X, slack: float = 0.0):
        """Per sample and piece: the metric distance to leave the piece across its nearest row
        (``inf`` for a piece without rows; negative when outside by more than ``slack``), and
        that row, shapes (n, P)."""
        n = X.shape[0]
        dist = np.full((n, self.P), np.inf)
        which = np.full((n, self.P), -1, dtype=int)
        if self.R.shape[0]:
            v = (self.r0 + X @ self.R.T) / self.rnorm  # (n, rows): metric distance inside each row
            has = np.flatnonzero(self.has_rows)
            starts = self.starts[has]
            mins = np.minimum.reduceat(v, starts, axis=1)
            dist[:, has] = mins
            # The row attaining each piece's minimum (its first such row), without a loop over
            # pieces: the largest of (rows - index) among the rows equal to the minimum.
            m = self.R.shape[0]
            at_min = v <= np.repeat(mins, np.diff(np.r_[starts, m]), axis=1)
            score = np.where(at_min, m - np.arange(m), 0)
            which[:, has] = m - np.maximum.reduceat(score, starts, axis=1)
        return dist + slack, which


def _least_distance(q, halfspaces, sqrt_winv):
    """The point nearest ``q`` (metric ``W``) with ``a @ x >= b`` for every ``(a, b)``, by the
    least-distance program's reduction to non-negative least squares (Lawson and Hanson, ch. 23),
    and which halfspaces it is pressed onto (positive multipliers); (None, None) when the
    halfspaces have no common point."""
    from scipy.optimize import nnls

    A = np.array([a for a, _ in halfspaces]) * sqrt_winv  # rows in y = W^(1/2) x coordinates
    c = np.array([b for _, b in halfspaces]) - np.array([a @ q for a, _ in halfspaces])
    E = np.vstack([A.T, c[None]])
    f = np.zeros(7)
    f[6] = 1.0
    u, _ = nnls(E, f, maxiter=200)
    r = E @ u - f
    if abs(r[6]) < 1e-12:
        return None, None
    # u is proportional to the multipliers: positive on the halfspaces the point is pressed onto.
    return q + sqrt_winv * (-r[:6] / r[6]), u > 1e-9 * max(float(u.max()), 1e-300)


def _settle(ob, Q, metric, resolution):
    """Each error moved to the nearest configuration outside every overlap: the exits of the
    overlaps met are collected as halfspaces and ``q`` projected onto their intersection, until
    nothing overlaps (at most ``SETTLE_ITERATIONS`` rounds). Returns the settled configurations,
    which samples did not settle, and per sample the set of candidates it is pressed onto."""
    n = Q.shape[0]
    X = Q.copy()
    sqrt_winv = np.sqrt(1.0 / metric)
    # A hair beyond each exit, so that round-off does not find the same overlap again.
    push = max(resolution * 1e-3, 1e-12)
    cuts = [[] for _ in range(n)]  # per sample: (nearest exit, plane exit) of each overlap met
    planes = np.zeros(n, dtype=bool)  # samples whose overlaps are all left across their planes
    pressed = [set() for _ in range(n)]
    active = np.ones(n, dtype=bool)
    unsettled = np.zeros(n, dtype=bool)
    for _ in range(SETTLE_ITERATIONS):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        x = X[idx]
        depth = -(ob.g0 + x @ ob.G.T) / ob.gnorm  # (m, K): metric depth under each plane
        inside, which = ob.inside(x)
        pd = depth[:, ob.piece_candidate]  # (m, P)
        over = np.minimum(pd, inside)  # each overlap's nearest exit (<= 0: no overlap)
        over = np.where(over > push, over, -np.inf)
        hit = np.isfinite(over)
        done = ~hit.any(axis=1)
        active[idx[done]] = False
        for k in np.flatnonzero(~done):
            i = idx[k]
            for p in np.flatnonzero(hit[k]):
                j = ob.piece_candidate[p]
                plane = (ob.G[j], -ob.g0[j] + push * ob.gnorm[j])  # across the contact plane: the gap opens
                if pd[k, p] <= inside[k, p]:
                    cuts[i].append((plane, plane, int(j)))
                else:  # nearer: out of the patch across its nearest row
                    r = which[k, p]
                    cuts[i].append(((-ob.R[r], ob.r0[r] + push * ob.rnorm[r]), plane, int(j)))
            x_new = None
            if len(cuts[i]) <= MAX_EXITS:
                # The nearest exits; when they exclude each other (an exit off one patch runs
                # into the next), every overlap is left across its contact plane instead,
                # which the nominal configuration satisfies (its gaps are not negative).
                if not planes[i]:
                    x_new, bound = _least_distance(Q[i], [c for c, _, _ in cuts[i]], sqrt_winv)
                if x_new is None:
                    planes[i] = True
                    x_new, bound = _least_distance(Q[i], [c for _, c, _ in cuts[i]], sqrt_winv)
            if x_new is None:
                unsettled[i] = True
                active[i] = False
            else:
                X[i] = x_new
                # Pressed: the candidates whose contact planes the point is pushed onto.
                pressed[i] = {j for (c, plane, j), b in zip(cuts[i], bound) if b and (planes[i] or c is plane)}
    unsettled |= active
    return X, unsettled, pressed


def _advance(ob, X, which, d, perturbation, resolution, through=None) -> dict:
    """The samples ``which`` (settled, pressed onto nothing) carried along the insertion
    direction ``d`` (unit, dq coordinates) until a candidate closes inside one of its pieces, at
    most to the box's bound. Returns sample -> the candidate it closes (int), or, when none closes
    but ``through`` (``(g0, G, E, e0, index)``: gaps, extent rows and candidate indices of the
    sampled contacts of smooth elements, :func:`_extents`) has a rim carried through a surface
    within that surface's extent (a first contact the sampled contacts do not resolve: a rim on
    the other part's rim), the tuple of those sampled contacts' candidate indices."""
    lo, hi = np.asarray(perturbation.lower, dtype=float), np.asarray(perturbation.upper, dtype=float)
    rate = ob.G @ d  # each gap's change per unit advance
    closing = np.flatnonzero(rate < 0)
    out = {}
    if closing.size == 0:
        return out
    for i in np.flatnonzero(which):
        x = X[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(d > 0, (hi - x) / d, np.where(d < 0, (lo - x) / d, np.inf))
        limit = float(max(room.min(), 0.0))
        tau = (ob.g0[closing] + ob.G[closing] @ x) / -rate[closing]
        for k in np.argsort(tau):
            t = float(tau[k])
            if t > limit:
                break
            if t < -resolution:
                continue
            ins, _ = ob.inside((x + max(t, 0.0) * d)[None], slack=resolution)
            if np.any(ins[0, ob.piece_candidate == closing[k]] >= 0):
                out[int(i)] = int(closing[k])
                break
        if int(i) not in out and through is not None and len(through[0]):
            g0, G, E, e0, index = through
            end = x + limit * d
            hit = (g0 + G @ end < -resolution) & np.all(e0 + E @ end >= -resolution, axis=1)
            if np.any(hit):
                out[int(i)] = tuple(int(j) for j in index[hit])
    return out


def _extents(candidates):
    """The sampled contacts of smooth elements (:mod:`.revolution`): gaps ``(g0, G)``, their
    two extent rows along the surface's meridian ``(E (m, 2, 6), e0 (m, 2))`` (their sector rows
    left out) and their indices among ``candidates``."""
    index = [k for k, c in enumerate(candidates)
             if c.geometry is not None and c.pieces and c.pieces[0][0].shape[0] >= 2]
    if not index:
        return None
    smooth = [candidates[k] for k in index]
    return (np.array([c.gap for c in smooth]), np.array([c.gap_row for c in smooth]),
            np.array([c.pieces[0][0][:2] for c in smooth]), np.array([c.pieces[0][1][:2] for c in smooth]),
            np.array(index, dtype=int))


def _face_states(states) -> list:
    """Per face contact of :mod:`.faces`: (its candidates, its boundary's, its combinations'
    indices with their members)."""
    out = []
    for roles in (states.stats.get("faces") or {}).get("roles", []):
        plane = set(roles["plane"])
        combos = [(k, set(c.contacts)) for k, c in enumerate(states.combinations) if c.contacts and set(c.contacts) <= plane]
        if combos:
            out.append((plane, set(roles["boundary"]), combos))
    return out


def _face_of(key, faces):
    """The face state an error pressed onto the samples ``key`` lies in: pressed onto a face
    contact's samples (and its boundary's) only, the face combination sharing most samples with
    it (the face's contact points differ by where the crescent lies); None otherwise."""
    pressed = set(key)
    for plane, boundary, combos in faces:
        if pressed & plane and pressed <= plane | boundary:
            return max(combos, key=lambda kc: (len(kc[1] & pressed), -kc[0]))[0]
    return None


def state_shares(states, *, length: float, samples: int = SHARE_SAMPLES, seed: int = 0) -> StateShares:
    """Estimate each contact state's share of the perturbation box (module docstring).

    Parameters
    ----------
    states : ContactStates
        One critical point's states (its ``candidates``, ``combinations``, ``perturbation`` and
        ``stats["resolution"]``).
    length : float
        Metres, positive: the weight of rotations in the distance (the schedule's torque scale).
    samples : int
        Errors drawn, at least 1.
    seed : int
        Of the random generator: the same input gives the same shares.

    Returns
    -------
    StateShares
    """
    if not (isinstance(samples, (int, np.integer)) and not isinstance(samples, bool) and samples >= 1):
        raise InputError(f"samples must be a positive integer; got {samples!r}")
    if not (np.isfinite(length) and length > 0):
        raise InputError(f"length must be a positive number of metres; got {length!r}")
    resolution = float(states.stats.get("resolution") or 0.0)
    n = int(samples)
    if not states.candidates:
        return StateShares({}, 1.0, 0.0, 0.0, n, float(length), resolution)
    rng = np.random.default_rng(seed)
    Q = _sample_box(states.perturbation, n, rng)
    metric = np.array([1.0, 1.0, 1.0, length ** 2, length ** 2, length ** 2])
    ob = _Obstacles(states.candidates, metric)
    X, unsettled, pressed = _settle(ob, Q, metric, resolution)
    unresolved = set()
    direction = None if states.twist is None else np.asarray(states.twist, dtype=float)
    faces = _face_states(states)
    if direction is not None and np.linalg.norm(direction) > 0:
        free_now = np.array([not unsettled[i] and not pressed[i] for i in range(n)], dtype=bool)
        for i, j in _advance(ob, X, free_now, direction / np.linalg.norm(direction), states.perturbation,
                             resolution, _extents(states.candidates)).items():
            if isinstance(j, tuple):
                # A rim carried through a surface between its samples. Through a face state's
                # plane only (the end face beside the opening, lower on the side over the
                # opening: its rim meets the face where the rims cross), the insertor tips onto
                # the face under the push and rests in that face state (module docstring);
                # otherwise a contact the sampled ones do not resolve: other.
                if _face_of(j, faces) is not None:
                    pressed[i] = set(j)
                else:
                    unresolved.add(i)
            else:
                pressed[i] = {j}
    index = {tuple(c.contacts): k for k, c in enumerate(states.combinations)}
    counts = np.zeros(len(states.combinations))
    free = other = 0
    for i in range(n):
        key = tuple(sorted(pressed[i]))
        if unsettled[i] or i in unresolved:
            other += 1
        elif not key:
            free += 1
        elif key in index:
            counts[index[key]] += 1
        elif (k := _face_of(key, faces)) is not None:
            counts[k] += 1
        else:
            other += 1
    shares = {k: float(counts[k] / n) for k in range(len(states.combinations))}
    return StateShares(shares, free / n, other / n, float(unsettled.sum()) / n, n, float(length), resolution)
