"""Random configuration errors played out as a robot following the schedule would.

Run: ``python benchmarks/errors.py [CONFIG ...] [--errors N] [--seed S]`` (default: every
configuration in configs/, 10 errors per critical point before the goal). Each configuration
goes through ``pipeline simulate CONFIG --samples 0 --combinations 1 --no-sequences --errors N``
in a new process (the schedule first; the witness trials kept to a minimum), and the table gives,
per critical point: the errors drawn and meaningful, how many got in under the schedule (the
command alone, and the sequence at a stall, of those it was run for), and from the same starts
for as long, the command alone and the plain 10 N push (docs/simulation.md, "Random errors").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _timing import simulate  # benchmarks/ is on sys.path when run as a script

ROOT = Path(__file__).resolve().parent.parent


def _of(k: int, n: int) -> str:
    return "-" if n == 0 else f"{100 * k / n:.0f}% ({k}/{n})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", help="configuration files (default: configs/*.yaml)")
    ap.add_argument("--errors", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    configs = [Path(c) for c in args.configs] or sorted((ROOT / "configs").glob("*.yaml"))
    print("| configuration | s | errors (meaningful) | in under the schedule | the command alone | the sequence, "
          "where run | for as long: the command alone | for as long: the 10 N push | wall |")
    print("|---|---|---|---|---|---|---|---|---|")
    for cfg in configs:
        sim, wall, why = simulate(cfg, "--samples", 0, "--combinations", 1, "--no-sequences", "--errors", args.errors,
                                  "--seed", args.seed)
        if sim is None:
            print(f"| {cfg.stem} | failed: {why} |")
            continue
        rows = [(f"{p['s']:.6f}", p["errors"]["summary"]) for p in sim["critical_points"] if p.get("errors")]
        if sim["summary"].get("errors"):
            rows.append(("all", sim["summary"]["errors"]))
        for s, e in rows:
            m = e["meaningful"]
            print(f"| {cfg.stem} | {s} | {e['errors']} ({m}) | {_of(e['in'], m)} | {_of(e['command'], m)} | "
                  f"{_of(e['sequence'], e['sequence_run'])} | {_of(e['command_long'], m)} | {_of(e['push'], m)} | "
                  f"{f'{wall:.1f} s' if s == 'all' else ''} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
