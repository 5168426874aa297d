"""The physics check of every example schedule: ``pipeline simulate`` on each configuration.

Run: ``python benchmarks/simulate.py [CONFIG ...] [--samples N] [--combinations N] [--workers N]``
(default: every configuration in configs/, two samples per region, all combinations, one worker
per core). Each configuration is run through ``pipeline simulate CONFIG`` in a new process (the
schedule first, then the trials), and the table gives, per configuration and critical point:
the command's success over the combinations it covers, the baseline push's (10 N along the
insertion direction) over all combinations, the region agreement inside, just outside and far
outside, the trials that were not meaningful, and the time per trial and in all.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _timing import simulate  # benchmarks/ is on sys.path when run as a script

ROOT = Path(__file__).resolve().parent.parent


def _rate(part: dict, key: str) -> str:
    if part["rate"] is None:
        return "-"
    return f"{100 * part['rate']:.0f}% ({part[key]}/{part['meaningful']})"


def _versus(summary: dict, which: str) -> str:
    from pipeline.simulation.campaign import versus

    pair = versus(summary, which)
    return "-" if pair is None else f"{_rate(pair[0], 'success')} / {_rate(pair[1], 'success')}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", help="configuration files (default: configs/*.yaml)")
    ap.add_argument("--samples", type=int, default=2)
    ap.add_argument("--combinations", type=int, default=None)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    configs = [Path(c) for c in args.configs] or sorted((ROOT / "configs").glob("*.yaml"))
    print("| configuration | s | combinations simulated | command success (covered) | command, baseline's criterion "
          "(all) | baseline push (10 N) | inside agrees | outside agrees | far outside agrees | not meaningful "
          "| inside samples of thin regions (not counted) | blocked states brought in: sequence / push as long "
          "| all states, strict: command (sequence where blocked) / push | ms per trial | wall (schedule + trials) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for cfg in configs:
        flags = ["--samples", args.samples]
        if args.combinations:
            flags += ["--combinations", args.combinations]
        if args.workers:
            flags += ["--workers", args.workers]
        sim, wall, why = simulate(cfg, *flags)
        if sim is None:
            print(f"| {cfg.stem} | failed: {why} |")
            continue
        rows = [(f"{p['s']:.6f}", len(p["simulated_combinations"]), p["summary"]) for p in sim["critical_points"]]
        rows.append(("all", sum(r[1] for r in rows), sim["summary"]))
        for s, n, summary in rows:
            per = summary["seconds_per_trial"]
            print(f"| {cfg.stem} | {s} | {n} | {_rate(summary['command'], 'success')} | "
                  f"{_rate(summary['command_all'], 'success')} | "
                  f"{_rate(summary['baseline'], 'success')} | {_rate(summary['inside'], 'agree')} | "
                  f"{_rate(summary['outside'], 'agree')} | {_rate(summary['far'], 'agree')} | "
                  f"{summary['not_meaningful']} of {summary['trials']} | {summary['inside'].get('thin', 0)} | "
                  f"{_versus(summary, 'blocked')} | {_versus(summary, 'strict')} | "
                  f"{'-' if per is None else f'{per * 1e3:.1f}'} | {f'{wall:.1f} s' if s == 'all' else ''} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
