"""End-to-end benchmark of the wrench schedule: time per stage for a configuration.

Run: ``python benchmarks/schedule.py [CONFIG ...]`` (default: configs/square_peg.yaml and
configs/agh_square.yaml; configs/factory_round.yaml takes about 75 s, its contact states cut by
its time limit and labelled INCOMPLETE). Prints one table row per configuration: parts and
features, critical points, contact states, combination regions, merge + command wrench +
guarantee, report; then the contact states to the guarantee again with the critical points
shared among processes as ``pipeline run`` does (two per core, at most one per point), the
total with that instead, and the wall time of ``pipeline run CONFIG`` itself in a new process
(imports included).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from pipeline.config import build_parts, build_perturbation, build_trajectory, contact_horizon, load_config
from pipeline.contacts import contact_states_along, enlarge_cavity
from pipeline.criticalpoints import critical_points
from pipeline.parts import extract_features
from pipeline.report import render_report
from pipeline.schedule import combination_regions, schedule_along, schedule_regions, schedule_to_dict

ROOT = Path(__file__).resolve().parent.parent


def run(path):
    warnings.simplefilter("ignore")
    t = {}
    t0 = time.perf_counter()
    cfg = load_config(path)
    ins, con = build_parts(cfg)
    fi, fc = extract_features(ins), extract_features(con)
    traj = build_trajectory(cfg, ins, con)
    t["parts"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    points = critical_points(ins, con, traj, contact_horizon(cfg, con), insertor_features=fi, container_features=fc)
    t["critical points"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    states = contact_states_along(ins, con, traj, points, build_perturbation(cfg, ins, con),
                                  clearance=cfg.contacts.clearance, max_size=cfg.contacts.max_size,
                                  insertor_features=fi, container_features=fc,
                                  maximise=cfg.contacts.maximise_margins, time_limit=cfg.contacts.time_limit)
    t["contact states"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    regions = [combination_regions(st, cfg.schedule.for_insertor(ins)) for st in states]
    t["regions"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    scheduled = [schedule_regions(st, regs, p.event, cfg.schedule.for_insertor(ins)) for p, st, regs in zip(points, states, regions)]
    t["merge + wrench + guarantee"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    data = schedule_to_dict(scheduled, config=str(path), options=cfg.schedule.for_insertor(ins))
    wide, _ = enlarge_cavity(con, fc, traj.twist()[:3], cfg.contacts.clearance)
    render_report(data, ins, wide, name=cfg.name)
    t["report"] = time.perf_counter() - t0
    # The same contact states and schedule with the critical points shared among processes, as
    # `pipeline run` does by default (two per core, at most one per point).
    workers = min(len(points), 2 * (os.cpu_count() or 1))
    # Forked workers would inherit the caches the serial run filled: empty them first.
    import pipeline.forceconstraints
    import pipeline.projection

    pipeline.projection._BLOCK_GENERATORS.clear()
    pipeline.forceconstraints._CONTACT_ROWS.clear()
    t0 = time.perf_counter()
    schedule_along(ins, con, traj, points, build_perturbation(cfg, ins, con), options=cfg.schedule.for_insertor(ins),
                   contacts=dict(clearance=cfg.contacts.clearance, max_size=cfg.contacts.max_size,
                                 maximise=cfg.contacts.maximise_margins, time_limit=cfg.contacts.time_limit),
                   insertor_features=fi, container_features=fc, workers=workers)
    parallel = time.perf_counter() - t0
    # And the command itself, in a new process: wall time, imports included.
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import sys; from pipeline.cli import main; sys.exit(main(sys.argv[1:]))",
                        "run", str(path), "-o", out, "-q"], check=True, capture_output=True)
        command = time.perf_counter() - t0
    return (t, sum(len(r) for r in regions), all(st.stats.get("complete", True) for st in states), workers, parallel,
            command)


def main():
    paths = sys.argv[1:] or [ROOT / "configs" / "square_peg.yaml", ROOT / "configs" / "agh_square.yaml"]
    cols = ["parts", "critical points", "contact states", "regions", "merge + wrench + guarantee", "report"]
    print("| configuration | combinations | " + " | ".join(cols) + " | total | workers | contact states to guarantee, "
          "in workers | total with workers | `pipeline run` (wall) |")
    print("|---|---|" + "---|" * len(cols) + "---|---|---|---|---|")
    for path in paths:
        t, n, complete, workers, parallel, command = run(Path(path))
        name = Path(path).stem + ("" if complete else " (INCOMPLETE: time limit)")
        serial = t["contact states"] + t["regions"] + t["merge + wrench + guarantee"]
        print(f"| {name} | {n} | " + " | ".join(f"{t[c]:.2f} s" for c in cols) + f" | {sum(t.values()):.2f} s | "
              f"{workers} | {parallel:.2f} s | {sum(t.values()) - serial + parallel:.2f} s | {command:.2f} s |")


if __name__ == "__main__":
    main()
