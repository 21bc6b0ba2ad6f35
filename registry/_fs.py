"""Durable file writes for the registry's own state: temp file, fsync, rename, fsync of the directory."""

from __future__ import annotations

import ctypes
import os
import secrets
import sys
from pathlib import Path
from typing import Any

__all__ = ["TEMP_PREFIX", "fsync_dir", "start_writeback", "write_durable"]

TEMP_PREFIX = ".tmp-"
_SYNC_FILE_RANGE_WRITE = 2


def _sync_file_range() -> Any:
    """Linux's `sync_file_range(2)` from libc, or None elsewhere (Python's os has no binding)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).sync_file_range
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int64, ctypes.c_int64, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_SFR = _sync_file_range()


def start_writeback(fd: int, offset: int, length: int) -> None:
    """Ask the kernel to start writing `length` bytes from `offset` to disk, without waiting.

    An upload calls this after each chunk, so the disk writes overlap the rest of the transfer
    and the `fsync` that makes the package durable at finalise finds (almost) nothing left to
    write; without it, Linux may keep the whole upload dirty in memory (`vm.dirty_expire`) and
    that fsync writes all of it while the publisher waits. Durability still comes only from
    the fsync; this is a hint, and a no-op where the call is missing.
    """
    if _SFR is not None and length > 0:
        _SFR(fd, offset, length, _SYNC_FILE_RANGE_WRITE)


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_durable(path: Path, data: bytes, *, mode: int = 0o644) -> None:
    """Replace `path` with `data` so that a crash leaves the old file or the new one, never a mix."""
    tmp = path.with_name(f"{TEMP_PREFIX}{secrets.token_hex(8)}-{path.name}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)
