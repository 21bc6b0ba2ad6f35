"""Verified loading benchmark (issue 10 item 1): verify-then-load costs no second pass.

Builds a signed sample avatar of `--vertices` vertices, then, in one run and on one file,
loads each LOD three ways through a counting raw file (bytes read) and times them:

  (a) plain: `Package.open` + `Avatar.load` (no verification: the baseline);
  (b) verified: `VerifiedPackage.open` (partial verification) + `Avatar.load` through it;
  (c) the old way: `check_package` (every entry hashed) and then `Package.open` + `Avatar.load`.

Target: (b) reads at most the LOD's entries, arf.json, the envelope and the central directory
(bytes(b) - bytes(a) is the envelope plus a few headers), far below (c), and takes within
1.5x of (a) (the SHA-256 of the LOD's entries is the only extra work).

    .venv/bin/python benchmarks/bench_verified_load.py
    .venv/bin/python benchmarks/bench_verified_load.py --vertices 60000
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from _counting import CountingRaw  # benchmarks run as scripts from this directory
from rich.console import Console
from rich.table import Table

from arfsec import Avatar, Package
from arfsec.package import Source
from arfsec.sample.build import SampleOptions, generate_sample
from arfsec.security import TrustPolicy, VerifiedPackage, check_package, sign_package

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from keys_test.generate import test_key  # the deterministic test keys (repository root on the path)


def _plain(src: Source, lod: str, policy: TrustPolicy) -> None:
    with Package.open(src) as pkg:
        Avatar.load(pkg, lod=lod)


def _verified(src: Source, lod: str, policy: TrustPolicy) -> None:
    with VerifiedPackage.open(src, policy=policy) as vp:
        Avatar.load(vp, lod=lod)


def _old(src: Source, lod: str, policy: TrustPolicy) -> None:
    assert check_package(src, policy=policy).trusted
    with Package.open(src) as pkg:
        Avatar.load(pkg, lod=lod)


def _measure(path: Path, fn: Callable[[Source, str, TrustPolicy], None], lod: str, policy: TrustPolicy,
             repeat: int) -> tuple[int, float]:
    times = []
    read = 0
    for _ in range(repeat):
        raw = CountingRaw(path)
        started = time.perf_counter()
        fn(raw, lod, policy)  # type: ignore[arg-type]
        times.append(time.perf_counter() - started)
        read = raw.bytes_read
        raw.close()
    return read, statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vertices", type=int, default=30_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    key = test_key("alice-ed25519")
    policy = TrustPolicy([key.public_key])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "avatar.arf"
        generate_sample(path, SampleOptions(vertices=args.vertices, seed=1))
        sign_package(path, key, name="alice/bench", version="1.0.0")
        size = path.stat().st_size
        table = Table(title=f"verified loading, {size / 2**20:.1f} MiB signed package")
        for col in ("LOD", "way", "bytes read", "median s", "x plain"):
            table.add_column(col, justify="right" if col != "way" else "left")
        verdicts = []
        for lod in ("low_quality", "high_quality"):
            plain_b, plain_t = _measure(path, _plain, lod, policy, args.repeat)
            for name, fn in (("plain (no verification)", _plain), ("verified handle", _verified),
                             ("check_package, then load", _old)):
                b, t = _measure(path, fn, lod, policy, args.repeat)
                table.add_row(lod, name, f"{b:,}", f"{t:.3f}", f"{t / plain_t:.2f}")
                if fn is _verified:
                    verdicts.append((lod, b - plain_b, t / plain_t))
        Console().print(table)
        for lod, extra, ratio in verdicts:
            print(f"{lod}: the verified handle reads {extra:,} bytes more than the plain load "
                  f"(envelope and headers) and takes {ratio:.2f}x its time (target <= 1.5x: "
                  f"{'met' if ratio <= 1.5 else 'NOT met'})")


if __name__ == "__main__":
    main()
