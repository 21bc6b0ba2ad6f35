"""Rewrite the tail of a package in place, under a rollback journal.

Why: signing adds one small entry to a package that may hold gigabytes. Copying the whole file
to a temporary one and renaming it over the original (`atomic_write`) costs a full write and
fsync of every byte, several times the hashing on an ordinary disk. Only the tail changes
(the old envelope, the central directory and the end records: kilobytes), because arfsec's own
entries sort last (format decision S4). So only the tail is rewritten, and the promise that
`atomic_write` makes to readers, "the old file or the new one, never a half", is kept by a
rollback journal, as SQLite keeps it for its database pages:

1. the caller holds the package's exclusive lock (`locked`: `flock`, non-blocking, so a second
   writer gets `PackageBusy` instead of waiting or racing);
2. `<package>.arfsec-journal` is created exclusively (mode 0600) holding the package's device,
   inode, size and `offset`, the original bytes from `offset` to the end, and a SHA-256 of all
   of it; the journal and its directory are fsynced;
3. the new tail is written at `offset`, the file truncated to its end, the package fsynced;
4. the journal is deleted and the directory fsynced: this is the commit point.

The bytes before `offset` are never written. An error in step 3 rolls back at once. A crash
before step 4 leaves a hot journal, and every arfsec reader refuses the package
(`InterruptedWrite`, raised by `check_no_journal`) until `recover` (CLI `arf recover`) puts
the original tail back, or deletes the journal if it is incomplete: then step 3 never began,
because the journal was complete and on disk before it. Recovery writes the journal's bytes
into the package, so it acts only on a journal that arfsec could have written: a regular file
of the package's owner, mode 0600, for the same device and inode, checked on the descriptor
the journal is read from (opened once, `O_NOFOLLOW`: no check-then-open race).

Locks are advisory (`flock`): they keep arfsec processes apart, not other programs. Where
`fcntl` does not exist (Windows), `IN_PLACE_SUPPORTED` is false and signing copies instead.

Example:

    with open(path, "r+b") as f, locked(f, path):
        replace_tail(f, path, offset, new_tail)
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import hmac
import logging
import os
import stat
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import BinaryIO, Literal

from arfsec._internal.atomic import fsync_directory
from arfsec.errors import InterruptedWrite, PackageBusy, UsageError

fcntl: ModuleType | None
try:
    import fcntl
except ImportError:  # pragma: no cover (Windows)
    fcntl = None

__all__ = [
    "IN_PLACE_SUPPORTED",
    "JOURNAL_SUFFIX",
    "MAX_TAIL",
    "Recovery",
    "check_no_journal",
    "journal_path",
    "locked",
    "recover",
    "replace_tail",
    "write_lock",
]

IN_PLACE_SUPPORTED = fcntl is not None
JOURNAL_SUFFIX = ".arfsec-journal"
# The saved tail is read back whole by `recover`; a central directory plus an envelope is far
# below this (Limits.max_central_directory is 64 MiB). Larger tails are copied instead.
MAX_TAIL = 256 << 20

_MAGIC = b"ARFSEC-JOURNAL\x00\x01"  # format version 1
_HEADER = struct.Struct("<16sQQQQQ")  # magic, device, inode, size, offset, tail length
_DIGEST = 32

logger = logging.getLogger(__name__)


def journal_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    return p.with_name(p.name + JOURNAL_SUFFIX)


def check_no_journal(path: str | os.PathLike[str], fileobj: BinaryIO | None = None) -> None:
    """Raise `InterruptedWrite` if `path` has a rollback journal (a write under way or cut off).

    With `fileobj` (open on `path`), a held write lock is told apart from a crash, so the
    message says whether to wait or to recover.
    """
    journal = journal_path(path)
    if not journal.exists():
        return
    busy = False
    if fileobj is not None and fcntl is not None:
        try:
            fcntl.flock(fileobj.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            busy = True
        else:
            fcntl.flock(fileobj.fileno(), fcntl.LOCK_UN)
    if busy:
        raise InterruptedWrite(f"{path} is being signed in place by another process (journal {journal}); "
                               "try again when it has finished")
    raise InterruptedWrite(f"an in-place write of {path} was interrupted and its journal {journal} is still "
                           f"there; run `arf recover {path}` to restore the last complete package")


@contextlib.contextmanager
def locked(f: BinaryIO, path: str | os.PathLike[str], *, recovering: bool = False) -> Iterator[None]:
    """Hold the package's exclusive write lock, or raise `PackageBusy` at once.

    Holding the lock, a journal can only be left by a crash: unless `recovering`, that is
    `InterruptedWrite` (run `arf recover`), before the caller reads anything.
    """
    if fcntl is None:  # pragma: no cover (Windows: no in-place writes, nothing to exclude)
        if not recovering:
            check_no_journal(path)
        yield
        return
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise PackageBusy(f"{path} is being written by another process") from None
    try:
        if not recovering:
            check_no_journal(path)
        yield
    finally:
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)


@contextlib.contextmanager
def write_lock(path: str | os.PathLike[str]) -> Iterator[None]:
    """Hold `path`'s write lock (as `locked`) while the package is rewritten by copy, so two
    arfsec writers of one package never interleave and neither undoes the other unseen."""
    try:
        f = open(path, "rb")  # noqa: SIM115 (entered below)
    except FileNotFoundError:  # the caller reports a missing package its own way
        yield
        return
    with f, locked(f, path):
        yield


def replace_tail(f: BinaryIO, path: str | os.PathLike[str], offset: int, tail: bytes) -> None:
    """Replace the bytes of `f` from `offset` to its end with `tail`, crash-safely.

    `f` is open read-write on `path` and the caller holds `locked(f, path)`. On return the new
    tail is durable; on an exception the file is as it was (or, if even the rollback failed,
    its journal is left for `recover`).
    """
    st = os.fstat(f.fileno())
    if not 0 <= offset <= st.st_size:
        raise ValueError(f"tail offset {offset} is outside the file (size {st.st_size})")
    if st.st_size - offset > MAX_TAIL or len(tail) > MAX_TAIL:
        raise ValueError(f"a tail over {MAX_TAIL} bytes is not rewritten in place")
    f.seek(offset)
    original = _read_exactly(f, st.st_size - offset)
    journal = journal_path(path)
    _write_journal(journal, _HEADER.pack(_MAGIC, st.st_dev, st.st_ino, st.st_size, offset, len(original)), original)
    try:
        _apply(f, offset, tail)
    except BaseException:
        try:
            _apply(f, offset, original)
        except BaseException:  # the journal stays: `recover` finishes the rollback
            logger.exception("rollback of %s failed; run `arf recover` on it", path)
            raise
        _remove_journal(journal)
        raise
    _remove_journal(journal)


@dataclass(frozen=True)
class Recovery:
    path: Path
    action: Literal["none", "rolled_back", "discarded"]
    restored_bytes: int = 0

    def to_dict(self) -> dict[str, object]:
        return {"path": str(self.path), "action": self.action, "restored_bytes": self.restored_bytes}


def recover(path: str | os.PathLike[str]) -> Recovery:
    """Finish what an interrupted `replace_tail` left: restore the original tail, or drop an
    incomplete journal (the package was not touched yet). A no-op without a journal.

    Raises:
        UsageError: `path` is not a file.
        PackageBusy: a writer still holds the lock (the journal is not stale).
        InterruptedWrite: the journal belongs to another file (device or inode differ), or is
            not a private regular file of the package's owner; nothing is changed and both
            are left for a person to look at.
    """
    p = Path(path)
    journal = journal_path(p)
    if not p.is_file():
        raise UsageError(f"{p} is not a file" + (f" (its journal {journal} exists: move it away)"
                                                 if journal.exists() else ""))
    if not journal.exists():
        return Recovery(p, "none")
    with open(p, "r+b", buffering=0) as f, locked(f, p, recovering=True):
        record = _read_journal(journal, os.fstat(f.fileno()))
        if record is None:
            _remove_journal(journal)
            logger.warning("discarded the incomplete journal of %s (the package was not changed)", p)
            return Recovery(p, "discarded")
        device, inode, size, offset, original = record
        st = os.fstat(f.fileno())
        if (st.st_dev, st.st_ino) != (device, inode) or st.st_size < offset or offset + len(original) != size:
            raise InterruptedWrite(f"journal {journal} was written for another file (device, inode or size "
                                   f"differ); move it away once you have checked {p}")
        _apply(f, offset, original)
        _remove_journal(journal)
        logger.warning("restored the last complete state of %s from its journal", p)
        return Recovery(p, "rolled_back", len(original))


# --- the steps (module functions, so crash tests can cut a process short between them) ------


def _write_journal(journal: Path, header: bytes, original: bytes) -> None:
    try:
        fd = os.open(journal, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o600)
    except FileExistsError:
        raise InterruptedWrite(f"{journal} already exists: run `arf recover` on the package first") from None
    try:
        with os.fdopen(fd, "wb") as out:
            digest = hashlib.sha256(header)
            digest.update(original)
            out.write(header)
            out.write(original)
            out.write(digest.digest())
            out.flush()
            os.fsync(out.fileno())
    except BaseException:
        journal.unlink(missing_ok=True)  # nothing of the package was touched yet
        raise
    fsync_directory(journal.parent)


def _apply(f: BinaryIO, offset: int, tail: bytes) -> None:
    f.seek(offset)
    view = memoryview(tail)
    while view:  # an unbuffered file may take part of a write
        written = f.write(view)
        if not written:
            raise OSError(f"no progress writing {len(view)} bytes at offset {f.tell()}")
        view = view[written:]
    f.truncate(offset + len(tail))
    f.flush()
    os.fsync(f.fileno())


def _remove_journal(journal: Path) -> None:
    journal.unlink(missing_ok=True)
    fsync_directory(journal.parent)


def _open_journal(journal: Path) -> int:
    """The journal, opened once without following a symbolic link (`O_NOFOLLOW`): every
    later check is on this descriptor, so nothing can be swapped in between check and use."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        return os.open(journal, flags)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise InterruptedWrite(f"journal {journal} is a symbolic link; it was not written by arfsec: check and "
                                   "remove it by hand") from None
        raise


def _check_journal_owner(journal: Path, st: os.stat_result, package: os.stat_result) -> None:
    """Recovery writes the journal's bytes into the package: only a journal its writer could
    have made is acted on. Someone who may create files in the directory but not write the
    package must not be able to plant one (a regular file, the package's owner, mode 0600).
    `st` is the opened journal's own `fstat`, not a look-up by name."""
    if not stat.S_ISREG(st.st_mode) or st.st_uid != package.st_uid or st.st_mode & 0o077:
        raise InterruptedWrite(f"journal {journal} is not a private regular file of the package's owner; "
                               "it was not written by arfsec: check and remove it by hand")


def _read_journal(journal: Path, package: os.stat_result) -> tuple[int, int, int, int, bytes] | None:
    """The journal's record, or None when it is incomplete or damaged (never acted on).

    Raises `InterruptedWrite` for a journal arfsec could not have written (checked on the
    descriptor it is then read from)."""
    fd = _open_journal(journal)
    try:
        _check_journal_owner(journal, os.fstat(fd), package)
    except BaseException:
        os.close(fd)
        raise
    with os.fdopen(fd, "rb") as j:
        head = j.read(_HEADER.size)
        if len(head) < _HEADER.size:
            return None
        magic, device, inode, size, offset, length = _HEADER.unpack(head)
        if magic != _MAGIC or length > MAX_TAIL:
            return None
        original = j.read(length)
        digest = j.read(_DIGEST + 1)
    check = hashlib.sha256(head)
    check.update(original)
    if len(original) != length or not hmac.compare_digest(digest, check.digest()):
        return None
    return device, inode, size, offset, original


def _read_exactly(f: BinaryIO, n: int) -> bytes:
    data = f.read(n)
    if len(data) != n:
        raise OSError(f"short read: {len(data)} of {n} bytes")
    return data
