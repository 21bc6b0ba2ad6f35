"""Partial access benchmark for the container reader (PERF.md section 6, target 6).

Builds a package of `--size-mib` MiB of STORED random entries of `--entry-mib` MiB each with
our writer, then measures, in one run and on one file:

  (a) ZipReader: open + read the middle entry, through a counting raw file (bytes, reads, seeks);
  (b) baseline: read the whole file;
  (c) stdlib zipfile: open + read the same entry, through the same counting wrapper.

Each case runs warm (page cache, median of several runs) and cold (pages evicted with
posix_fadvise(DONTNEED) before each run, where the platform allows). Targets: <= 5 ms warm,
<= 10 ms cold, bytes read <= 1.2 x (entry + central directory).

    .venv/bin/python benchmarks/bench_partial_read.py               # 1 GiB, 1 MiB entries
    .venv/bin/python benchmarks/bench_partial_read.py --size-mib 64
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from _counting import CountingRaw  # benchmarks run as scripts from this directory
from rich.console import Console
from rich.table import Table

from arfsec.container import ZipReader, ZipWriter
from arfsec.limits import MiB


@dataclass
class Result:
    name: str
    warm_s: float
    cold_s: float | None
    bytes_read: int
    reads: int
    seeks: int


def build_package(path: Path, size_mib: int, entry_mib: int) -> list[str]:
    rng = random.Random(20240501)
    count = max(1, size_mib // entry_mib)
    names = [f"data/item{i:06d}.bin" for i in range(count)]
    with open(path, "wb") as out:
        writer = ZipWriter(out)
        writer.add("arf.json", b'{"preamble": {"signature": "ARF", "version": "1.0"}}')
        for name in names:
            writer.add(name, rng.randbytes(entry_mib * MiB))
        writer.close()
        out.flush()
        os.fsync(out.fileno())  # so that DONTNEED can evict every page
    return names


def evict(path: Path) -> bool:
    if not hasattr(os, "posix_fadvise"):
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)
    return True


def measure(name: str, path: Path, run: Callable[[CountingRaw], None], warm_runs: int, cold_runs: int) -> Result:
    run(CountingRaw(path))  # prime the cache (and imports)
    warm = []
    counted = None
    for _ in range(warm_runs):
        f = CountingRaw(path)
        start = time.perf_counter()
        run(f)
        warm.append(time.perf_counter() - start)
        counted = f
        f.close()
    cold: list[float] = []
    for _ in range(cold_runs):
        if not evict(path):
            break
        f = CountingRaw(path)
        start = time.perf_counter()
        run(f)
        cold.append(time.perf_counter() - start)
        f.close()
    assert counted is not None
    return Result(
        name,
        statistics.median(warm),
        statistics.median(cold) if cold else None,
        counted.bytes_read,
        counted.reads,
        counted.seeks,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size-mib", type=int, default=1024, help="package size (MiB)")
    parser.add_argument("--entry-mib", type=int, default=1, help="size of each entry (MiB)")
    parser.add_argument("--runs", type=int, default=20, help="warm runs per case")
    parser.add_argument("--cold-runs", type=int, default=5, help="cold runs per case")
    args = parser.parse_args()
    console = Console(width=150)  # also when piped into a log

    with tempfile.TemporaryDirectory(prefix="arfsec-bench-") as tmp:
        path = Path(tmp) / "package.arf"
        start = time.perf_counter()
        names = build_package(path, args.size_mib, args.entry_mib)
        build_s = time.perf_counter() - start
        file_size = path.stat().st_size
        target = names[len(names) // 2]
        with ZipReader(path) as zr:
            entry_size = zr.info(target).size
            _, cd_size = zr.central_directory
            expected = zr.read(target)
        console.print(
            f"package: {file_size:,} B, {len(names) + 1} entries, central directory "
            f"{cd_size:,} B, built in {build_s:.1f} s; reading {target!r} ({entry_size:,} B)"
        )

        def ours(f: CountingRaw) -> None:
            with ZipReader(f) as zr:
                assert len(zr.read(target)) == entry_size

        def read_all(f: CountingRaw) -> None:
            buf = bytearray(8 * MiB)
            while f.readinto(buf):
                pass

        def stdlib(f: CountingRaw) -> None:
            with zipfile.ZipFile(f) as zf:  # type: ignore[arg-type]
                assert len(zf.read(target)) == entry_size

        def ours_open_only(f: CountingRaw) -> None:
            ZipReader(f).close()

        results = [
            measure("arfsec ZipReader: open + read 1 entry", path, ours, args.runs, args.cold_runs),
            measure("arfsec ZipReader: open only", path, ours_open_only, args.runs, args.cold_runs),
            measure("stdlib zipfile: open + read 1 entry", path, stdlib, args.runs, args.cold_runs),
            measure("baseline: read whole file", path, read_all, max(3, args.runs // 5), min(2, args.cold_runs)),
        ]
        with ZipReader(path) as zr:
            assert zr.read(target) == expected

    baseline = results[-1]
    table = Table(title=f"Partial read, {file_size / MiB:,.0f} MiB package")
    for col in (
        "case",
        "warm ms",
        "cold ms",
        "bytes read",
        "reads",
        "seeks",
        "bytes/(entry+CD)",
        "vs read-all warm/cold",
    ):
        table.add_column(col, justify="left" if col == "case" else "right")
    for r in results:
        cold = f"{r.cold_s * 1e3:.2f}" if r.cold_s is not None else "n/a"
        speed_warm = baseline.warm_s / r.warm_s
        speed_cold = (
            f"{baseline.cold_s / r.cold_s:.0f}x" if r.cold_s is not None and baseline.cold_s is not None else "n/a"
        )
        table.add_row(
            r.name,
            f"{r.warm_s * 1e3:.2f}",
            cold,
            f"{r.bytes_read:,}",
            str(r.reads),
            str(r.seeks),
            f"{r.bytes_read / (entry_size + cd_size):.3f}",
            f"{speed_warm:.0f}x / {speed_cold}" if r is not baseline else "1x",
        )
    console.print(table)
    ours_result = results[0]
    ok_bytes = ours_result.bytes_read <= 1.2 * (entry_size + cd_size)
    ok_warm = ours_result.warm_s <= 0.005
    console.print(
        f"targets (PERF.md 11.6): bytes <= 1.2 x (entry + CD): {'ok' if ok_bytes else 'MISSED'}; "
        f"warm <= 5 ms: {'ok' if ok_warm else 'MISSED'}"
        + (
            f"; cold <= 10 ms: {'ok' if ours_result.cold_s <= 0.010 else 'MISSED'}"
            if ours_result.cold_s is not None
            else ""
        )
    )


if __name__ == "__main__":
    main()
