"""Publish of an N MiB signed package to the embedded registry vs one SHA-256 pass over its bytes.

    .venv/bin/python benchmarks/bench_registry_publish.py --size-mib 256 [--repeat 3]

Builds and signs the package (sample avatar plus 64 MiB STORED entries, as bench_sign_verify
does), reads it once so every step runs from the page cache, then in one run:

- `sha256 baseline`: hashlib over the file in 1 MiB reads, one thread;
- `upload`: the chunks (8 MiB PATCHes over loopback), which the server writes to its staging file
  and hashes in the same pass;
- `finalise`: the server side of `PUT ?digest=`: digest check (already computed), fsync, strict
  validation, signature verification, countersignature in place, the stored package's sha256
  (only the rewritten tail), the blob (a rename), the rows and the TUF metadata.

Each run publishes a new version (versions are immutable). Target (issue 13, set for 1 GiB):
publish <= 1.5x one sha256 pass, server side (`finalise`; the upload line shows the transfer,
whose hashing is that of the pass the baseline counts).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench_registry_support import Registry, build_signed_package, sha256_seconds, upload  # type: ignore[import-not-found]

MiB = 1 << 20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size-mib", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    from arfsec.security import PrivateKey

    key = PrivateKey.generate("ed25519")
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        packages = []
        for i in range(args.repeat):
            pkg = tmp / f"bench{i}.arf"
            build_signed_package(pkg, args.size_mib, key, "bench/avatar", f"1.0.{i}")
            packages.append(pkg)
        reg = Registry(tmp / "reg").start()
        try:
            reg.register(key)
            base, sends, fins = [], [], []
            for i, pkg in enumerate(packages):
                base.append(sha256_seconds(pkg))  # also warms the page cache for the upload
                with reg.client() as c:
                    _v, send, fin = upload(c, pkg, "bench/avatar", f"1.0.{i}")
                sends.append(send)
                fins.append(fin)
        finally:
            reg.stop()
    size = packages[0].stat().st_size if packages[0].exists() else args.size_mib * MiB
    b, s, f = min(base), min(sends), min(fins)
    print(f"package: {args.size_mib} MiB; best of {args.repeat}")
    print(f"sha256 baseline      {b:7.3f} s  ({args.size_mib / b:6.0f} MiB/s)")
    print(f"upload (chunks)      {s:7.3f} s  ({args.size_mib / s:6.0f} MiB/s)   {s / b:.2f}x the baseline")
    print(f"finalise (server)    {f:7.3f} s                      {f / b:.2f}x the baseline "
          f"[target <= 1.5x: {'met' if f / b <= 1.5 else 'MISSED'}]")
    print(f"upload + finalise    {s + f:7.3f} s                      {(s + f) / b:.2f}x the baseline")
    _ = size


if __name__ == "__main__":
    main()
