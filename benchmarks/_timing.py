"""Timing helpers shared by the benchmark scripts."""

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def best_time(fn, repeat):
    """(best wall time in seconds over ``repeat`` calls, the last result)."""
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def simulate(config, *flags):
    """``pipeline simulate CONFIG -q FLAGS`` in a new process: (its simulation.json as a dict, or
    None when it failed, its wall time in seconds, the last line of its stderr)."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "pipeline.cli", "simulate", str(config), "-o", out, "-q", *map(str, flags)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            return None, wall, (proc.stderr.strip().splitlines() or [""])[-1]
        return json.loads((Path(out) / "simulation.json").read_text()), wall, ""
