"""Shared timing helper of the benchmark modules."""

from __future__ import annotations

import statistics
import time

# Paired rounds behind the LCR-Net mode ratios (bench_lcrnet, bench_lcrnet_plugins): single rounds range
# about 4.4-6.9x on this host (its speed changes in phases of seconds), so a median of 5 moved by several
# tenths between runs.
RATIO_ROUNDS = 15


def median_time(fn, repeats: int) -> tuple[float, object]:
    """Median wall time in seconds of `repeats` calls of fn(), and the last call's result."""
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out
