"""ZipWriter: canonical layout, determinism, validation, ZIP64, and write_package atomicity."""

from __future__ import annotations

import io
import json
import os
import random
import time
import zipfile
from pathlib import Path

import pytest

from arfsec.container import ZipReader, ZipWriter, canonical_order, write_package
from arfsec.container import writer as writer_module
from arfsec.errors import LimitExceeded, NameCollision, UnsafePath, UsageError
from arfsec.limits import DEFAULT_LIMITS, MiB


def _write(entries: dict[str, object], **kwargs) -> bytes:
    buf = io.BytesIO()
    w = ZipWriter(buf, **kwargs)
    for name in canonical_order(entries):
        w.add(name, entries[name])  # type: ignore[arg-type]
    w.close()
    return buf.getvalue()


ENTRIES: dict[str, bytes] = {
    "meshes/body.glb": os.urandom(5000),
    "arf.json": b'{"preamble": {"signature": "ARF", "version": "1.0"}}',
    "animations/index.json": b"[]",
    "data/weights.bin": b"\x01\x02" * 1000,
    "META-INF/arfsec/manifest.json": b'{"entries": []}' * 10,
}


# ---------------------------------------------------------------- canonical order


def test_canonical_order_puts_arf_json_first_then_utf8_bytes():
    names = ["b", "arf.json", "a/b", "a-b", "B", "a.json", "\u00e9", "z", "META-INF/x"]
    assert canonical_order(names) == ["arf.json", "B", "META-INF/x", "a-b", "a.json", "a/b", "b", "z", "\u00e9"]


def test_canonical_order_is_by_utf8_bytes_not_utf16():
    # U+FF5E sorts before U+1F600 in UTF-8 (and code points) but after it in UTF-16.
    assert canonical_order(["\U0001f600", "\uff5e"]) == ["\uff5e", "\U0001f600"]


def test_writer_refuses_out_of_order_add():
    w = ZipWriter(io.BytesIO())
    w.add("arf.json", b"{}")
    w.add("b.bin", b"")
    with pytest.raises(ValueError, match="canonical"):
        w.add("a.bin", b"")


def test_writer_non_canonical_mode_keeps_call_order():
    buf = io.BytesIO()
    w = ZipWriter(buf, canonical=False)
    w.add("b.bin", b"2")
    w.add("a.bin", b"1")
    w.close()
    assert ZipReader(buf.getvalue()).names() == ["b.bin", "a.bin"]


# ---------------------------------------------------------------- round trip and layout


def test_round_trip_and_canonical_layout():
    data = _write(ENTRIES)
    with ZipReader(data) as zr:
        zr.verify()
        assert zr.names() == canonical_order(ENTRIES)
        assert zr.names()[0] == "arf.json"
        for name, content in ENTRIES.items():
            assert zr.read(name) == content
            info = zr.info(name)
            assert info.method == (8 if name.endswith(".json") else 0)
            assert info.flags == 0x0800


def test_header_fields_are_fixed():
    data = _write(ENTRIES)
    zf = zipfile.ZipFile(io.BytesIO(data))
    for info in zf.infolist():
        assert info.date_time == (1980, 1, 1, 0, 0, 0)
        assert info.create_system == 3
        assert info.create_version == 20
        assert info.extract_version == 20
        assert info.external_attr == 0o100644 << 16
        assert info.flag_bits == 0x0800
        assert info.extra == b""
        assert info.comment == b""
    assert zf.comment == b""


def test_directory_entries():
    buf = io.BytesIO()
    w = ZipWriter(buf)
    w.add("d/", b"")
    w.add("d/x", b"1")
    w.close()
    zf = zipfile.ZipFile(io.BytesIO(buf.getvalue()))
    assert zf.getinfo("d/").external_attr == (0o40755 << 16) | 0x10
    assert ZipReader(buf.getvalue()).info("d/").is_dir


def test_identical_input_gives_identical_bytes():
    assert _write(ENTRIES) == _write(dict(reversed(list(ENTRIES.items()))))


def test_bytes_path_and_stream_sources_give_identical_bytes(tmp_path):
    paths = {}
    for name, content in ENTRIES.items():
        p = tmp_path / name.replace("/", "_")
        p.write_bytes(content)
        paths[name] = p
    streams = {name: io.BytesIO(content) for name, content in ENTRIES.items()}
    assert _write(ENTRIES) == _write(paths) == _write(streams)


class _Pipe(io.RawIOBase):
    def __init__(self, data: bytes) -> None:
        self._src = io.BytesIO(data)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def readinto(self, b) -> int:  # type: ignore[no-untyped-def]
        chunk = self._src.read(min(len(b), 4096))
        b[: len(chunk)] = chunk
        return len(chunk)


def test_unseekable_stream_sources_give_identical_bytes():
    pipes = {name: io.BufferedReader(_Pipe(c)) for name, c in ENTRIES.items()}
    assert _write(pipes) == _write(ENTRIES)


def test_large_streamed_entries_round_trip_past_the_spool_size(monkeypatch):
    monkeypatch.setattr(writer_module, "_SPOOL_IN_MEMORY", 64 * 1024)  # spill to disk
    big = os.urandom(1 * MiB) * 3
    rng = random.Random(7)
    big_json = json.dumps([rng.random() for _ in range(100_000)]).encode()
    assert len(big_json) > 1 * MiB
    pipe = io.BufferedReader(_Pipe(big))
    data = _write({"a.bin": pipe, "b.json": io.BytesIO(big_json), "c.bin": io.BytesIO(big)})
    with ZipReader(data) as zr:
        assert zr.read("a.bin") == big
        assert zr.read("b.json") == big_json
        assert zr.read("c.bin") == big
        assert zr.info("b.json").method == 8


def test_compress_override():
    buf = io.BytesIO()
    w = ZipWriter(buf)
    w.add("a.bin", b"x" * 1000, compress=True)
    w.add("b.json", b"[]", compress=False)
    w.close()
    zr = ZipReader(buf.getvalue())
    assert zr.info("a.bin").method == 8
    assert zr.info("b.json").method == 0


def test_default_compression_falls_back_to_stored_for_a_ratio_bomb():
    zeros = b"\0" * (2 * MiB)  # deflates 1000:1, over max_compression_ratio
    data = _write({"arf.json": zeros, "z.json": io.BytesIO(zeros)})
    with ZipReader(data) as zr:  # our reader accepts what our writer made
        assert zr.info("arf.json").method == 0
        assert zr.info("z.json").method == 0
        assert zr.read("z.json") == zeros


def test_explicit_compression_of_a_ratio_bomb_is_refused():
    w = ZipWriter(io.BytesIO())
    with pytest.raises(LimitExceeded, match="max_compression_ratio"):
        w.add("a.bin", b"\0" * (2 * MiB), compress=True)


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize("name", ["../x", "/abs", "a\\b", "C:x", "a//b", "a\x00", "", "./a"])
def test_unsafe_names_are_refused(name):
    with pytest.raises(UnsafePath):
        ZipWriter(io.BytesIO()).add(name, b"1")


def test_directory_name_with_data_is_refused():
    with pytest.raises(UnsafePath, match="directory"):
        ZipWriter(io.BytesIO()).add("d/", b"data")


@pytest.mark.parametrize(("a", "b"), [("a", "a"), ("Tex.png", "tex.png"), ("a", "a/b")])
def test_colliding_names_are_refused(a, b):
    w = ZipWriter(io.BytesIO(), canonical=False)
    w.add(a, b"1")
    with pytest.raises(NameCollision):
        w.add(b, b"2")


def test_refused_entry_leaves_the_writer_usable():
    buf = io.BytesIO()
    w = ZipWriter(buf, limits=DEFAULT_LIMITS.with_(max_entry_size=10))
    with pytest.raises(LimitExceeded):
        w.add("big.bin", b"x" * 11)
    w.add("big.bin", b"x" * 10)  # not registered by the failed attempt
    w.close()
    assert ZipReader(buf.getvalue()).read("big.bin") == b"x" * 10


def test_str_data_is_refused_as_ambiguous():
    with pytest.raises(TypeError, match="Path"):
        ZipWriter(io.BytesIO()).add("a.txt", "hello")  # type: ignore[arg-type]


def test_entry_count_limit():
    w = ZipWriter(io.BytesIO(), limits=DEFAULT_LIMITS.with_(max_entries=2))
    w.add("a", b"")
    w.add("b", b"")
    with pytest.raises(LimitExceeded, match="max_entries"):
        w.add("c", b"")


def test_total_size_limit_on_a_stream():
    w = ZipWriter(io.BytesIO(), limits=DEFAULT_LIMITS.with_(max_total_size=100))
    w.add("a", b"x" * 60)
    with pytest.raises(LimitExceeded, match="max_total_size"):
        w.add("b", io.BytesIO(b"x" * 60))


class _Changing(io.BytesIO):
    """A seekable source whose content changes between the measuring and the copying pass."""

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self.passes = 0

    def seek(self, pos: int, whence: int = 0) -> int:
        self.passes += 1
        if self.passes == 1:  # rewinding for the copy
            with self.getbuffer() as view:
                view[0] ^= 0xFF
        return super().seek(pos, whence)


def test_source_changing_during_write_breaks_the_writer():
    w = ZipWriter(io.BytesIO())
    with pytest.raises(UsageError, match="changed"):
        w.add("a.bin", _Changing(b"abcdef" * 100))
    with pytest.raises(ValueError, match="broken"):
        w.add("b.bin", b"")
    with pytest.raises(ValueError, match="broken"):
        w.close()


def test_exception_in_with_block_writes_no_central_directory():
    buf = io.BytesIO()
    with pytest.raises(RuntimeError), ZipWriter(buf) as w:
        w.add("a", b"1")
        raise RuntimeError("boom")
    assert b"PK\x05\x06" not in buf.getvalue()


def test_closed_writer_refuses_more_entries():
    w = ZipWriter(io.BytesIO())
    w.close()
    w.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        w.add("a", b"")


# ---------------------------------------------------------------- ZIP64


def test_zip64_sizes_and_offsets_with_a_lowered_threshold(monkeypatch):
    # The code paths for 4 GiB, exercised at 100 bytes: same records, tiny archive.
    monkeypatch.setattr(writer_module, "_ZIP64_LIMIT", 100)
    entries = {"arf.json": b"{}", "big.bin": os.urandom(300), "c.bin": b"c" * 50}
    data = _write(entries)
    with ZipReader(data) as zr:
        assert zr.is_zip64
        zr.verify()
        for name, content in entries.items():
            assert zr.read(name) == content
    zf = zipfile.ZipFile(io.BytesIO(data))
    assert zf.testzip() is None
    assert zf.getinfo("big.bin").extract_version == 45


def _many_entries_archive(n: int) -> bytes:
    buf = io.BytesIO()
    w = ZipWriter(buf)
    for i in range(n):
        w.add(f"e/{i:06d}", b"")
    w.close()
    return buf.getvalue()


@pytest.mark.slow
def test_zip64_more_than_65535_entries():
    start = time.perf_counter()
    data = _many_entries_archive(70_000)
    write_s = time.perf_counter() - start
    assert b"PK\x06\x06" in data[-200:] and b"PK\x06\x07" in data[-200:]
    start = time.perf_counter()
    with ZipReader(data) as zr:
        open_s = time.perf_counter() - start
        assert len(zr) == 70_000
        assert zr.is_zip64
        assert zr.read("e/069999") == b""
        zr.verify_layout()
    assert len(zipfile.ZipFile(io.BytesIO(data)).namelist()) == 70_000
    assert write_s < 10 and open_s < 5, (write_s, open_s)


def test_zip64_entry_count_with_a_lowered_threshold(monkeypatch):
    monkeypatch.setattr(writer_module, "_ZIP64_COUNT_LIMIT", 10)
    data = _many_entries_archive(12)
    with ZipReader(data) as zr:
        assert zr.is_zip64 and len(zr) == 12
        zr.verify_layout()
    assert len(zipfile.ZipFile(io.BytesIO(data)).namelist()) == 12


# ---------------------------------------------------------------- write_package


def test_write_package_round_trip(tmp_path):
    target = tmp_path / "avatar.arf"
    (tmp_path / "body.glb").write_bytes(ENTRIES["meshes/body.glb"])
    entries: dict[str, bytes | Path] = dict(ENTRIES)
    entries["meshes/body.glb"] = tmp_path / "body.glb"
    write_package(target, entries)
    assert target.read_bytes() == _write(ENTRIES)
    assert (target.stat().st_mode & 0o777) == 0o644 & ~_umask()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_write_package_failure_leaves_previous_file_untouched(tmp_path):
    target = tmp_path / "avatar.arf"
    write_package(target, {"arf.json": b"{}"})
    before = target.read_bytes()
    with pytest.raises(UnsafePath):
        write_package(target, {"arf.json": b"{}", "a.bin": b"1", "../evil": b"x"})
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["avatar.arf"]


def test_write_package_compress_overrides(tmp_path):
    target = tmp_path / "p.arf"
    write_package(target, {"arf.json": b"{}", "a.bin": b"a" * 100}, compress={"a.bin": True})
    assert ZipReader(target).info("a.bin").method == 8


# ---------------------------------------------------------------- add_streamed: written once, CRC patched


def _streamed(entries: dict[str, bytes], chunk: int = 777, **kwargs) -> bytes:
    buf = io.BytesIO()
    w = ZipWriter(buf, **kwargs)
    for name in canonical_order(entries):
        data = entries[name]
        if name.endswith(".json"):
            w.add(name, data)
            continue

        def produce(write, data=data):
            scratch = bytearray(chunk)  # one reused buffer, as the decrypt path hands it over
            for at in range(0, len(data), chunk):
                part = data[at : at + chunk]
                scratch[: len(part)] = part
                write(memoryview(scratch)[: len(part)])

        w.add_streamed(name, len(data), produce)
    w.close()
    return buf.getvalue()


def test_streamed_entries_are_the_bytes_add_writes():
    binaries = {n: d for n, d in ENTRIES.items()} | {"data/empty.bin": b""}
    assert _streamed(binaries) == _write(binaries)
    with ZipReader(io.BytesIO(_streamed(binaries))) as r:
        r.verify_layout()
        for name, data in binaries.items():
            assert r.read(name) == data  # CRC-32 checked by the reader


def test_streamed_entries_with_zip64_headers(monkeypatch):
    monkeypatch.setattr(writer_module, "_ZIP64_LIMIT", 1000)
    entries = {"arf.json": b"{}", "a.bin": os.urandom(3000), "b.bin": os.urandom(500)}
    assert _streamed(entries) == _write(entries)


@pytest.mark.parametrize("made", [99, 101])
def test_streamed_entry_of_the_wrong_length_breaks_the_writer(made):
    w = ZipWriter(io.BytesIO())
    with pytest.raises(UsageError, match="declared"):
        w.add_streamed("a.bin", 100, lambda write: write(b"x" * made))
    with pytest.raises(ValueError, match="broken"):
        w.add("b.bin", b"")


def test_streamed_entry_failure_breaks_the_writer():
    w = ZipWriter(io.BytesIO())

    def produce(write):
        write(b"half")
        raise OSError("no space left")

    with pytest.raises(OSError, match="no space"):
        w.add_streamed("a.bin", 8, produce)
    with pytest.raises(ValueError, match="broken"):
        w.close()


def test_streamed_entry_needs_a_seekable_output_and_a_file_name():
    class WriteOnly(io.RawIOBase):
        def writable(self):
            return True

        def write(self, b):
            return len(b)

    with pytest.raises(ValueError, match="seekable"):
        ZipWriter(WriteOnly()).add_streamed("a.bin", 1, lambda write: write(b"x"))
    w = ZipWriter(io.BytesIO())
    with pytest.raises(UnsafePath):
        w.add_streamed("dir/", 0, lambda write: None)
    with pytest.raises(LimitExceeded):
        ZipWriter(io.BytesIO(), limits=DEFAULT_LIMITS.with_(max_entry_size=10)
                  ).add_streamed("a.bin", 11, lambda write: write(b"x" * 11))
