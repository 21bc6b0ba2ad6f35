"""What the benchmarks share (they run as scripts, so this module is imported from the
benchmarks directory): the median timing loop, cases timed in interleaved rounds, an AAU
stream split into its units, and a measure of how fast this machine is right now, for the few
targets that are absolute times rather than ratios."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_seconds(fn: Callable[[], object], runs: int, *, warm_up: bool = False) -> float:
    """Median of `runs` timed calls of `fn`, after one untimed call when `warm_up`."""
    if warm_up:
        fn()
    return statistics.median(_timed(fn) for _ in range(runs))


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


def interleaved(cases: dict[str, Callable[[], object]], runs: int, *,
                before: Callable[[], object] | None = None) -> tuple[dict[str, float], dict[str, float]]:
    """Median time of each case, and the median per-round ratio of each case to the first one:
    the cases alternate round by round, so a change in the machine's load moves them alike.

    `before` runs untimed ahead of every call. Cases that write a big file pass one that removes
    the last case's output, so that every case writes a new file into pages the kernel has just
    freed: our VMs report free memory to the host (virtio-balloon free page reporting), and a
    page the host has taken back costs ~11 us to touch again, ~3 s per GiB, so a case that
    happened to get such pages would be timed on the host's memory, not on its own work."""
    for fn in cases.values():
        if before is not None:
            before()
        fn()  # warm-up
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(runs):
        for name, fn in cases.items():
            if before is not None:
                before()
            times[name].append(_timed(fn))
    first = next(iter(cases))
    ratios = {name: statistics.median(t / b for t, b in zip(ts, times[first], strict=True))
              for name, ts in times.items()}
    return {name: statistics.median(ts) for name, ts in times.items()}, ratios


def split_units(stream: bytes) -> list[bytes]:
    """An AAU stream's units (5-byte header: type, then the payload's length), in order."""
    units, pos = [], 0
    while pos < len(stream):
        end = pos + 5 + int.from_bytes(stream[pos + 1:pos + 5], "big")
        units.append(stream[pos:end])
        pos = end
    return units
