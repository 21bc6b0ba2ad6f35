"""Tail rewrites under a rollback journal: the old bytes or the new ones, never a half
(SECURITY.md section 0, rule 7), whatever step fails."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from arfsec.container import ZipReader, inplace, recover
from arfsec.container.inplace import JOURNAL_SUFFIX, check_no_journal, journal_path, locked, replace_tail
from arfsec.errors import InterruptedWrite, PackageBusy, UsageError

BODY = bytes(range(256)) * 40
OLD_TAIL = b"old tail: central directory and end records"


@pytest.fixture
def target(tmp_path: Path) -> Path:
    p = tmp_path / "p.arf"
    p.write_bytes(BODY + OLD_TAIL)
    return p


def _replace(path: Path, tail: bytes) -> None:
    with open(path, "r+b", buffering=0) as f, locked(f, path):
        replace_tail(f, path, len(BODY), tail)


@pytest.mark.parametrize("tail", [b"a longer new tail " * 20, b"short", b""])
def test_replaces_the_tail_in_place_and_leaves_no_journal(target: Path, tail: bytes) -> None:
    inode = target.stat().st_ino
    _replace(target, tail)
    assert target.read_bytes() == BODY + tail
    assert target.stat().st_ino == inode  # the same file, not a copy renamed over it
    assert [p.name for p in target.parent.iterdir()] == ["p.arf"]


def test_an_error_while_writing_the_tail_rolls_back_at_once(target: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = inplace._apply
    calls = []

    def disk_full(f, offset, tail):  # type: ignore[no-untyped-def]
        calls.append(tail)
        if len(calls) == 1:
            f.seek(offset)
            f.write(tail[:7])  # a torn write, then the error
            raise OSError(28, "No space left on device")
        real(f, offset, tail)

    monkeypatch.setattr(inplace, "_apply", disk_full)
    with pytest.raises(OSError, match="No space"):
        _replace(target, b"N" * 500)
    assert target.read_bytes() == BODY + OLD_TAIL
    assert not journal_path(target).exists()


def test_a_failed_rollback_leaves_the_journal_and_recover_finishes_it(
        target: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(f, offset, tail):  # type: ignore[no-untyped-def]
        f.seek(offset)
        f.write(b"\xff" * 3)
        raise OSError(5, "EIO")

    monkeypatch.setattr(inplace, "_apply", broken)
    with pytest.raises(OSError, match="EIO"):
        _replace(target, b"N" * 500)
    monkeypatch.undo()
    assert journal_path(target).exists()
    with pytest.raises(InterruptedWrite, match="arf recover"):
        ZipReader(target)
    result = recover(target)
    assert (result.action, result.restored_bytes) == ("rolled_back", len(OLD_TAIL))
    assert target.read_bytes() == BODY + OLD_TAIL
    assert not journal_path(target).exists()


def test_recover_without_a_journal_does_nothing(target: Path, tmp_path: Path) -> None:
    assert recover(target).action == "none"
    assert target.read_bytes() == BODY + OLD_TAIL
    with pytest.raises(UsageError, match="not a file"):
        recover(tmp_path / "missing.arf")
    journal_path(tmp_path / "gone.arf").write_bytes(b"")
    with pytest.raises(UsageError, match="move it away"):
        recover(tmp_path / "gone.arf")


def _journal_bytes(target: Path, monkeypatch: pytest.MonkeyPatch) -> bytes:
    """The journal `replace_tail` writes for `target`, captured before the tail is touched."""
    captured = {}
    real = inplace._apply

    def stop(f, offset, tail):  # type: ignore[no-untyped-def]
        if captured:  # the rollback
            return real(f, offset, tail)
        captured["journal"] = journal_path(target).read_bytes()
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(inplace, "_apply", stop)
        with pytest.raises(KeyboardInterrupt):
            _replace(target, b"new")
    return captured["journal"]


@pytest.mark.parametrize("damage", ["truncated", "flipped", "empty"])
def test_an_incomplete_journal_is_discarded_and_the_package_kept(
        target: Path, monkeypatch: pytest.MonkeyPatch, damage: str) -> None:
    # The journal is fsynced before the package is touched, so a torn journal means the
    # package still holds its original bytes.
    journal = _journal_bytes(target, monkeypatch)
    assert target.read_bytes() == BODY + OLD_TAIL and not journal_path(target).exists()
    bad = {"truncated": journal[:-9], "flipped": journal[:60] + bytes([journal[60] ^ 1]) + journal[61:],
           "empty": b""}[damage]
    _plant(target, bad)
    with pytest.raises(InterruptedWrite):
        ZipReader(target)
    assert recover(target).action == "discarded"
    assert target.read_bytes() == BODY + OLD_TAIL
    assert not journal_path(target).exists()


def test_a_journal_for_another_file_is_refused_and_both_left_alone(
        target: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    journal = _journal_bytes(target, monkeypatch)
    other = tmp_path / "other.arf"
    other.write_bytes(BODY + b"something else entirely")
    _plant(other, journal)  # inode differs from the one recorded
    with pytest.raises(InterruptedWrite, match="another file"):
        recover(other)
    assert other.read_bytes() == BODY + b"something else entirely"
    assert journal_path(other).read_bytes() == journal


def _plant(package: Path, data: bytes, mode: int = 0o600) -> Path:
    journal = journal_path(package)
    journal.write_bytes(data)
    journal.chmod(mode)
    return journal


@pytest.mark.parametrize("kind", ["group-writable", "symlink", "directory"])
def test_a_journal_arfsec_could_not_have_written_is_never_applied(
        target: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str) -> None:
    # Whoever may create files next to the package, but not write it, must not get bytes
    # into it through `arf recover`.
    journal = _journal_bytes(target, monkeypatch)
    if kind == "group-writable":
        _plant(target, journal, 0o660)
    elif kind == "symlink":
        real = _plant(tmp_path / "elsewhere.arf", journal)
        journal_path(target).symlink_to(real)
    else:
        journal_path(target).mkdir()
    with pytest.raises(InterruptedWrite, match="not written by arfsec"):
        recover(target)
    assert target.read_bytes() == BODY + OLD_TAIL


def test_a_second_writer_is_refused_while_the_lock_is_held(target: Path) -> None:
    with open(target, "r+b") as f, locked(f, target):
        with open(target, "r+b") as g, pytest.raises(PackageBusy), locked(g, target):
            pass
        # a journal with its writer alive: readers are told to wait, not to recover
        journal_path(target).write_bytes(b"")
        with open(target, "rb") as h, pytest.raises(InterruptedWrite, match="another process"):
            check_no_journal(target, h)
        with pytest.raises(PackageBusy):
            recover(target)
    with open(target, "rb") as h, pytest.raises(InterruptedWrite, match="arf recover"):
        check_no_journal(target, h)


def test_an_existing_journal_is_never_overwritten(target: Path) -> None:
    journal_path(target).write_bytes(b"someone's journal")
    with pytest.raises(InterruptedWrite, match="arf recover"):
        _replace(target, b"new")  # the lock refuses first...
    with open(target, "r+b") as f, pytest.raises(InterruptedWrite, match="already exists"):
        replace_tail(f, target, len(BODY), b"new")  # ...and the journal's exclusive creation after it
    assert target.read_bytes() == BODY + OLD_TAIL
    assert journal_path(target).read_bytes() == b"someone's journal"


def test_journal_is_private_and_named_after_the_package(target: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    modes = []
    real = inplace._apply

    def look(f, offset, tail):  # type: ignore[no-untyped-def]
        if modes:  # the rollback
            return real(f, offset, tail)
        modes.append(os.stat(journal_path(target)).st_mode & 0o777)
        raise KeyboardInterrupt

    monkeypatch.setattr(inplace, "_apply", look)
    with pytest.raises(KeyboardInterrupt):
        _replace(target, b"new")
    assert modes == [0o600]
    assert journal_path(target).name == "p.arf" + JOURNAL_SUFFIX


_ON_OPEN: dict[str, object] = {}


def _swap_on_open(path: str, action: object) -> None:
    """Run `action` when `path` is about to be opened (any open: builtin or `os.open`), once.
    An audit hook cannot be removed, so it is installed once and acts only while armed."""
    if not _ON_OPEN.get("installed"):
        def hook(event: str, args: tuple[object, ...]) -> None:
            armed = _ON_OPEN.get("path")
            if event == "open" and armed is not None and args and isinstance(args[0], str | os.PathLike) \
                    and os.fspath(args[0]) == armed:
                _ON_OPEN.pop("path")
                _ON_OPEN.pop("action")()  # type: ignore[operator]

        sys.addaudithook(hook)
        _ON_OPEN["installed"] = True
    _ON_OPEN["path"], _ON_OPEN["action"] = path, action


@pytest.mark.parametrize("swap", ["symlink", "public-file"])
def test_a_journal_swapped_between_check_and_open_is_never_applied(
        target: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, swap: str) -> None:
    # The race of issue 10 item 6: a legitimate journal is checked, then, before it is opened,
    # someone who may write the directory swaps in their own, a well-formed journal whose
    # "original" tail is theirs. The checks must be on the descriptor that is read.
    import hashlib

    _plant(target, _journal_bytes(target, monkeypatch))  # arfsec's own: private, the owner's
    st = target.stat()
    evil = b"attacker's tail" * 10
    header = inplace._HEADER.pack(inplace._MAGIC, st.st_dev, st.st_ino, len(BODY) + len(evil), len(BODY), len(evil))
    planted = tmp_path / "planted"
    planted.write_bytes(header + evil + hashlib.sha256(header + evil).digest())
    planted.chmod(0o644)  # an attacker's file is never private to the package's owner
    jpath = os.fspath(journal_path(target))

    def swap_in() -> None:
        os.replace(jpath, tmp_path / "moved-away")
        (os.symlink if swap == "symlink" else os.link)(planted, jpath)

    _swap_on_open(jpath, swap_in)
    try:
        with pytest.raises(InterruptedWrite, match="symbolic link" if swap == "symlink" else "not a private"):
            recover(target)
    finally:
        _ON_OPEN.pop("path", None)
        _ON_OPEN.pop("action", None)
    assert target.read_bytes() == BODY + OLD_TAIL
