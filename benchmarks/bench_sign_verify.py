"""Sign and verify an N MiB package against a hashlib SHA-256 baseline over the same bytes.

    .venv/bin/python benchmarks/bench_sign_verify.py --size-mib 1024

Builds a package in a temporary directory (the sample avatar plus 64 MiB blobs up to N MiB,
every entry STORED, as `arf pack --store` writes it), reads it once so every step runs from
the page cache, then measures in one run:

- `sha256 baseline`: hashlib over the file in 1 MiB reads, one thread;
- `sign`: `sign_package` (hash every entry, build and sign the manifest, write the envelope
  over the tail under a rollback journal, fsync), in a child process;
- `verify`: `check_package` with the signer trusted, in a child process;
- `countersign`: a second key signs (verify everything, then write the envelope in place);
- `sign by copy`: `sign_package(rewrite=True)`, the whole file re-written and fsynced, as
  for a package whose `arf.json` is DEFLATEd (`arf pack` without `--store`).

Each child reports its wall time and its own peak RSS (Linux `VmHWM` after resetting it; the
whole interpreter with its imports, numpy and pydantic included). Targets (issue 5): sign then
verify within 1.25x of the baseline, peak < 100 MiB.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BLOB = 64 << 20

CHILD = r"""
import json, re, resource, sys, time
from pathlib import Path

def peak_kib():
    # VmHWM after clear_refs "5" (Linux) is this process's own peak; ru_maxrss would include
    # the parent's pages inherited across fork.
    try:
        return int(re.search(r"VmHWM:\s+(\d+)", Path("/proc/self/status").read_text()).group(1))
    except (OSError, AttributeError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

try:
    Path("/proc/self/clear_refs").write_text("5")
except OSError:
    pass
import arfsec.model  # imported lazily by signing (the document check); a one-off cost, not per byte
from arfsec.security import TrustPolicy, check_package, sign_package
from arfsec.security.keys import PrivateKey
key = PrivateKey.from_seed("ed25519", b"bench")
op, path, workers = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
base = peak_kib()
t = time.perf_counter()
if op in ("sign", "copy"):
    ok = sign_package(path, key, name="bench/avatar", version="1.0.0", workers=workers, replace=True,
                      rewrite=op == "copy").in_place == (op == "sign")
elif op == "countersign":
    ok = sign_package(path, PrivateKey.from_seed("ed25519", b"registry"), workers=workers).in_place
else:
    ok = bool(check_package(path, policy=TrustPolicy([key.public_key]), workers=workers))
seconds = time.perf_counter() - t
peak = peak_kib()
print(json.dumps({"seconds": seconds, "peak_mib": peak / 1024, "import_mib": base / 1024, "ok": ok}))
"""


def build(path: Path, size_mib: int) -> int:
    from arfsec.container import ZipReader, ZipWriter, canonical_order
    from arfsec.sample.build import SampleOptions, generate_sample

    sample = path.with_suffix(".sample.arf")
    generate_sample(sample, SampleOptions(vertices=3000, seed=1))
    block = bytearray(os.urandom(BLOB))
    with ZipReader(sample) as r, path.open("wb") as out:
        remaining = size_mib * (1 << 20) - sample.stat().st_size
        blobs = {f"data/blob{i:03d}.bin": i for i in range(max(0, -(-remaining // BLOB)))}
        w = ZipWriter(out)
        for name in canonical_order([*r.names(), *blobs]):
            if name in blobs:
                block[:8] = blobs[name].to_bytes(8, "little")  # distinct contents, one buffer
                w.add(name, block)
            else:
                w.add(name, r.read(name), compress=False)
        w.close()
        out.flush()
        os.fsync(out.fileno())  # a package written earlier: signing's fsync must not pay for the build
    sample.unlink()
    return path.stat().st_size


def sha256_file(path: Path) -> float:
    t = time.perf_counter()
    h = hashlib.sha256()
    with path.open("rb", buffering=0) as f:
        buf = bytearray(1 << 20)
        view = memoryview(buf)
        while n := f.readinto(buf):
            h.update(view[:n])
    return time.perf_counter() - t


def child(op: str, path: Path, workers: int) -> dict[str, float]:
    proc = subprocess.run([sys.executable, "-c", CHILD, op, str(path), str(workers)], capture_output=True,
                          text=True, check=True, cwd=ROOT)
    result: dict[str, float] = json.loads(proc.stdout)
    if not result["ok"]:
        raise SystemExit(f"{op} did not succeed")
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size-mib", type=int, default=1024)
    ap.add_argument("--workers", type=int, default=0, help="hashing threads (default: arfsec's, one per CPU up to 8)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of sign and of verify; the best is shown")
    ap.add_argument("--dir", type=Path, default=None, help="where to build the package (default: a temp dir)")
    args = ap.parse_args()
    from arfsec.security._hashing import default_workers

    workers = args.workers or default_workers()
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        pkg = Path(tmp) / "bench.arf"
        t = time.perf_counter()
        size = build(pkg, args.size_mib)
        print(f"built {size / (1 << 20):.0f} MiB package in {time.perf_counter() - t:.1f} s; "
              f"{workers} hashing thread(s), {os.cpu_count()} CPUs, CRC-32 by {crc_implementation()}")
        sha256_file(pkg)  # warm the page cache
        bases = [sha256_file(pkg) for _ in range(2)]
        runs: dict[str, list[dict[str, float]]] = {"sign": [], "verify": [], "countersign": [], "copy": []}
        for _ in range(args.repeat):  # interleaved, so a noisy moment hits every operation alike
            runs["sign"].append(child("sign", pkg, workers))
            runs["verify"].append(child("verify", pkg, workers))
            runs["countersign"].append(child("countersign", pkg, workers))
            bases.append(sha256_file(pkg))
        for _ in range(max(1, args.repeat // 2)):
            runs["copy"].append(child("copy", pkg, workers))
            sha256_file(pkg)  # the copy is a new file: warm it before the next copy
        base = min(bases)
    best = {op: min(rs, key=lambda r: r["seconds"]) for op, rs in runs.items()}
    spread = {op: [round(r["seconds"], 2) for r in rs] for op, rs in runs.items()}
    mib = size / (1 << 20)
    sign_verify = best["sign"]["seconds"] + best["verify"]["seconds"]
    peak = max(r["peak_mib"] for r in best.values())
    rows = [
        ("sha256 baseline (hashlib, 1 thread)", base, None),
        ("sign (hash + manifest + envelope in place + fsync)", best["sign"]["seconds"], best["sign"]["peak_mib"]),
        ("verify (container + signature + hashes)", best["verify"]["seconds"], best["verify"]["peak_mib"]),
        ("**sign then verify**", sign_verify, max(best["sign"]["peak_mib"], best["verify"]["peak_mib"])),
        ("countersign (verify all + envelope in place)", best["countersign"]["seconds"],
         best["countersign"]["peak_mib"]),
        ("sign by copy (--rewrite: whole file + fsync)", best["copy"]["seconds"], best["copy"]["peak_mib"]),
    ]
    print(f"\n| operation ({mib:.0f} MiB) | seconds | MiB/s | x sha256 | peak RSS MiB |")
    print("|---|---:|---:|---:|---:|")
    for label, seconds, rss in rows:
        rss_s = f"{rss:.0f}" if rss is not None else "-"
        print(f"| {label} | {seconds:.2f} | {mib / seconds:.0f} | {seconds / base:.2f} | {rss_s} |")
    print(f"\nbest of {args.repeat} runs (copy: {len(runs['copy'])}); all runs (s): {spread}; "
          f"baselines (s): {[round(b, 2) for b in bases]}")
    print(f"interpreter with imports, before the work: {best['verify']['import_mib']:.0f} MiB RSS")
    ratio_met = "met" if sign_verify <= 1.25 * base else "NOT met"
    print("targets (issue 5, set for 1 GiB: smaller packages pay per-operation costs that do not shrink with "
          "them, the document, threads and fsyncs):")
    print(f"  sign then verify <= 1.25x sha256 ({ratio_met}: {sign_verify / base:.2f}x), "
          f"peak < 100 MiB ({'met' if peak < 100 else 'NOT met'}: {peak:.0f})")


def crc_implementation() -> str:
    from arfsec._internal.crc import IMPLEMENTATION

    return IMPLEMENTATION


if __name__ == "__main__":
    main()
