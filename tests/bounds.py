"""Bounded-cost assertions for bombs (issue 10): peak memory and time, in the test process.

Time is taken without tracing (tracemalloc slows allocation-heavy code several times), memory on
a second run under tracemalloc; both runs must raise the same typed error. Time is this process's
CPU time (`time.process_time`): the test machines are shared, and wall time (`perf_counter`, also
reported in the failure message) measures the neighbours as much as the code.
"""

from __future__ import annotations

import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import pytest

from arfsec.errors import ArfError
from arfsec.limits import MiB

MAX_SECONDS = 2.0
MAX_PEAK = 256 * MiB


def refused_cheaply(
    expected: type[ArfError], fn: Callable[[], Any], *, seconds: float = MAX_SECONDS, peak: int = MAX_PEAK
) -> ArfError:
    """Run the attack twice; it must raise `expected` within `seconds` and `peak` bytes."""
    start, wall = time.process_time(), time.perf_counter()
    with pytest.raises(expected) as first:
        fn()
    elapsed, wall = time.process_time() - start, time.perf_counter() - wall
    tracemalloc.start()
    try:
        with pytest.raises(expected):
            fn()
        _, high = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert elapsed < seconds, f"refusal took {elapsed:.2f} s of CPU ({wall:.2f} s wall)"
    assert high < peak, f"refusal peaked at {high / MiB:.0f} MiB"
    return first.value


def runs_cheaply(fn: Callable[[], Any], *, seconds: float = MAX_SECONDS, peak: int = MAX_PEAK) -> Any:
    """Run the attack twice; it must finish within `seconds` and `peak` bytes; returns its result."""
    start, wall = time.process_time(), time.perf_counter()
    result = fn()
    elapsed, wall = time.process_time() - start, time.perf_counter() - wall
    del result
    tracemalloc.start()
    try:
        result = fn()
        _, high = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert elapsed < seconds, f"took {elapsed:.2f} s of CPU ({wall:.2f} s wall)"
    assert high < peak, f"peaked at {high / MiB:.0f} MiB"
    return result
