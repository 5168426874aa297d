"""Contact states' shares of the perturbation box (pipeline.contacts.shares): closed forms on
planar toy problems, the square peg's symmetry, and their use in choosing the command."""

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from pipeline.contacts.shares import state_shares
from pipeline.contacts.states import Combination, Contact, ContactStates, Perturbation
from pipeline.criticalpoints import FeaturePair
from pipeline.errors import InputError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
NO_ROWS = (np.zeros((0, 6)), np.zeros(0))


def _contact(k, gap, row, pieces=(NO_ROWS,)):
    z = np.zeros(3)
    return Contact(FeaturePair("vertex-face", k, k, gap), z, z, z, z, None, float(gap), np.asarray(row, dtype=float),
                   tuple(pieces), NO_ROWS)


def _states(candidates, combos, lower, upper, twist=None, resolution=1e-9):
    combinations = tuple(Combination(tuple(c), np.zeros(6), 1e-3) for c in combos)
    return ContactStates(0.5, None, Perturbation(np.asarray(lower, float), np.asarray(upper, float)), tuple(candidates),
                         (), combinations, {"resolution": resolution}, None,
                         None if twist is None else np.asarray(twist, dtype=float))


def _within(estimate, exact, n, sigmas=4.0):
    return abs(estimate - exact) <= sigmas * math.sqrt(max(exact * (1 - exact), 1e-12) / n) + 1e-12


def test_two_walls_shares_are_the_overlapping_fractions_of_the_box():
    """A peg between two walls at +-c, the lateral error uniform in [-a, a]: an error beyond a wall
    is pushed back onto it (that wall's state), one between them touches nothing."""
    a, c, n = 1e-4, 3e-5, 4000
    walls = [_contact(0, c, [-1, 0, 0, 0, 0, 0]), _contact(1, c, [1, 0, 0, 0, 0, 0])]
    out = state_shares(_states(walls, [(0,), (1,)], [-a, 0, 0, 0, 0, 0], [a, 0, 0, 0, 0, 0]), length=0.01, samples=n)
    exact = (a - c) / (2 * a)
    assert _within(out.shares[0], exact, n) and _within(out.shares[1], exact, n)
    assert _within(out.free, c / a, n) and out.other == 0.0 and out.unsettled == 0.0
    assert out.shares[0] + out.shares[1] + out.free + out.other == pytest.approx(1.0)
    assert out.standard_error(0.25) == pytest.approx(math.sqrt(0.25 * 0.75 / n))
    # Seeded: the same input gives the same shares; another seed other samples.
    again = state_shares(_states(walls, [(0,), (1,)], [-a, 0, 0, 0, 0, 0], [a, 0, 0, 0, 0, 0]), length=0.01, samples=n)
    assert again == out


def test_a_corner_error_is_pushed_onto_both_walls_and_into_their_two_contact_state():
    """Two perpendicular walls x >= -c and y >= -c, errors uniform in the square [-a, a]^2: the
    errors beyond both (x < -c and y < -c) settle in the corner, pressed onto both (the nearest
    point of the quadrant is the corner), those beyond one wall onto that wall."""
    a, c, n = 1e-4, 2e-5, 6000
    walls = [_contact(0, c, [1, 0, 0, 0, 0, 0]), _contact(1, c, [0, 1, 0, 0, 0, 0])]
    st = _states(walls, [(0,), (1,), (0, 1)], [-a, -a, 0, 0, 0, 0], [a, a, 0, 0, 0, 0])
    out = state_shares(st, length=0.01, samples=n)
    beyond = (a - c) / (2 * a)  # per axis
    assert _within(out.shares[2], beyond ** 2, n)
    assert _within(out.shares[0], beyond * (1 - beyond), n) and _within(out.shares[1], beyond * (1 - beyond), n)
    assert _within(out.free, (1 - beyond) ** 2, n)


def test_patch_rows_and_the_insertion_push():
    """A floor under the insertion (its gap closes as the insertor advances along -y) whose patch
    covers x >= 0 only: the nearest exit of an overlap is up through the floor or sideways off
    the patch, and an error touching nothing is carried down by the insertion."""
    a, h, n = 1e-4, 2e-5, 4000
    floor = _contact(0, h, [0, 1, 0, 0, 0, 0], pieces=[(np.array([[1.0, 0, 0, 0, 0, 0]]), np.zeros(1))])
    st = _states([floor], [(0,)], [-a, -a, 0, 0, 0, 0], [a, a, 0, 0, 0, 0], twist=[0, -1.0, 0, 0, 0, 0])
    out = state_shares(st, length=0.01, samples=n)
    # Over the patch (0 <= x <= a): above the floor's plane (y >= -h) the insertion carries the
    # error down onto it; below it by d = -h - y the nearest exit is up onto the floor when d <= x,
    # else sideways off the patch (beside it, under the plane: a vertex below the plane of a face
    # it is not over does not penetrate it). Beside the patch (x < 0): nothing.
    below = (a - h) * a - (a - h) ** 2 / 2  # area of {0 <= x <= a, -a <= y < -h, -h - y <= x}
    assert _within(out.shares[0], (a * (a + h) + below) / (4 * a * a), n)
    assert out.free == pytest.approx(1.0 - out.shares[0]) and out.other == 0.0
    without_push = state_shares(dataclasses.replace(st, twist=None), length=0.01, samples=n)
    assert _within(without_push.shares[0], below / (4 * a * a), n)


def test_bad_arguments_are_refused():
    st = _states([_contact(0, 1e-5, [1, 0, 0, 0, 0, 0])], [(0,)], [-1e-4] + [0] * 5, [1e-4] + [0] * 5)
    with pytest.raises(InputError, match="samples"):
        state_shares(st, length=0.01, samples=0)
    with pytest.raises(InputError, match="length"):
        state_shares(st, length=-1.0)


def _square_peg_seated():
    from pipeline.config import contact_horizon
    from pipeline.contacts import contact_states_along
    from pipeline.testing import configured_pair

    p = configured_pair(CONFIGS / "square_peg.yaml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        states = contact_states_along(p.ins, p.con, p.traj, [p.cps[-1]], p.pert, insertor_features=p.fi,
                                      container_features=p.fc, clearance=p.cfg.contacts.clearance,
                                      horizon=contact_horizon(p.cfg, p.con))[0]
    return p, states


@pytest.fixture(scope="module")
def seated():
    return _square_peg_seated()


def test_symmetric_states_have_equal_shares_on_the_square_peg(seated):
    """The seated square peg's four corner contacts on the floor are one orbit of the problem's
    symmetry: their shares agree within the sampling error, and every share is a fraction."""
    p, states = seated
    n = 4000
    out = state_shares(states, length=p.cfg.schedule.for_insertor(p.ins).torque_scale, samples=n)
    assert all(0.0 <= v <= 1.0 for v in out.shares.values())
    assert sum(out.shares.values()) + out.free + out.other == pytest.approx(1.0)
    singles = {c.contacts[0]: k for k, c in enumerate(states.combinations) if c.size == 1
               and states.candidates[c.contacts[0]].kind == "vertex-face"}
    orbit = [k for j, k in singles.items() if out.shares[k] > 0.01]
    assert len(orbit) >= 4
    values = [out.shares[k] for k in orbit]
    mean = float(np.mean(values))
    assert all(_within(v, mean, n, sigmas=5.0) for v in values)


def test_the_command_covers_the_largest_share_when_states_conflict(seated, monkeypatch):
    """With shares, the command is the candidate covering the largest share of the box, not the
    most states: a predictor under which small pushes hold many rare states and large ones one
    frequent state."""
    from pipeline.motion import Outcome, StatePredictor
    from pipeline.schedule import combination_regions, merge_command_regions, select_command

    p, states = seated
    opts = p.cfg.schedule.for_insertor(p.ins)
    regions = combination_regions(states, opts)
    frequent = regions[-1].index
    rare = {r.index for r in regions[:6]}

    def outcome(self, keys, points, normals, wrench):
        big = float(np.linalg.norm(np.asarray(wrench)[:3])) >= 19.0
        key = tuple(keys)
        index = next(r.index for r, c in zip(regions, states.combinations) if tuple(c.contacts) == key)
        ok = (index == frequent) if big else (index in rare)
        return Outcome(ok, (), "sliding", (), None if ok else "toy", 1.0 if ok else 0.0)

    monkeypatch.setattr(StatePredictor, "outcome", outcome)
    merge = merge_command_regions(regions, opts)
    w, _, _, outcomes = select_command(states, regions, merge, opts)
    assert np.linalg.norm(w[:3]) < 19.0 and {i for i, o in outcomes.items() if o.ok} == rare
    weights = {r.index: (0.5 if r.index == frequent else 0.01) for r in regions}
    w, _, _, outcomes = select_command(states, regions, merge, opts, weights=weights)
    assert np.linalg.norm(w[:3]) >= 19.0 and {i for i, o in outcomes.items() if o.ok} == {frequent}


def test_shares_in_the_schedule_and_pushes_within_the_bound(seated):
    """No candidate command, plain pushes included, exceeds the bound (a 40 N push was chosen under
    a 5 N bound before). With f_max too small for some states, the schedule weighs the states by
    their shares: each combination's ``share``, the point's ``shares`` adding up."""
    from pipeline.schedule import point_to_dict, schedule_point

    p, states = seated
    base = p.cfg.schedule.for_insertor(p.ins)
    bounded = point_to_dict(schedule_point(states, "", dataclasses.replace(base, force_bound=5.0)))
    assert np.abs(bounded["command_wrench"][:3]).max() <= 5.0 + 1e-9
    assert bounded["shares"] is None and len(bounded["covers"]) == len(bounded["combinations"])  # all held
    weak = dataclasses.replace(base, force_bound=5.0, forces=dataclasses.replace(base.forces, f_max=0.5, f_min=0.25))
    point = point_to_dict(schedule_point(states, "", weak))
    summary = point["shares"]
    assert summary is not None and point["uncovered"] and point["covers"]
    assert all(c["share"] is not None and 0.0 <= c["share"] <= 1.0 for c in point["combinations"])
    covered = sum(c["share"] for c in point["combinations"] if c["index"] in set(point["covers"]))
    assert summary["covered"] == pytest.approx(covered) and summary["covered"] > 0
    assert summary["covered"] + summary["uncovered"] + summary["free"] + summary["other"] == pytest.approx(1.0)
    # The report's table of states gives each type's covered and total share.
    from pipeline.report import render_report
    from pipeline.schedule import schedule_to_dict

    page = render_report(schedule_to_dict([], options=weak) | {"critical_points": [point]}, p.ins, p.wide, name="t")
    assert "share of the errors (covered / all)" in page
    kind = point["combinations"][0]["type"]
    same = [c for c in point["combinations"] if c["type"] == kind]
    held = sum(c["share"] for c in same if c["index"] in set(point["covers"]))
    assert f"<td>{held:.1%} / {sum(c['share'] for c in same):.1%}</td>" in page


def test_round_bounds_are_sampled_inside_their_polygons():
    """With round bounds (circumscribed polygons on the lateral offset and the tilt), every error
    drawn lies inside the cuts, and the disc's share of the box is what it covers of the square."""
    from pipeline.contacts.shares import _sample_box

    box = Perturbation(np.array([-1e-4] * 3 + [-1e-2] * 3), np.array([1e-4] * 3 + [1e-2] * 3))
    rounded = box.rounded(np.array([0.0, 0.0, 1.0]))
    q = _sample_box(rounded, 3000, np.random.default_rng(1))
    assert q.shape == (3000, 6)
    assert np.all(q @ rounded.cuts.T <= rounded.cut_offsets + 1e-15)
    assert np.all(q >= box.lower) and np.all(q <= box.upper)
    # The lateral offsets fill the 32-gon about the disc of radius 1e-4, not the square's corners.
    r = np.linalg.norm(q[:, :2], axis=1)
    assert r.max() <= 1e-4 / np.cos(np.pi / 32) + 1e-15 and r.max() > 0.97e-4


def test_contacts_cli_prints_the_shares(capsys):
    """``pipeline contacts --shares``: per critical point the states' shares, which with the free
    and other errors account for every sample, in the text and in the JSON."""
    from pipeline.cli import main

    small = Path(__file__).resolve().parent / "golden" / "square_peg_small.yaml"
    assert main(["contacts", str(small), "--max-size", "2", "--shares", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for cp in data["critical_points"]:
        sh = cp["shares"]
        assert len(sh["combinations"]) == len(cp["combinations"])
        assert sum(sh["combinations"]) + sh["free"] + sh["other"] == pytest.approx(1.0)
        n = sh["samples"]
        assert all(abs(v * n - round(v * n)) < 1e-6 for v in sh["combinations"])  # whole samples
    assert main(["contacts", str(small), "--max-size", "2", "--shares"]) == 0
    assert "shares of the box (2000 errors)" in capsys.readouterr().out


def test_the_command_is_the_one_every_candidate_judged_in_full_would_give(seated):
    """select_command drops a candidate once it fails more states (or a larger share) than the
    best so far, and reuses the candidates judged by an earlier call (``shared``): its choice is
    the one judging every candidate on every state with a fresh predictor and taking the
    documented order (largest share, most states, margin up to the schedule's, smallest wrench,
    preference) gives, with and without weights. Under a small f_max the candidates conflict,
    so the dropping is exercised."""
    from pipeline.motion import StatePredictor
    from pipeline.schedule import (_nominal_twist, combination_regions, command_candidates, merge_command_regions,
                                   select_command, wrench_scaling)

    p, states = seated
    base = p.cfg.schedule.for_insertor(p.ins)
    opts = dataclasses.replace(base, force_bound=5.0, forces=dataclasses.replace(base.forces, f_max=0.5, f_min=0.25))
    regions = combination_regions(states, opts)
    s = wrench_scaling(opts)
    data = {r.index: (c.contacts, [x.point_insertor for x in states.contacts_of(c)],
                      [x.normal_insertor for x in states.contacts_of(c)]) for r, c in zip(regions, states.combinations)}
    rng = np.random.default_rng(3)
    weighted = {r.index: float(v) for r, v in zip(regions, rng.dirichlet(np.ones(len(regions))))}
    shared = {}
    for weights in (None, weighted):
        merge = merge_command_regions(regions, opts, weights=weights, shared=shared)
        f = opts.forces
        best = None
        for w, rob, note, pref in command_candidates(states, regions, merge, opts, weights=weights):
            fresh = StatePredictor(_nominal_twist(states, opts), opts.reference, opts.torque_scale, mu=f.mu,
                                   f_min=f.f_min, f_max=f.f_max, slip_angle=opts.slip_angle)
            ok = {i for i in data if fresh.outcome(*data[i], w).ok}
            margins = [fresh.outcome(*data[i], w).margin for i in ok]
            share = sum(weights[i] for i in ok) if weights else 0.0
            key = (-share, -len(ok), -min(min(margins, default=0.0), opts.robustness), float(np.linalg.norm(s * w)),
                   pref)
            if best is None or key < best[0]:
                best = (key, w, ok)
        assert 0 < len(best[2]) < len(data)  # the candidates conflict
        w, _, _, outcomes = select_command(states, regions, merge, opts, weights=weights, shared=shared)
        assert np.allclose(w, best[1]) and {i for i, o in outcomes.items() if o.ok} == best[2]
        assert set(outcomes) == set(data)
    assert shared["outcomes"]  # the weighted call met the first call's judged candidates
