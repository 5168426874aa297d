"""Critical-point benchmark: time per stage for each example configuration.

Run: ``python benchmarks/criticalpoints.py``. Prints a table: triangles of both parts, time to load
and validate, to extract features, to compute the trajectory, and to find the critical points
(including the FCL check of each), best of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np
from _timing import best_time  # benchmarks/ is on sys.path when run as a script

from pipeline.config import build_parts, build_trajectory, load_config
from pipeline.criticalpoints import critical_points
from pipeline.parts import MeshRepairWarning, extract_features

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    warnings.simplefilter("ignore", MeshRepairWarning)
    build_parts(load_config(CONFIGS / "square_peg.yaml"))  # warm up imports
    print("| configuration | triangles (insertor / container) | load | features | trajectory | critical points | total | points |")
    print("|---|---|---|---|---|---|---|---|")
    for path in sorted(CONFIGS.glob("*.yaml")):
        config = load_config(path)
        t_load, (ins, con) = best_time(lambda: build_parts(config), args.repeat)
        t_feat, (fi, fc) = best_time(lambda: (extract_features(ins), extract_features(con)), args.repeat)
        t_traj, traj = best_time(lambda: build_trajectory(config, ins, con), args.repeat)
        h = config.contact_horizon or 1e-6 * float(np.ptp(con.vertices, axis=0).max())
        t_cp, points = best_time(lambda: critical_points(ins, con, traj, h, insertor_features=fi, container_features=fc),
                             args.repeat)
        total = t_load + t_feat + t_traj + t_cp
        print(f"| {path.stem} | {len(ins.faces)} / {len(con.faces)} | {t_load * 1e3:.0f} ms | {t_feat * 1e3:.0f} ms | "
              f"{t_traj * 1e3:.0f} ms | {t_cp * 1e3:.0f} ms | {total * 1e3:.0f} ms | {len(points)} |", flush=True)


if __name__ == "__main__":
    main()
