
"""Partial access: opening reads only the end records and the central directory, and reading
one entry reads only that entry (PERF.md section 6, target 6: bytes read <= 1.2 x (member + CD))."""

from __future__ import annotations

import io
import os
import random

import pytest

from arfsec.container import ZipReader, ZipWriter
from arfsec.errors import CorruptEntry
from arfsec.limits import MiB
from tests.conftest import CountingFile

N_ENTRIES = 8
CONSTANT = 512  # end records (22 + 20 + 56) plus one local header, generously


def _package() -> tuple[bytes, dict[str, bytes]]:
    rng = random.Random(1234)
    entries = {f"data/item{i:02d}.bin": rng.randbytes(1 * MiB) for i in range(N_ENTRIES)}
    entries["arf.json"] = b'{"data": []}'
    buf = io.BytesIO()
    w = ZipWriter(buf)
    for name in sorted(entries, key=lambda n: (n != "arf.json", n.encode())):
        w.add(name, entries[name])
    w.close()
    return buf.getvalue(), entries


def test_reading_one_entry_reads_little_more_than_that_entry():
    data, entries = _package()
    f = CountingFile(data)
    with ZipReader(f) as zr:
        _, cd_size = zr.central_directory
        name = "data/item05.bin"
        assert zr.read(name) == entries[name]
    budget = 1.2 * (len(entries[name]) + cd_size + CONSTANT)
    assert f.bytes_read < budget, (f.bytes_read, budget)
    assert f.bytes_read < len(data) / 4
    assert not f.closed  # the caller's file stays open


def test_opening_reads_only_end_records_and_central_directory():
    data, _ = _package()
    f = CountingFile(data)
    zr = ZipReader(f)
    _, cd_size = zr.central_directory
    assert f.bytes_read <= cd_size + 42
    assert f.reads <= 3


def test_read_range_reads_only_the_range_and_the_local_header():
    data, entries = _package()
    f = CountingFile(data)
    zr = ZipReader(f)
    after_open = f.bytes_read
    name = "data/item03.bin"
    assert zr.read_range(name, 1000, 1100) == entries[name][1000:1100]
    assert f.bytes_read - after_open <= 100 + 30 + len(name)


def test_streaming_an_entry_reads_it_once():
    data, entries = _package()
    f = CountingFile(data)
    zr = ZipReader(f)
    after_open = f.bytes_read
    with zr.open("data/item07.bin") as stream:
        chunks = iter(lambda: stream.read(100_000), b"")
        assert b"".join(chunks) == entries["data/item07.bin"]
    assert f.bytes_read - after_open < 1 * MiB + CONSTANT


def test_interleaved_streams_share_one_file():
    data, entries = _package()
    zr = ZipReader(data)
    a = zr.open("data/item00.bin")
    b = zr.open("data/item01.bin")
    parts_a, parts_b = [], []
    while True:
        x, y = a.read(300_000), b.read(300_000)
        if not x and not y:
            break
        parts_a.append(x)
        parts_b.append(y)
        zr.read("arf.json")  # moves the shared file position in between
    assert b"".join(parts_a) == entries["data/item00.bin"]
    assert b"".join(parts_b) == entries["data/item01.bin"]


def test_path_source_is_opened_and_closed_by_the_reader(tmp_path):
    data, entries = _package()
    path = tmp_path / "p.arf"
    path.write_bytes(data)
    with ZipReader(path) as zr:
        assert zr.read("arf.json") == entries["arf.json"]
        fp = zr._fp
    assert fp.closed
    with ZipReader(os.fspath(path)) as zr:
        assert len(zr) == N_ENTRIES + 1


def test_bytes_like_sources():
    data, entries = _package()
    for source in (bytearray(data), memoryview(data)):
        assert ZipReader(source).read("arf.json") == entries["arf.json"]


def test_verify_layout_reads_only_local_headers():
    data, entries = _package()
    f = CountingFile(data)
    zr = ZipReader(f)
    after_open = f.bytes_read
    zr.verify_layout()
    headers = sum(30 + len(name.encode()) for name in entries)
    assert f.bytes_read - after_open == headers


class ShortReads(CountingFile):
    """Returns at most 1000 bytes per read, like a socket-backed Range file may."""

    def read(self, n: int = -1) -> bytes:
        return super().read(1000 if n < 0 else min(n, 1000))


def test_short_reads_are_retried():
    data, entries = _package()
    with ZipReader(ShortReads(data)) as zr:
        zr.verify()
        assert zr.read("data/item02.bin") == entries["data/item02.bin"]
        assert zr.read_range("data/item02.bin", 5, 5000) == entries["data/item02.bin"][5:5000]


def test_read_range_into_fills_a_reused_buffer_with_the_same_bytes(tmp_path) -> None:
    from arfsec.container import write_package

    data = bytes(range(256)) * 64
    path = tmp_path / "p.arf"
    write_package(path, {"arf.json": b"{}", "data/x.bin": data})
    with ZipReader(path) as r:
        scratch = bytearray(1000)
        r.read_range_into("data/x.bin", 300, scratch)
        assert bytes(scratch) == r.read_range("data/x.bin", 300, 1300) == data[300:1300]
        with pytest.raises(ValueError, match="not inside"):
            r.read_range_into("data/x.bin", len(data) - 10, bytearray(11))


def test_iter_data_into_reuses_one_buffer_and_still_checks_crc(tmp_path) -> None:
    from arfsec.container import write_package

    data = bytes(range(251)) * 411  # not a multiple of the buffer
    path = tmp_path / "p.arf"
    write_package(path, {"arf.json": b'{"a": 1}', "data/x.bin": data})
    with ZipReader(path) as r:
        buf = bytearray(4096)
        chunks = [bytes(c) for c in r.iter_data_into("data/x.bin", buf)]
        assert b"".join(chunks) == data and {len(c) for c in chunks[:-1]} == {4096}
        views = list(r.iter_data_into("data/x.bin", buf))
        assert all(isinstance(v, memoryview) and v.obj is buf for v in views)
        # DEFLATE entries cannot be read in place: fresh chunks, same checks
        assert b"".join(r.iter_data_into("arf.json", buf)) == b'{"a": 1}'
        offset = r.data_offset("data/x.bin")
    raw = bytearray(path.read_bytes())
    raw[offset + 5000] ^= 0x01
    with ZipReader(bytes(raw)) as r, pytest.raises(CorruptEntry, match="CRC-32"):
        for _ in r.iter_data_into("data/x.bin", bytearray(4096)):
            pass
