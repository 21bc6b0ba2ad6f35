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

Then, the decrypt path of every consumer (issue 15 item 2) at each of `--path-sizes` (default
64, 256 and 1024 MiB), against baselines measured in the same run:

  (d) baseline "raw records to file": the protected records read from the package file into one
      reused buffer, each `decrypt_into` one reused plaintext buffer, written to a file, fsynced:
      the least any unprotect can do. Against it: `arf unprotect --grant` as a whole process
      (start-up, the grant's KDF, the rewrite of the package, fsyncs); target <= 1.3x at 1 GiB;
  (e) baseline `ProtectedItemReader.read_all` into a reused buffer. Against it:
      `open_protected_item(..., out=buffer)` (the whole call: configuration, key, header, every
      record); target <= 1.2x; and, for reference, `open_protected_item` into a new bytearray
      beside the cost of `bytearray(n)` alone (fresh memory: page faults, PERF.md section 1);
  (f) growth: seconds per MiB at each size, and the slope of a line through the sizes for
      unprotect and its baseline (linear: the same per-MiB cost at every size).

And the CENC stream scheme (`--part cenc`, format decision I17): a one-hour 60 Hz track of 52
blendshape weights (216,000 samples, ~70 MB) protected as `arfsec-cenc-v1`, against

  (g) baseline: raw AES-128-CTR over the same number of bytes, one call; against it
      `decrypt_cenc` (framing checks, the HMAC tag, the keystream of every sample) and
      `CencItemReader.read_all` from a package (the reader's whole path).

The cases of each comparison take turns, round after round, and each ratio is the median of the
per-round ratios, so a change of load on a shared machine hits both sides of a ratio alike. In
(d), each case writes a new file, the previous output removed untimed: a user's `-o` names a
new file, and on our VMs (free page reporting) pages freed seconds earlier cost ~3 s per GiB to
touch again, which had made the ratio swing 1.4-3.1x from run to run.

    .venv/bin/python benchmarks/bench_protect.py                 # 1 GiB item, then 64/256/1024 MiB paths
    .venv/bin/python benchmarks/bench_protect.py --size-mib 64 --path-sizes 16,32,64
    .venv/bin/python benchmarks/bench_protect.py --part paths --runs 3
"""

from __future__ import annotations

import argparse
import compileall
import contextlib
import functools
import json
import os
import shutil
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO, cast

import numpy as np
from _counting import CountingRaw  # benchmarks run as scripts from this directory
from _timing import interleaved, median_seconds
from cryptography.hazmat.primitives.ciphers.aead import AESGCM
from rich.console import Console
from rich.table import Table

from arfsec.container import ZipReader, ZipWriter
from arfsec.limits import MiB
from arfsec.package import Package
from arfsec.security.contentkeys import ContentKey, KeyRing, write_grant
from arfsec.security.keys import PrivateKey
from arfsec.security.package_protect import ProtectedItemReader, protect_package, unprotect_package
from arfsec.security.protect import HEADER_SIZE, TAG_SIZE, decrypt_stream
from arfsec.security.protected_read import open_protected_item

ROOT = Path(__file__).resolve().parent.parent
URI = "data/blob.bin"
AVATAR_ID = "8f9d3f4e-2b1a-4c3d-9e8f-7a6b5c4d3e2f"
ARF = ROOT / ".venv" / "bin" / "arf"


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size-mib", type=int, default=1024, help="size of the protected item (MiB)")
    parser.add_argument("--segment", type=int, default=65536, help="plaintext bytes per record")
    parser.add_argument("--runs", type=int, default=5, help="timed runs per case (median)")
    parser.add_argument("--part", choices=("all", "detail", "paths", "cenc"), default="all",
                        help="detail: (a)-(c) at --size-mib; paths: (d)-(f) at --path-sizes; cenc: (g)")
    parser.add_argument("--path-sizes", default="64,256,1024", help="item sizes (MiB) for the decrypt paths")
    args = parser.parse_args()
    console = Console(width=180)
    if args.part in ("all", "detail"):
        detail(args, console)
    if args.part in ("all", "paths"):
        paths(args, console, [int(x) for x in args.path_sizes.split(",")])
    if args.part in ("all", "cenc"):
        cenc_stream(args, console)


def cenc_stream(args: argparse.Namespace, console: Console) -> None:
    """(g): the CENC stream scheme's decryption against raw AES-128-CTR, same run."""
    from cryptography.hazmat.primitives.ciphers import Cipher, algorithms, modes

    from arfsec import Package, generate_sample
    from arfsec.sample.build import SampleOptions
    from arfsec.security import cenc, protect_package
    from arfsec.security.protected_read import open_item_reader
    from arfsec.stream import BlendshapeUnit, ConfigUnit, encode_stream
    from arfsec.tracks import add_track

    units = [ConfigUnit(0, "urn:mpeg:avatar:animation:face:2024", 60.0)]
    units += [BlendshapeUnit(t, 0, np.arange(52), np.full(52, 0.5, np.float32)) for t in range(216_000)]
    stream = encode_stream(units)
    recipient = PrivateKey.from_seed("x25519", b"bench")
    with tempfile.TemporaryDirectory() as d:
        pkg_path, out = Path(d) / "a.arf", Path(d) / "p.arf"
        generate_sample(pkg_path, SampleOptions(vertices=300, seed=1))
        add_track(pkg_path, "hour", stream)
        result = protect_package(pkg_path, out, "animations/hour.aau", recipients=[recipient.public_key])
        pkg = Package.open(out)
        item = next(x for x in pkg.document.data if x.uri == "animations/hour.aau")
        data = pkg.reader.read(item.uri)
        key = result.keys.require(result.items[0].kid)
        ctx = {"avatar_id": result.avatar_id, "uri": item.uri, "kid": key.kid_bytes}
        buf = bytearray(len(stream))
        ctr_key = bytes(16)
        times, ratios = interleaved({
            "raw AES-128-CTR, one call": lambda: Cipher(algorithms.AES(ctr_key), modes.CTR(bytes(16)))
                .encryptor().update(stream),
            "decrypt_cenc (framing, tag, keystream)": lambda: cenc.decrypt_cenc(data, key.secret(), out=buf, **ctx),
            "CencItemReader.read_all from the package": lambda: open_item_reader(pkg, item, result.keys).read_all(buf),
        }, args.runs)
        assert bytes(buf) == stream
    table = Table(title=f"(g) CENC stream: {len(stream) / 1e6:.1f} MB, 216,000 samples, median of {args.runs}")
    for col in ("case", "seconds", "MB/s", "x baseline"):
        table.add_column(col)
    for name, t in times.items():
        table.add_row(name, f"{t:.3f}", f"{len(stream) / t / 1e6:.0f}", f"{ratios[name]:.1f}")
    console.print(table)
    base, cenc_t = next(iter(times.values())), times["decrypt_cenc (framing, tag, keystream)"]
    print(f"(g) CENC stream decrypt: {cenc_t:.3f} s = {ratios['decrypt_cenc (framing, tag, keystream)']:.1f}x raw "
          f"AES-128-CTR ({base:.3f} s)")


def detail(args: argparse.Namespace, console: Console) -> None:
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

        raw_s = median_seconds(raw_one_call, args.runs, warm_up=True)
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

        rec_s = median_seconds(per_record, args.runs, warm_up=True)

        # (b) decrypt_stream into the reused buffer: from memory, then from the package file.
        def stream_memory() -> None:
            decrypt_stream(lambda o, s: mv[o : o + s], len(ct), secret, avatar_id=avatar_id, uri=URI, kid=kid, out=out)

        mem_s = median_seconds(stream_memory, args.runs, warm_up=True)
        assert out == plain
        with Package.open(paid) as pkg:
            reader = ProtectedItemReader.open(pkg, 0, ring)
            file_s = median_seconds(lambda: reader.read_all(out), args.runs, warm_up=True)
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


# --- (d)-(f): the decrypt path of every consumer, at several sizes -----------------------------------


def build(tmp: Path, size: int, seg: int, recipient: PrivateKey) -> tuple[Path, bytes]:
    """A protected package around one `size`-byte item; returns it and the item's plaintext."""
    clear, paid = tmp / f"clear-{size}.arf", tmp / f"paid-{size}.arf"
    plain = np.random.default_rng(size).bytes(size)
    with open(clear, "wb") as f, ZipWriter(f) as w:
        w.add("arf.json", document())
        w.add(URI, plain)
    protect_package(clear, paid, "0", recipients=[recipient.public_key], seg_size=seg)
    clear.unlink()
    return paid, plain


def raw_records_to_file(paid: Path, key: ContentKey, dst: Path, batch: int = 1 << 20) -> None:
    """The baseline: read the records into one buffer, decrypt each into one buffer, write, fsync."""
    with ZipReader(paid) as r:
        start = r.data_offset(URI)
        protected = r.info(URI).size
    aead = AESGCM(key.secret())
    with open(paid, "rb", buffering=0) as src, open(dst, "wb", buffering=0) as out:
        src.seek(start)
        header = src.read(HEADER_SIZE)
        seg, prefix, length = struct.unpack(">I8sQ", header[8:])
        n = max(1, -(-length // seg))
        assert protected == HEADER_SIZE + length + n * TAG_SIZE
        aad0 = header + b"arfsec-seg-v1\x00" + AVATAR_ID.encode() + b"\x00" + URI.encode() + b"\x00" + key.kid_bytes
        per = max(1, batch // (seg + TAG_SIZE))
        inbuf, outbuf = bytearray(per * (seg + TAG_SIZE)), bytearray(per * seg)
        iv, ov = memoryview(inbuf), memoryview(outbuf)
        for first in range(0, n, per):
            last = min(n, first + per)
            plen = min(length, last * seg) - first * seg
            want = plen + (last - first) * TAG_SIZE
            if src.readinto(iv[:want]) != want:
                raise SystemExit("short read")
            pos = at = 0
            for i in range(first, last):
                p = min(seg, length - i * seg)
                aead.decrypt_into(prefix + struct.pack(">I", i), iv[pos : pos + p + TAG_SIZE],
                                  aad0 + struct.pack(">IB", i, i == n - 1), ov[at : at + p])
                pos += p + TAG_SIZE
                at += p
            out.write(ov[:plen])
        os.fsync(out.fileno())


@contextlib.contextmanager
def bytecode() -> Iterator[None]:
    """arfsec's bytecode compiled, as an install-time `compileall` leaves it (issue 15 item 1): with
    PYTHONDONTWRITEBYTECODE=1 and no `__pycache__`, every run compiles arfsec again. Only the
    `__pycache__` directories this creates are removed afterwards."""
    package = ROOT / "arfsec"
    before = {p for p in package.rglob("__pycache__")}
    compileall.compile_dir(package, quiet=1)
    try:
        yield
    finally:
        for d in set(package.rglob("__pycache__")) - before:
            shutil.rmtree(d, ignore_errors=True)


def whole_process(argv: list[str], runs: int, env: dict[str, str]) -> float:
    def once() -> None:
        subprocess.run(argv, check=True, env=env, stdout=subprocess.DEVNULL)

    return median_seconds(once, runs, warm_up=True)


def slope(sizes_mib: list[int], seconds: list[float]) -> tuple[float, float]:
    """Least-squares line through (MiB, s): (intercept s, s per MiB)."""
    mx, my = statistics.fmean(sizes_mib), statistics.fmean(seconds)
    b = sum((x - mx) * (y - my) for x, y in zip(sizes_mib, seconds, strict=True)) / sum(
        (x - mx) ** 2 for x in sizes_mib)
    return my - b * mx, b


def measure(tmp: Path, mib: int, seg: int, recipient: PrivateKey, runs: int, env: dict[str, str],
            passfile: Path) -> dict[str, float]:
    """(d) and (e) at one size."""
    size = mib * MiB
    paid, plain = build(tmp, size, seg, recipient)
    with Package.open(paid) as pkg:
        ring = KeyRing.from_document(pkg.document, recipient)
    (key,) = list(ring)
    grant = tmp / f"g-{mib}.grant"
    write_grant(grant, ring, passphrase=b"bench passphrase", avatar_id=AVATAR_ID, scrypt_n=2**10)
    row: dict[str, float] = {"mib": mib}
    argv = [str(ARF), "unprotect", str(paid), "--grant", str(grant), "-o", str(tmp / "clear.arf"),
            "--passphrase-file", str(passfile), "--json"]
    raw = functools.partial(raw_records_to_file, paid, key, tmp / "raw.bin")
    cli = functools.partial(subprocess.run, argv, check=True, env=env, stdout=subprocess.DEVNULL)
    # Each comparison is interleaved (the cases take turns, round after round) and its ratio is
    # the median of the per-round ratios: on a shared machine the load changes between rounds.
    # Every case writes a new file (what a user's `-o` names), the last one's removed untimed.

    def fresh_outputs() -> None:
        (tmp / "raw.bin").unlink(missing_ok=True)
        (tmp / "clear.arf").unlink(missing_ok=True)

    t1, r1 = interleaved({"raw_file": raw, "cli": cli}, runs, before=fresh_outputs)
    with ZipReader(tmp / "clear.arf") as r:
        if r.read(URI) != plain:
            raise SystemExit("arf unprotect wrote the wrong bytes")
    with bytecode():
        t2, r2 = interleaved({"raw_file": raw, "cli_pyc": cli,
                              "in_process": lambda: unprotect_package(paid, tmp / "clear.arf", ring)}, runs,
                              before=fresh_outputs)
    row.update(t1 | t2, raw_file=statistics.median([t1["raw_file"], t2["raw_file"]]))
    row["cli_ratio"], row["cli_pyc_ratio"] = r1["cli"], r2["cli_pyc"]
    row["in_process_ratio"] = r2["in_process"]
    fresh_outputs()
    out = bytearray(size)
    np.frombuffer(out, np.uint8)[::4096] = 1  # touched once: no first-touch faults in timings
    with Package.open(paid) as pkg:
        reader = ProtectedItemReader.open(pkg, 0, ring)
        t3, r3 = interleaved({"read_all": lambda: reader.read_all(out),
                              "open_out": lambda: open_protected_item(pkg, 0, ring, out=out),
                              "open_new": lambda: open_protected_item(pkg, 0, ring),
                              "alloc": lambda: bytearray(size)}, runs)
        if out != plain:
            raise SystemExit("open_protected_item decrypted the wrong bytes")
    row.update(t3)
    row["open_out_ratio"], row["open_new_ratio"] = r3["open_out"], r3["open_new"]
    paid.unlink()
    return row


def paths(args: argparse.Namespace, console: Console, sizes_mib: list[int]) -> None:
    recipient = PrivateKey.from_pem((ROOT / "keys_test" / "verifier-x25519.key.pem").read_bytes())
    seg = args.segment
    rows: list[dict[str, float]] = []
    t_total = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="arfsec-bench-", dir=os.environ.get("TMPDIR")) as tmp_name:
        tmp = Path(tmp_name)
        passfile = tmp / "pass"
        passfile.write_bytes(b"bench passphrase\n")
        passfile.chmod(0o600)
        env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
        startup = whole_process([str(ARF), "--version"], args.runs, env)
        with bytecode():
            startup_pyc = whole_process([str(ARF), "--version"], args.runs, env)
        for mib in sizes_mib:
            rows.append(measure(tmp, mib, seg, recipient, args.runs, env, passfile))

    table = Table(caption="ratios: arf unprotect / raw records to file (target <= 1.3), unprotect_package in-process "
                          "/ raw, open_protected_item(out=) / read_all (target <= 1.2); open (new): into a new "
                          "bytearray",
                  title=f"Decrypt paths: one protected item, {seg}-byte records; median of {args.runs} "
                        f"(whole-process start-up, `arf --version`: {startup * 1e3:.0f} ms, "
                        f"{startup_pyc * 1e3:.0f} ms with bytecode)")
    for col in ("MiB", "raw to file (d)", "arf unprotect", "ratio", "+ bytecode", "ratio", "in-process", "ratio",
                "read_all (e)", "open(out=)", "ratio", "open (new)", "bytearray(n)"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(f"{r['mib']:.0f}", f"{r['raw_file']:.3f} s", f"{r['cli']:.3f} s",
                      f"[bold]{r['cli_ratio']:.2f}[/]", f"{r['cli_pyc']:.3f} s",
                      f"[bold]{r['cli_pyc_ratio']:.2f}[/]", f"{r['in_process']:.3f} s",
                      f"{r['in_process_ratio']:.2f}", f"{r['read_all']:.3f} s", f"{r['open_out']:.3f} s",
                      f"[bold]{r['open_out_ratio']:.2f}[/]", f"{r['open_new']:.3f} s", f"{r['alloc']:.3f} s")
    console.print(table)
    growth = Table(title="Growth: milliseconds per MiB at each size (linear = the same at every size)")
    growth.add_column("case")
    for r in rows:
        growth.add_column(f"{r['mib']:.0f} MiB", justify="right")
    growth.add_column("largest / smallest", justify="right")
    for case, label in (("raw_file", "raw records to file"), ("cli", "arf unprotect"),
                        ("cli_pyc", "arf unprotect (bytecode compiled)"),
                        ("in_process", "unprotect_package (in-process)"), ("read_all", "read_all"),
                        ("open_out", "open_protected_item(out=)"), ("open_new", "open_protected_item (new)")):
        per = [r[case] / r["mib"] * 1e3 for r in rows]
        growth.add_row(label, *(f"{x:.2f}" for x in per), f"{per[-1] / per[0]:.2f}")
    console.print(growth)
    mibs = [int(r["mib"]) for r in rows]
    if len(mibs) >= 2:
        a_raw, b_raw = slope(mibs, [r["raw_file"] for r in rows])
        a_cli, b_cli = slope(mibs, [r["cli"] for r in rows])
        a_pyc, b_pyc = slope(mibs, [r["cli_pyc"] for r in rows])
        a_all, b_all = slope(mibs, [r["read_all"] for r in rows])
        a_out, b_out = slope(mibs, [r["open_out"] for r in rows])
        console.print(f"line through the sizes: raw records to file {a_raw * 1e3:.0f} ms + {b_raw * 1e3:.2f} ms/MiB; "
                      f"arf unprotect {a_cli * 1e3:.0f} ms + {b_cli * 1e3:.2f} ms/MiB (marginal ratio "
                      f"{b_cli / b_raw:.2f}); with bytecode {a_pyc * 1e3:.0f} ms + {b_pyc * 1e3:.2f} ms/MiB "
                      f"({b_pyc / b_raw:.2f}); read_all {a_all * 1e3:.0f} ms + {b_all * 1e3:.2f} ms/MiB; "
                      f"open_protected_item(out=) {a_out * 1e3:.0f} ms + {b_out * 1e3:.2f} ms/MiB (marginal ratio "
                      f"{b_out / b_all:.2f})")
    last = rows[-1]
    ok_cli, ok_open = last["cli_ratio"] <= 1.3, last["open_out_ratio"] <= 1.2
    ok_pyc = last["cli_pyc_ratio"] <= 1.3
    console.print(f"at {last['mib']:.0f} MiB: arf unprotect <= 1.3x raw records to file "
                  f"{'[green]met[/]' if ok_cli else '[red]missed[/]'} (with bytecode: "
                  f"{'[green]met[/]' if ok_pyc else '[red]missed[/]'}); open_protected_item <= 1.2x read_all "
                  f"{'[green]met[/]' if ok_open else '[red]missed[/]'}; total run "
                  f"{time.perf_counter() - t_total:.0f} s")


if __name__ == "__main__":
    main()
