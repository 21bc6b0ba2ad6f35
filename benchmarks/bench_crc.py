"""CRC-32 of zip entries: arfsec's implementation (ISA-L's folding CRC through python-isal)
against zlib's `crc32` and hashlib's SHA-256 over the same buffer, in one run.

    .venv/bin/python benchmarks/bench_crc.py [--mib 256] [--repeat 7]

Each is the median of `--repeat` passes over one random buffer already in memory (so the
figures are the functions', not the disk's), in 1 MiB slices as the zip reader feeds them.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import time
import zlib
from collections.abc import Callable

from arfsec._internal.crc import IMPLEMENTATION, crc32

MiB = 1 << 20


def _rate(fn: Callable[[memoryview], object], data: memoryview, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn(data)
        times.append(time.perf_counter() - t)
    return len(data) / statistics.median(times) / 1e9


def _sliced(update: Callable[[memoryview, int], int]) -> Callable[[memoryview], int]:
    def run(data: memoryview) -> int:
        value = 0
        for i in range(0, len(data), MiB):
            value = update(data[i:i + MiB], value)
        return value

    return run


def _sha256(data: memoryview) -> str:
    h = hashlib.sha256()
    for i in range(0, len(data), MiB):
        h.update(data[i:i + MiB])
    return h.hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mib", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    data = memoryview(os.urandom(args.mib * MiB))
    ours, base = _sliced(crc32), _sliced(zlib.crc32)
    assert ours(data) == base(data)
    r_ours = _rate(ours, data, args.repeat)
    r_zlib = _rate(base, data, args.repeat)
    r_sha = _rate(_sha256, data, args.repeat)
    print(f"crc32 ({IMPLEMENTATION}) {r_ours:.1f} GB/s; zlib crc32 {r_zlib:.1f} GB/s; sha256 {r_sha:.1f} GB/s "
          f"({args.mib} MiB in memory, medians of {args.repeat}): {r_ours / r_zlib:.1f}x zlib, "
          f"{r_ours / r_sha:.1f}x sha256")


if __name__ == "__main__":
    main()
