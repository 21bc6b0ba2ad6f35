"""Crash-safe file replacement (SECURITY.md section 0, rule 7: "no half states").

A reader of `path` sees either the old file or the complete new one, never a prefix: the bytes go
to a temporary file in the same directory (same filesystem, so the rename is atomic), which is
flushed and fsynced, then `os.replace`d over the target; the directory is fsynced so the rename
itself survives a power cut. If the block raises, the temporary file is removed and the target
is untouched.

Example:

    with atomic_write("trusted/root.json") as f:
        f.write(data)
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_write", "fsync_directory"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], *, mode: int = 0o600) -> Iterator[BinaryIO]:
    """Yield a binary file that replaces `path` when the block exits normally.

    Args:
        path: the file to create or replace. Its directory must exist.
        mode: permission bits of the new file. The default is private, because a forgotten
            argument must not publish a key; pass 0o644 for shareable files.
    """
    # absolute(), not resolve(): a symlink at `path` is replaced, never written through.
    target = Path(path).absolute()
    directory = target.parent
    import tempfile  # here, not at import: reading a key file must not pay for it (~5 ms, issue 15)

    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name[:64]}.", suffix=".tmp", dir=directory)
    except OSError as e:  # name the file asked for, not the temporary name nobody chose
        raise OSError(e.errno, e.strerror, str(target)) from e
    tmp = Path(tmp_name)
    replaced = False
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)
            yield f
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(target)
        replaced = True
    finally:
        if not replaced:
            tmp.unlink(missing_ok=True)
    fsync_directory(directory)


def fsync_directory(directory: str | os.PathLike[str]) -> None:
    """Persist a rename or unlink in `directory` (no-op where directories cannot be opened)."""
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
    try:
        fd = os.open(directory, flags)
    except (PermissionError, IsADirectoryError):  # Windows cannot open directories
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
