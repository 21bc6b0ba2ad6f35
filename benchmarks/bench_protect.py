"""Protected-item benchmark (issue 6, PERF.md section 11 target 5).

Builds a package holding one `--size-mib` MiB data item (default 1024: a 1 GiB item), protects
it with `protect_package` (one recipient, the test X25519 key), then measures in one run:

  (a) baseline: raw AES-256-GCM `decrypt_into` of the same number of bytes, one call, into a
      preallocated buffer (and, for reference, the same records one call each);
  (b) whole-item `decrypt_stream` into the same reused buffer, reading the records from memory
      and, separately, from the package file through `ZipReader.read_range` (page cache warm);
      target: >= 0.8 of (a);
  (c) random access: 1 MiB from the middle of the item through a counting file: time, bytes
      read from the package, records decrypted (must be only the covering ones).

Every timing is the median of `--runs` runs after one warm-up; the output buffer is touched
before timing, so first-touch page faults (PERF.md section 1) do not count against anyone.

    .venv/bin/python benchmarks/bench_protect.py                 # 1 GiB item
    .venv/bin/python benchmarks/bench_protect.py --size-mib 64
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import struct
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO, cast

import numpy as np
from _counting import CountingRaw  # benchmarks run as scripts from this directory
from cryptography.hazmat.primitives.ciphers.aead import AESGCM
from rich.console import Console
from rich.table import Table

from arfsec.container import ZipWriter
from arfsec.limits import MiB
from arfsec.package import Package
from arfsec.security.contentkeys import KeyRing
from arfsec.security.keys import PrivateKey
from arfsec.security.package_protect import ProtectedItemReader, protect_package
from arfsec.security.protect import HEADER_SIZE, TAG_SIZE, decrypt_stream

ROOT = Path(__file__).resolve().parent.parent
URI = "data/blob.bin"


def document() -> bytes:
    """The smallest valid ARF document around one dense data item."""
    doc = {
        "preamble": {"signature": "ARF", "version": "1.0"},
        "metadata": {"name": "bench", "id": "8f9d3f4e-2b1a-4c3d-9e8f-7a6b5c4d3e2f", "age": 30, "gender": "other"},
        "structure": {"assets": [{"id": 0, "name": "body", "isMain": True,
                                  "lods": [{"name": "high_quality", "meshes": [0]}]}]},
        "components": {"meshes": [{"id": 0, "name": "blob", "data": [0]}]},
        "data": [{"id": 0, "name": "blob", "type": "application/mpeg.arf.dense", "uri": URI}],
    }
    return (json.dumps(doc, indent=2) + "\n").encode()


def median_time(fn: Callable[[], object], runs: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size-mib", type=int, default=1024, help="size of the protected item (MiB)")
    parser.add_argument("--segment", type=int, default=65536, help="plaintext bytes per record")
    parser.add_argument("--runs", type=int, default=5, help="timed runs per case (median)")
    args = parser.parse_args()
    console = Console(width=150)
    size = args.size_mib * MiB
    recipient = PrivateKey.from_pem((ROOT / "keys_test" / "verifier-x25519.key.pem").read_bytes())
    t_total = time.perf_counter()

    with tempfile.TemporaryDirectory(prefix="arfsec-bench-", dir=os.environ.get("TMPDIR")) as tmp:
        clear, paid = Path(tmp) / "clear.arf", Path(tmp) / "paid.arf"
        plain = np.random.default_rng(20240601).bytes(size)
        with open(clear, "wb") as f, ZipWriter(f) as w:
            w.add("arf.json", document())
            w.add(URI, plain)
        t0 = time.perf_counter()
        protect_package(clear, paid, "0", recipients=[recipient.public_key], seg_size=args.segment)
        protect_s = time.perf_counter() - t0
        clear.unlink()

        with Package.open(paid) as pkg:
            ring = KeyRing.from_document(pkg.document, recipient)
            (key,) = list(ring)
            ct = pkg.reader.read(URI)  # the protected bytes, in memory, for the in-memory cases
        secret, kid = key.secret(), key.kid_bytes
        avatar_id = "8f9d3f4e-2b1a-4c3d-9e8f-7a6b5c4d3e2f"
        out = bytearray(size)
        np.frombuffer(out, np.uint8)[::4096] = 1  # touch every page once: no first-touch faults in timings
        aead = AESGCM(secret)

        # (a) baseline: one AES-256-GCM message of the same size, decrypt_into the same buffer.
        nonce = os.urandom(12)
        one = aead.encrypt(nonce, plain, b"")

        def raw_one_call(message: bytes = one) -> None:
            aead.decrypt_into(nonce, message, b"", out)

        raw_s = median_time(raw_one_call, args.runs)
        del one, raw_one_call  # 1 GiB less to hold
        # (a') the same records, one decrypt_into each, nonces and AADs precomputed: crypto + call cost.
        seg = args.segment
        n = max(1, -(-size // seg))
        prefix, header = ct[12:20], ct[:HEADER_SIZE]
        aad0 = header + b"arfsec-seg-v1\x00" + avatar_id.encode() + b"\x00" + URI.encode() + b"\x00" + kid
        nonces = [prefix + struct.pack(">I", i) for i in range(n)]
        aads = [aad0 + struct.pack(">IB", i, i == n - 1) for i in range(n)]
        mv, ov = memoryview(ct), memoryview(out)

        def per_record() -> None:
            for i in range(n):
                off = HEADER_SIZE + i * (seg + TAG_SIZE)
                plen = min(seg, size - i * seg)
                aead.decrypt_into(nonces[i], mv[off : off + plen + TAG_SIZE], aads[i], ov[i * seg : i * seg + plen])

        rec_s = median_time(per_record, args.runs)

        # (b) decrypt_stream into the reused buffer: from memory, then from the package file.
        def stream_memory() -> None:
            decrypt_stream(lambda o, s: mv[o : o + s], len(ct), secret, avatar_id=avatar_id, uri=URI, kid=kid, out=out)

        mem_s = median_time(stream_memory, args.runs)
        assert out == plain
        with Package.open(paid) as pkg:
            reader = ProtectedItemReader.open(pkg, 0, ring)
            file_s = median_time(lambda: reader.read_all(out), args.runs)
        assert out == plain

        # (c) random access: 1 MiB from the middle, through a counting file.
        start = size // 2 - MiB // 2 + 12345
        end = min(size, start + MiB)
        counting = CountingRaw(paid)
        with Package.open(cast(BinaryIO, counting)) as pkg:
            reader = ProtectedItemReader.open(pkg, 0, ring)
            open_bytes = counting.bytes_read
            times, got = [], b""
            for _ in range(args.runs + 1):
                before_b, before_r = counting.bytes_read, reader.records_decrypted
                t0 = time.perf_counter()
                got = reader.read(start, end)
                times.append(time.perf_counter() - t0)
                ra_bytes, ra_records = counting.bytes_read - before_b, reader.records_decrypted - before_r
        counting.close()
        assert got == plain[start:end]
        ra_s = statistics.median(times[1:])
        covering = (end - 1) // seg - start // seg + 1
        file_size = paid.stat().st_size

    def gbps(seconds: float) -> float:
        return float(size / seconds / 1e9)

    table = Table(title=f"Protected item: {args.size_mib} MiB, {seg}-byte records ({n} records), "
                        f"package {file_size / MiB:,.1f} MiB; median of {args.runs}")
    for col in ("case", "time", "GB/s", "vs raw", "bytes read", "records decrypted"):
        table.add_column(col, justify="left" if col == "case" else "right")
    table.add_row("protect_package (encrypt + write, one recipient)", f"{protect_s:.2f} s", f"{gbps(protect_s):.2f}",
                  "", "", f"{n:,}")
    table.add_row("raw AES-256-GCM decrypt_into, one call (baseline)", f"{raw_s * 1e3:.0f} ms", f"{gbps(raw_s):.2f}",
                  "1.00", f"{size:,}", "")
    table.add_row("raw AES-256-GCM decrypt_into, per record", f"{rec_s * 1e3:.0f} ms", f"{gbps(rec_s):.2f}",
                  f"{raw_s / rec_s:.2f}", f"{len(ct):,}", f"{n:,}")
    table.add_row("decrypt_stream into reused buffer (from memory)", f"{mem_s * 1e3:.0f} ms", f"{gbps(mem_s):.2f}",
                  f"[bold]{raw_s / mem_s:.2f}[/]", f"{len(ct):,}", f"{n:,}")
    table.add_row("ProtectedItemReader.read_all (package file, read_range_into)", f"{file_s * 1e3:.0f} ms",
                  f"{gbps(file_s):.2f}", f"{raw_s / file_s:.2f}", f"{len(ct):,}", f"{n:,}")
    table.add_row("random access: 1 MiB from the middle", f"{ra_s * 1e3:.2f} ms", f"{MiB / ra_s / 1e9:.2f}", "",
                  f"{ra_bytes:,}", f"{ra_records} (covering: {covering})")
    console.print(table)
    target = raw_s / mem_s >= 0.8
    console.print(f"package open (central directory + arf.json + header): {open_bytes:,} bytes read; "
                  f"random access read {ra_bytes:,} bytes = header {HEADER_SIZE} + {ra_records} records of "
                  f"{seg + TAG_SIZE} bytes")
    console.print(f"target decrypt_stream >= 0.8 x raw: {'[green]met[/]' if target else '[red]missed[/]'} "
                  f"({raw_s / mem_s:.2f}); total run {time.perf_counter() - t_total:.0f} s")
    if ra_records != covering:
        sys.exit("random access decrypted more than the covering records")


if __name__ == "__main__":
    main()
