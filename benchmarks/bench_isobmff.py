"""Partial access to the ISOBMFF form (issue 17), in one run, through a file that counts what is read:

1. one LOD's items from a `--size-mib` package (the sample avatar plus 64 MiB random items):
   open + read the LOD's items, bytes read against (those items' bytes + the `meta` box); the
   target is <= 1.2;
2. a named sequence of a `--minutes`-long 60 Hz track (the sample's face units repeated, one
   AAU per sample, a 10 s sequence in the middle): open + sample tables + that sequence's
   samples, bytes read against (the `meta` and `moov` boxes + the sequence's samples), and the time against
   the baseline of the zip form (read the whole stream, decode it, keep the sequence's units);
3. verifying a signed `--verify-mib` package in the ISOBMFF form against the zip form;
4. recording (decision I18) the `--minutes` track as it would arrive live, one unit per call,
   a fragment per second (60 samples), fsynced, against the baseline of the same run: the
   same units appended to a file with a write and an fsync per 60 units (what any durable
   recorder must do); and the recording then played back as an entry.

    .venv/bin/python benchmarks/bench_isobmff.py [--size-mib 1024] [--minutes 60] [--runs 5]
"""

from __future__ import annotations

import argparse
import os
import shutil
import struct
import tempfile
from pathlib import Path

from _counting import CountingRaw  # benchmarks run as scripts from this directory
from _timing import interleaved, median_seconds, split_units

from arfsec import IsobmffReader, Package, TrackRecorder, convert_package
from arfsec.container import ZipReader, ZipWriter, canonical_order
from arfsec.limits import MiB
from arfsec.sample.build import SampleOptions, generate_sample
from arfsec.security import PrivateKey, TrustPolicy, sign_package, verify_package
from arfsec.stream import decode_stream
from arfsec.stream.codec import encode_unit
from arfsec.stream.units import ConfigUnit
from arfsec.tracks import add_track

BLOCK = 64 * MiB
RATE = 60


def _big_package(sample: Path, out: Path, size_mib: int) -> None:
    block = bytearray(os.urandom(BLOCK))
    with ZipReader(sample) as r, out.open("wb") as f:
        remaining = size_mib * MiB - sample.stat().st_size
        blobs = [f"data/pad{i:03d}.bin" for i in range(max(0, -(-remaining // BLOCK)))]
        w = ZipWriter(f)
        for n in canonical_order([*r.names(), *blobs]):
            if n in blobs:
                block[:8] = blobs.index(n).to_bytes(8, "little")
                w.add(n, bytes(block), compress=False)
            else:
                w.add(n, r.read(n), compress=False)
        w.close()


def _long_track(sample: Path, minutes: int) -> tuple[bytes, int, int]:
    """(stream, first tick, last tick of the middle 10 s): the face track's units cycled at 60 Hz."""
    with ZipReader(sample) as r:
        face = r.read("animations/face.aau")
    units = decode_stream(face).units
    raw, pos = [], 0
    while pos < len(face):
        length = int.from_bytes(face[pos + 1:pos + 5], "big")
        raw.append(bytearray(face[pos:pos + 5 + length]))
        pos += 5 + length
    config = units[0]
    assert isinstance(config, ConfigUnit)
    head = encode_unit(ConfigUnit(timestamp=0, profile=config.profile, timescale=float(RATE)))
    body = raw[1:]
    n = minutes * 60 * RATE
    parts = [head]
    for i in range(n):
        u = body[i % len(body)]
        struct.pack_into(">I", u, 5, i)
        parts.append(bytes(u))
    mid = n // 2
    return b"".join(parts), mid, mid + 10 * RATE - 1


def _top_level(path: Path) -> dict[str, int]:
    """Top-level box type -> size, from the 8-byte headers (the files here use no largesize)."""
    out, pos, size = {}, 0, path.stat().st_size
    with path.open("rb") as f:
        while pos < size:
            f.seek(pos)
            n, kind = struct.unpack(">I4s", f.read(8))
            out[kind.decode()] = n
            pos += n
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size-mib", type=int, default=1024)
    ap.add_argument("--minutes", type=int, default=60)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--verify-mib", type=int, default=256, help="size of the signed package of case 3")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="arfsec-bench-") as d:
        tmp = Path(d)
        sample = tmp / "sample.arf"
        generate_sample(sample, SampleOptions(vertices=3000, seed=1, animation=True))

        # 1. one LOD's items out of a big package
        big, big_mp4 = tmp / "big.arf", tmp / "big.mp4"
        _big_package(sample, big, args.size_mib)
        convert_package(big, big_mp4)
        big.unlink()
        with Package.open(big_mp4) as pkg:
            sel = pkg.index.select(None, None)
            names = sorted({i.uri for i in pkg.index.lod_data_items(sel)})
            wanted = sum(pkg.reader.info(n).size for n in names)
            assert isinstance(pkg.reader, IsobmffReader)
            meta = pkg.reader.meta_range[1]

        def one_lod() -> int:
            f = CountingRaw(big_mp4)
            with IsobmffReader(f) as r:
                for n in names:
                    r.read(n)
            f.close()
            return f.bytes_read

        got = one_lod()
        ms = median_seconds(one_lod, args.runs) * 1e3
        ratio = got / (wanted + meta)
        print(f"1. {big_mp4.stat().st_size / MiB:,.0f} MiB ISOBMFF package, LOD {sel.lod.name!r}: {len(names)} items "
              f"({wanted:,} B) + meta ({meta:,} B); read {got:,} B = {ratio:.3f}x items + meta "
              f"({'ok' if ratio <= 1.2 else 'MISSED'}, target <= 1.2) in {ms:.1f} ms (median of {args.runs})")
        big_mp4.unlink()

        # 2. a named sequence of a long track
        pkg_path, mp4 = tmp / "long.arf", tmp / "long.mp4"
        shutil.copyfile(sample, pkg_path)
        stream, first, last = _long_track(sample, args.minutes)
        add_track(pkg_path, "hour", stream, sequences=[("middle", first, last)])
        convert_package(pkg_path, mp4)
        item = "animations/hour.aau"
        with IsobmffReader(mp4) as r:
            t = r.track(item)
            start, count = t.sequences["middle"]
            seq_bytes = sum(t.sizes[start:start + count])
        boxes = _top_level(mp4)
        moov, meta = boxes["moov"], boxes["meta"]

        def from_groups() -> int:
            f = CountingRaw(mp4)
            with IsobmffReader(f) as r:
                got = list(r.read_samples(item, "middle"))
            f.close()
            assert len(got) == count
            return f.bytes_read

        def from_zip() -> None:
            with ZipReader(pkg_path) as z:
                units = decode_stream(z.read(item)).units
            assert sum(1 for u in units[1:] if first <= u.timestamp <= last) == count

        read = from_groups()
        seek_ms = median_seconds(from_groups, args.runs) * 1e3
        zip_ms = median_seconds(from_zip, max(1, args.runs // 2)) * 1e3
        print(f"2. {args.minutes} min track at {RATE} Hz ({t.sample_count:,} samples, {len(stream) / MiB:.1f} MiB), "
              f"sequence of {count} samples ({seq_bytes:,} B), meta {meta:,} B, moov {moov:,} B: read {read:,} B "
              f"= {read / (meta + moov + seq_bytes):.3f}x meta + moov + sequence; {seek_ms:.1f} ms against "
              f"{zip_ms:.1f} ms to "
              f"decode the whole stream from the zip form ({zip_ms / seek_ms:.1f}x faster; medians)")
        # 3. verifying the ISOBMFF form (format decision I14) against the zip form
        signed_zip, signed_mp4 = tmp / "signed.arf", tmp / "signed.mp4"
        key = PrivateKey.generate("ed25519")
        _big_package(sample, signed_zip, args.verify_mib)
        sign_package(signed_zip, key, name="bench/avatar", version="1.0.0")
        convert_package(signed_zip, signed_mp4)
        policy = TrustPolicy([key.public_key])
        t_zip = median_seconds(lambda: verify_package(signed_zip, policy=policy), args.runs)
        t_mp4 = median_seconds(lambda: verify_package(signed_mp4, policy=policy), args.runs)
        print(f"3. verify a signed {signed_zip.stat().st_size / MiB:,.0f} MiB package: zip form {t_zip:.2f} s, "
              f"ISOBMFF form {t_mp4:.2f} s ({t_mp4 / t_zip:.1f}x the zip form: its zip form rebuilt, its ISOBMFF form "
              "generated again and compared, then the zip steps)")
        # 4. recording a live stream (format decision I18) against appending it to a file
        units = split_units(stream)

        def baseline() -> None:
            out = tmp / "append.aau"
            with open(out, "wb") as f:
                batch = []
                for i, u in enumerate(units):
                    batch.append(u)
                    if i % RATE == 0:
                        f.write(b"".join(batch))
                        f.flush()
                        os.fsync(f.fileno())
                        batch.clear()
                f.write(b"".join(batch))
            out.unlink()

        def record() -> None:
            out = tmp / "rec.mp4"
            with TrackRecorder(sample, out, "live", flush_every=RATE) as rec:
                for u in units:
                    rec.append(u)
            out.unlink()

        times, ratios = interleaved({"append": baseline, "record": record}, max(1, args.runs // 2))
        t_base, t_rec = times["append"], times["record"]
        print(f"4. record {len(units) - 1:,} units ({len(stream) / MiB:.1f} MiB) one by one, a fragment per "
              f"{RATE} samples, fsynced: {t_rec:.2f} s ({(len(units) - 1) / t_rec:,.0f} units/s, "
              f"{ratios['record']:.2f}x appending them to a file with the same fsyncs: {t_base:.2f} s)")
    print("(machine shared with other jobs: compare ratios, not absolute times)")


if __name__ == "__main__":
    main()
