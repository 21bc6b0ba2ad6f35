"""What the benchmarks share (they run as scripts, so this module is imported from the
benchmarks directory): the median timing loop, and a measure of how fast this machine is right
now, for the few targets that are absolute times rather than ratios."""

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


def machine_speed() -> str:
    """A fixed pure-Python loop (10 M additions), best of three, wall time, as a line to print
    beside absolute figures. Our shared 2-core machines have slow spells (the host's load, which
    a guest's CPU time does not show, hence wall time): the same loop took 0.68 s and 1.68 s on
    one afternoon, and every absolute figure moves with it, so read an absolute target against
    this line of the same run."""

    def loop() -> int:
        s = 0
        for i in range(10_000_000):
            s += i
        return s

    best = min(_timed(loop) for _ in range(3))
    return f"machine speed: 10 M Python additions in {best:.2f} s (wall, best of 3)"


def _timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start
