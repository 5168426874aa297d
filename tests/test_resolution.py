"""What the contact model resolves (pipeline.contacts.resolution): the linearisation error against
the exact gaps, degenerate states, witnesses checked as finite poses, and their refinement."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import load_config
from pipeline.contacts import contact_states, linearise_contacts, perturbed_pose
from pipeline.contacts.resolution import (_corners, _reaches_patch, default_geometric_tolerance, exact_margin,
                                          linearisation_error, verify_witnesses)
from pipeline.errors import ConfigError, InputError
from pipeline.realisation import ContactSpec, exact_gap, feature_distance
from pipeline.testing import configured_pair

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _setup(name):
    s = configured_pair(CONFIGS / name)
    return s.cfg, s.ins, s.wide, s.fi, s.fw, s.traj, s.cps, s.pert


@pytest.fixture(scope="module")
def agh():
    return _setup("agh_square.yaml")


def test_linearisation_error_is_the_largest_gap_error_over_the_box_corners(agh):
    """The vectorised error equals the exact gaps (pipeline.realisation.exact_gap, one pose at a
    time) minus the linear ones, maximised over the 64 corners; and it is the second-order
    error: a tenth of the box gives about a hundredth of it."""
    cfg, ins, wide, fi, fw, traj, cps, pert = agh
    cp = cps[-1]
    cands, _, _ = linearise_contacts(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw)
    # Only the candidates that a tenth of the box brings inside their patches (the others' rows
    # are never used, and do not count: test_contacts.py), so that both boxes count the same.
    small = replace(pert, lower=pert.lower / 10, upper=pert.upper / 10)
    cands = [c for c in cands if _reaches_patch(c, small.lower, small.upper)]
    assert len(cands) > 10
    err = linearisation_error(cands, cp.pose, pert, fi, fw)
    worst = 0.0
    for dq in _corners(pert):
        P = perturbed_pose(cp.pose, dq)
        for c in cands:
            g = exact_gap(ContactSpec(c.kind, c.pair.insertor, c.pair.container, tuple(c.normal)), P, fi, fw)
            worst = max(worst, abs(g - (c.gap + c.gap_row @ dq)))
    assert err == pytest.approx(worst, rel=1e-6)
    assert linearisation_error(cands, cp.pose, small, fi, fw) == pytest.approx(err / 100, rel=0.2)


def test_every_state_realises_and_the_rest_are_reported(agh):
    """At the AGH square peg's exit: every combination's witness, realised as a finite pose,
    closes its contacts' features (Euclidean), keeps the insertor out of the container and every
    other pair of features more than the geometric tolerance apart (checked here with the
    functions the stage uses, but from the returned witnesses); the ones that failed are
    listed with a reason."""
    cfg, ins, wide, fi, fw, traj, cps, pert = agh
    cp = cps[-1]
    st = contact_states(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw, max_size=3)
    geo = st.stats["geometric_tolerance"]
    assert geo == pytest.approx(default_geometric_tolerance(wide))
    assert len(st.combinations) > 50
    for combo in st.combinations[::7]:
        specs = [ContactSpec(c.kind, c.pair.insertor, c.pair.container, tuple(c.normal)) for c in st.contacts_of(combo)]
        from pipeline.realisation import realise_witness

        dq, residual = realise_witness(cp.pose, combo.witness, specs, fi, fw, length=0.1, tol=1e-3 * geo)
        P = perturbed_pose(cp.pose, dq)
        assert max(feature_distance(s, P, ins, fi, wide, fw) for s in specs) <= geo
        claimed = [(s.kind, s.insertor, s.container) for s in specs]
        assert exact_margin(ins, wide, P, claimed, insertor_features=fi, container_features=fw,
                            within=10 * geo) > geo
        assert combo.exact_margin is not None and combo.exact_margin > geo
    assert all(isinstance(why, str) and why for _, why in st.stats["unrealised"])


def test_degenerate_states_are_reported_not_returned():
    """The paper's square peg at its entry, its base in the rim's plane: most combinations close
    with margins of picometres; they are degenerate (counted, listed with their margins) and
    none of them is returned."""
    cfg, ins, wide, fi, fw, traj, cps, pert = _setup("square_peg.yaml")
    st = contact_states(ins, wide, cps[0], traj, pert, insertor_features=fi, container_features=fw, max_size=3)
    geo = st.stats["geometric_tolerance"]
    assert st.stats["degenerate"] > 20
    assert all(0 < margin <= geo for _, margin in st.stats["degenerate_sets"])
    found = {c.contacts for c in st.combinations}
    assert not found & {tuple(s) for s, _ in st.stats["degenerate_sets"]}
    assert all(c.margin > geo for c in st.combinations)


def test_verification_flags_a_witness_that_does_not_realise(agh):
    """A witness moved a millimetre sideways (the clearance is 0.35 mm) puts the insertor in the
    wall: the check says so (so it can fail); the witness as found passes."""
    cfg, ins, wide, fi, fw, traj, cps, pert = agh
    cp = cps[-1]
    st = contact_states(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw, max_size=1,
                        verify=False)
    geo = default_geometric_tolerance(wide)
    combo = next(c for c in st.combinations if c.image is None)
    good = verify_witnesses(ins, wide, cp.pose, st.candidates, [combo], insertor_features=fi, container_features=fw,
                            length=0.1, geometric_tolerance=geo)
    assert good[combo.contacts][1] is None and good[combo.contacts][0] > geo
    moved = replace(combo, witness=combo.witness + np.r_[1e-3, 1e-3, 0, 0, 0, 0])
    bad = verify_witnesses(ins, wide, cp.pose, st.candidates, [moved], insertor_features=fi, container_features=fw,
                           length=0.1, geometric_tolerance=geo)
    assert bad[combo.contacts][0] is None and "inside the container" in bad[combo.contacts][1]


def test_refinement_recovers_states_the_nominal_linearisation_misplaces(agh):
    """At the AGH square peg's second critical point (the rim contacts leaving), the witnesses
    of the nominal linearisation put a contact point a micrometre off its face (a linearisation
    error of 7.5 um at these bounds); sequential linearisation at the witnesses finds real
    states there, every one checked."""
    cfg, ins, wide, fi, fw, traj, cps, pert = agh
    cp = cps[1]
    plain = contact_states(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw, verify=False)
    st = contact_states(ins, wide, cp, traj, pert, insertor_features=fi, container_features=fw)
    assert plain.stats["linearisation_error"] > 5e-6
    assert 0 < len(st.combinations) <= len(plain.combinations)
    moved = [c for c in st.combinations if not any(np.allclose(c.witness, p.witness) for p in plain.combinations)]
    assert moved, "no witness was refined"
    assert all(c.exact_margin > st.stats["geometric_tolerance"] for c in st.combinations)


def test_a_geometric_tolerance_above_the_clearance_is_refused(tmp_path):
    text = (CONFIGS / "square_peg.yaml").read_text().replace("../meshes", str(CONFIGS.parent / "meshes"))
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("rotation: 0.02", "rotation: 0.02\n  geometric_tolerance: 2.0e-6"))
    with pytest.raises(ConfigError, match="geometric_tolerance .* exceeds contacts.clearance"):
        load_config(bad)
    cfg, ins, wide, fi, fw, traj, cps, pert = _setup("square_peg.yaml")
    with pytest.raises(InputError, match="geometric tolerance"):
        contact_states(ins, wide, cps[0], traj, pert, insertor_features=fi, container_features=fw,
                       geometric_tolerance=2e-6, clearance=1e-6)


def test_the_time_limit_stops_the_witness_refinement_and_says_so(monkeypatch):
    """Refining failed witnesses relinearises every candidate; the point's time limit covers it:
    once spent, the failed witnesses left are dropped unrefined, counted, and the point is
    incomplete. (Each refinement here burns twice the whole unlimited run's CPU time, so the
    limit, that run's time, is spent after the first.)"""
    import time

    import pipeline.contacts.resolution as resolution
    from pipeline.schedule import incompleteness

    s = configured_pair(CONFIGS / "square_peg.yaml")
    c = s.cfg.contacts
    kw = dict(insertor_features=s.fi, container_features=s.fw, clearance=c.clearance, max_size=c.max_size)
    t0 = time.process_time()
    full = contact_states(s.ins, s.wide, s.cps[0], s.traj, s.pert, **kw)
    spent = time.process_time() - t0
    assert not full.stats["unrefined"] and incompleteness(full.stats) is None
    calls, refine = [], resolution.refine_witness

    def slow(*args, **kwargs):
        calls.append(1)
        t = time.process_time()
        while time.process_time() - t < 2 * spent:
            pass
        return refine(*args, **kwargs)

    monkeypatch.setattr(resolution, "refine_witness", slow)
    limited = contact_states(s.ins, s.wide, s.cps[0], s.traj, s.pert, time_limit=spent, **kw)
    assert limited.stats["complete"]  # the enumeration itself finished within the limit
    assert 1 <= len(calls) <= 2 and limited.stats["unrefined"] >= 1  # one set (its two passes at most)
    assert "witnesses that failed the exact check" in incompleteness(limited.stats)
    assert {x.contacts for x in limited.combinations} <= {x.contacts for x in full.combinations}


def test_the_states_do_not_depend_on_the_frame_the_parts_are_modelled_in(tmp_path):
    """The square pair turned by a half turn about x (the insertion reversed) and by a quarter
    turn about z, both of which map the perturbation box onto itself: the same states at every
    critical point, feature for feature. Below the linearisation error a state rests on its
    refined witness; the refinement's full steps jump between vertices of the margin program's
    optimal face (15 mrad between iterates), and 24 against 32 entry states (20 against 28 at
    the second point) were realised depending on the frame. Where full steps fail, the
    refinement now takes the shortest steps that keep half the margin
    (``resolution._shortest_step``): 32 and 28 in every frame."""
    import trimesh

    root = CONFIGS.parent
    text = (CONFIGS / "square_peg.yaml").read_text()
    found = {}
    for key, (axis, angle) in {"file": ([1, 0, 0], 0.0), "x": ([1, 0, 0], np.pi), "z": ([0, 0, 1], np.pi / 2)}.items():
        T = trimesh.transformations.rotation_matrix(angle, axis)
        for name in ("square_peg", "square_hole_block"):
            m = trimesh.load(root / "meshes" / "square_peg" / f"{name}.stl")
            m.apply_transform(T)
            m.export(tmp_path / f"{key}_{name}.stl")
        (tmp_path / f"{key}.yaml").write_text(text.replace("../meshes/square_peg/", f"{key}_"))
        s = configured_pair(tmp_path / f"{key}.yaml")
        per_point = []
        for cp in s.cps:
            st = contact_states(s.ins, s.wide, cp, s.traj, s.pert, insertor_features=s.fi, container_features=s.fw,
                                clearance=s.cfg.contacts.clearance)
            K = st.candidates
            per_point.append({tuple(sorted((K[i].kind, K[i].pair.insertor, K[i].pair.container) for i in c.contacts))
                              for c in st.combinations})
        found[key] = per_point
    assert [len(p) for p in found["file"]] == [len(p) for p in found["x"]] == [len(p) for p in found["z"]]
    assert all(len(p) > 0 for p in found["file"])
    assert found["x"] == found["file"] and found["z"] == found["file"]
