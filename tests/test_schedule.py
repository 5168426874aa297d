"""The wrench schedule: regions against the dd referee, merging, command wrench, guarantee, CLI."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.forceconstraints import ForceParameters
from pipeline.paper import SQUARE_PEG_POINTS, square_peg_three_point
from pipeline.polyhedron import Polyhedron
from pipeline.projection import project
from pipeline.schedule import (CombinationRegion, ScheduleOptions, combination_region, command_wrench, guarantee,
                               merge_regions, physical_constraints, wrench_scaling)
from pipeline.testing import assert_same_region
from pipeline.tolerances import DEFAULT as DEFAULT_TOL

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SMALL_CONFIG = Path(__file__).resolve().parent / "golden" / "square_peg_small.yaml"  # the square peg at a tenth of the bounds
SECTION5 = dict(normals=[[0, 0, -1.0], [-1.0, 0, 0], [1.0, 0, 0]], slidings=[[0, -1.0, 0], [0, -1.0, 0], [0, 0, -1.0]])


def _section5(mu=0.25, f_min=0.0, f_max=1.0):
    opts = ScheduleOptions(forces=ForceParameters(mu, f_min, f_max, lateral_mu=None))  # the paper's rows
    return combination_region(SQUARE_PEG_POINTS, SECTION5["normals"], SECTION5["slidings"], opts), opts


def test_combination_region_matches_the_double_description_referee():
    r, _ = _section5(0.3, 0.1, 2.0)
    P, A = square_peg_three_point(0.3, 0.1, 2.0, "text")
    assert_same_region(r.region, project(P, A, method="dd").region)
    assert r.dim == 6


def test_reference_point_moves_the_torques():
    r0, opts = _section5()
    shifted = ScheduleOptions(forces=opts.forces, reference=(0.0, -4.0, 0.0))
    r1 = combination_region(SQUARE_PEG_POINTS, SECTION5["normals"], SECTION5["slidings"], shifted)
    # A wrench about the origin, w0 = (F, M0), is (F, M0 - c x F) about c.
    w0, _ = command_wrench(r0.region, opts)
    c = np.array([0.0, -4.0, 0.0])
    w1 = np.concatenate([w0[:3], w0[3:] - np.cross(c, w0[:3])])
    assert r1.region.contains(w1) and r0.region.contains(w0)


def _box_region(index, lo, hi):
    return CombinationRegion(index, np.zeros((3, 3)), np.eye(3), (None,) * 3, Polyhedron.whole_space(9), np.zeros((6, 9)),
                             Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.concatenate([hi, -np.asarray(lo)])))


def test_merge_intersects_full_dimensional_regions_and_reports_conflicts():
    a = _box_region(0, -np.ones(6), np.ones(6))
    b = _box_region(1, np.zeros(6), 2 * np.ones(6))
    c = _box_region(2, np.full(6, 3.0), np.full(6, 4.0))  # disjoint from a and b
    flat = CombinationRegion(3, np.zeros((1, 3)), np.eye(3)[:1], (None,), Polyhedron.whole_space(3), np.zeros((6, 3)),
                             Polyhedron(np.zeros((0, 6)), np.zeros(0), np.eye(6)[:1], np.array([5.0])))
    m = merge_regions([a, b, flat])
    assert m["merged"] == [0, 1] and m["transient"] == [3] and not m["region"].empty
    assert m["region"].contains(np.full(6, 0.5)) and not m["region"].contains(np.full(6, 1.5))
    m = merge_regions([a, b, c, flat])
    assert m["region"].empty
    assert sorted(m["conflict"]) in ([0, 2], [1, 2])  # a smallest conflicting set
    assert m["consistent"] == [0, 1]
    m_all = merge_regions([a, b, flat], policy="all")
    assert m_all["region"].empty and m_all["transient"] == []
    with pytest.raises(InputError, match="merge policy"):
        merge_regions([a], policy="some")


def test_partial_command_wrench_holds_a_maximal_subset_inside_the_bound():
    """An empty merged region still gets a commandable wrench for a maximal subset: greedy in
    order, inside the wrench bound; the regions it leaves out do not contain it."""
    from pipeline.schedule import partial_command

    opts = ScheduleOptions(torque_scale=1.0, force_bound=10.0, torque_bound=10.0)
    a = _box_region(0, -np.ones(6), np.ones(6))
    far = _box_region(1, np.full(6, 50.0), np.full(6, 60.0))  # consistent with nothing inside the bound
    b = _box_region(2, np.zeros(6), 2 * np.ones(6))
    c = _box_region(3, np.full(6, 3.0), np.full(6, 4.0))  # disjoint from a and b
    regions = [far, a, b, c]
    m = merge_regions(regions, scaling=wrench_scaling(opts))
    assert m["region"].empty
    part = partial_command(regions, m, opts)
    assert part["covers"] == [0, 2] and part["uncovered"] == [1, 3]
    w = part["command_wrench"]
    assert a.region.contains(w) and b.region.contains(w) and part["region"].contains(w)
    assert not far.region.contains(w) and not c.region.contains(w)
    assert np.all(np.abs(w) <= 10.0 + 1e-9)
    assert part["guarantee"]["verdict"] in ("guaranteed", "necessary only", "unrealisable")
    # Not vacuous: merge's own consistent subset ignores the bound and takes the far region.
    assert 1 in m["consistent"]
    # Nothing to do when the merged region is not empty.
    assert partial_command([a, b], merge_regions([a, b]), opts) is None


def test_no_command_wrench_when_nothing_is_merged():
    """Only transient (lower-dimensional) combinations: no wrench is recommended, rather than
    the centre of all of R^6."""
    from types import SimpleNamespace

    from pipeline.schedule import schedule_regions

    flat = CombinationRegion(0, np.zeros((1, 3)), np.eye(3)[:1], (None,), Polyhedron.whole_space(3), np.zeros((6, 3)),
                             Polyhedron(np.zeros((0, 6)), np.zeros(0), np.eye(6)[:1], np.array([5.0])))
    point = schedule_regions(SimpleNamespace(s=0.5, pose=None), [flat], options=ScheduleOptions(merge="full-dimensional"))
    assert point.merge["merged"] == [] and point.merge["transient"] == [0]
    assert point.command_wrench is None and point.guarantee["verdict"] == "none"
    # Not vacuous: with the "all" policy the flat region is merged and gets a wrench on it.
    point = schedule_regions(SimpleNamespace(s=0.5, pose=None), [flat], options=ScheduleOptions(merge="all"))
    assert point.command_wrench is not None and abs(point.command_wrench[0] - 5.0) < 1e-6


def test_incomplete_contact_states_never_give_a_guaranteed_verdict():
    """A single contact's force is fixed by the wrench, so a wrench that a pressing force inside
    the friction cone and the constraints produces is guaranteed; when the enumeration stopped
    early or left sets undecided, other combinations may exist, and the verdict drops to
    "necessary only" with the reason recorded."""
    from types import SimpleNamespace

    from pipeline.schedule import incompleteness, qualify_guarantee, schedule_regions

    opts = ScheduleOptions(merge="all")
    n, m = np.array(SECTION5["normals"][0]), np.array(SECTION5["slidings"][0])
    one = combination_region(SQUARE_PEG_POINTS[:1], [n], [m], opts)
    mu = opts.forces.mu
    w = one.A @ (5.0 * (n - mu * m))  # on the cone edge that opposes the motion; f_min < 5 N < f_max
    g = guarantee(w, [one], opts)
    assert g["verdict"] == "guaranteed"
    assert qualify_guarantee(g, incompleteness({"complete": True, "undecided": 0})) == dict(g, incomplete=None)
    for stats, why in (({"complete": False, "stopped": "time limit of 1 s reached"}, "stopped early"),
                       ({"complete": True, "undecided": 2}, "2 sets reached")):
        q = qualify_guarantee(g, incompleteness(stats))
        assert q["verdict"] == "necessary only" and why in q["incomplete"]
        assert q["combinations"] == g["combinations"]  # per combination: unchanged
        # schedule_regions applies it, to its own command wrench.
        point = schedule_regions(SimpleNamespace(s=0.5, pose=None, stats=stats), [one], options=opts)
        assert why in point.guarantee["incomplete"] and point.guarantee["verdict"] != "guaranteed"


def test_command_wrench_is_inside_the_region_and_bound():
    r, opts = _section5(0.25, 0.5, 5.0)
    w, radius = command_wrench(r.region, opts)
    assert r.region.contains(w) and radius > 0
    assert np.all(np.abs(w[:3]) <= opts.force_bound + 1e-9) and np.all(np.abs(w[3:]) <= opts.torque_bound + 1e-9)
    # The ball of that radius (metric |F|^2 + |M|^2 / l^2) stays inside: check along random directions.
    rng = np.random.default_rng(1)
    scale = np.r_[1, 1, 1, opts.torque_scale, opts.torque_scale, opts.torque_scale]
    for _ in range(50):
        u = rng.normal(size=6)
        u /= np.linalg.norm(u)
        assert r.region.contains(w + 0.99 * radius * u * scale)


def test_guarantee_for_three_contacts_is_necessary_only_with_a_checkable_witness():
    r, opts = _section5(0.25, 0.5, 5.0)
    # A wrench that sliding contact forces produce: each on its cone edge opposing the motion.
    mu = opts.forces.mu
    f0 = np.concatenate([fn * (np.array(n) - mu * np.array(m)) for fn, n, m in
                         zip((1.0, 2.0, 1.5), SECTION5["normals"], SECTION5["slidings"])])
    w = r.A @ f0
    assert r.region.contains(w)
    g = guarantee(w, [r], opts)
    assert g["verdict"] == "necessary only"  # 9 force components, 6 wrench components (theorem 4)
    wit = g["combinations"][0]["witness"]
    f = np.array(wit["forces"])
    assert not np.allclose(f, f0)
    assert np.allclose(r.A @ f, w, atol=1e-7)  # produces the wrench
    assert r.constraints.normals[wit["row"]] @ f > r.constraints.offsets[wit["row"]]  # violates the row
    phys = physical_constraints(r.normals, r.slidings, opts.forces.mu)
    assert np.all(phys.normals @ f <= phys.offsets + 1e-7)  # presses and stays in the friction pyramids


def test_a_wrench_outside_every_cone_is_unrealisable():
    r, opts = _section5(0.25, 0.5, 5.0)
    g = guarantee(np.array([0, 50.0, 0, 0, 0, 0]), [r], opts)  # pulling the peg out: no pressing forces do that
    assert g["verdict"] == "unrealisable" and g["combinations"][0]["witness"] is None
    assert guarantee(None, [r], opts)["verdict"] == "none"


def test_schedule_options_validation():
    with pytest.raises(InputError, match="torque_scale"):
        ScheduleOptions(torque_scale=0)
    with pytest.raises(InputError, match="merge"):
        ScheduleOptions(merge="union")


def test_cli_run_writes_a_versioned_schedule(tmp_path, capsys):
    from pipeline.cli import main

    cfg = SMALL_CONFIG
    out = tmp_path / "out"
    assert main(["run", str(cfg), "-o", str(out), "--max-size", "3", "-q"]) == 0
    data = json.loads((out / "schedule.json").read_text())
    assert data["schema"] == "pipeline.schedule" and data["version"] == "2.12"
    assert set(data["parts"]) == {"insertor", "container", "clearance"}
    assert data["parts"]["insertor"]["sha256"] != data["parts"]["container"]["sha256"]
    assert data["options"]["merge"] == "command" and data["options"]["torque_scale"] > 0
    seen = 0
    for cp in data["critical_points"]:
        assert {"s", "pose", "event", "twist", "perturbation", "combinations", "region", "command_wrench", "guarantee",
                "covers", "uncovered", "uncoverable", "resolution", "degenerate"} <= set(cp)
        assert np.linalg.norm(cp["twist"][:3]) > 0
        assert cp["command_wrench"] is not None  # every point gets a command, a plain push at the least
        indices = {c["index"] for c in cp["combinations"]}
        assert set(cp["covers"]) | set(cp["uncovered"]) == indices and not set(cp["covers"]) & set(cp["uncovered"])
        if not cp["combinations"]:
            assert cp["command_note"] and cp["guarantee"]["verdict"] == "no anticipated state"
            continue
        seen += 1
        for c in cp["combinations"]:
            assert {"contacts", "witness", "margin", "exact_margin", "region", "mode", "command_region",
                    "command_labels", "command_outcome"} <= set(c)
            assert c["margin"] > cp["resolution"]["geometric_tolerance"]  # a state above the resolution
            assert c["exact_margin"] > cp["resolution"]["geometric_tolerance"]
            assert c["command_outcome"]["ok"] == (c["index"] in cp["covers"])
            command = Polyhedron.from_dict(c["command_region"])
            assert len(c["command_labels"]) == command.normals.shape[0]
        verdict = cp["guarantee"]["verdict"]
        assert verdict == ("predicted" if len(cp["covers"]) == len(indices) else
                           "partly predicted" if cp["covers"] else "none")
    assert seen >= 1
    blocker = tmp_path / "file"
    blocker.write_text("x")
    capsys.readouterr()
    assert main(["run", str(cfg), "-o", str(blocker / "sub"), "--max-size", "1", "-q"]) == 2
    err = capsys.readouterr().err
    assert "-o " in err and "cannot create the output folder" in err
    assert "pipeline: mesh:" not in err  # refused before anything was loaded


def _chromium():
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def _dom_text(dom: str) -> list:
    """The text nodes of a DOM dump (outside scripts and styles), stripped."""
    from html.parser import HTMLParser

    class Texts(HTMLParser):
        def __init__(self):
            super().__init__()
            self.out, self.skip = [], 0

        def handle_starttag(self, tag, attrs):
            self.skip += tag in ("script", "style")

        def handle_endtag(self, tag):
            self.skip -= tag in ("script", "style")

        def handle_data(self, data):
            if not self.skip and data.strip():
                self.out.append(data.strip())

    p = Texts()
    p.feed(dom)
    return p.out


def test_report_renders_in_headless_chromium(tmp_path):
    """report.html is one self-contained file under 2 MB; Chromium renders it; its DOM has the
    summary table (a row per critical point with the command and the verdict), the overview
    plot, per point the parts picture, the slices and the states grouped by type, and no text
    node reads None. A screenshot is taken (kept in the test's temporary folder only)."""
    import re
    import subprocess

    from pipeline.cli import main

    browser = _chromium()
    if browser is None:
        pytest.skip("no Chromium: install Debian's chromium package (apt-get install chromium) to run this test; "
                    ".ci/run installs it")
    cfg = SMALL_CONFIG
    out = tmp_path / "out"
    assert main(["run", str(cfg), "-o", str(out), "--max-size", "3", "-q"]) == 0
    page = out / "report.html"
    source = page.read_text()
    assert page.stat().st_size < 2_000_000
    assert "<script src" not in source and "<link" not in source and "<img src=\"http" not in source
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([browser, *flags, "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    assert dom.returncode == 0, dom.stderr[-2000:]
    data = json.loads((out / "schedule.json").read_text())
    points = data["critical_points"]
    n = len(points)
    html_ = dom.stdout
    summary = html_[html_.index("<table class=\"summary\">"):]
    summary = summary[:summary.index("</table>")]
    rows = re.findall(r"<tr>(.*?)</tr>", summary, re.S)[1:]  # after the header
    assert len(rows) == n
    for row, cp in zip(rows, points):
        cells = [re.sub(r"<[^>]+>", "", c).strip() for c in re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)]
        force = "[" + ", ".join(format(float(x) + 0.0, ".3g") for x in cp["command_wrench"][:3]) + "]"
        assert cells[4] == force and cells[7] == cp["guarantee"]["verdict"]
        slid = sum(r.get("wrench") is not None for r in cp.get("recoveries") or ())
        assert cells[8] == ((f"{len(cp['covers'])} / {len(cp['combinations'])}" if cp["combinations"] else "no states")
                            + (f"; {slid} blocked with a recovery" if slid else ""))
    assert html_.count("class=\"figure overview\"") == 1
    assert html_.count("<section id=\"cp") == n
    assert html_.count("class=\"figure parts\"") == n
    assert html_.count("class=\"figure slices\"") == sum(1 for cp in points if cp["combinations"])
    assert html_.count("<table class=\"groups\"") == sum(1 for cp in points if cp["combinations"])
    groups = sum(len({c["type"] for c in cp["combinations"]}) for cp in points)
    assert html_.count("<table class=\"combinations\"") == groups  # one folded table per contact type
    assert html_.count("<details>") >= groups
    texts = _dom_text(html_)
    assert not [t for t in texts if re.search(r"\bNone\b", t)]
    shot = tmp_path / "shot.png"
    res = subprocess.run([browser, *flags, f"--screenshot={shot}", "--window-size=1400,2000", page.as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and shot.stat().st_size > 10_000


def test_report_says_why_a_state_is_not_covered(tmp_path):
    """A point whose command leaves states uncovered: the report says, in words, how many, why
    (the predictor's reason) and what to change, without listing indices in prose."""
    from pipeline.cli import main
    from pipeline.config import build_parts, load_config
    from pipeline.report import render_report

    out = tmp_path / "out"
    assert main(["run", str(SMALL_CONFIG), "-o", str(out), "--max-size", "2", "-q", "--workers", "1"]) == 0
    data = json.loads((out / "schedule.json").read_text())
    cp = next(p for p in data["critical_points"] if len(p["combinations"]) >= 3)
    gone = [g["index"] for g in cp["guarantee"]["combinations"][:3]]
    for g in cp["guarantee"]["combinations"]:
        if g["index"] in gone:
            g["verdict"], g["reason"] = "uncovered", "contact 0 would press with 66.2 N, more than f_max (50 N)"
    cp["covers"] = [i for i in cp["covers"] if i not in gone]
    cp["guarantee"]["verdict"] = "partly predicted"
    insertor, container = build_parts(load_config(SMALL_CONFIG))
    page = render_report(data, insertor, container, name="test")
    import re

    assert re.search(r"3 contact states not covered( \([\d.]+% of the errors\))?: contact 0 would press with 66\.2 N, "
                     r"more than f_max \(50 N\)", page)
    # Where shares were estimated (this point has states no wrench within the bound holds), the
    # report weighs the uncovered ones by them: their shares add up to what it prints.
    if cp["shares"]:
        part = sum(c["share"] for c in cp["combinations"] if c["index"] in gone)
        assert f"3 contact states not covered ({part:.1%} of the errors)" in page
        assert f"covers the states of {cp['shares']['covered']:.1%} of the errors" in page
    assert "command a smaller push, or raise forces.f_max" in page
    assert "partly predicted" in page and str(gone) not in page


def test_closest_to_a_nominal_wrench_keeps_the_margin():
    box = Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.ones(12))  # |F_i| <= 1, |M_i| <= 1
    far = ScheduleOptions(nominal_wrench=(5.0, 0, 0, 0, 0, 0), nominal_margin=0.2, torque_scale=1.0)
    w, r = command_wrench(box, far)
    assert w == pytest.approx([0.8, 0, 0, 0, 0, 0], abs=1e-9) and r == 0.2
    near = ScheduleOptions(nominal_wrench=(0.1, -0.2, 0, 0, 0.3, 0), nominal_margin=0.2, torque_scale=1.0)
    assert command_wrench(box, near)[0] == pytest.approx([0.1, -0.2, 0, 0, 0.3, 0], abs=1e-9)
    too_big = ScheduleOptions(nominal_wrench=(0, 0, 0, 0, 0, 0), nominal_margin=1.5, torque_scale=1.0)
    assert command_wrench(box, too_big) == (None, 0.0)
    with pytest.raises(InputError, match="nominal_margin"):
        ScheduleOptions(nominal_margin=-1.0)


def test_greedy_witness_shortcut_keeps_what_one_program_per_step_keeps(monkeypatch):
    """_greedy_consistent skips the emptiness program when the last witness lies in the next
    region; the kept regions and the first conflict equal those of one program per step."""
    from pipeline.schedule import _greedy_consistent

    programs = []
    witness = Polyhedron.witness
    monkeypatch.setattr(Polyhedron, "witness", lambda self, tol=DEFAULT_TOL: programs.append(1) or witness(self, tol))

    rng = np.random.default_rng(5)
    regions = []
    for k in range(14):  # overlapping boxes around the origin, and a few far ones
        c = rng.uniform(-1, 1, 6) * (6.0 if k % 5 == 4 else 0.6)
        regions.append(_box_region(k, c - 1.0, c + 1.0))
    local = {r.index: r.region for r in regions}
    kept, first = _greedy_consistent(regions, local, DEFAULT_TOL)
    assert len(programs) < len(regions) // 2  # the shortcut took most steps
    plain_kept, plain_first = [], None
    for r in regions:
        from pipeline.schedule import intersect_regions

        if not intersect_regions([local[q.index] for q in plain_kept + [r]]).is_empty():
            plain_kept.append(r)
        elif plain_first is None:
            plain_first = plain_kept + [r]
    assert [r.index for r in kept] == [r.index for r in plain_kept]
    assert [r.index for r in first] == [r.index for r in plain_first]
    assert 2 < len(kept) < len(regions)  # not vacuous: some kept, some rejected


def test_witness_lies_in_the_set_and_holds_at_checks_every_row():
    box = _box_region(0, np.zeros(6), np.ones(6)).region
    x = box.witness()
    assert x is not None and box.contains(x) and box.holds_at(x)
    assert not box.holds_at(np.full(6, 1.1))
    flat = Polyhedron(np.zeros((0, 6)), np.zeros(0), np.eye(6)[:1], np.array([5.0]))
    assert flat.holds_at(np.r_[5.0, np.zeros(5)]) and not flat.holds_at(np.zeros(6))
    empty = Polyhedron(np.array([[1.0, 0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0, 0]]), np.array([-1.0, -1.0]))
    assert empty.witness() is None and empty.is_empty()


def test_unscale_region_rejects_a_bad_scaling():
    from pipeline.schedule import unscale_region

    box = Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.ones(12))
    scaled = unscale_region(box, [1, 1, 1, 10, 10, 10])
    assert scaled.contains(np.array([0, 0, 0, 0.1, 0, 0])) and not scaled.contains(np.array([0, 0, 0, 0.11, 0, 0]))
    for bad in ([1, 1, 1, 0, 1, 1], [1, 1, 1, np.inf, 1, 1], [1, 1, 1]):
        with pytest.raises(InputError, match="scaling"):
            unscale_region(box, bad)


def test_report_figures_reused_across_critical_points_draw_what_fresh_ones_draw(tmp_path):
    """The report redraws one pair of figures per critical point: what it draws for the second
    point must equal what new figures draw for it alone (no artist of the first left over)."""
    from pipeline.cli import main
    from pipeline.config import build_parts, load_config
    from pipeline.report import _Figures

    out = tmp_path / "out"
    assert main(["run", str(SMALL_CONFIG), "-o", str(out), "--max-size", "2", "-q"]) == 0
    data = json.loads((out / "schedule.json").read_text())
    points = [dict(cp, _mu=data["options"]["mu"]) for cp in data["critical_points"]]
    assert len(points) >= 2
    insertor, container = build_parts(load_config(SMALL_CONFIG))
    opts = data["options"]
    box = Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.r_[[20.0] * 3, [0.5] * 3, [20.0] * 3, [0.5] * 3])
    reused = _Figures(container)
    reused.parts_svg(points[0], insertor)
    reused.slices_svg(box, np.zeros(6), opts, "first")
    second = (reused.parts_svg(points[1], insertor), reused.slices_svg(box, np.full(6, 0.1), opts, "second"))
    fresh = _Figures(container)
    alone = (fresh.parts_svg(points[1], insertor), fresh.slices_svg(box, np.full(6, 0.1), opts, "second"))
    assert second == alone
    assert "first" not in second[1] and "second" in second[1]
    # The whole report is reproducible: the same schedule, the same bytes; and the report that
    # `pipeline run` builds a point at a time, as its workers finish, is the one-shot report.
    from pipeline.config import build_trajectory
    from pipeline.contacts import enlarge_cavity
    from pipeline.parts import extract_features
    from pipeline.report import render_report

    assert render_report(data, insertor, container) == render_report(data, insertor, container)
    cfg = load_config(SMALL_CONFIG)
    axis = build_trajectory(cfg, insertor, container).twist()[:3]
    widened, _ = enlarge_cavity(container, extract_features(container), axis, cfg.contacts.clearance)
    assert (out / "report.html").read_text() == render_report(data, insertor, widened, name=cfg.name)


def test_schedule_along_in_worker_processes_gives_the_serial_schedule(capsys, monkeypatch):
    """Critical points shared among forked workers give the schedule computed in this process,
    and the progress callback hears of every combination and point either way."""
    import pickle

    from pipeline.config import build_parts, build_perturbation, build_trajectory, contact_horizon, load_config
    from pipeline.cli import main
    from pipeline.criticalpoints import critical_points
    from pipeline.schedule import schedule_along, schedule_to_dict

    cfg = load_config(SMALL_CONFIG)
    ins, con = build_parts(cfg)
    traj = build_trajectory(cfg, ins, con)
    points = critical_points(ins, con, traj, contact_horizon(cfg, con))
    assert len(points) >= 2
    pert = build_perturbation(cfg, ins, con)
    contacts = dict(clearance=cfg.contacts.clearance, max_size=2)
    import multiprocessing

    contexts, get_context = [], multiprocessing.get_context
    monkeypatch.setattr(multiprocessing, "get_context", lambda method=None: contexts.append(method) or get_context(method))
    runs, heard = {}, {}
    import os

    def finish(k, scheduled):  # run where point k was computed
        return os.getpid(), k, len(scheduled.regions)

    for workers in (1, 2):
        events = []
        out = schedule_along(ins, con, traj, points, pert, options=cfg.schedule.for_insertor(ins), contacts=contacts, workers=workers,
                             progress=lambda *e: events.append(e), finish=finish)
        # Each point's finish result reaches progress with it, made in a worker when there are workers.
        finished = {e[1]: e[3] for e in events if e[0] == "point"}
        assert sorted(finished) == list(range(len(points)))
        for k, (pid, kk, n_regions) in finished.items():
            assert kk == k and n_regions == len(out[k].regions)
            assert (pid == os.getpid()) == (workers == 1 or not sys.platform.startswith("linux"))
        data = schedule_to_dict(out, options=cfg.schedule.for_insertor(ins))
        for cp in data["critical_points"]:
            cp["contact_stats"].pop("seconds")
        runs[workers], heard[workers] = data, events

    assert set(contexts) == ({"fork"} if sys.platform.startswith("linux") else set())  # the second run forked (Linux)
    assert bool(contexts) == sys.platform.startswith("linux")
    assert runs[1] == runs[2]
    # The points' entries made once (as pipeline run makes them for the report) are the schedule's.
    from pipeline.schedule import point_to_dict

    opts = cfg.schedule.for_insertor(ins)
    reused = schedule_to_dict(out, options=opts, point_dicts=[point_to_dict(p) for p in out])
    assert json.dumps(reused) == json.dumps(schedule_to_dict(out, options=opts))
    with pytest.raises(ValueError, match="point_dicts"):
        schedule_to_dict(out, options=opts, point_dicts=[point_to_dict(out[0])])
    n = sum(len(cp["combinations"]) for cp in runs[1]["critical_points"])
    for events in heard.values():
        assert events.count(("combination",)) == n > 0
        assert sorted(e[1] for e in events if e[0] == "point") == list(range(len(points)))
    # Polyhedra come back from a worker read-only, as they were made.
    with_regions = next(p for p in out if p.regions)
    region = pickle.loads(pickle.dumps(with_regions.regions[0].region))
    assert not region.normals.flags.writeable and region.empty == with_regions.regions[0].region.empty
    with pytest.raises(InputError, match="workers"):
        schedule_along(ins, con, traj, points, pert, workers=0)
    with pytest.raises(SystemExit):
        main(["run", str(SMALL_CONFIG), "--workers", "0"])
    assert "--workers: expected a positive integer" in capsys.readouterr().err


def _square_peg_states(symmetry):
    import warnings

    from pipeline.config import build_parts, build_perturbation, build_trajectory, contact_horizon, load_config
    from pipeline.contacts import contact_states_along
    from pipeline.criticalpoints import critical_points

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_config(CONFIGS / "square_peg.yaml")
        ins, con = build_parts(cfg)
    traj = build_trajectory(cfg, ins, con)
    cps = critical_points(ins, con, traj, contact_horizon(cfg, con))
    return contact_states_along(ins, con, traj, cps, build_perturbation(cfg, ins, con), clearance=cfg.contacts.clearance,
                                symmetry=symmetry)


def test_regions_mapped_by_the_symmetry_equal_projected_ones(monkeypatch):
    """Combinations that the enumeration mapped from a searched one get its region mapped by the
    symmetry instead of a projection: the same regions as projecting every one (on all three
    critical points of the square peg), and projected again when the reference point is off
    the symmetries' axis."""
    import pipeline.schedule as schedule

    with_sym, without = _square_peg_states(True), _square_peg_states(False)
    projected = []
    real = schedule.combination_region
    monkeypatch.setattr(schedule, "combination_region", lambda *a, **k: projected.append(1) or real(*a, **k))
    mapped_total = 0
    for a, b in zip(with_sym, without):
        # Below the linearisation's resolution a state is kept on the exact check of the witness
        # found for it, which the two searches find differently: a state one run has and the
        # other lacks must be one whose witness the other's check refused.
        sa, sb = {c.contacts for c in a.combinations}, {c.contacts for c in b.combinations}
        refused_a = {tuple(u[0]) for u in a.stats["unrealised"]}
        refused_b = {tuple(u[0]) for u in b.stats["unrealised"]}
        assert sa - sb <= refused_b and sb - sa <= refused_a
        assert len(sa ^ sb) <= 0.5 * len(sa | sb)
        assert all(c.margin < a.stats["resolution"] for c in a.combinations if c.contacts in sa ^ sb)
        projected.clear()
        ra = schedule.combination_regions(a)
        # Images whose contact data do not map are projected (the square peg's entry has pairs
        # exactly the snapping distance apart, 1 um, snapped in one image and not in another).
        images = sum(c.image is not None for c in a.combinations)
        mapped = len(a.combinations) - len(projected)
        assert 0 < mapped <= images and mapped > len(a.combinations) / 2
        mapped_total += mapped
        rb = schedule.combination_regions(b)
        by_contacts = {c.contacts: r for c, r in zip(b.combinations, rb)}
        for c, x in zip(a.combinations, ra):
            if c.contacts not in by_contacts or c.points is not None:
                # (A face state's region is that of its witness's overlap, and the two searches
                # find different witnesses: tests/test_coplanar.py compares its mapped regions.)
                continue
            y = by_contacts[c.contacts]
            assert_same_region(x.region, y.region)
            assert np.allclose(x.A, y.A) and np.allclose(x.points, y.points)
            assert_same_region(x.constraints, y.constraints)
    assert mapped_total > 150  # of the 264 states (entry 24 + 20, seated 220)
    # A reference point that the symmetries move: nothing can be mapped, all are projected.
    off = ScheduleOptions(reference=(0.003, 0.002, 0.001))
    projected.clear()
    regions = schedule.combination_regions(with_sym[2], off)
    assert len(projected) == len(with_sym[2].combinations)
    direct = [real(r.points, r.normals, r.slidings, off, index=r.index) for r in regions[:20]]
    for x, y in zip(regions, direct):
        assert_same_region(x.region, y.region)


def test_choose_command_is_the_smallest_wrench_with_the_margin_from_the_force_rows():
    """In a box of wrenches whose force rows ask a margin and whose bound rows do not, the command
    is the smallest wrench the margin inside the force rows, checked against the closed form."""
    from pipeline.schedule import choose_command

    opts = ScheduleOptions(torque_scale=1.0, margin=0.5)
    lo, hi = np.array([2.0, -1, -1, -1, -1, -1]), np.array([5.0, 1, 1, 1, 1, 1])
    box = Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.concatenate([hi, -lo]))
    kinds = ["excess"] + ["bound"] * 5 + ["breaking"] + ["bound"] * 5
    w, margin, note = choose_command(box, opts, row_kinds=kinds)
    assert note is None and margin == 0.5
    assert w == pytest.approx([2.5, 0, 0, 0, 0, 0], abs=1e-7)  # 0.5 N inside the breaking row, nothing else moved
    w_all, _, _ = choose_command(box, opts)  # every row asks the margin: still the smallest, now 0.5 inside all
    assert w_all == pytest.approx([2.5, 0, 0, 0, 0, 0], abs=1e-7)
    thin = Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.concatenate([[2.4, 1, 1, 1, 1, 1], [-2.0, 1, 1, 1, 1, 1]]))
    w, margin, note = choose_command(thin, opts, row_kinds=kinds)  # 0.4 N wide: half the largest margin, 0.1
    assert margin == pytest.approx(0.1, abs=1e-7) and "thinner" in note
    assert w[0] == pytest.approx(2.1, abs=1e-7)
    near, _, _ = choose_command(box, ScheduleOptions(torque_scale=1.0, margin=0.5, nominal_wrench=(4, 0, 0, 0, 3, 0)),
                                row_kinds=kinds)
    assert near == pytest.approx([4, 0, 0, 0, 1, 0], abs=1e-6)  # closest to the nominal one inside the box


def test_a_qp_solve_error_falls_back_to_slsqp_with_the_same_command(monkeypatch):
    """Where HiGHS's QP ends with a solve error (a round peg in a hole off its block's centre
    stopped the whole run so), choose_command takes SLSQP from the Chebyshev centre: on the
    closed-form cases of the test above, and on random polytopes against HiGHS's own answer."""
    import pipeline.lp as L
    from pipeline.errors import BackendError
    from pipeline.schedule import _closest_by_slsqp, choose_command

    rng = np.random.default_rng(3)
    for _ in range(20):
        N = rng.normal(size=(14, 6))
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        d = rng.uniform(0.5, 2.0, 14) - N @ rng.normal(size=6)  # a point inside, not the origin
        u0 = rng.normal(size=6) * 3
        a = L.solve_qp(np.full(6, 2.0), -2.0 * u0, N, d)
        b = _closest_by_slsqp(N, d, u0)
        assert a.optimal and b.optimal
        assert b.x == pytest.approx(a.x, abs=1e-6)
    assert not _closest_by_slsqp(np.array([[1.0, 0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0, 0]]), np.array([-1.0, -1.0]),
                                 np.zeros(6)).optimal  # x <= -1 and x >= 1: empty

    def broken(*args, **kwargs):
        raise BackendError("HiGHS QP ended with status HighsModelStatus.kSolveError")

    monkeypatch.setattr(L, "solve_qp", broken)
    opts = ScheduleOptions(torque_scale=1.0, margin=0.5)
    lo, hi = np.array([2.0, -1, -1, -1, -1, -1]), np.array([5.0, 1, 1, 1, 1, 1])
    box = Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.concatenate([hi, -lo]))
    kinds = ["excess"] + ["bound"] * 5 + ["breaking"] + ["bound"] * 5
    w, margin, note = choose_command(box, opts, row_kinds=kinds)
    assert note is None and margin == 0.5 and w == pytest.approx([2.5, 0, 0, 0, 0, 0], abs=1e-6)
    thin = Polyhedron(np.vstack([np.eye(6), -np.eye(6)]), np.concatenate([[2.4, 1, 1, 1, 1, 1], [-2.0, 1, 1, 1, 1, 1]]))
    w, margin, note = choose_command(thin, opts, row_kinds=kinds)
    assert margin == pytest.approx(0.1, abs=1e-7) and "thinner" in note and w[0] == pytest.approx(2.1, abs=1e-6)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers are forked on Linux only")
def test_worker_processes_run_one_blas_thread():
    """The workers limit BLAS to one thread (small matrices; a second thread spins on shared
    cores), whatever this process uses."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from pipeline.processes import worker_pool

    with worker_pool(1) as pool:
        info = pool.submit(threadpoolctl.threadpool_info).result()
    blas = [lib for lib in info if lib["user_api"] == "blas"]
    assert blas and all(lib["num_threads"] == 1 for lib in blas)
