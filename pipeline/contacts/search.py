"""The margin programs and the enumeration of possible combinations (see :mod:`pipeline.contacts`)."""

from __future__ import annotations

import heapq
import itertools
import time

import numpy as np

from ..errors import BackendError, InputError
from ..lp import LPResult, solve_lp
from ..tolerances import DEFAULT, Tolerances
from .states import Combination, Perturbation
from .symmetry import problem_symmetries

__all__ = ["enumerate_combinations", "NODE_LIMIT", "BATCH_SIZE"]


NODE_LIMIT = 2000
"""Branch-and-bound nodes per set; a set that reaches it is reported as undecided."""
DIVE = True
"""Depth-first searches dive (:meth:`_Problem.best_margin`)."""
FAIL_FIRST_AFTER = 30
"""After this many nodes of one set's search, branch on the violated piece whose best option is
furthest from holding (fail first) rather than the most violated one: long searches (the
Factory peg's singletons) otherwise branch on far-away pieces whose choice does not matter and
backtrack through them all when a neighbour of the members fails."""
ORDER_BY_LEAVES = True
"""Branches try first the option that a subset's leaf (or else the last leaf found) took."""
DIVE_MISSES = 2
"""Failed nodes inside a dive's subtree after which the search gives the dive up."""
BATCH_PENALTY = 1e3
"""Cost per unit of a gap equality's slack in :meth:`_Problem.batch_roots` (scaled units)."""
BATCH_SIZE = 32
"""Sets per program of :meth:`_Problem.batch_roots`."""
DEGENERATE_CHECKS = 2000
"""Sets below the resolution checked again at the round-off floor (:func:`enumerate_combinations`)."""


class _Problem:
    """The candidates' rows stacked for the margin LPs."""

    def __init__(self, contacts, perturbation: Perturbation, tol: Tolerances, backend: str, resolution: float = 0.0,
                 reach_bound: float | None = None):
        self.contacts = contacts
        self.K = len(contacts)
        self.lower, self.upper = perturbation.lower, perturbation.upper
        self.backend = backend
        # The round bounds' polygons (Perturbation.rounded), rows A z <= b of every program.
        self.cut_rows = np.hstack([perturbation.cuts, np.zeros((perturbation.cuts.shape[0], 1))])
        self.cut_b = np.asarray(perturbation.cut_offsets, dtype=float)
        self._scaled_cut_part = None
        self.G = np.array([c.gap_row for c in contacts]).reshape(-1, 6)
        self.g0 = np.array([c.gap for c in contacts], dtype=float)
        center = 0.5 * (self.lower + self.upper)
        half = 0.5 * (self.upper - self.lower)
        self.center, self.half = center, half
        # Largest change of any gap over the box: the scale of margins.
        change = np.abs(self.G) @ half + np.abs(self.G @ center)
        self.reach = float(change.max()) if self.K else 0.0
        # No gap can change by more than the box moves any point of the insertor: a row whose
        # lever is the far crossing of two nearly parallel edge lines must not set the scale.
        if reach_bound is not None:
            self.reach = min(self.reach, float(reach_bound))
        # Margins are decided against the resolution (what the linearised model resolves,
        # :mod:`.resolution`); ``low``, the round-off floor, is kept for the programs' slacks.
        self.low = tol.margin * max(self.reach, 1e-300)
        self.tol = max(self.low, float(resolution))
        self.scale = self.reach if self.reach > 0 else 1.0
        self.gap = tol.margin_gap
        self.cap = max(self.reach, float(np.abs(self.g0).max()) if self.K else 0.0) + self.tol
        # Flattened patch rows of every (contact, piece), for the open-by-margin checks.
        rows, offs, owner = [], [], []
        self.piece_keys = []
        for j, c in enumerate(contacts):
            for q, (Vr, v0) in enumerate(c.pieces):
                self.piece_keys.append((j, q))
                rows.append(Vr)
                offs.append(v0)
                owner.append(np.full(v0.shape[0], len(self.piece_keys) - 1))
        self.PV = np.vstack(rows) if rows else np.zeros((0, 6))
        self.pv0 = np.concatenate(offs) if offs else np.zeros(0)
        self.pown = np.concatenate(owner) if owner else np.zeros(0, dtype=int)
        self.piece_owner = np.array([j for j, _ in self.piece_keys], dtype=int)
        self.n_pieces = len(self.piece_keys)
        # Pieces of candidates along one line against one face (the guards of a parallel edge
        # pair) form a group, which the depth-first search dives through at once.
        groups = {}
        owner_group = np.array([groups.setdefault((c.pair.kind, c.pair.insertor, c.pair.container,
                                                   tuple(np.round(c.normal, 9))), j)
                                for j, c in enumerate(contacts)], dtype=int)
        piece_group = owner_group[self.piece_owner] if self.n_pieces else np.zeros(0, dtype=int)
        # Per piece: the pieces of its group when there are several, else None.
        members_of = {}
        for q, grp in enumerate(piece_group.tolist()):
            members_of.setdefault(grp, []).append(q)
        self.group_of_piece = [np.array(members_of[grp]) if len(members_of[grp]) > 1 else None
                               for grp in piece_group.tolist()]
        # The rows are grouped by piece (pown is sorted): per-piece maxima by reduceat.
        self._row_pieces, self._row_starts = np.unique(self.pown, return_index=True)
        bounds = np.searchsorted(self.pown, np.arange(self.n_pieces + 1))
        self._piece_rows = [np.arange(bounds[q], bounds[q + 1]) for q in range(self.n_pieces)]
        self._index_rows: dict = {}
        self._option_lists: dict = {}
        self.leaf = self.last_leaf = None  # choices of the last set's leaf, and of the last leaf found
        # Pieces that can never be within the margin cap: their gap stays above it over the box.
        gmin = self.g0 - np.abs(self.G) @ half + self.G @ center
        self.always_open = gmin[self.piece_owner] >= self.cap if self.n_pieces else np.zeros(0, dtype=bool)
        self.lps = 0
        self._scaled_choices, self._scaled_members = {}, {}
        # z = (dq, t) scaled (see _scaled): dq = center + half z[:6], t = scale z[6].
        self._unscale_ab = (np.concatenate([center, [0.0]]), np.concatenate([half, [self.scale]]))
        bounds = np.array(self._bounds())
        cost = np.zeros(7)
        cost[6] = -1.0
        self._columns = (cost, np.ascontiguousarray(bounds[:, 0]), np.ascontiguousarray(bounds[:, 1]))

    def openness(self, dq, exact: bool = True):
        """Per piece, at dq: by how much (metres) it is open, so that it is open by ``t`` when
        the value is ``>= t``.

        ``exact``: the largest of its gap, its distance outside the patch (across the row it is
        most outside), and its depth under the plane when it is beside the patch. Otherwise the
        relaxation the search branches on first: the gap, or ``inf`` when beside the patch at all.
        """
        out, outside = self._piece_values(dq)
        if outside is not None:
            if exact:
                under = np.where(outside >= 0, -out[self.pown], -np.inf)
                per_row = np.maximum(outside, under)
            else:
                per_row = np.where(outside >= 0, np.inf, -np.inf)
            pieces = self._row_pieces
            out[pieces] = np.maximum(out[pieces], np.maximum.reduceat(per_row, self._row_starts))
        return out

    def _piece_values(self, dq):
        """Each piece's gap at dq (metres, shape (pieces,)) and each patch row's distance outside
        its patch (shape (rows,), None when there are no rows)."""
        gap = (self.g0 + self.G @ dq)[self.piece_owner]
        return gap, (-(self.pv0 + self.PV @ dq) if self.PV.shape[0] else None)

    def best_slack(self, dq, t):
        """Per piece: the largest slack at ``(dq, t)`` of its relaxed options (open: gap - t;
        beside across a row: the distance outside it)."""
        out, outside = self._piece_values(dq)
        out -= t
        if outside is not None:
            pieces = self._row_pieces
            out[pieces] = np.maximum(out[pieces], np.maximum.reduceat(outside, self._row_starts))
        return out

    def enough(self, best_t):
        """Bounds up to this cannot improve ``best_t`` enough to matter: within the relative gap
        ``tol.margin_gap`` of a positive margin (or ``tol.margin * 1e-3`` absolute)."""
        if best_t == -np.inf:
            return -np.inf
        return best_t + max(self.low * 1e-3, self.gap * best_t)

    def incremental_solver(self):
        """A highspy solver of this problem's own (the shared one in pipeline.lp gets a new model
        on every call there), created on first use."""
        if getattr(self, "_solver", None) is None:
            from ..lp import new_highs

            self._solver = new_highs()
        return self._solver

    def _rows(self, members, member_piece, choices, cuts: bool = True):
        """Rows ``A z <= b`` of the margin LP in dq-space (z = (dq, t)), their owners (-1 for
        members' rows and the round bounds' cuts, included with ``cuts``), and the equalities."""
        rows, rhs, owners = [], [], []
        if cuts and self.cut_b.size:
            rows.append(self.cut_rows)
            rhs.append(self.cut_b)
            owners += [-1] * self.cut_b.size
        for j in members:
            Vr, v0 = self.contacts[j].pieces[member_piece[j]]
            Ar, a0 = self.contacts[j].applicability
            for M, m0 in ((Vr, v0), (Ar, a0)):
                if M.shape[0]:
                    rows.append(np.hstack([-M, np.ones((M.shape[0], 1))]))
                    rhs.append(m0)
                    owners += [-1] * M.shape[0]
        for q, choice in choices:
            r_, b_, o_ = self._choice_rows(q, choice)
            rows.append(r_)
            rhs.append(b_)
            owners += o_
        A_ub = np.vstack(rows) if rows else np.zeros((0, 7))
        b_ub = np.concatenate([np.ravel(x) for x in rhs]) if rhs else np.zeros(0)
        A_eq = np.hstack([self.G[list(members)], np.zeros((len(members), 1))])
        b_eq = -self.g0[list(members)]
        return A_ub, b_ub, np.array(owners, dtype=int), A_eq, b_eq

    def _choice_rows(self, q, choice):
        """Rows ``A z <= b`` (z = (dq, t)) of the options ``choice`` (a tuple of ``(how, row)``)
        taken for piece ``q``, and their owner.

        "open": gap ``>= t``; "beside": outside the patch across the row; "off": outside by
        ``t`` across it; "under": ``t`` under the plane and outside the patch across the row.
        """
        j = int(self.piece_owner[q])
        rows, rhs = [], []
        for how, r in choice:
            if how == "open":
                rows.append(np.concatenate([-self.G[j], [1.0]])), rhs.append(self.g0[j])
            elif how == "off":
                rows.append(np.concatenate([self.PV[r], [1.0]])), rhs.append(-self.pv0[r])
            else:
                if how == "under":
                    rows.append(np.concatenate([self.G[j], [1.0]])), rhs.append(-self.g0[j])
                rows.append(np.concatenate([self.PV[r], [0.0]])), rhs.append(-self.pv0[r])
        return np.array(rows), rhs, [j] * len(rows)

    def _options(self, q, dq, t, exact: bool):
        """The branches on piece ``q`` at the node solution ``(dq, t)``, most promising first
        (largest slack at dq): each a tuple of ``(how, row)``.

        Relaxed: open (gap ``>= t``) or beside the patch across one of its rows. Exact: open, off
        by ``t`` across a row, or ``t`` under the plane and beside it across a row (a point on
        the wall just below a rim is t away from the rim's top face though neither of the
        others holds).
        """
        j = self.piece_owner[q]
        g = float(self.g0[j] + self.G[j] @ dq)
        rows = self._piece_rows[q]
        outside = -(self.pv0[rows] + self.PV[rows] @ dq)
        options = self._option_lists.get((q, exact))
        if options is None:
            rs = rows.tolist()
            if exact:
                options = [(("open", -1),)] + [o for r in rs for o in ((("off", r),), (("under", r),))]
            else:
                options = [(("open", -1),)] + [(("beside", r),) for r in rs]
            self._option_lists[(q, exact)] = options
        if exact:
            slack = np.empty(1 + 2 * rows.size)
            slack[1::2] = outside - t
            slack[2::2] = np.minimum(-g - t, outside)
        else:
            slack = np.empty(1 + rows.size)
            slack[1:] = outside
        slack[0] = g - t
        # Stable, so that ties keep the order above (open first, then by row), as before.
        return [options[k] for k in np.argsort(-slack, kind="stable")]

    def scaled_member(self, j, piece):
        """Candidate ``j``'s rows as a member closed on patch piece ``piece``, scaled
        (:meth:`_scaled`) and laid out for highspy (row-wise values, row lower and upper
        bounds: its inequalities, then its gap row as an equality), computed once."""
        key = (j, piece)
        out = self._scaled_members.get(key)
        if out is None:
            A_ub, b_ub, _, A_eq, b_eq = self._rows((j,), {j: piece}, [], cuts=False)
            (A1, b1), (A2, b2) = self._scaled(A_ub, b_ub), self._scaled(A_eq, b_eq)
            out = self._scaled_members[key] = (np.concatenate([A1.ravel(), A2.ravel()]),
                                               np.concatenate([np.full(b1.shape, -np.inf), b2]),
                                               np.concatenate([b1, b2]))
        return out

    def scaled_cuts(self) -> list:
        """The round bounds' cuts laid out as :meth:`scaled_member`'s rows (none: an empty list)."""
        if not self.cut_b.size:
            return []
        if self._scaled_cut_part is None:
            A, b = self._scaled(self.cut_rows, self.cut_b)
            self._scaled_cut_part = (np.ascontiguousarray(A.ravel()), np.full(b.shape, -np.inf), b)
        return [self._scaled_cut_part]

    def scaled_choice(self, q, choice):
        """The rows of :meth:`_choice_rows`, scaled and laid out for highspy's ``addRows``
        (flattened values, lower and upper bounds, row starts, column indices, owners),
        computed once per (piece, choice)."""
        key = (q, choice)
        out = self._scaled_choices.get(key)
        if out is None:
            A, b, owners = self._choice_rows(q, choice)
            A, b = self._scaled(A, b)
            n = A.shape[0]
            starts, index = self.rowwise_index(n)
            out = (np.ascontiguousarray(A.ravel()), np.full(n, -np.inf), np.ascontiguousarray(b, dtype=float),
                   starts[:-1], index, owners)
            self._scaled_choices[key] = out
        return out

    def rowwise_index(self, m: int):
        """Row starts and column indices of ``m`` dense rows of 7 columns (highspy row-wise), cached."""
        out = self._index_rows.get(m)
        if out is None:
            out = self._index_rows[m] = (np.arange(0, 7 * m + 1, 7, dtype=np.int32), np.tile(np.arange(7, dtype=np.int32), m))
        return out

    def _scaled(self, A, b):
        """Rows in the scaled variables z = ((dq - center) / half, t / S), divided by S (the
        reach): every quantity of order one, as HiGHS's absolute tolerances expect; in metres
        and radians margins of 1e-8 m would drown in them."""
        S = self.scale
        return A * (np.concatenate([self.half, [S]]) / S), (np.asarray(b, dtype=float) - A[:, :6] @ self.center) / S

    def _bounds(self):
        return [(-1.0, 1.0) if h > 0 else (0.0, 0.0) for h in self.half] + [(-self.cap / self.scale, self.cap / self.scale)]

    def _unscale(self, z):
        a, b = self._unscale_ab
        return a + b * np.asarray(z, dtype=float)

    def batch_roots(self, sets) -> list:
        """Root margins of many sets (their members closed, non-members ignored), from one
        program: the root programs of the sets (one per choice of the members' patch pieces)
        side by side, each in columns of its own, so the joint maximum of their sum is each
        one's maximum.

        A set whose members cannot close (an infeasible root) would make the joint program
        infeasible, so each gap equality gets two nonnegative slack columns costing
        ``BATCH_PENALTY`` per unit, and ``t`` has no lower bound. A block that ends with its
        slacks at zero is at its own maximum: any feasible point of its program is a point of
        the relaxed one with zero slack, so it cannot have a larger ``t``. A set with a block
        of nonzero slack is undecided (searched on its own).

        Parameters
        ----------
        sets : sequence of tuple of int

        Returns
        -------
        list of (float, dict or None)
            Per set: its root margin scaled by ``1 / self.scale`` (the largest over its piece
            choices) and the maximisers ``(dq, t)`` (shape (7,), metres and radians) by piece
            choice (a tuple, one piece index per member); ``(nan, None)`` when undecided.
        """
        out = [(np.nan, None)] * len(sets)
        owner, combos, parts, rows_of = [], [], [], []
        for k, members in enumerate(sets):
            pieces = [len(self.contacts[j].pieces) for j in members]
            for combo in (itertools.product(*map(range, pieces)) if max(pieces) > 1 else ((0,) * len(members),)):
                block = [self.scaled_member(j, q) for j, q in zip(members, combo)] + self.scaled_cuts()
                owner.append(k)
                combos.append(combo)
                parts += block
                rows_of.append(sum(q[1].size for q in block))
        nb = len(owner)
        if not nb:
            return out
        rows_of = np.array(rows_of)
        m = int(rows_of.sum())
        values = np.concatenate([q[0] for q in parts]).reshape(m, 7)
        lower, upper = np.concatenate([q[1] for q in parts]), np.concatenate([q[2] for q in parts])
        block_of_row = np.repeat(np.arange(nb), rows_of)
        # Row-wise: each row's 7 entries in its block's z columns, then for a gap equality its
        # two slack columns (after all the z columns).
        eq = np.isfinite(lower)
        n_eq = int(eq.sum())
        ncol = 7 * nb + 2 * n_eq
        slack_col = np.full(m, -1)
        slack_col[eq] = 7 * nb + np.arange(n_eq)
        index = np.empty((m, 9), dtype=np.int32)
        index[:, :7] = (7 * block_of_row)[:, None] + np.arange(7)[None, :]
        index[:, 7], index[:, 8] = slack_col, slack_col + n_eq
        entries = np.empty((m, 9))
        entries[:, :7], entries[:, 7], entries[:, 8] = values, 1.0, -1.0
        used = np.ones((m, 9), dtype=bool)
        used[:, 7:] = eq[:, None]
        starts = np.concatenate([[0], np.cumsum(7 + 2 * eq)[:-1]]).astype(np.int32)
        index, entries = index[used], entries[used]
        cost0, lo0, hi0 = self.model_columns()
        cost = np.concatenate([np.tile(cost0, nb), np.full(2 * n_eq, BATCH_PENALTY)])
        lo = np.concatenate([np.tile(np.concatenate([lo0[:6], [-np.inf]]), nb), np.zeros(2 * n_eq)])
        hi = np.concatenate([np.tile(hi0, nb), np.full(2 * n_eq, np.inf)])
        highspy, h = self.incremental_solver()
        h.clearSolver()
        h.passModel(int(ncol), int(m), int(entries.size), int(highspy.MatrixFormat.kRowwise),
                    int(highspy.ObjSense.kMinimize), 0.0, cost, lo, hi, lower, upper, starts, index, entries,
                    np.zeros(ncol, dtype=np.int32))
        self.lps += 1
        h.run()
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return out
        x = np.asarray(h.getSolution().col_value, dtype=float)
        z = x[:7 * nb].reshape(nb, 7)
        slack = np.zeros(nb)
        np.add.at(slack, block_of_row[eq], x[7 * nb:7 * nb + n_eq] + x[7 * nb + n_eq:])  # per block
        X = self._unscale(z)
        decided = {}
        for b, k in enumerate(owner):
            if slack[b] > 1e-9:
                decided[k] = None
            elif decided.get(k, {}) is not None:
                decided.setdefault(k, {})[combos[b]] = b
        for k, blocks in decided.items():
            if blocks is not None:
                out[k] = (max(z[b, 6] for b in blocks.values()), {combo: X[b] for combo, b in blocks.items()})
        return out

    def model_columns(self):
        """Cost, lower and upper bounds of the scaled variables z = (dq, t), for highspy."""
        return self._columns

    def solve(self, members, member_piece, choices):
        """Max margin LP from scratch. ``choices``: sequence of (piece, options), the options a
        tuple of ``(how, patch row)`` (:meth:`_choice_rows`). Returns (LPResult in dq-space,
        non-members whose rows bound it)."""
        A_ub, b_ub, owners, A_eq, b_eq = self._rows(members, member_piece, list(choices))
        c = np.zeros(7)
        c[6] = -1.0
        self.lps += 1
        res = solve_lp(c, *self._scaled(A_ub, b_ub), *self._scaled(A_eq, b_eq), self._bounds(), backend=self.backend,
                       precise=self.backend == "highspy")
        if not res.optimal:
            return res, set(int(j) for j in owners[owners >= 0])
        keep = owners >= 0
        if res.ineq_duals is not None:
            keep &= res.ineq_duals > 1e-12
        x = self._unscale(res.x)
        return LPResult("optimal", x, -x[6]), set(int(j) for j in owners[keep])


    def best_margin(self, members, node_limit: int = NODE_LIMIT, *, maximise: bool = False, hint=None, roots=None):
        """Branch and bound over member pieces and the open-by-margin disjunctions.

        Nodes whose bound is not above ``self.tol`` are never branched, so a set is possible
        exactly when some leaf keeps every disjunction with ``t > self.tol``.

        ``maximise=False`` (the default) searches depth first, the most promising option first,
        and stops at the first such leaf: whether the set is possible is decided exactly, and the
        margin is the largest one within that leaf's convex cell of the free space (a lower
        bound on the set's largest margin). ``maximise=True`` searches best first and returns the
        largest margin over every cell, within the relative gap ``tol.margin_gap``; it costs
        many more programs (the relaxations know nothing of the non-members not yet branched on,
        so their bounds are loose).

        Returns ``(t, dq, root, branched, limited)``: the margin (``-inf`` when no leaf has a
        margin above ``self.tol``, or the members cannot close inside the box) and its witness;
        ``root``, the margin before any branching; ``branched``, the non-member contacts whose
        constraints took part (branched on, with a nonzero multiplier or in an infeasible
        program): a superset that adds none of them cannot have a larger margin; ``limited``,
        whether the node limit stopped the search or a node's program failed in HiGHS (then
        the set is undecided, not closed off).

        ``hint``: the choices of a leaf of a subset (``self.leaf`` after its search), tried as a
        dive from the root (depth first only). The leaf found is kept in ``self.leaf``.
        ``roots``: the root programs' maximisers ``(dq, t)``, shape (7,), by choice of the
        members' pieces, when they are known (from :meth:`batch_roots`), so that they are not
        solved again.
        """
        order = (hint or self.last_leaf) if ORDER_BY_LEAVES else None
        members = tuple(members)
        best_t, best_x = -np.inf, None
        self.leaf = None
        piece_sets = itertools.product(*(range(len(self.contacts[j].pieces)) for j in members))
        # Heap keys: best first, nodes ordered by their parent's margin (an upper bound on theirs),
        # so the first node whose solution keeps every disjunction is optimal; depth first, by
        # the push counter alone (last pushed, first popped).
        heap = [(-np.inf if maximise else 0.0, k, dict(zip(members, ps)), {}, False, False)
                for k, ps in enumerate(piece_sets)]
        counter = len(heap)
        diving, misses = DIVE and not maximise, 0
        is_member = np.zeros(self.K, dtype=bool)
        is_member[list(members)] = True
        skip = is_member[self.piece_owner] | self.always_open
        nodes, root, branched = 0, -np.inf, set()
        unsolved = False  # a node's program failed in HiGHS
        model_key, model = None, None  # one incremental model at a time, per member-piece choice

        def abandon_dives():
            nonlocal diving, heap
            diving = False
            heap = [e for e in heap if not e[4]]
            heapq.heapify(heap)

        while heap and nodes < node_limit:
            bound, _, member_piece, choices, dived, is_dive = heapq.heappop(heap)
            if maximise and -bound <= self.enough(best_t):
                heap = []
                break
            mkey = tuple(member_piece[j] for j in members)
            nodes += 1
            if roots is not None and not choices:
                xr = roots[mkey]
                res, active = LPResult("optimal", xr, -xr[6]), set()
            else:
                try:
                    if self.backend == "highspy":
                        if mkey != model_key:
                            model_key, model = mkey, _IncrementalLP(self, members, member_piece)
                        res, active = model.solve(choices.items())
                    else:
                        res, active = self.solve(members, member_piece, choices.items())
                except BackendError:
                    # HiGHS gave no answer on every retry: this node is undecided, like the
                    # nodes a node limit leaves (the set may be possible; it is not closed off).
                    unsolved, model_key = True, None
                    continue
            failed = not res.optimal or res.x[6] <= max(self.tol, self.enough(best_t))
            if dived:
                if failed:
                    misses += 1
                    if is_dive or misses > DIVE_MISSES:
                        # A failed dive: back to the plain search, which never dives again here.
                        abandon_dives()
                    continue
            else:
                branched |= active
            if not res.optimal:
                continue
            t, dq = float(res.x[6]), res.x[:6]
            if not choices:
                root = max(root, t)
            if failed:
                continue
            # Branch first on the relaxation (open, or beside the patch at all: few options);
            # at its leaves, on the exact condition of a piece that is beside its patch by less
            # than t with its gap under t (off by t, or t under the plane; a point that close to
            # a patch's boundary is not open by t).
            q, refine, violation = -1, False, None
            for exact in (False, True):
                violation = t - self.openness(dq, exact) - self.low * 1e-3
                violation[skip] = -np.inf
                if choices:
                    done = [k for k, c in choices.items() if not exact or any(h != "beside" for h, _ in c)]
                    violation[done] = -np.inf
                k = int(np.argmax(violation)) if violation.size else -1
                if k >= 0 and violation[k] > 0:
                    if nodes > FAIL_FIRST_AFTER and not exact:  # see FAIL_FIRST_AFTER
                        best = self.best_slack(dq, t)
                        cand = np.flatnonzero(violation > 0)
                        k = int(cand[np.argmin(best[cand])])
                    q, refine = k, exact
                    break
            if q < 0:
                best_t, best_x = t, dq
                self.leaf = self.last_leaf = choices
                if not maximise:
                    heap = []
                    break
                continue
            if not dived:
                branched.add(int(self.piece_owner[q]))
            # The branched piece's choice goes last (a refined one moves there), so the
            # incremental model keeps every other row of this node.
            rest = {k: c for k, c in choices.items() if k != q}
            options = self._options(q, dq, t, refine)
            if order and q in order:
                # The subset's leaf took an option here: try it first.
                have = choices.get(q, ())
                prefer = order[q][len(have):len(have) + 1] if order[q][:len(have)] == have else ()
                if prefer in options:
                    options.remove(prefer)
                    options.insert(0, prefer)
            for option in reversed(options):  # the most promising pops first
                counter += 1
                heapq.heappush(heap, (-t if maximise else 0.0, -counter, member_piece,
                                      {**rest, q: choices.get(q, ()) + option}, dived, False))
            group = self.group_of_piece[q] if diving else None
            many = group[violation[group] > 0] if group is not None else ()
            if diving and hint and not choices:
                dive = {k: c for k, c in hint.items() if not skip[k]}
                if dive:
                    counter += 1
                    heapq.heappush(heap, (0.0, -counter, member_piece, dive, True, True))
            elif len(many) > 1:
                # Dive: one node that takes the most promising option of every violated piece
                # at once, popped first. It restricts the first child above, so the plain
                # search it shortcuts is still there: when a dive fails, its nodes are dropped,
                # and the plain search (and the non-members it reports) is the one without dives.
                dive = dict(choices)
                for k in many.tolist():
                    dive[k] = choices.get(k, ()) + self._options(k, dq, t, refine)[0]
                counter += 1
                heapq.heappush(heap, (0.0, -counter, member_piece, dive, True, True))
        return best_t, best_x, root, branched, bool(heap) or unsolved


_CONTINUOUS = np.zeros(7, dtype=np.int32)  # highspy's integrality codes of the 7 columns


class _IncrementalLP:
    """One set's margin LP in highspy, modified row by row between branch-and-bound nodes
    (depth-first nodes differ by a few rows) instead of built anew.

    Each node is solved from a fresh start (``clearSolver``), not from the last basis: on these
    seven-column programs HiGHS's fixed cost per run dominates, so warm starts saved nothing
    (3,933 cold against 4,028 warm programs on the square peg, in the same time), and on
    degenerate programs a warm start returned optima that were not (a margin of 8e-13 where the
    program's is 2e-7): the plain search then missed a three-contact set of the small square
    peg that scipy's from-scratch programs find."""

    def __init__(self, prob: "_Problem", members, member_piece):
        self.highspy, self.h = prob.incremental_solver()
        self.prob, self.members, self.member_piece = prob, members, member_piece
        parts = [prob.scaled_member(j, member_piece[j]) for j in members] + prob.scaled_cuts()
        if len(parts) == 1:
            values, lower, upper = parts[0]
        else:
            values, lower, upper = (np.concatenate([q[k] for q in parts]) for k in range(3))
        m = lower.size
        starts, index = prob.rowwise_index(m)
        cost, col_lower, col_upper = prob.model_columns()
        self.h.clearSolver()
        self.h.passModel(7, m, 7 * m, int(self.highspy.MatrixFormat.kRowwise), int(self.highspy.ObjSense.kMinimize),
                         0.0, cost, col_lower, col_upper, lower, upper, starts[:m], index, values,
                         _CONTINUOUS)
        self.base = m
        self.applied = []  # [(key, owners)] of the choice rows in the model, in order
        self.counts = [0]  # cumulative numbers of choice rows in the model, per applied key
        self.owners = []  # the owners of those rows

    def solve(self, choices):
        prob, h = self.prob, self.h
        choices = list(choices)
        applied, counts = self.applied, self.counts
        k, n = 0, min(len(choices), len(applied))
        while k < n and applied[k][0] == choices[k]:
            k += 1
        keep_rows, total = self.base + counts[k], self.base + counts[-1]
        if total > keep_rows:
            h.deleteRows(total - keep_rows, np.arange(keep_rows, total, dtype=np.int32))
            del self.owners[counts[k]:]
        del applied[k:], counts[k + 1:]
        new = [prob.scaled_choice(*key) for key in choices[k:]]
        if len(new) == 1:
            A, lower, b, starts, index, owners = new[0]
            h.addRows(b.size, lower, b, A.size, starts, index, A)
        elif new:  # one call for all of them
            A, lower, b = (np.concatenate([q[i] for q in new]) for i in range(3))
            starts, index = prob.rowwise_index(b.size)
            h.addRows(b.size, lower, b, A.size, starts[:-1], index, A)
        for key, q in zip(choices[k:], new):
            applied.append((key, q[5]))
            counts.append(counts[-1] + len(q[5]))
            self.owners += q[5]
        prob.lps += 1
        h.clearSolver()  # a fresh start: see the class docstring
        h.run()
        status = h.getModelStatus()
        if status != self.highspy.HighsModelStatus.kOptimal:
            if status == self.highspy.HighsModelStatus.kInfeasible:
                return LPResult("infeasible", None, np.inf), set(self.owners)
            # Anything else: solve this node from scratch through the checked path.
            return prob.solve(self.members, self.member_piece, choices)
        sol = h.getSolution()
        x = prob._unscale(sol.col_value)
        if not self.owners:
            return LPResult("optimal", x, -x[6]), set()
        duals = np.asarray(sol.row_dual, dtype=float)[self.base:]
        if duals.size != len(self.owners):
            return LPResult("optimal", x, -x[6]), set(self.owners)
        rows = np.nonzero(np.abs(duals) > 1e-12)[0]
        return LPResult("optimal", x, -x[6]), {self.owners[i] for i in rows.tolist()}


def enumerate_combinations(contacts, perturbation: Perturbation, *, max_size: int = 6, tol: Tolerances = DEFAULT,
                           backend: str = "highspy", guards=(), maximise: bool = False,
                           time_limit: float | None = None, symmetry: bool = True, resolution: float = 0.0,
                           reach_bound: float | None = None) -> tuple:
    """All possible combinations of the candidate contacts, up to ``max_size`` contacts.

    The search grows sets one contact at a time. Turning a non-member into a member only adds
    constraints to the programs of a set T unless that non-member's own constraints took part in
    them, so when T is not possible a superset can only be possible if it adds one of the
    non-members that T's branch and bound branched on; the others are
    not tried; and when T's margin is not positive even without any non-member constraint, no
    superset of T is tried at all. Every possible set is reached along a chain of tested sets,
    each adding one such contact, so the enumeration is complete up to ``max_size``.

    Parameters
    ----------
    contacts : sequence of Contact
    perturbation : Perturbation
    max_size : int
        Largest combination examined (default 6).
    backend : {"highspy", "scipy"}
        HiGHS interface for the LPs (:func:`pipeline.lp.solve_lp`).
    guards : sequence of Contact
        Non-penetration obstacles that are never members (see :func:`linearise_contacts`).
    maximise : bool
        Give every combination its largest margin (within ``tol.margin_gap``) instead of the
        largest margin in the first free-space cell found (:meth:`_Problem.best_margin`). The
        combinations found are the same; the search costs several times more programs.
    reach_bound : float, optional
        Metres: the most the box moves any point of the insertor (:func:`.linearisation.box_reach`);
        the reach that scales the margins is at most this.
    time_limit : float, optional
        CPU seconds of this process's search (not its set-up, not other processes sharing the
        cores) after which no further set is examined. The combinations found by then are
        returned and ``stats["complete"]`` is False, with ``stats["stopped"]`` saying where
        (sets not examined: ``stats["unexamined"]``). None (the default): no limit.
    symmetry : bool
        Search one set per orbit of the problem's symmetries (:func:`problem_symmetries`) and
        map its answer onto the others: the image of a possible set is possible, with the
        mapped witness and the same margin; the image of an impossible or undecided one is
        too. The same sets as without (a test compares them); the counts in the stats are of
        all sets, ``searched`` of those searched.
    resolution : float
        Metres: a set is possible when its margin exceeds this (and the round-off floor
        ``tol.margin`` times the reach); see :mod:`.resolution`. Sets whose members close with a
        positive margin that do not reach it are checked once more at the round-off floor
        (at most ``DEGENERATE_CHECKS`` of them): those possible there are *degenerate*, listed
        in ``stats["degenerate_sets"]`` as ``[contacts, margin]`` and counted (orbits
        included) in ``stats["degenerate"]``; ``stats["degenerate_unchecked"]`` counts the
        representatives left unchecked.

    Returns
    -------
    (tuple of Combination, dict of stats)
    """
    if int(max_size) != max_size or max_size < 1:
        raise InputError(f"max_size must be a positive integer, got {max_size!r}")
    if time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise InputError(f"time_limit must be a positive number of seconds or None, got {time_limit!r}")
    stopped, unexamined = None, 0
    K = len(contacts)
    prob = _Problem(list(contacts) + list(guards), perturbation, tol, backend, resolution, reach_bound)
    below = []  # representatives that close with a positive margin but not above the resolution
    group = problem_symmetries(contacts, perturbation, guards, tol) if symmetry and K else ()
    perms = [s.permutation[:K] for s in group[1:]]
    # The time limit counts this process's CPU time of the search itself, from here: neither the
    # set-up nor other processes sharing the cores (so the answer does not depend on --workers).
    start = time.process_time()  # the time limit counts this process's CPU time
    wall = time.perf_counter()

    def orbit(members):
        """The distinct images of a set, with the symmetry that maps ``members`` onto each."""
        out = {members: None}
        for s, perm in zip(group[1:], perms):
            out.setdefault(tuple(sorted(perm[list(members)].tolist())), s)
        return out

    def canonical(members):
        """The orbit's representative (the least image) and whether it is ``members`` itself."""
        best = min(orbit(members))
        return best, best == members

    family = [None if getattr(c, "geometry", None) is None else
              (c.kind, tuple(c.geometry.get("family", c.geometry["elements"])))
              for c in contacts]
    found = []
    dead = set()  # sets whose margin is not positive even without non-member constraints (representatives)
    level = {canonical((j,))[0] for j in range(K)}
    hints = {}  # set -> the leaf choices of a possible subset, tried first
    examined = closable = cut = batches = batched_dead = searched = 0
    batch = backend == "highspy" and BATCH_SIZE > 0
    undecided_sets = []
    for size in range(1, int(max_size) + 2):
        if size > max_size:
            cut = sum(len(orbit(m)) for m in level)
            break
        children = set()
        nxt_hints = {}
        # Sets with a subset that cannot close are never examined (the dead sets of this
        # size, added below, are no subsets of others of this size).
        sizes = sorted({len(d) for d in dead})  # only subsets of sizes some dead set has
        todo = [m for m in sorted(level) if not any(canonical(sub)[0] in dead for r in sizes if r < len(m)
                                                    for sub in itertools.combinations(m, r))]
        roots = {}
        for n_done, members in enumerate(todo):
            if time_limit is not None and time.process_time() - start > time_limit:
                unexamined = sum(len(orbit(m)) for m in todo[n_done:]) + sum(len(orbit(m)) for m in children)
                stopped = (f"time limit of {time_limit:g} s reached at size {size}, after {examined} sets; "
                           f"{len(todo) - n_done} sets of that size and every larger one not examined")
                break
            if batch and members not in roots:
                chunk = todo[n_done:n_done + BATCH_SIZE]
                roots.update(zip(chunk, prob.batch_roots(chunk)))
                batches += 1
            images = orbit(members) if perms else {members: None}
            examined += len(images)
            searched += 1
            r, x = roots.pop(members, (np.nan, None))
            if r <= 0.5 * prob.tol / prob.scale:  # NaN: undecided, searched below
                # The members cannot close with a margin above the resolution even ignoring every
                # other candidate (decided in a batch, with room for the solver's tolerance).
                dead.add(members)
                batched_dead += len(images)
                if r > 0.5 * prob.low / prob.scale:
                    below.append(members)
                continue
            t, dq, root, branched, limited = prob.best_margin(members, maximise=maximise, hint=hints.pop(members, None),
                                                              roots=x)
            if limited and t <= prob.tol:
                undecided_sets += list(images)
            if t <= prob.tol and root > prob.low and not limited:
                below.append(members)
            if root <= prob.tol:  # no superset can do better than the members alone
                dead.add(members)
                continue
            closable += len(images)
            if t > prob.tol:
                for image, s in images.items():
                    found.append(Combination(image, dq, t) if s is None else
                                 Combination(image, s.twist @ dq, t, (members, s)))
                allowed = range(K)
            elif limited:
                allowed = range(K)
            else:
                allowed = branched
            # By the symmetry, the children of an image are the images of these children. Two
            # samples of one pair of smooth elements are one contact, never two (.revolution).
            taken = {family[m] for m in members if family[m] is not None}
            new = [canonical(tuple(sorted(members + (j,)))) for j in allowed
                   if j < K and j not in members and (family[j] is None or family[j] not in taken)]
            children.update(child for child, _ in new)
            if t > prob.tol and prob.leaf:
                for child, itself in new:
                    if itself:  # the leaf's choices are this set's own, not an image's
                        nxt_hints.setdefault(child, prob.leaf)
        if stopped:
            break
        level, hints = children, nxt_hints
        if not level:
            break
    found.sort(key=lambda c: (c.size, c.contacts))
    degenerate, degenerate_sets = 0, []
    if prob.tol > prob.low and below:
        # Below the resolution: possible at the round-off floor? (A second search per set.)
        prob.tol, threshold = prob.low, prob.tol
        try:
            for members in below[:DEGENERATE_CHECKS]:
                if time_limit is not None and time.process_time() - start > time_limit:
                    break
                t, _, _, _, _ = prob.best_margin(members, maximise=False)
                if t > prob.low:
                    images = orbit(members) if perms else {members: None}
                    degenerate += len(images)
                    degenerate_sets += [[list(image), float(t)] for image in images]
        finally:
            prob.tol = threshold
    stats = {"candidates": K, "guards": len(guards), "symmetries": max(len(group), 1), "searched": searched,
             "examined": examined, "closable": closable, "possible": len(found),
             "cut": cut, "undecided": len(undecided_sets), "undecided_sets": [list(u) for u in undecided_sets],
             "lps": prob.lps, "batches": batches, "batched_dead": batched_dead, "reach": prob.reach,
             "complete": stopped is None, "stopped": stopped, "unexamined": unexamined,
             "resolution": prob.tol, "degenerate": degenerate, "degenerate_sets": degenerate_sets[:200],
             "degenerate_unchecked": max(0, len(below) - DEGENERATE_CHECKS), "seconds": time.perf_counter() - wall}
    return tuple(found), stats
