"""The speed claims of README.md and docs/, each with the benchmark run that measures it
(issue 15 item 5). `make bench` runs this: every benchmark a claim needs, once, then one table
with where the claim is, what it says, what this run measured, the baseline measured in the
same run, and whether the doc still holds.

A claim holds when this run's figure is no worse than the doc's by more than its tolerance
(machines and loads differ; the ratios are what the docs quote). tests/test_claims.py checks,
without running anything, that every quote is still in its doc and every benchmark exists: a
doc edited without its claim here (or the reverse) fails the build.

    .venv/bin/python benchmarks/claims.py [--only NAME]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


@dataclass(frozen=True)
class Claim:
    name: str
    doc: str  # path from the repository root
    quote: str  # the words of the doc that make the claim (found verbatim)
    bench: tuple[str, ...]  # the benchmark and its arguments, run from benchmarks/
    measured: str  # regex on the benchmark's output: group 1 is the figure the doc quotes
    baseline: str  # regex: what the same run measured for the baseline (shown beside it)
    claimed: float
    lower_is_better: bool
    tolerance: float = 0.25

    def holds(self, value: float) -> bool:
        if self.lower_is_better:
            return value <= self.claimed * (1 + self.tolerance)
        return value >= self.claimed * (1 - self.tolerance)


CLAIMS: tuple[Claim, ...] = (
    Claim("crc32 vs zlib", "docs/dependencies.md", "ISA-L's folding CRC: 3.3x zlib's `crc32`",
          ("bench_crc.py",), r"([\d.]+)x zlib", r"zlib crc32 ([\d.]+ GB/s)", 3.3, lower_is_better=False),
    Claim("sign by copy", "docs/security-model.md", "that costs 3.5x a SHA-256 pass over the package",
          ("bench_sign_verify.py", "--size-mib", "512", "--repeat", "3"),
          r"\| sign by copy [^|]*\| [\d.]+ \| \d+ \| ([\d.]+) \|", r"\| sha256 baseline [^|]*\| ([\d.]+) \|",
          3.5, lower_is_better=True),
    Claim("sign in place", "docs/security-model.md", "in place: 0.62x",
          ("bench_sign_verify.py", "--size-mib", "512", "--repeat", "3"),
          r"\| sign \(hash [^|]*\| [\d.]+ \| \d+ \| ([\d.]+) \|", r"\| sha256 baseline [^|]*\| ([\d.]+) \|",
          0.62, lower_is_better=True),
    Claim("isobmff LOD read", "docs/format-decisions.md", "package read\n    1.000x those items + the `meta` box",
          ("bench_isobmff.py", "--runs", "3"), r"= ([\d.]+)x items \+ meta", r"\+ meta \(([\d,]+ B)\)", 1.0,
          lower_is_better=True, tolerance=0.2),
    Claim("isobmff sequence seek", "docs/format-decisions.md", "11.9x faster than decoding the whole stream",
          ("bench_isobmff.py", "--runs", "3"), r"\(([\d.]+)x faster", r"against ([\d.]+ ms) to decode", 11.9,
          lower_is_better=False),
    Claim("isobmff verify", "docs/format-decisions.md", "took 4.1x the zip form's time",
          ("bench_isobmff.py", "--runs", "3"), r"\(([\d.]+)x the zip form", r"zip form ([\d.]+ s)", 4.1,
          lower_is_better=True, tolerance=0.5),
    Claim("cenc stream decrypt", "docs/protection.md", "takes 6.5x one raw AES-128-CTR\ncall over the same bytes",
          ("bench_protect.py", "--part", "cenc", "--runs", "3"), r"CENC stream decrypt: [\d.]+ s = ([\d.]+)x raw",
          r"AES-128-CTR \(([\d.]+ s)\)", 6.5, lower_is_better=True, tolerance=0.5),
    Claim("recording", "docs/format-decisions.md", "took 1.9x appending the same\n    bytes to a file",
          ("bench_isobmff.py", "--runs", "3"), r"fsynced: [\d.]+ s \([\d,]+ units/s, ([\d.]+)x appending",
          r"same fsyncs: ([\d.]+ s)", 1.9, lower_is_better=True, tolerance=0.5),
    Claim("gated download", "docs/registry.md", "anonymously: 1.08x",
          ("bench_registry_access.py",), r"ratio ([\d.]+)", r"1 MiB entry: public ([\d.]+ ms)", 1.08,
          lower_is_better=True, tolerance=0.15),
    Claim("licence checks held", "docs/registry.md", "at 200 per second from 32 clients for 30 s: held",
          ("bench_registry_access.py",), r"achieved ([\d.]+)/s", r"licence checks at ([\d.]+/s)", 200,
          lower_is_better=False, tolerance=0.01),
    Claim("package page first paint", "docs/registry.md", "(the login page\n196 ms, 1.24x)",
          ("bench_web_pages.py", "--repeat", "9"), r"FCP \d+ ms \(([\d.]+)x the baseline page",
          r"baseline FCP (\d+ ms), package", 1.24, lower_is_better=True),
    # an absolute figure (CPU time): a loaded machine moves it most, hence the tolerance
    Claim("licence check CPU", "docs/registry.md", "1.75 ms of\nserver CPU per check",
          ("bench_registry_access.py",), r"CPU per check: server ([\d.]+) ms", r"load generator ([\d.]+ ms)", 1.75,
          lower_is_better=True, tolerance=1.0),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", action="append", default=[], help="run only the claims with this name")
    args = ap.parse_args()
    claims = [c for c in CLAIMS if not args.only or c.name in args.only]
    outputs: dict[tuple[str, ...], str] = {}
    for c in claims:
        if c.bench not in outputs:
            print(f"running {' '.join(c.bench)} ...", file=sys.stderr, flush=True)
            t = time.perf_counter()
            proc = subprocess.run([sys.executable, *c.bench], cwd=HERE, capture_output=True, text=True, check=False)
            outputs[c.bench] = proc.stdout + proc.stderr
            print(f"  {time.perf_counter() - t:.0f} s, exit {proc.returncode}", file=sys.stderr, flush=True)
    rows = []
    for c in claims:
        out = outputs[c.bench]
        m, b = re.search(c.measured, out), re.search(c.baseline, out)
        value = float(m.group(1).replace(",", "")) if m else None
        verdict = "no figure" if value is None else ("holds" if c.holds(value) else "STALE")
        rows.append((c.name, f"{c.doc}", " ".join(c.quote.split()), f"{c.claimed:g}",
                     "-" if value is None else f"{value:g}", b.group(1) if b else "-", verdict))
    head = ("claim", "doc", "the doc says", "claimed", "measured", "baseline (same run)", "verdict")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    for r in [head, tuple("-" * w for w in widths), *rows]:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)))
    print("(a claim holds when this run is no worse than the doc by more than its tolerance; machine load moves "
          "absolute times, the docs quote ratios)")
    sys.exit(1 if any(r[-1] != "holds" for r in rows) else 0)


if __name__ == "__main__":
    main()
