"""Timing helper shared by the benchmark scripts."""

import math
import time


def best_time(fn, repeat):
    """(best wall time in seconds over ``repeat`` calls, the last result)."""
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out
