"""Deterministic writer for arfsec's canonical zip layout (ARF.md section 4).

One input gives one output, byte for byte, so a package can be rebuilt and compared, and a
signature over container facts stays meaningful. The layout:

- entries in `canonical_order`: `arf.json` first, then by UTF-8 path bytes;
- `.json` entries DEFLATE level 6, everything else STORED (so HTTP Range can seek into binary
  items); a default-compressed entry that would break `Limits.max_compression_ratio` is stored
  instead, so our reader never refuses what our writer made;
- timestamp 1980-01-01 00:00, flag bit 11 (UTF-8) on every entry, version made by unix/2.0,
  modes 0o100644 (files) and 0o40755 (directories);
- no extra fields except ZIP64 where a size, offset or count needs it, no data descriptors,
  no comments.

CRC-32 and sizes go in the local header, so each entry is measured before it is written: bytes
directly; files and streams by one pass that spools the DEFLATE output (or, for STORED
entries, re-reads the source and checks it did not change), in bounded memory. The output
needs only `write`, never `seek`, except for `add_streamed`: content that exists only as it
is made (records being decrypted or encrypted) is written once, its CRC-32 computed as it
passes and patched into the local header afterwards, which needs a seekable output (the
temporary file of `atomic_write` is one). Its bytes are the ones `add` would write.
DEFLATE output is identical for one zlib build; STORED entries are identical everywhere.

Example:

    write_package("avatar.arf", {"arf.json": doc_bytes, "meshes/body.glb": Path("body.glb")})
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import IO, BinaryIO

from arfsec._internal.atomic import atomic_write
from arfsec._internal.crc import crc32
from arfsec.container import _format as fmt
from arfsec.container._names import NameIndex, check_name
from arfsec.container.reader import EntryInfo, ZipReader
from arfsec.errors import ContainerNotCanonical, LimitExceeded, UnsafePath, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = [
    "SECURITY_PREFIX",
    "EntrySource",
    "Producer",
    "ZipWriter",
    "canonical_order",
    "check_canonical_layout",
    "write_package",
]

EntrySource = bytes | bytearray | memoryview | os.PathLike[str] | BinaryIO
#: `produce(write)` of `ZipWriter.add_streamed`: calls `write(chunk)` with the entry's bytes, in order.
Producer = Callable[[Callable[[bytes | bytearray | memoryview], None]], object]

DOCUMENT_NAME = "arf.json"
SECURITY_PREFIX = "META-INF/arfsec/"  # arfsec's own entries (ARF.md section 4)
#: The DSSE envelope of a signed package (`arfsec.security.dsse.ENVELOPE_PATH`)
SIGNATURE_ENTRY = SECURITY_PREFIX + "signature.dsse.json"
_DOS_TIME = 0  # 00:00:00
_DOS_DATE = (0 << 9) | (1 << 5) | 1  # 1980-01-01
_VERSION = 20  # 2.0: DEFLATE and directories
_VERSION_ZIP64 = 45
_FILE_ATTR = 0o100644 << 16
_DIR_ATTR = (0o40755 << 16) | 0x10  # unix mode plus the MS-DOS directory bit
_CHUNK = 1 << 20
_SPOOL_IN_MEMORY = 8 << 20
_LEVEL = 6
# Values at or above these need ZIP64. Module-level so tests can lower them and exercise the
# ZIP64 code without writing 4 GiB.
_ZIP64_LIMIT = fmt.U32_MAX
_ZIP64_COUNT_LIMIT = fmt.U16_MAX
_CRC_AT = 14  # offset of the CRC-32 in a local file header (APPNOTE 4.3.7)


def canonical_order(names: Iterable[str]) -> list[str]:
    """`arf.json` first, then every other name by its UTF-8 bytes (not by code points
    after locale collation, which differs between machines), and arfsec's own entries
    (`META-INF/arfsec/`) last.

    The signature envelope covers everything before it; kept last, it can be added or
    replaced by rewriting only the tail of the file (`arfsec.container.inplace`), so signing
    a large package does not copy it (format decision S4).
    """
    return sorted(names, key=_order_key)


def _order_key(name: str) -> tuple[int, bytes]:
    if name == DOCUMENT_NAME:
        return (0, b"")
    return (2 if name.startswith(SECURITY_PREFIX) else 1, name.encode("utf-8"))


@dataclass(frozen=True, slots=True)
class _Central:
    raw_name: bytes
    flags: int
    method: int
    crc: int
    csize: int
    size: int
    offset: int
    is_dir: bool


class ZipWriter:
    """Writes entries to `fileobj` in canonical layout; `close()` adds the central directory.

    Args:
        fileobj: binary output; only `write` and `flush` are used. It is not closed.
        limits: what our reader accepts; the writer refuses to make anything it would reject.
        canonical: require `add` calls in `canonical_order` (the default). `False` writes in
            call order, for tests and for copying foreign layouts.

    Raises (from `add`):
        UnsafePath, NameCollision: the name breaks the reader's rules.
        LimitExceeded: a count, size or ratio over `limits`.
        ValueError: out of canonical order, or the writer is closed or broken.
    """

    def __init__(self, fileobj: BinaryIO, *, limits: Limits = DEFAULT_LIMITS, canonical: bool = True) -> None:
        self._out = fileobj
        self._limits = limits
        self._canonical = canonical
        self._names = NameIndex()
        self._central: list[bytes] = []  # finished central directory records, in order
        self._last: _Central  # the entry `_commit` wrote last
        self._offset = 0
        self._total = 0
        self._cd_size = 0
        self._last_key: tuple[int, bytes] | None = None
        self._closed = False
        self._broken = False

    def __enter__(self) -> ZipWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            # An incomplete archive must not look complete: no central directory is written.
            self._closed = True

    def _admit(self, name: str) -> tuple[bool, tuple[int, bytes], bytes]:
        """Name, count and order checks, before any byte is written (a refusal leaves the output usable)."""
        limits = self._limits
        is_dir = check_name(name, limits)
        key = _order_key(name)
        if len(self._central) + 1 > limits.max_entries:
            raise LimitExceeded("max_entries", len(self._central) + 1, limits.max_entries)
        self._names.check(name, is_dir)
        if self._canonical and self._last_key is not None and key < self._last_key:
            raise ValueError(f"{name!r} added out of canonical order; sort with canonical_order()")
        return is_dir, key, name.encode("utf-8")

    def add(self, name: str, data: EntrySource, *, compress: bool | None = None) -> EntryInfo:
        """Append one entry (a name ending in `/` is a directory and takes `b""`).

        `data` is bytes, a `pathlib.Path` (any `os.PathLike`), or a binary file object read
        from its current position to EOF. A plain `str` is refused: it is ambiguous between
        content and a path. `compress=None` picks DEFLATE for `.json` names, STORED otherwise.
        """
        if self._closed or self._broken:
            raise ValueError(
                "ZipWriter is closed"
                if self._closed
                else "ZipWriter is broken after a failed write; discard its output"
            )
        if isinstance(data, str):
            raise TypeError("pass bytes for content or a pathlib.Path for a file, not str")
        limits = self._limits
        is_dir, key, raw_name = self._admit(name)
        offset = self._offset
        cd_size = self._cd_size + fmt.CENTRAL.size + len(raw_name) + 28
        if cd_size > limits.max_central_directory:
            raise LimitExceeded("max_central_directory", cd_size, limits.max_central_directory)
        want_deflate = name.endswith(".json") if compress is None else compress
        if is_dir:
            if not _is_empty(data):
                raise UnsafePath(
                    "trailing '/' is only allowed for directory entries, which hold no data",
                    entry=name,
                )
            self._commit(name, raw_name, key, fmt.STORED, 0, 0, 0, b"", None, is_dir=True)
        elif isinstance(data, bytes | bytearray | memoryview):
            self._add_bytes(name, raw_name, key, memoryview(data).cast("B"), want_deflate, compress)
        elif isinstance(data, os.PathLike):
            with open(data, "rb") as src:
                self._add_stream(name, raw_name, key, src, want_deflate, compress)
        else:
            self._add_stream(name, raw_name, key, data, want_deflate, compress)
        rec = self._last
        return EntryInfo(name, offset, rec.csize, rec.size, rec.crc, rec.method, rec.flags, is_dir)

    def add_raw(self, info: EntryInfo, chunks: Iterable[bytes]) -> EntryInfo:
        """Append an entry copied from another archive: its stored bytes, as they are.

        `info` (from `ZipReader.info`) gives the name, method, CRC-32 and sizes; `chunks`
        (from `ZipReader.iter_raw`) the stored, possibly compressed, bytes. Nothing is
        recompressed, so re-writing a package (to add a signature) costs one copy and the
        copied entry keeps the bytes that were verified; the headers are this writer's
        canonical ones. The caller vouches for the CRC-32: verify the entry first
        (`ZipReader.iter_data`). Raises as `add`, and `UsageError` if `chunks` do not add up
        to `info.compressed_size`.
        """
        if self._closed or self._broken:
            raise ValueError("ZipWriter is closed or broken")
        if info.method not in (fmt.STORED, fmt.DEFLATED):
            raise ValueError(f"cannot copy an entry with method {info.method}")
        name = info.name
        is_dir, key, raw_name = self._admit(name)
        offset = self._offset
        if is_dir:
            self._commit(name, raw_name, key, fmt.STORED, 0, 0, 0, b"", None, is_dir=True)
        else:
            self._check_size(name, info.size)
            self._commit(name, raw_name, key, info.method, info.crc32, info.compressed_size,
                         info.size, None, _ChunkReader(chunks))  # type: ignore[arg-type]
        rec = self._last
        return EntryInfo(name, offset, rec.csize, rec.size, rec.crc, rec.method, rec.flags, is_dir)

    def add_streamed(self, name: str, size: int, produce: Producer) -> EntryInfo:
        """Append a STORED entry of exactly `size` bytes that `produce(write)` makes as it goes.

        For bytes that exist only while they are made, such as records being decrypted into
        a reused buffer: each `write(chunk)` goes straight to the output (the chunk may be
        reused once `write` returns), the CRC-32 is computed on the way and patched into the
        local header at the end, so the entry is written once and never spooled. The output
        must be seekable. Raises as `add`; `UsageError` (and a broken writer) if `produce`
        writes more or fewer than `size` bytes; whatever `produce` raises breaks the writer.
        """
        if self._closed or self._broken:
            raise ValueError("ZipWriter is closed or broken")
        if not _seekable(self._out):
            raise ValueError("add_streamed needs a seekable output (the CRC-32 is patched in afterwards)")
        is_dir, key, raw_name = self._admit(name)
        if is_dir:
            raise UnsafePath("a streamed entry holds data; a name ending in '/' is a directory", entry=name)
        cd_size = self._cd_size + fmt.CENTRAL.size + len(raw_name) + 28
        if cd_size > self._limits.max_central_directory:
            raise LimitExceeded("max_central_directory", cd_size, self._limits.max_central_directory)
        self._check_size(name, size)
        offset = self._offset
        out = self._out
        header = self._local_header(raw_name, fmt.STORED, 0, size, size)
        state = [0, 0]  # CRC-32, bytes written

        def write(chunk: bytes | bytearray | memoryview) -> None:
            n = len(chunk)
            if state[1] + n > size:
                raise UsageError(f"entry {name!r} is longer than the {size} bytes it declared")
            state[0] = crc32(chunk, state[0])
            state[1] += n
            out.write(chunk)

        try:
            start = out.tell()
            out.write(header)
            produce(write)
            if state[1] != size:
                raise UsageError(f"entry {name!r} holds {state[1]} bytes, not the {size} it declared")
            end = out.tell()
            out.seek(start + _CRC_AT)
            out.write(state[0].to_bytes(4, "little"))
            out.seek(end)
        except BaseException:
            self._broken = True
            raise
        self._offset += len(header) + size
        self._total += size
        self._register(_Central(raw_name, fmt.FLAG_UTF8, fmt.STORED, state[0], size, size, offset, False), key, name)
        return EntryInfo(name, offset, size, size, state[0], fmt.STORED, fmt.FLAG_UTF8, False)

    @classmethod
    def continuing(cls, fileobj: BinaryIO, reader: ZipReader, keep: int, *,
                   limits: Limits = DEFAULT_LIMITS) -> ZipWriter:
        """A writer that carries on after the first `keep` entries of `reader`'s archive.

        Nothing of those entries is written again: `fileobj` receives only what is added
        next, then the central directory (theirs included) and end records, all as if one
        writer had made the whole archive, with offsets counted from the end of the kept
        entries. That is the tail `arfsec.container.inplace` swaps in. The archive must be
        in canonical layout (`check_canonical_layout`), which this relies on for the
        length of each kept local header.
        """
        writer = cls(fileobj, limits=limits)
        for info in sorted(reader.entries, key=lambda e: e.offset)[:keep]:
            if info.offset != writer._offset:
                raise ValueError(f"{info.name!r} does not follow the entry before it (canonical layout needed)")
            is_dir, key, raw_name = writer._admit(info.name)
            header = _canonical_local_header(raw_name, info.method, info.crc32, info.compressed_size, info.size,
                                             info.offset)
            writer._offset += len(header) + info.compressed_size
            writer._total += info.size
            writer._register(_Central(raw_name, fmt.FLAG_UTF8, info.method, info.crc32, info.compressed_size,
                                      info.size, info.offset, is_dir), key, info.name)
        return writer

    def close(self) -> None:
        """Write the central directory and end records (ZIP64 ones when needed)."""
        if self._closed:
            return
        if self._broken:
            raise ValueError("ZipWriter is broken after a failed write; discard its output")
        self._closed = True
        cd_offset = self._offset
        out = self._out
        for start in range(0, len(self._central), 4096):
            out.write(b"".join(self._central[start : start + 4096]))
        batch: list[bytes] = []
        cd_size = self._cd_size
        count = len(self._central)
        eocd64_offset = cd_offset + cd_size
        if count >= _ZIP64_COUNT_LIMIT or cd_size >= _ZIP64_LIMIT or cd_offset >= _ZIP64_LIMIT:
            batch.append(
                fmt.EOCD64.pack(
                    fmt.SIG_EOCD64,
                    fmt.EOCD64.size - 12,
                    (fmt.SYSTEM_UNIX << 8) | _VERSION_ZIP64,
                    _VERSION_ZIP64,
                    0,
                    0,
                    count,
                    count,
                    cd_size,
                    cd_offset,
                )
            )
            batch.append(fmt.LOCATOR.pack(fmt.SIG_LOCATOR, 0, eocd64_offset, 1))
            count = min(count, fmt.U16_MAX)
            cd_size = min(cd_size, fmt.U32_MAX)
            cd_offset = min(cd_offset, fmt.U32_MAX)
        batch.append(fmt.EOCD.pack(fmt.SIG_EOCD, 0, 0, count, count, cd_size, cd_offset, 0))
        out.write(b"".join(batch))
        out.flush()

    # ------------------------------------------------------------------ internals

    def _add_bytes(
        self,
        name: str,
        raw_name: bytes,
        key: tuple[int, bytes],
        data: memoryview,
        want_deflate: bool,
        compress: bool | None,
    ) -> None:
        size = len(data)
        self._check_size(name, size)
        crc = crc32(data)
        payload: bytes | memoryview = data
        method = fmt.STORED
        if want_deflate:
            co = zlib.compressobj(_LEVEL, zlib.DEFLATED, -zlib.MAX_WBITS)
            deflated = co.compress(data) + co.flush()
            if self._deflate_allowed(name, size, len(deflated), compress):
                payload, method = deflated, fmt.DEFLATED
        self._commit(name, raw_name, key, method, crc, len(payload), size, payload, None)

    def _add_stream(
        self,
        name: str,
        raw_name: bytes,
        key: tuple[int, bytes],
        src: IO[bytes],
        want_deflate: bool,
        compress: bool | None,
    ) -> None:
        seekable = _seekable(src)
        with tempfile.SpooledTemporaryFile(max_size=_SPOOL_IN_MEMORY) as spool_raw:
            if not seekable:
                # One copy makes it re-readable; the copy costs disk, not memory.
                shutil.copyfileobj(src, spool_raw, _CHUNK)
                spool_raw.seek(0)
                src = spool_raw
            start = src.tell()
            with tempfile.SpooledTemporaryFile(max_size=_SPOOL_IN_MEMORY) as spool:
                co = zlib.compressobj(_LEVEL, zlib.DEFLATED, -zlib.MAX_WBITS)
                crc = size = csize = 0
                while chunk := src.read(_CHUNK):
                    crc = crc32(chunk, crc)
                    size += len(chunk)
                    self._check_size(name, size)
                    if want_deflate:
                        part = co.compress(chunk)
                        csize += len(part)
                        spool.write(part)
                if want_deflate:
                    part = co.flush()
                    csize += len(part)
                    spool.write(part)
                if want_deflate and self._deflate_allowed(name, size, csize, compress):
                    spool.seek(0)
                    self._commit(name, raw_name, key, fmt.DEFLATED, crc, csize, size, None, spool)
                else:
                    src.seek(start)
                    self._commit(name, raw_name, key, fmt.STORED, crc, size, size, None, src, verify=True)

    def _check_size(self, name: str, size: int) -> None:
        limits = self._limits
        if size > limits.max_entry_size:
            raise LimitExceeded("max_entry_size", size, limits.max_entry_size, f"entry {name!r}")
        if self._total + size > limits.max_total_size:
            raise LimitExceeded("max_total_size", self._total + size, limits.max_total_size, f"entry {name!r}")

    def _deflate_allowed(self, name: str, size: int, csize: int, compress: bool | None) -> bool:
        limits = self._limits
        if size < limits.ratio_exempt_below or size <= csize * limits.max_compression_ratio:
            return True
        if compress is None:
            return False  # default choice: STORED keeps the package readable
        raise LimitExceeded(
            "max_compression_ratio",
            round(size / max(csize, 1), 1),
            limits.max_compression_ratio,
            f"entry {name!r}",
        )

    def _commit(
        self,
        name: str,
        raw_name: bytes,
        key: tuple[int, bytes],
        method: int,
        crc: int,
        csize: int,
        size: int,
        payload: bytes | memoryview | None,
        stream: IO[bytes] | None,
        *,
        is_dir: bool = False,
        verify: bool = False,
    ) -> None:
        """Write header and data; after the first byte any failure breaks the writer."""
        offset = self._offset
        flags = fmt.FLAG_UTF8
        header = self._local_header(raw_name, method, crc, csize, size)
        written = 0
        try:
            self._out.write(header)
            written = len(header)
            if payload is not None:
                self._out.write(payload)
                written += len(payload)
            elif stream is not None:
                check = 0
                got = 0
                while chunk := stream.read(_CHUNK):
                    check = crc32(chunk, check) if verify else 0
                    got += len(chunk)
                    if got > csize:
                        break
                    self._out.write(chunk)
                written += got
                if got != csize or (verify and check != crc):
                    raise UsageError(f"source of {name!r} changed while it was being written")
        except BaseException:
            self._broken = True
            raise
        self._offset += written
        self._total += size
        self._register(_Central(raw_name, flags, method, crc, csize, size, offset, is_dir), key, name)

    def _local_header(self, raw_name: bytes, method: int, crc: int, csize: int, size: int) -> bytes:
        """The local header, name and ZIP64 extra of the next entry (at `self._offset`)."""
        return _canonical_local_header(raw_name, method, crc, csize, size, self._offset)

    def _register(self, rec: _Central, key: tuple[int, bytes], name: str) -> None:
        self._last_key = key
        self._names.add(name, rec.is_dir)
        self._last = rec
        record = _central_record(rec)
        self._central.append(record)
        self._cd_size += len(record)


def _central_record(rec: _Central) -> bytes:
    extra_values = []
    size, csize, offset = rec.size, rec.csize, rec.offset
    if size >= _ZIP64_LIMIT:
        extra_values.append(size)
        size = fmt.U32_MAX
    if csize >= _ZIP64_LIMIT:
        extra_values.append(csize)
        csize = fmt.U32_MAX
    if offset >= _ZIP64_LIMIT:
        extra_values.append(offset)
        offset = fmt.U32_MAX
    extra = b""
    if extra_values:
        extra = fmt.EXTRA_ZIP64.to_bytes(2, "little") + (8 * len(extra_values)).to_bytes(2, "little")
        extra += b"".join(v.to_bytes(8, "little") for v in extra_values)
    version = _VERSION_ZIP64 if extra_values else _VERSION
    return (
        fmt.CENTRAL.pack(
            fmt.SIG_CENTRAL,
            (fmt.SYSTEM_UNIX << 8) | version,
            version,
            rec.flags,
            rec.method,
            _DOS_TIME,
            _DOS_DATE,
            rec.crc,
            csize,
            size,
            len(rec.raw_name),
            len(extra),
            0,
            0,
            0,
            _DIR_ATTR if rec.is_dir else _FILE_ATTR,
            offset,
        )
        + rec.raw_name
        + extra
    )


def _is_empty(data: EntrySource) -> bool:
    if isinstance(data, bytes | bytearray | memoryview):
        return len(data) == 0
    return False


def _seekable(src: IO[bytes]) -> bool:
    try:
        return bool(src.seekable())
    except (AttributeError, OSError, ValueError):
        return False


def write_package(
    path: str | os.PathLike[str],
    entries: Mapping[str, bytes | os.PathLike[str]],
    *,
    limits: Limits = DEFAULT_LIMITS,
    compress: Mapping[str, bool] | None = None,
) -> None:
    """Write `entries` in canonical order to `path`, atomically (temp file, fsync, rename).

    `compress` overrides the per-name default (`.json` DEFLATE, else STORED). On any error the
    previous file at `path`, if any, is untouched.
    """
    overrides = compress or {}
    with atomic_write(path, mode=0o644) as out:
        writer = ZipWriter(out, limits=limits)
        for name in canonical_order(entries):
            writer.add(name, entries[name], compress=overrides.get(name))
        writer.close()


# --- copying entries and checking a signed package's layout (used by arfsec.security) ------


class _ChunkReader:
    """`read()` over a chunk iterator, for `_commit`'s copy loop (chunk sizes as they come)."""

    def __init__(self, chunks: Iterable[bytes]) -> None:
        self._it = iter(chunks)

    def read(self, _n: int = -1) -> bytes:
        return next(self._it, b"")


def _canonical_local_header(raw_name: bytes, method: int, crc: int, csize: int, size: int,
                            offset: int) -> bytes:
    """The local header `_commit` writes for these values (name and ZIP64 extra included)."""
    local_zip64 = size >= _ZIP64_LIMIT or csize >= _ZIP64_LIMIT
    version = _VERSION_ZIP64 if local_zip64 or offset >= _ZIP64_LIMIT else _VERSION
    extra = b""
    lsize, lcsize = size, csize
    if local_zip64:
        extra = fmt.EXTRA_ZIP64.to_bytes(2, "little") + (16).to_bytes(2, "little")
        extra += size.to_bytes(8, "little") + csize.to_bytes(8, "little")
        lsize = lcsize = fmt.U32_MAX
    return fmt.LOCAL.pack(fmt.SIG_LOCAL, version, fmt.FLAG_UTF8, method, _DOS_TIME, _DOS_DATE, crc,
                          lcsize, lsize, len(raw_name), len(extra)) + raw_name + extra


def _canonical_end_records(count: int, cd_offset: int, cd_size: int) -> bytes:
    """The end records `close` writes (ZIP64 record and locator first when needed)."""
    parts = []
    if count >= _ZIP64_COUNT_LIMIT or cd_size >= _ZIP64_LIMIT or cd_offset >= _ZIP64_LIMIT:
        parts.append(fmt.EOCD64.pack(fmt.SIG_EOCD64, fmt.EOCD64.size - 12,
                                     (fmt.SYSTEM_UNIX << 8) | _VERSION_ZIP64, _VERSION_ZIP64, 0, 0,
                                     count, count, cd_size, cd_offset))
        parts.append(fmt.LOCATOR.pack(fmt.SIG_LOCATOR, 0, cd_offset + cd_size, 1))
        count = min(count, fmt.U16_MAX)
        cd_size = min(cd_size, fmt.U32_MAX)
        cd_offset = min(cd_offset, fmt.U32_MAX)
    parts.append(fmt.EOCD.pack(fmt.SIG_EOCD, 0, 0, count, count, cd_size, cd_offset, 0))
    return b"".join(parts)


def check_canonical_layout(reader: ZipReader) -> None:
    """Raise `ContainerNotCanonical` unless the archive is byte for byte what `ZipWriter` makes
    of its entries: canonical order, local headers, central directory and end records.

    A signature over entry contents says nothing about header fields such as times, versions,
    attributes or extra fields; requiring the canonical layout of a signed package leaves no
    byte in the file that the signature does not pin (any single-byte change is refused). The
    entry data itself (and so the DEFLATE stream of a copied entry) is free. Reads every local
    header and the central directory, no entry data. Call `reader.verify_layout()` first: it
    proves the entries lie back to back from offset 0.
    """
    by_offset = sorted(reader.entries, key=lambda e: e.offset)
    names = [e.name for e in by_offset]
    ordered = canonical_order(names)
    if names != ordered:
        first = next(a for a, b in zip(names, ordered, strict=True) if a != b)
        raise ContainerNotCanonical("entries are not in canonical order", entry=first)
    records: list[bytes] = []
    for info in by_offset:
        raw_name = info.name.encode("utf-8")
        expected = _canonical_local_header(raw_name, info.method, info.crc32,
                                           info.compressed_size, info.size, info.offset)
        if reader.data_offset(info.name) != info.offset + len(expected) or reader.raw_range(
            info.offset, len(expected)
        ) != expected:
            raise ContainerNotCanonical(
                "local header differs from the canonical one (time, version, flags or extra field)",
                entry=info.name,
                offset=info.offset,
            )
        records.append(_central_record(_Central(raw_name, fmt.FLAG_UTF8, info.method, info.crc32,
                                                info.compressed_size, info.size, info.offset,
                                                info.is_dir)))
    cd_offset, cd_size = reader.central_directory
    if reader.raw_range(cd_offset, cd_size) != b"".join(records):
        raise ContainerNotCanonical(
            "central directory differs from the canonical one (order, attributes, versions or "
            "extra fields)",
            offset=cd_offset,
        )
    end = cd_offset + cd_size
    if reader.raw_range(end, reader.file_size - end) != _canonical_end_records(len(records),
                                                                              cd_offset, cd_size):
        raise ContainerNotCanonical("end records differ from the canonical ones", offset=end)
