"""The median wall time of a callable: the one timing loop the benchmarks share (they run as
scripts, so this module is imported from the benchmarks directory)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_seconds(fn: Callable[[], object], runs: int, *, warm_up: bool = False) -> float:
    """Median of `runs` timed calls of `fn`, after one untimed call when `warm_up`."""
    if warm_up:
        fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)
