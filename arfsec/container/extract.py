"""Extraction that cannot write outside its destination (SECURITY.md section 7, test C1).

`zipfile.extractall` repairs hostile names and follows whatever already sits in the target
directory. Here, nothing is repaired and nothing is followed:

1. `verify_layout()` runs first, so the archive is the one every other check saw.
2. Every name is re-checked (no empty, `.` or `..` component) and every path that already exists
   under the destination is inspected with `lstat` before the first byte is written: a symlink
   on the way is `UnsafePath`; an existing file is `UsageError` (extraction never overwrites).
3. Writing walks the tree with directory file descriptors and `O_NOFOLLOW`, so a symlink planted
   after the pre-check is refused too, then writes each file to a temporary name, fsyncs it and
   renames it into place.
4. On any error, the files and directories made by this call are removed and the error is
   re-raised: the destination is left as it was.

Permissions from the archive are ignored (files 0o644, directories 0o755, minus the umask).
POSIX only (`dir_fd`, `O_NOFOLLOW`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import shutil
import stat
from pathlib import Path
from typing import TYPE_CHECKING

from arfsec.container.reader import EntryInfo, ZipReader
from arfsec.errors import ArfError, UnsafePath, UsageError

if TYPE_CHECKING:
    from arfsec.container.isobmff.reader import IsobmffReader

__all__ = ["safe_extract"]

_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
_CHUNK = 1 << 20

Parts = tuple[str, ...]


def safe_extract(reader: ZipReader | IsobmffReader, dest_dir: str | os.PathLike[str]) -> list[Path]:
    """Extract every entry of `reader` under `dest_dir` (created if missing).

    Returns:
        The paths of the extracted files, in central directory order.

    Raises:
        ContainerError, LimitExceeded: the archive is bad (layout, names, data, CRC).
        UnsafePath: a name, or something already in `dest_dir`, would lead outside it.
        UsageError: a file to be written already exists, or `dest_dir` is not a directory.
        OSError: the filesystem failed (disk full, permissions). In every case nothing that
            this call wrote remains.
    """
    reader.verify_layout()
    # normpath: `-o ../x` or `./sub/../x` names the folder x; compared unnormalised, every
    # entry would seem to "leave" it. Entry names never hold `..` (checked below), so the
    # containment test stays exact.
    dest = os.path.normpath(Path(dest_dir).absolute())
    plan = [(info, _components(info, dest)) for info in reader.entries]
    missing = _missing_directories(dest)
    if not missing:
        _precheck(dest, plan)
    written: list[Parts] = []
    made: list[Parts] = []
    created_root: list[str] = []
    try:
        for directory in missing:
            Path(directory).mkdir(0o755)
            created_root.append(directory)
        root_fd = os.open(dest, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            parents: set[Parts] = set()
            for info, parts in plan:
                if info.is_dir:
                    os.close(_walk(root_fd, parts, made, info.name))
                    continue
                parent_fd = _walk(root_fd, parts[:-1], made, info.name)
                try:
                    _write_file(reader, info, parent_fd, parts, written)
                finally:
                    os.close(parent_fd)
                parents.add(parts[:-1])
            parents.update(parts[:-1] for parts in made)
            for parent in parents:  # make the renames and new directories durable
                fd = _walk(root_fd, parent, made, "")
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
        finally:
            os.close(root_fd)
    except BaseException:
        _rollback(dest, written, made, created_root)
        raise
    return [Path(dest, *parts) for info, parts in plan if not info.is_dir]


def _components(info: EntryInfo, dest: str) -> Parts:
    """Split a name into path components, re-checking what the reader already refused."""
    parts = tuple(info.name.rstrip("/").split("/"))
    for part in parts:
        if part in ("", ".", "..") or "\\" in part or "\x00" in part:
            raise UnsafePath("entry name would leave the destination", entry=info.name)
    target = os.path.normpath(Path(dest, *parts))
    if os.path.commonpath([dest, target]) != dest or target == dest:
        raise UnsafePath("entry name would leave the destination", entry=info.name)
    return parts


def _missing_directories(dest: str) -> list[str]:
    """`dest` and its missing ancestors, outermost first (empty when `dest` exists)."""
    missing: list[str] = []
    path = Path(dest)
    while not os.path.lexists(path):
        missing.append(str(path))
        if path.parent == path:
            break
        path = path.parent
    if not path.is_dir():
        raise UsageError(f"extraction target {str(path)!r} is not a directory")
    return missing[::-1]


def _precheck(dest: str, plan: list[tuple[EntryInfo, Parts]]) -> None:
    """Refuse, before writing anything, every entry that would meet an existing path."""
    for info, parts in plan:
        path = Path(dest)
        for i, part in enumerate(parts):
            path = path / part
            try:
                st = os.lstat(path)
            except FileNotFoundError:
                break
            rel = "/".join(parts[: i + 1])
            if stat.S_ISLNK(st.st_mode):
                raise UnsafePath(
                    f"{rel!r} in the destination is a symbolic link; extraction would follow it",
                    entry=info.name,
                )
            last = i == len(parts) - 1
            if last and not info.is_dir:
                raise UsageError(f"{rel!r} already exists in the destination", entry=info.name)
            if not stat.S_ISDIR(st.st_mode):
                raise UsageError(f"{rel!r} in the destination is not a directory", entry=info.name)


def _walk(root_fd: int, parts: Parts, made: list[Parts], name: str, *, create: bool = True) -> int:
    """Open (creating as needed) the directory `parts` below `root_fd`, never via a symlink."""
    fd = os.dup(root_fd)
    try:
        for i, part in enumerate(parts):
            try:
                next_fd = os.open(part, _DIR_FLAGS, dir_fd=fd)
            except FileNotFoundError:
                if not create:
                    raise
                with contextlib.suppress(FileExistsError):
                    os.mkdir(part, 0o755, dir_fd=fd)
                    made.append(parts[: i + 1])
                next_fd = os.open(part, _DIR_FLAGS, dir_fd=fd)
            except OSError as exc:
                if exc.errno in (errno.ELOOP, errno.ENOTDIR):
                    raise UnsafePath(
                        f"{'/'.join(parts[: i + 1])!r} in the destination is a symbolic link or not a directory",
                        entry=name,
                    ) from None
                raise
            os.close(fd)
            fd = next_fd
    except BaseException:
        os.close(fd)
        raise
    return fd


def _write_file(reader: ZipReader | IsobmffReader, info: EntryInfo, parent_fd: int, parts: Parts,
                written: list[Parts]) -> None:
    leaf = parts[-1]
    _refuse_existing(parent_fd, leaf, info.name)
    tmp = f".arfsec-{secrets.token_hex(8)}.tmp"
    fd = os.open(
        tmp,
        os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC,
        0o644,
        dir_fd=parent_fd,
    )
    written.append((*parts[:-1], tmp))
    with os.fdopen(fd, "wb") as out, reader.open(info.name) as src:
        shutil.copyfileobj(src, out, _CHUNK)  # CRC-32 is checked at EOF, inside the copy
        out.flush()
        os.fsync(out.fileno())
    _refuse_existing(parent_fd, leaf, info.name)
    os.rename(tmp, leaf, src_dir_fd=parent_fd, dst_dir_fd=parent_fd)
    written[-1] = parts


def _refuse_existing(parent_fd: int, leaf: str, name: str) -> None:
    try:
        os.stat(leaf, dir_fd=parent_fd, follow_symlinks=False)
    except FileNotFoundError:
        return
    raise UsageError(f"{name!r} already exists in the destination", entry=name)


def _rollback(dest: str, written: list[Parts], made: list[Parts], created_root: list[str]) -> None:
    """Best effort: remove what this call created, newest first, without following links."""
    with contextlib.suppress(OSError):
        root_fd = os.open(dest, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            for parts in reversed(written):
                with contextlib.suppress(OSError, ArfError):
                    fd = _walk(root_fd, parts[:-1], [], "", create=False)
                    try:
                        os.unlink(parts[-1], dir_fd=fd)
                    finally:
                        os.close(fd)
            for parts in reversed(made):
                with contextlib.suppress(OSError, ArfError):
                    fd = _walk(root_fd, parts[:-1], [], "", create=False)
                    try:
                        os.rmdir(parts[-1], dir_fd=fd)
                    finally:
                        os.close(fd)
        finally:
            os.close(root_fd)
    for directory in reversed(created_root):
        with contextlib.suppress(OSError):
            Path(directory).rmdir()
