"""The golden square peg schedule (tests/golden/square_peg_schedule.json), compared with tolerances.

The golden file was checked when it was written (tests/golden/make_golden.py): every region
against the double description and the LP referee. This test guards against regressions.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
sys.path.insert(0, str(GOLDEN_DIR))


@pytest.fixture(scope="module")
def current():
    from make_golden import compact, compute

    return compact(compute())


def _key(combo):
    return combo["type"], tuple(map(tuple, np.round(np.array(combo["contacts"]) * 1e9).astype(int).tolist()))


def test_schedule_matches_the_golden_file(current):
    from pipeline.polyhedron import Polyhedron
    from pipeline.schedule import ScheduleOptions, unscale_region, wrench_scaling
    from pipeline.testing import assert_same_region

    golden = json.loads((GOLDEN_DIR / "square_peg_schedule.json").read_text())
    assert len(current["critical_points"]) == len(golden["critical_points"])
    s = wrench_scaling(ScheduleOptions())
    for now, then in zip(current["critical_points"], golden["critical_points"]):
        assert now["s"] == pytest.approx(then["s"], abs=1e-9)
        assert len(now["combinations"]) == len(then["combinations"])
        by_key = {_key(c): c for c in then["combinations"]}
        assert len(by_key) == len(then["combinations"])
        for c in now["combinations"]:
            g = by_key[_key(c)]
            a = unscale_region(Polyhedron.from_dict(c["region"]), 1.0 / s)
            b = unscale_region(Polyhedron.from_dict(g["region"]), 1.0 / s)
            assert_same_region(a, b)
        for field in ("merged", "transient", "conflict", "consistent", "empty"):
            assert now[field] == then[field], field


def test_conflicts_are_smallest_and_consistent_subsets_consistent(current):
    """Checked by their definitions, not against the file: the conflicting set's regions do not
    meet and any one fewer do; the consistent subset's regions meet."""
    from pipeline.polyhedron import Polyhedron
    from pipeline.schedule import ScheduleOptions, intersect_regions, unscale_region, wrench_scaling

    s = wrench_scaling(ScheduleOptions())
    checked = 0
    for cp in current["critical_points"]:
        if not cp["empty"]:
            continue
        regions = {i: unscale_region(Polyhedron.from_dict(c["region"]), 1.0 / s)
                   for i, c in enumerate(cp["combinations"])}
        conflict = cp["conflict"]
        assert intersect_regions([regions[i] for i in conflict]).is_empty()
        for k in conflict:
            assert not intersect_regions([regions[i] for i in conflict if i != k]).is_empty()
        assert not intersect_regions([regions[i] for i in cp["consistent"]]).is_empty()
        checked += 1
    assert checked >= 1
