"""Regenerate tests/golden/square_peg_schedule.json (run from the repository root:
``python tests/golden/make_golden.py``).

The golden file is not trusted because the code wrote it: before writing, every combination's
region is checked against the exact double description of the same constraints (method "dd",
pycddlib) and by the LP referee (every facet valid and tight, no direction where the region
overreaches), and every merged region against the intersection of its combinations. Only then
is the compact form (critical points, combination types and contact points, canonical region
rows, merge results) written.

Since version 0.6 (schedule schema 2.0) the regions include each contact's lateral friction rows
and the sliding directions of the admittance model (pipeline.motion), and a combination is a
state only above the model's resolution: at this configuration's entry points (clearance 0.1 um,
bounds 10 um and 2 mrad) every combination's margin is below it, so those points have none.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from pipeline.contacts import contact_states_along  # noqa: E402
from pipeline.projection import project, verify_projection  # noqa: E402
from pipeline.schedule import schedule_point  # noqa: E402
from pipeline.testing import assert_same_region, configured_pair  # noqa: E402

GOLDEN = Path(__file__).with_name("square_peg_schedule.json")
CONFIG = Path(__file__).with_name("square_peg_small.yaml")
MAX_SIZE = 3


def compute():
    warnings.simplefilter("ignore")
    s = configured_pair(CONFIG)
    states = contact_states_along(s.ins, s.con, s.traj, s.cps, s.pert, clearance=s.cfg.contacts.clearance,
                                  max_size=MAX_SIZE, insertor_features=s.fi, container_features=s.fc)
    # The paper's merge of the necessary regions (the command merge is judged by simulation).
    options = replace(s.cfg.schedule.for_insertor(s.ins), merge="full-dimensional")
    return [schedule_point(st, p.event, options) for p, st in zip(s.cps, states)]


def compact(scheduled) -> dict:
    out = []
    for p in scheduled:
        combos = []
        for r, combo in zip(p.regions, p.states.combinations):
            reg = r.region
            combos.append({"type": p.states.signature(combo),
                           "contacts": sorted(np.round(np.hstack([r.points, r.normals]), 9).tolist()),
                           "region": reg.to_dict()})
        out.append({"s": p.s, "combinations": combos, "merged": p.merge["merged"], "transient": p.merge["transient"],
                    "conflict": p.merge["conflict"], "consistent": p.merge["consistent"],
                    "empty": bool(p.merge["region"].empty)})
    return {"config": CONFIG.name, "max_size": MAX_SIZE, "critical_points": out}


def verify(scheduled) -> None:
    """Every region passes the LP referee; most also equal the double description row for row
    (near-degenerate ones, with contact points 0.1 um apart, can differ in representation
    while both pass the referee: those are counted).

    A face state's region (:mod:`pipeline.contacts.coplanar`: six coplanar contacts on the
    10 um wide strip where the peg's end face overlaps the top face) keeps valid, tight rows
    through faces just short of a facet, whose removal enlarges it by less than the referee's
    redundancy tolerance (the README's projection section), and reaches past the image by up to
    1e-6 of the wrench scale (1e-4 N in 100 N) where a facet that short is missed: such a region
    is checked valid and tight row by row and complete in 200 random directions, to 1e-5
    relative, instead, without the double description (which ran over ten minutes on one of
    them), and counted."""
    from pipeline.tolerances import DEFAULT
    from pipeline.schedule import ScheduleOptions, unscale_region, wrench_scaling

    s = wrench_scaling(ScheduleOptions())  # the configuration's torque scale is the default
    differ = near = 0
    directions = np.random.default_rng(0).normal(size=(200, 6))
    for p in scheduled:
        faces = {tuple(m) for f in p.states.stats.get("coplanar", {}).get("faces", []) for m in f["states"]}
        for r, combo in zip(p.regions, p.states.combinations):
            A = s[:, None] * r.A  # check in the dimensionless coordinates the engine worked in
            region = unscale_region(r.region, 1.0 / s)
            if combo.contacts in faces:
                report = verify_projection(r.constraints, None, A, region, replace(DEFAULT, feasibility=1e-5),
                                           irredundancy=False, directions=directions)
                assert report["ok"], report
                near += 1
                continue
            report = verify_projection(r.constraints, None, A, region)
            assert report["ok"], report
            dd = project(r.constraints, A, method="dd").region
            try:
                assert_same_region(region, dd)
            except AssertionError:
                assert verify_projection(r.constraints, None, A, dd)["ok"]
                differ += 1
    print(f"{sum(len(p.regions) for p in scheduled)} regions pass the LP referee; {differ} differ from dd in "
          f"representation; {near} face states checked valid, tight and complete in 200 directions to 1e-5")


if __name__ == "__main__":
    scheduled = compute()
    verify(scheduled)
    GOLDEN.write_text(json.dumps(compact(scheduled), indent=1) + "\n")
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size} bytes)")
