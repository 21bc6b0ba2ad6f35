"""Path checks that run while the command line is parsed, before any work starts.

A missing input, a directory given as a package, an output folder that does not exist or
cannot be written: each is refused with a `PathError` naming the path and what to do, before
a sample is generated or a key is unlocked. Used as parameter callbacks (`arfsec.cli._typed`):

    path: Path = cli.Argument(..., callback=input_file)
    output: Path = cli.Option(..., "-o", callback=output_file)

The checks are advisory (a race can still change the file system); whatever escapes them
is turned into the same errors by the boundary (`_boundary.from_os_error`).
"""

from __future__ import annotations

import os
from pathlib import Path

from arfsec.errors import NoSpace, PathIsDirectory, PathNotFound, PathNotPermitted

__all__ = ["input_dir", "input_file", "input_file_or_url", "output_dir", "output_file"]


def _missing(path: Path) -> PathNotFound:
    parent = path.absolute().parent
    if not parent.is_dir():
        return PathNotFound(f"{path} does not exist (nor does its folder {parent}): check the path", path=str(path))
    return PathNotFound(f"{path} does not exist: check the path", path=str(path))


def input_file(value: Path | None) -> Path | None:
    """An existing, readable regular file (or `-` for stdin)."""
    if value is None or str(value) == "-":
        return value
    if not value.exists():
        raise _missing(value)
    if value.is_dir():
        raise PathIsDirectory(f"{value} is a directory, not a file: give the file itself (a package is one "
                              ".arf file; `arf pack DIR -o PKG.arf` makes one from a directory)", path=str(value))
    if not os.access(value, os.R_OK):
        raise PathNotPermitted(f"cannot read {value}: permission denied (check its owner and mode)", path=str(value))
    return value


def input_file_or_url(value: str | None) -> str | None:
    """A local file as `input_file` checks it, or an http(s) URL (checked when fetched)."""
    if value is None or value.startswith(("https://", "http://")):
        return value
    input_file(Path(value))
    return value


def input_dir(value: Path | None) -> Path | None:
    """An existing, readable directory."""
    if value is None:
        return value
    if not value.exists():
        raise _missing(value)
    if not value.is_dir():
        raise PathIsDirectory(f"{value} is a file, not a directory: give the directory to read", path=str(value))
    if not os.access(value, os.R_OK | os.X_OK):
        raise PathNotPermitted(f"cannot read {value}: permission denied (check its owner and mode)", path=str(value))
    return value


def _writable_folder(folder: Path, target: Path) -> None:
    if not folder.exists():
        raise PathNotFound(f"the folder {folder} does not exist: create it (mkdir -p {folder}) or choose another "
                           f"path for {target}", path=str(folder))
    if not folder.is_dir():
        raise PathIsDirectory(f"{folder} is a file, so {target} cannot be written inside it", path=str(folder))
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PathNotPermitted(f"cannot write in {folder}: it is read-only or not yours; choose another folder "
                               f"for {target}", path=str(folder))
    try:
        st = os.statvfs(folder)
    except OSError:
        return
    if st.f_bavail == 0:
        raise NoSpace(f"no space left in {folder}: free some space before writing {target}", path=str(folder))


def output_file(value: Path | None) -> Path | None:
    """A file to create or replace: its folder exists and is writable, it is not a directory."""
    if value is None or str(value) == "-":
        return value
    if value.is_dir():
        raise PathIsDirectory(f"{value} is a directory: give a file name to write (e.g. {value / 'out.arf'})",
                              path=str(value))
    _writable_folder(value.absolute().parent, value)
    return value


def output_dir(value: Path | None) -> Path | None:
    """A directory to create or fill: not a file, and its nearest existing ancestor is writable."""
    if value is None:
        return value
    if value.exists():
        if not value.is_dir():
            raise PathIsDirectory(f"{value} is a file: give a directory to write into", path=str(value))
        if not os.access(value, os.W_OK | os.X_OK):
            raise PathNotPermitted(f"cannot write in {value}: it is read-only or not yours", path=str(value))
        return value
    ancestor = value.absolute().parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    _writable_folder(ancestor, value)
    return value
