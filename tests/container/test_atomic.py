"""atomic_write: all or nothing (SECURITY.md section 0, rule 7)."""

from __future__ import annotations

import os

import pytest

from arfsec._internal import atomic
from arfsec._internal.atomic import atomic_write


def test_writes_and_replaces(tmp_path):
    target = tmp_path / "f.bin"
    target.write_bytes(b"old")
    with atomic_write(target) as f:
        f.write(b"new")
        assert target.read_bytes() == b"old"  # invisible until the block ends
    assert target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_exception_leaves_target_untouched_and_no_temp(tmp_path):
    target = tmp_path / "f.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_write(target) as f:
        f.write(b"partial")
        raise RuntimeError("crash")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_new_file_is_not_created_on_failure(tmp_path):
    with pytest.raises(KeyboardInterrupt), atomic_write(tmp_path / "new.bin") as f:
        f.write(b"x")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_failed_replace_removes_the_temp_file(tmp_path, monkeypatch):
    target = tmp_path / "f.bin"
    target.write_bytes(b"old")

    def boom(self, other):
        raise OSError("replace failed")

    monkeypatch.setattr(type(target), "replace", boom)
    with pytest.raises(OSError, match="replace failed"), atomic_write(target) as f:
        f.write(b"new")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_failed_fsync_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "f.bin"
    target.write_bytes(b"old")

    def boom(fd):
        raise OSError("EIO")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="EIO"), atomic_write(target) as f:
        f.write(b"new")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_file_and_directory_are_fsynced(tmp_path, monkeypatch):
    synced: list[str] = []
    real = os.fsync

    def record(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(os, "fsync", record)
    with atomic_write(tmp_path / "f.bin") as f:
        f.write(b"x")
    assert len(synced) == 2
    assert synced[1] == str(tmp_path)


def test_default_mode_is_private_and_mode_is_settable(tmp_path):
    with atomic_write(tmp_path / "secret") as f:
        f.write(b"k")
    assert (tmp_path / "secret").stat().st_mode & 0o777 == 0o600
    with atomic_write(tmp_path / "public", mode=0o644) as f:
        f.write(b"p")
    assert (tmp_path / "public").stat().st_mode & 0o777 == 0o644


def test_symlink_target_is_replaced_not_written_through(tmp_path):
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    link = tmp_path / "link"
    link.symlink_to(victim)
    with atomic_write(link) as f:
        f.write(b"new")
    assert victim.read_bytes() == b"precious"
    assert not link.is_symlink() and link.read_bytes() == b"new"


def test_fsync_directory_is_exported():
    assert "fsync_directory" in atomic.__all__
