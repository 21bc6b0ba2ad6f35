"""safe_extract never writes outside its destination and leaves nothing behind on failure."""

from __future__ import annotations

import io
import os
from pathlib import Path

import pytest

from arfsec.container import ZipReader, ZipWriter, safe_extract
from arfsec.errors import CorruptEntry, StrayBytes, UnsafePath, UsageError
from tests.container.craft import Member, build


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every path under root (symlinks not followed) with file contents."""
    out: dict[str, bytes | None] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath, name)
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = b"-> " + os.readlink(p).encode()
            elif p.is_file():
                out[rel] = p.read_bytes()
            else:
                out[rel] = None
    return out


def _package(entries: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    w = ZipWriter(buf, canonical=False)
    for name, data in entries.items():
        w.add(name, data)
    w.close()
    return buf.getvalue()


ENTRIES = {"arf.json": b"{}", "meshes/": b"", "meshes/body.glb": b"glb", "a/b/c.bin": b"abc"}


def test_extracts_every_entry(tmp_path):
    dest = tmp_path / "out"
    paths = safe_extract(ZipReader(_package(ENTRIES)), dest)
    assert paths == [dest / "arf.json", dest / "meshes/body.glb", dest / "a/b/c.bin"]
    assert _tree(dest) == {
        "arf.json": b"{}",
        "meshes": None,
        "meshes/body.glb": b"glb",
        "a": None,
        "a/b": None,
        "a/b/c.bin": b"abc",
    }
    assert (dest / "arf.json").stat().st_mode & 0o7000 == 0  # no setuid from the archive


def test_extracts_into_an_existing_directory_tree(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "keep.txt").write_bytes(b"mine")
    safe_extract(ZipReader(_package(ENTRIES)), tmp_path)
    assert (tmp_path / "meshes/body.glb").read_bytes() == b"glb"
    assert (tmp_path / "keep.txt").read_bytes() == b"mine"


def test_symlinked_directory_in_dest_is_refused_before_writing(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    dest = tmp_path / "dest"
    dest.mkdir()
    (dest / "meshes").symlink_to(outside)
    before = _tree(tmp_path)
    with pytest.raises(UnsafePath, match="symbolic link"):
        safe_extract(ZipReader(_package(ENTRIES)), dest)
    assert _tree(tmp_path) == before  # arf.json (first entry) was not written either
    assert list(outside.iterdir()) == []


def test_symlinked_file_in_dest_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"precious")
    dest = tmp_path / "dest"
    dest.mkdir()
    (dest / "arf.json").symlink_to(victim)
    with pytest.raises(UnsafePath):
        safe_extract(ZipReader(_package(ENTRIES)), dest)
    assert victim.read_bytes() == b"precious"


def test_symlink_planted_after_the_precheck_is_not_followed(tmp_path, monkeypatch):
    # Race: the attacker swaps in a symlink between the pre-check and the write.
    outside = tmp_path / "outside"
    outside.mkdir()
    dest = tmp_path / "dest"
    dest.mkdir()
    reader = ZipReader(_package({"arf.json": b"{}", "a/b/c.bin": b"abc"}))
    real_open = reader.open

    def planting_open(name):
        if name == "arf.json":
            (dest / "a").symlink_to(outside)
        return real_open(name)

    monkeypatch.setattr(reader, "open", planting_open)
    with pytest.raises(UnsafePath):
        safe_extract(reader, dest)
    assert list(outside.iterdir()) == []
    assert not (dest / "arf.json").exists()


def test_existing_file_is_not_overwritten(tmp_path):
    (tmp_path / "arf.json").write_bytes(b"old")
    with pytest.raises(UsageError, match="already exists"):
        safe_extract(ZipReader(_package(ENTRIES)), tmp_path)
    assert _tree(tmp_path) == {"arf.json": b"old"}


def test_file_in_the_way_of_a_directory_is_refused(tmp_path):
    (tmp_path / "meshes").write_bytes(b"not a dir")
    with pytest.raises(UsageError, match="not a directory"):
        safe_extract(ZipReader(_package(ENTRIES)), tmp_path)
    assert _tree(tmp_path) == {"meshes": b"not a dir"}


def test_corrupt_entry_midway_rolls_back_everything(tmp_path):
    data = build(
        [
            Member("arf.json", b"{}"),
            Member("deep/dir/ok.bin", b"ok"),
            Member("deep/bad.bin", b"12345", crc=99),
        ]
    )
    dest = tmp_path / "new" / "dest"
    with pytest.raises(CorruptEntry):
        safe_extract(ZipReader(data), dest)
    assert _tree(tmp_path) == {}  # even the created destination directories are gone


def test_rollback_keeps_what_was_there(tmp_path):
    (tmp_path / "deep").mkdir()
    (tmp_path / "deep" / "mine.txt").write_bytes(b"mine")
    data = build([Member("deep/ok.bin", b"ok"), Member("deep/x/bad.bin", b"1", crc=1)])
    with pytest.raises(CorruptEntry):
        safe_extract(ZipReader(data), tmp_path)
    assert _tree(tmp_path) == {"deep": None, "deep/mine.txt": b"mine"}


def test_layout_is_verified_before_anything_is_written(tmp_path):
    data = build([Member("a.bin", b"1", after=b"HIDDEN"), Member("b.bin", b"2")])
    with pytest.raises(StrayBytes):
        safe_extract(ZipReader(data), tmp_path)
    assert _tree(tmp_path) == {}


def test_os_error_midway_rolls_back(tmp_path, monkeypatch):
    reader = ZipReader(_package(ENTRIES))
    calls = {"n": 0}
    real_rename = os.rename

    def failing_rename(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(28, "No space left on device")
        return real_rename(*args, **kwargs)

    monkeypatch.setattr(os, "rename", failing_rename)
    with pytest.raises(OSError, match="No space"):
        safe_extract(reader, tmp_path / "out")
    assert _tree(tmp_path) == {}


def test_destination_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_bytes(b"")
    with pytest.raises(UsageError):
        safe_extract(ZipReader(_package(ENTRIES)), tmp_path / "f")
