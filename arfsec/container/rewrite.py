"""The one way a package is rewritten by copy (protect, unprotect, auth-features set, tracks
add, signing by copy), so every rewriter takes the same safety steps, in this order:

1. open the package once and hold its write lock on that handle (another writer gets
   `PackageBusy`; a rollback journal is `InterruptedWrite`: run `arf recover`); an ISOBMFF
   package is read through its zip form and written back in the ISOBMFF form, in the layout
   it had (format decisions I13, I15);
2. remember the file's identity (device, inode, size, mtime) as it is read;
3. read it through `ZipReader` on that same handle: every entry copied is CRC-32 checked as
   it streams (a DEFLATE entry is inflated and checked, then copied as stored), so a corrupt
   entry is never carried into the new package;
4. write the new package by atomic copy (`atomic_write`: temporary file, fsync, rename, fsync
   of the directory) to the package itself or to another path;
5. drop or keep `META-INF/arfsec/` as the caller says (`security="drop"` or `"keep"`: there
   is no default), and report which entries were dropped;
6. before the rename, the source must still have the identity of step 2, else
   `PackageChanged` and nothing is written.

Example:

    with PackageRewrite("avatar.arf") as rw:
        doc = rw.reader.read("arf.json")
        outcome = rw.write(replace={"arf.json": new_doc}, security="drop")
"""

from __future__ import annotations

import contextlib
import os
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Literal

from arfsec._internal.atomic import atomic_write
from arfsec.container.isobmff.magic import is_isobmff_source
from arfsec.container.reader import ZipReader
from arfsec.container.writer import SECURITY_PREFIX, ZipWriter, canonical_order
from arfsec.errors import CorruptEntry, PackageChanged, PathNotFound
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["EntryWriter", "FileIdentity", "PackageRewrite", "RewriteOutcome", "checked_raw", "write_rewrite"]

#: Writes one entry itself (e.g. encrypting it as it streams): called with the writer and the name.
EntryWriter = Callable[[ZipWriter, str], None]
Security = Literal["drop", "keep"]
STORED = 0  # zip method: no compression


@dataclass(frozen=True)
class FileIdentity:
    """What must not change about a file while it is read twice (or by two handles)."""

    device: int
    inode: int
    size: int
    mtime_ns: int

    @classmethod
    def of(cls, f: BinaryIO) -> FileIdentity:
        st = os.fstat(f.fileno())
        return cls(st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


@dataclass(frozen=True)
class RewriteOutcome:
    """Where the package went and what happened to its security entries (step 5)."""

    path: Path
    dropped_security: tuple[str, ...]
    kept_security: tuple[str, ...]


def checked_raw(reader: ZipReader, name: str) -> Iterator[bytes]:
    """An entry's stored bytes for `ZipWriter.add_raw`, CRC-32 checked (step 3).

    STORED entries are checked as they stream (the last chunk raises on a mismatch, so the
    atomic write is abandoned); DEFLATE entries are inflated and checked first, then copied
    without recompressing.
    """
    info = reader.info(name)
    if not info.is_stored:
        for _ in reader.iter_data(name):
            pass
        yield from reader.iter_raw(name)
        return
    crc = 0
    for chunk in reader.iter_raw(name):
        crc = zlib.crc32(chunk, crc)
        yield chunk
    if crc != info.crc32:
        raise CorruptEntry("CRC-32 mismatch while copying", entry=name, offset=info.offset)


def write_rewrite(
    reader: ZipReader,
    dst: str | os.PathLike[str],
    *,
    replace_entries: Mapping[str, bytes | EntryWriter] | None = None,
    drop: frozenset[str] | set[str] = frozenset(),
    security: Security,
    store: bool = False,
    unchanged: Callable[[], bool] | None = None,
    what: str = "the package",
    limits: Limits = DEFAULT_LIMITS,
) -> RewriteOutcome:
    """Steps 3 to 6: copy `reader`'s entries to `dst` atomically, in canonical order.

    `replace_entries` gives new bytes (or an `EntryWriter`) for some names, added if absent;
    names in `drop` are left out unless replaced. With `store`, every entry is written STORED
    (DEFLATE entries inflated on the way, CRC-checked), as a signed package requires.
    `unchanged()` is asked before the rename; False raises `PackageChanged`.
    """
    new = dict(replace_entries or {})
    names = reader.names()
    security_names = tuple(n for n in names if n.startswith(SECURITY_PREFIX))
    dropped = tuple(n for n in security_names if security == "drop" and n not in new)
    skip = set(drop) | set(dropped)
    order = canonical_order([*(n for n in names if n not in skip and n not in new), *new])
    target = Path(dst)
    with atomic_write(target, mode=0o644) as out:
        writer = ZipWriter(out, limits=limits)
        for n in order:
            entry = new.get(n)
            if isinstance(entry, bytes | bytearray | memoryview):
                writer.add(n, bytes(entry), compress=False if store else None)
            elif entry is not None:
                entry(writer, n)
            else:
                info = reader.info(n)
                if store and info.method != STORED:
                    # iter_data checks size and CRC-32 at the end; a mismatch breaks the writer
                    # and atomic_write discards the output.
                    writer.add_raw(replace(info, method=STORED, compressed_size=info.size), reader.iter_data(n))
                else:
                    writer.add_raw(info, checked_raw(reader, n))
        writer.close()
        if unchanged is not None and not unchanged():
            raise PackageChanged(f"{what} changed while it was being rewritten; nothing was "
                                 "written: run the command again")
    kept = tuple(n for n in security_names if n not in dropped and n not in drop)
    return RewriteOutcome(target, dropped, kept)


class PackageRewrite(contextlib.AbstractContextManager["PackageRewrite"]):
    """Steps 1 and 2 around `write_rewrite`: the package open, locked and identified.

    `reader` reads the locked handle; `handle` is that handle, for readers that want a file
    object (`Package.open(rw.handle)`). `write()` defaults to rewriting the package itself.
    """

    def __init__(self, path: str | os.PathLike[str], *, limits: Limits = DEFAULT_LIMITS) -> None:
        self.path = Path(path)
        self._limits = limits
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> PackageRewrite:
        from arfsec.container.inplace import locked

        try:
            handle = self._stack.enter_context(open(self.path, "rb", buffering=0))
        except FileNotFoundError:
            raise PathNotFound(f"{self.path} does not exist", path=str(self.path)) from None
        try:
            self._stack.enter_context(locked(handle, self.path))
            self.handle: BinaryIO = handle
            self.identity = FileIdentity.of(handle)
            zip_form: BinaryIO = handle
            self.isobmff = self.fragmented = False
            if is_isobmff_source(handle):  # rewritten through its zip form, written back as ISOBMFF
                from arfsec.container.isobmff.convert import zip_form_of
                from arfsec.container.isobmff.reader import IsobmffReader

                with IsobmffReader(handle, limits=self._limits) as r:
                    self.isobmff, self.fragmented = True, r.fragmented
                    zip_form = self._stack.enter_context(zip_form_of(r, limits=self._limits))
            self.reader = self._stack.enter_context(ZipReader(zip_form, limits=self._limits))
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stack.close()

    def unchanged(self) -> bool:
        """Step 6: the package still is the file this rewrite read."""
        try:
            return FileIdentity.of(self.handle) == self.identity and self.path.stat().st_ino == self.identity.inode
        except OSError:
            return False

    def write(self, dst: str | os.PathLike[str] | None = None, *,
              replace_entries: Mapping[str, bytes | EntryWriter] | None = None,
              drop: frozenset[str] | set[str] = frozenset(), security: Security, store: bool = False) -> RewriteOutcome:
        target = Path(self.path if dst is None else dst)
        if not self.isobmff:
            return write_rewrite(self.reader, target, replace_entries=replace_entries, drop=drop, security=security,
                                 store=store, unchanged=self.unchanged, what=str(self.path), limits=self._limits)
        from arfsec.container.isobmff.convert import through_zip_form

        with through_zip_form(target, fragmented=self.fragmented, limits=self._limits) as zipped:
            outcome = write_rewrite(self.reader, zipped, replace_entries=replace_entries, drop=drop,
                                    security=security, store=store, unchanged=self.unchanged, what=str(self.path),
                                    limits=self._limits)
            if not self.unchanged():
                raise PackageChanged(f"{self.path} changed while it was being rewritten; nothing was written")
        return replace(outcome, path=target)
