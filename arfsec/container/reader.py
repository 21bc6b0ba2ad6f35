"""Hardened, lazy zip reader for ARF packages (ARF.md section 4, SECURITY.md sections 0 and 7).

The reader parses the zip structure itself with `struct` and uses `zlib` only to inflate. It does
not use `zipfile` for any decision: `zipfile`'s answers depend on the CPython patch level
(3.11.7 reads overlapping entries, CVE-2024-0450) and it keeps duplicates, stray bytes and
symlinks. There is exactly one parse, so a verifier and an installer built on this class cannot
see different archives (the Android "Master Key" lesson).

Work is split so that opening costs only the end records plus the central directory, which is
what partial access (HTTP Range) needs:

At open (reads the last 42 bytes, the ZIP64 end record if any, and the central directory):
- the end of central directory record ends the file exactly (no zip comment, no appended bytes:
  `StrayBytes`); single disk only (`UnsupportedEntry`); ZIP64 end record and locator are
  consistent with the classic record (`ContainerError`);
- the declared entry count and central directory size are checked against `Limits` before
  anything is parsed (`LimitExceeded`), and a count that cannot fit in the declared size is
  refused (`ContainerError`); the central directory ends where the end records begin;
- each central directory record: safe, unambiguous UTF-8 name (`UnsafePath`), no duplicates
  or case/NFC collisions (`NameCollision`), no encryption, patch data or methods other than
  STORE/DEFLATE (`UnsupportedEntry`), only regular files and directories (`UnsupportedEntry`),
  declared sizes and DEFLATE ratio within `Limits` (`LimitExceeded`), STORED sizes equal
  (`HeaderMismatch`);
- layout from the central directory alone: the lowest local header sits at offset 0
  (`StrayBytes`), and the minimum span of every entry (30 + name + compressed size, plus 12
  for a data descriptor) ends before the next entry and before the central directory
  (`OverlappingEntries`: Fifield's overlapping zip bomb, on every Python version).

At read (reads only that entry's local header, data and data descriptor):
- the local header agrees with the central directory on signature, name bytes, method, flags,
  CRC and sizes (or, with flag bit 3, the data descriptor does) (`HeaderMismatch`);
- the exact span, now known with the local extra field and the descriptor, still ends before the
  next entry (`OverlappingEntries`);
- inflate runs in chunks with a hard cap on produced bytes (declared size + 1, so extra output is
  detected without trusting the declared size): `CorruptEntry`, or `LimitExceeded` at the
  `max_entry_size` cap; a truncated stream, bytes after the end of the stream and a CRC-32
  mismatch are `CorruptEntry`.

`verify_layout()` reads every local header and demands that entries lie back to back from
offset 0 up to the central directory (`StrayBytes` names the first unexplained byte).
`verify()` additionally inflates every entry and checks its CRC.

Every error names the entry and a byte offset: for checks on a central directory record, the
offset of that record; for layout and local header checks, the offset of the local header (or of
the first stray byte). The ZIP64 extra field is read the APPNOTE 4.5.3 way (only the saturated
fields, in fixed order), as `zipfile` does. Data descriptors are accepted with or without their
signature, with 8-byte sizes exactly when the local header carries a ZIP64 extra field.

The reader is not thread-safe: it owns one file position. Streams from `open()` seek before
every read, so several may be interleaved with `read()` calls on one thread.

Example:

    with ZipReader("avatar.arf") as zr:
        doc = zr.read("arf.json")
        header = zr.read_range("meshes/body.glb", 0, 12)
"""

from __future__ import annotations

import io
import os
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, BinaryIO, NamedTuple, TypeVar

from arfsec._internal.crc import crc32
from arfsec.container import _format as fmt
from arfsec.container._names import NameIndex, check_name, decode_name
from arfsec.container.inplace import check_no_journal
from arfsec.errors import (
    ContainerError,
    CorruptEntry,
    EntryNotFound,
    HeaderMismatch,
    LimitExceeded,
    OverlappingEntries,
    StrayBytes,
    UnsafePath,
    UnsupportedEntry,
)
from arfsec.limits import DEFAULT_LIMITS, Limits

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

__all__ = ["EntryInfo", "Source", "ZipReader"]

Source = str | os.PathLike[str] | bytes | bytearray | memoryview | BinaryIO

_CHUNK = 1 << 20  # bytes per read of entry data; also the most a stream keeps in memory
_S_IFMT = 0o170000
_S_IFREG = 0o100000
_S_IFDIR = 0o040000
# Minimum data descriptor: crc-32 + two 32-bit sizes, no signature.
_MIN_DESCRIPTOR = 12
# How far back from the end we look for a misplaced end record, only to explain the error.
_DIAGNOSE_TAIL = fmt.EOCD.size + fmt.U16_MAX
_UNIX_SYSTEMS = (fmt.SYSTEM_UNIX, fmt.SYSTEM_DARWIN)
# Flags we accept: DEFLATE options (bits 1-2, informational), data descriptor, UTF-8. Any
# other bit is encryption, patch data or unknown: refused.
_REFUSED_FLAGS = 0xFFFF & ~(0x0006 | fmt.FLAG_DATA_DESCRIPTOR | fmt.FLAG_UTF8)
_Chunk = TypeVar("_Chunk", bytes, bytes | memoryview)


@dataclass(frozen=True, slots=True)
class EntryInfo:
    """One central directory record, after validation.

    `offset` is the local header's offset; the data offset depends on the local extra field
    and is known only once that header is read (`ZipReader.data_offset`).
    """

    name: str
    offset: int
    compressed_size: int
    size: int
    crc32: int
    method: int
    flags: int
    is_dir: bool

    @property
    def is_stored(self) -> bool:
        return self.method == fmt.STORED

    @property
    def has_data_descriptor(self) -> bool:
        return bool(self.flags & fmt.FLAG_DATA_DESCRIPTOR)


# EntryInfo's fields as a tuple: name, offset, compressed size, size, crc-32, method, flags, dir.
_Record = tuple[str, int, int, int, int, int, int, bool]


class _Span(NamedTuple):
    data_offset: int
    end: int  # one past the last byte of the entry, data descriptor included


def read_exactly(fp: BinaryIO, offset: int, n: int, size: int, *, entry: str | None = None) -> bytes:
    """Exactly `n` bytes at `offset` of a `size`-byte file, or `ContainerError` naming the entry
    and offset if the file is shorter (or got shorter while open). Short reads are legal for raw
    files and network streams, so they are continued; shared by the zip and ISOBMFF readers."""
    if offset < 0 or offset + n > size:
        raise ContainerError(f"truncated: needs {n} bytes at offset {offset} of a {size}-byte file",
                             entry=entry, offset=offset)
    fp.seek(offset)
    data = fp.read(n)
    if len(data) != n:
        parts = [data]
        got = len(data)
        while got < n:
            more = fp.read(n - got)
            if not more:
                raise ContainerError(f"file ended after {got} of {n} bytes (changed while open?)",
                                     entry=entry, offset=offset + got)
            parts.append(more)
            got += len(more)
        data = b"".join(parts)
    return data


class ZipReader:
    """Validated, lazy view of a zip archive; see the module docstring for what is checked when.

    Args:
        source: a path, the archive bytes, or a seekable binary file object. File objects are
            used only through `seek` (`SEEK_END` once, for the size), `tell` and `read`, so an
            HTTP Range file plugs in here, and are never read whole. Short reads are retried.
            The reader closes only files it opened itself.
        limits: bounds for counts, sizes and ratios.

    Raises:
        ContainerError: any subclass, naming the entry and byte offset at fault;
            `InterruptedWrite` for a file with a rollback journal (`arfsec.container.inplace`).
        LimitExceeded: a declared count or size is over `limits`.
    """

    def __init__(self, source: Source, *, limits: Limits = DEFAULT_LIMITS) -> None:
        self._limits = limits
        self._fp, self._owned = _open_source(source)
        self._closed = False
        # Central directory order. Records are plain tuples in EntryInfo field order, turned
        # into EntryInfo only when asked for: a frozen dataclass costs ~0.9 us to build, a
        # quarter of the whole per-entry parse.
        self._records: dict[str, _Record] = {}
        self._infos: dict[str, EntryInfo] = {}
        self._next_start: dict[str, int] = {}
        self._spans: dict[str, _Span] = {}
        self._by_offset: list[str] = []
        self._layout: list[tuple[int, int, str]] = []
        # Entries whose bytes are kept after their first read (see `keep_read`).
        self._keep: frozenset[str] = frozenset()
        self._kept: dict[str, bytes] = {}
        self.inflations: dict[str, int] = {}
        try:
            # A package on disk with a rollback journal may have a half-written tail.
            path = source if isinstance(source, str | os.PathLike) else getattr(self._fp, "name", None)
            if isinstance(path, str | os.PathLike):
                check_no_journal(path, self._fp)
            self._fp.seek(0, os.SEEK_END)
            self._size = self._fp.tell()
            self._parse()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ public API

    @property
    def entries(self) -> list[EntryInfo]:
        """Entries in central directory order (a fresh list)."""
        return [self.info(name) for name in self._records]

    @property
    def file_size(self) -> int:
        return self._size

    @property
    def central_directory(self) -> tuple[int, int]:
        """(offset, size) of the central directory: container-level facts worth signing."""
        return self._cd_offset, self._cd_size

    @property
    def is_zip64(self) -> bool:
        return self._zip64

    @property
    def closed(self) -> bool:
        return self._closed

    def names(self) -> list[str]:
        return list(self._records)

    def info(self, name: str) -> EntryInfo:
        """Raises `EntryNotFound`."""
        info = self._infos.get(name)
        if info is None:
            record = self._records.get(name)
            if record is None:
                raise EntryNotFound("no such entry in the container", entry=name)
            info = self._infos[name] = EntryInfo(*record)
        return info

    def __contains__(self, name: object) -> bool:
        return name in self._records

    def __len__(self) -> int:
        return len(self._records)

    def data_offset(self, name: str) -> int:
        """Offset of the entry's first data byte; reads and checks its local header."""
        return self._span(self.info(name)).data_offset

    def read(self, name: str) -> bytes:
        """The entry's bytes, after header, size and CRC-32 checks.

        Raises:
            EntryNotFound, HeaderMismatch, OverlappingEntries, CorruptEntry, LimitExceeded.
        """
        kept = self._kept.get(name)
        if kept is not None:
            return kept
        info = self.info(name)
        data = b"".join(self._iter_data(info))
        if not info.is_stored:
            self.inflations[name] = self.inflations.get(name, 0) + 1
        if name in self._keep:
            self._kept[name] = data
        return data

    def keep_read(self, names: Iterable[str]) -> None:
        """Keep the bytes of these entries after their first `read`, until `release_kept`.

        One operation that reads an entry several times (validation: N data items that are
        slices of one DEFLATE entry) then inflates and CRC-checks it once. The caller chooses
        the entries, so it decides what memory this costs.
        """
        self._keep = frozenset(names)

    def release_kept(self) -> None:
        self._keep = frozenset()
        self._kept.clear()

    def open(self, name: str) -> BinaryIO:
        """Stream an entry in bounded memory.

        The local header is checked now; the CRC-32 is checked when the stream reaches EOF, so
        data is unverified until `read()` has returned `b""`. A `CorruptEntry` is raised from
        the `read` call that reaches the problem.
        """
        info = self.info(name)
        self._span(info)
        raw = _ChunkStream(self._iter_data(info))
        return io.BufferedReader(raw, buffer_size=64 * 1024)

    def iter_data(self, name: str) -> Iterator[bytes]:
        """The entry's bytes as chunks of at most 1 MiB, with the checks of `read`.

        For consumers that hash or copy an entry in bounded memory without the extra copy a
        file-like `open()` stream makes. Size and CRC-32 are checked after the last chunk, so
        the data is verified only once the iterator is exhausted without raising.
        """
        return self._iter_data(self.info(name))

    def iter_data_into(self, name: str, buffer: bytearray) -> Iterator[bytes | memoryview]:
        """`iter_data`, but a STORED entry is read into `buffer`, `len(buffer)` bytes at a time,
        each chunk a view of it that is valid until the next one.

        No allocation per chunk: for hashing gigabytes that saves the page faults of a fresh
        megabyte per read (PERF.md section 1). DEFLATE entries yield fresh chunks as `iter_data`.
        """
        info = self.info(name)
        if info.method != fmt.STORED or not buffer:
            return self._iter_data(info)
        return self._checked(info, self._iter_stored_into(info, self._span(info).data_offset, memoryview(buffer)))

    def iter_raw(self, name: str) -> Iterator[bytes]:
        """The entry's stored bytes (compressed, for DEFLATE) as chunks, after the header checks.

        For copying an entry into another archive without recompressing it. Nothing is
        inflated and no CRC-32 is checked: callers must already have verified the entry
        (`iter_data`) and must guard against the file changing in between.
        """
        info = self.info(name)
        return self._iter_stored(info, self._span(info).data_offset)

    def raw_range(self, offset: int, length: int) -> bytes:
        """`length` bytes of the archive itself at `offset` (headers, central directory).

        For checks of container-level facts such as `check_canonical_layout`; no validation.
        Raises `ContainerError` if the range runs past the end of the file.
        """
        return self._read_at(offset, length)

    def read_range(self, name: str, start: int, end: int) -> bytes:
        """Bytes `[start, end)` of a STORED entry, read without touching the rest.

        No CRC-32 check is possible on a part of an entry: callers that need integrity must
        check a hash of the range (the signed manifest lists item hashes) or use `read`.

        Raises:
            UnsupportedEntry: the entry is compressed, so it has no random access.
            ValueError: unless `0 <= start <= end <= size`.
        """
        info = self.info(name)
        if info.method != fmt.STORED:
            raise UnsupportedEntry(
                "random access needs a STORED entry; this one is DEFLATE-compressed",
                entry=name,
                offset=info.offset,
            )
        if not 0 <= start <= end <= info.size:
            raise ValueError(f"range [{start}, {end}) is not inside 0..{info.size} of {name!r}")
        span = self._span(info)
        if start == end:
            return b""
        return self._read_at(span.data_offset + start, end - start, entry=name)

    def read_range_into(self, name: str, start: int, buf: bytearray | memoryview) -> None:
        """Fill `buf` with bytes `[start, start + len(buf))` of a STORED entry, with no new allocation.

        The zero-copy twin of `read_range`, for hot loops that reuse one buffer (decrypting a
        protected item record batch by batch): a fresh megabyte per read costs more in page
        faults than the read itself on this kind of machine (PERF.md section 1).
        """
        mv = memoryview(buf).cast("B")
        info = self.info(name)
        if info.method != fmt.STORED:
            raise UnsupportedEntry(
                "random access needs a STORED entry; this one is DEFLATE-compressed", entry=name, offset=info.offset
            )
        end = start + len(mv)
        if not 0 <= start <= end <= info.size:
            raise ValueError(f"range [{start}, {end}) is not inside 0..{info.size} of {name!r}")
        offset = self._span(info).data_offset + start
        if offset + len(mv) > self._size:
            raise ContainerError(f"truncated: needs {len(mv)} bytes at offset {offset} of a {self._size}-byte file",
                                 entry=name, offset=offset)
        self._fp.seek(offset)
        got = 0
        while got < len(mv):
            n = self._fp.readinto(mv[got:])  # type: ignore[attr-defined]
            if not n:
                raise ContainerError(f"file ended after {got} of {len(mv)} bytes (changed while open?)",
                                     entry=name, offset=offset + got)
            got += n

    def verify_layout(self) -> None:
        """Read every local header and require entries back to back from 0 to the CD.

        Raises:
            StrayBytes: bytes that belong to no entry, with the offset of the first one.
            HeaderMismatch, OverlappingEntries: as for `read`.
        """
        expected = 0
        for name in self._by_offset:
            info = self.info(name)
            if info.offset != expected:
                raise StrayBytes(
                    f"{info.offset - expected} bytes belong to no entry (before this one)",
                    entry=info.name,
                    offset=expected,
                )
            expected = self._span(info).end
        if expected != self._cd_offset:
            raise StrayBytes(
                f"{self._cd_offset - expected} bytes between the last entry and the central directory",
                offset=expected,
            )

    def verify(self) -> None:
        """`verify_layout`, then inflate every entry and check its size and CRC-32."""
        self.verify_layout()
        for name in self._records:
            for _ in self._iter_data(self.info(name)):
                pass

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._owned:
                self._fp.close()

    def __enter__(self) -> ZipReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<ZipReader {len(self._records)} entries, {self._size} bytes>"

    # ------------------------------------------------------------------ I/O

    def _read_at(self, offset: int, n: int, *, entry: str | None = None) -> bytes:
        return read_exactly(self._fp, offset, n, self._size, entry=entry)

    # ------------------------------------------------------------------ open-time checks

    def _parse(self) -> None:
        end_pos, tail = self._find_end_record()
        (_, disk, cd_disk, n_disk, n_total, cd_size, cd_offset, _) = fmt.EOCD.unpack_from(
            tail, len(tail) - fmt.EOCD.size
        )
        self._zip64 = False
        cd_end_expected = end_pos
        locator_pos = end_pos - fmt.LOCATOR.size
        if len(tail) >= fmt.EOCD.size + fmt.LOCATOR.size and _sig(tail) == fmt.SIG_LOCATOR:
            classic = (disk, cd_disk, n_disk, n_total, cd_size, cd_offset)
            disk, cd_disk, n_disk, n_total, cd_size, cd_offset, eocd64_pos = self._parse_zip64(
                tail, locator_pos, classic
            )
            self._zip64 = True
            cd_end_expected = eocd64_pos
        if disk != 0 or cd_disk != 0 or n_disk != n_total:
            raise UnsupportedEntry("multi-disk (split) archives are not supported", offset=end_pos)

        # Bounds before parsing: a hostile count or size must not cost time or memory.
        where = "end of central directory"
        if n_total > self._limits.max_entries:
            raise LimitExceeded("max_entries", n_total, self._limits.max_entries, where)
        if cd_size > self._limits.max_central_directory:
            raise LimitExceeded("max_central_directory", cd_size, self._limits.max_central_directory, where)
        if n_total * fmt.CENTRAL.size > cd_size:
            raise ContainerError(
                f"central directory claims {n_total} entries but is only {cd_size} bytes "
                f"(each needs at least {fmt.CENTRAL.size})",
                offset=cd_offset,
            )
        cd_end = cd_offset + cd_size
        if cd_end > cd_end_expected:
            raise ContainerError(
                f"central directory [{cd_offset}, {cd_end}) runs into the end records at {cd_end_expected}",
                offset=cd_offset,
            )
        if cd_end < cd_end_expected:
            raise StrayBytes(
                f"{cd_end_expected - cd_end} bytes between the central directory and the end records",
                offset=cd_end,
            )
        if n_total == 0 and cd_offset != 0:
            raise StrayBytes(f"{cd_offset} bytes before the central directory", offset=0)
        self._cd_offset = cd_offset
        self._cd_size = cd_size
        cd = self._read_at(cd_offset, cd_size) if cd_size else b""
        self._parse_central_directory(cd, n_total)
        self._check_layout()

    def _find_end_record(self) -> tuple[int, bytes]:
        """Position of the classic end record, which must be the file's last 22 bytes.

        Also returns the bytes read (up to 20 more, where a ZIP64 locator would sit)."""
        size = self._size
        if size < fmt.EOCD.size:
            raise ContainerError(f"{size}-byte file is too short to be a zip archive", offset=0)
        tail_len = min(size, fmt.EOCD.size + fmt.LOCATOR.size)
        tail = self._read_at(size - tail_len, tail_len)
        sig, *_, comment_len = fmt.EOCD.unpack_from(tail, tail_len - fmt.EOCD.size)
        if sig == fmt.SIG_EOCD and comment_len == 0:
            return size - fmt.EOCD.size, tail
        raise self._diagnose_bad_end()

    def _diagnose_bad_end(self) -> ContainerError:
        """The error explaining why the file does not end with an end record."""
        size = self._size
        start = max(0, size - _DIAGNOSE_TAIL)
        window = self._read_at(start, size - start)
        sig = fmt.SIG_EOCD.to_bytes(4, "little")
        pos = window.rfind(sig)
        while pos != -1 and pos + fmt.EOCD.size > len(window):
            pos = window.rfind(sig, 0, pos)
        if pos != -1:
            comment_len = fmt.EOCD.unpack_from(window, pos)[-1]
            record_end = start + pos + fmt.EOCD.size
            if comment_len and record_end + comment_len == size:
                return StrayBytes(
                    f"zip comment of {comment_len} bytes after the end record (not allowed)",
                    offset=record_end,
                )
            if record_end + comment_len < size:
                return StrayBytes(
                    f"{size - record_end - comment_len} bytes after the end of central directory record",
                    offset=record_end + comment_len,
                )
            return ContainerError(
                "end of central directory record declares a comment longer than the file",
                offset=start + pos,
            )
        if _sig(self._read_at(0, 4)) == fmt.SIG_LOCAL:
            return StrayBytes(
                "the file starts like a zip archive but does not end with an end of central "
                "directory record: bytes were appended, or the end record is damaged",
                offset=size,
            )
        return ContainerError("not a zip archive (no end of central directory record)", offset=size)

    def _parse_zip64(
        self, tail: bytes, locator_pos: int, classic: tuple[int, ...]
    ) -> tuple[int, int, int, int, int, int, int]:
        _, locator_disk, eocd64_pos, total_disks = fmt.LOCATOR.unpack_from(tail, 0)
        if locator_disk != 0 or total_disks not in (0, 1):
            raise UnsupportedEntry("multi-disk (split) ZIP64 archives are not supported", offset=locator_pos)
        if eocd64_pos + fmt.EOCD64.size > locator_pos:
            raise ContainerError("ZIP64 end record does not fit before its locator", offset=eocd64_pos)
        rec = self._read_at(eocd64_pos, fmt.EOCD64.size)
        (sig, rest_len, _, _, disk, cd_disk, n_disk, n_total, cd_size, cd_offset) = fmt.EOCD64.unpack(rec)
        if sig != fmt.SIG_EOCD64:
            raise ContainerError("no ZIP64 end record where the locator points", offset=eocd64_pos)
        if rest_len != fmt.EOCD64.size - 12:
            raise UnsupportedEntry(
                f"ZIP64 end record with a {rest_len - (fmt.EOCD64.size - 12)}-byte extensible "
                "data sector is not supported",
                offset=eocd64_pos,
            )
        if eocd64_pos + fmt.EOCD64.size != locator_pos:
            raise StrayBytes(
                "bytes between the ZIP64 end record and its locator",
                offset=eocd64_pos + fmt.EOCD64.size,
            )
        # The classic record must say the same thing or be saturated: a parser that ignores
        # ZIP64 must not see a different archive.
        ours = (disk, cd_disk, n_disk, n_total, cd_size, cd_offset)
        saturated = (fmt.U16_MAX, fmt.U16_MAX, fmt.U16_MAX, fmt.U16_MAX, fmt.U32_MAX, fmt.U32_MAX)
        for old, new, sat in zip(classic, ours, saturated, strict=True):
            if old not in (new, sat):
                raise ContainerError(
                    "end of central directory record disagrees with the ZIP64 end record",
                    offset=self._size - fmt.EOCD.size,
                )
        return disk, cd_disk, n_disk, n_total, cd_size, cd_offset, eocd64_pos

    def _parse_central_directory(self, cd: bytes, count: int) -> None:
        # The hot loop of open (about 3 us per entry): constants are bound to locals, and each
        # rare condition costs one cheap test; its detailed diagnosis lives out of line.
        limits = self._limits
        max_entry = limits.max_entry_size
        max_total = limits.max_total_size
        exempt = limits.ratio_exempt_below
        max_ratio = limits.max_compression_ratio
        add_name = NameIndex().add
        unpack = fmt.CENTRAL.unpack_from
        header = fmt.CENTRAL.size
        local_header = fmt.LOCAL.size
        sig_central = fmt.SIG_CENTRAL
        flag_utf8 = fmt.FLAG_UTF8
        flag_dd = fmt.FLAG_DATA_DESCRIPTOR
        u32 = fmt.U32_MAX
        u16 = fmt.U16_MAX
        base = self._cd_offset
        cd_len = len(cd)
        records = self._records
        layout = self._layout
        total = 0
        pos = 0
        for index in range(count):
            where = base + pos
            if pos + header > cd_len:
                raise ContainerError(f"central directory ends inside record {index} of {count}", offset=where)
            (
                sig,
                made_by,
                _needed,
                flags,
                method,
                _time,
                _date,
                crc,
                csize,
                usize,
                name_len,
                extra_len,
                comment_len,
                disk_start,
                _internal,
                external,
                offset,
            ) = unpack(cd, pos)
            if sig != sig_central:
                raise ContainerError(f"bad signature for central directory record {index}", offset=where)
            name_end = pos + header + name_len
            record_end = name_end + extra_len + comment_len
            if record_end > cd_len:
                raise ContainerError(
                    f"central directory record {index} runs past the central directory",
                    offset=where,
                )
            name = decode_name(cd[pos + header : name_end], (flags & flag_utf8) != 0, offset=where)
            is_dir = check_name(name, limits, offset=where)
            if flags & _REFUSED_FLAGS or (method != fmt.STORED and method != fmt.DEFLATED):
                raise _refused_flags_or_method(name, where, flags, method)
            if extra_len:
                usize, csize, offset, disk_start = self._central_extra(
                    cd[name_end : name_end + extra_len],
                    name,
                    where,
                    usize,
                    csize,
                    offset,
                    disk_start,
                )
            elif usize == u32 or csize == u32 or offset == u32 or disk_start == u16:
                raise ContainerError("saturated size or offset but no ZIP64 extra field", entry=name, offset=where)
            if disk_start != 0:
                raise UnsupportedEntry("entry on another disk", entry=name, offset=where)
            mode = external >> 16
            if mode and (made_by >> 8) in _UNIX_SYSTEMS:
                kind = mode & _S_IFMT
                if kind and kind != (_S_IFDIR if is_dir else _S_IFREG):
                    raise _refused_kind(name, where, kind)
            if is_dir and usize:
                raise UnsafePath(
                    f"trailing '/' is only allowed for directory entries; this one holds {usize} bytes",
                    entry=name,
                    offset=where,
                )
            if usize > max_entry:
                raise LimitExceeded("max_entry_size", usize, max_entry, f"entry {name!r}")
            total += usize
            if total > max_total:
                raise LimitExceeded("max_total_size", total, max_total, f"entry {name!r}")
            if method == fmt.STORED:
                if csize != usize:
                    raise HeaderMismatch(
                        f"STORED entry has compressed size {csize} but size {usize}",
                        entry=name,
                        offset=where,
                    )
            elif usize >= exempt and usize > csize * max_ratio:
                ratio = round(usize / csize, 1) if csize else float("inf")
                raise LimitExceeded("max_compression_ratio", ratio, max_ratio, f"entry {name!r}")
            add_name(name, is_dir, offset=where)
            records[name] = (name, offset, csize, usize, crc, method, flags, is_dir)
            # Least space the entry can occupy: header, name, data, smallest descriptor.
            end = offset + local_header + name_len + csize
            layout.append((offset, end + _MIN_DESCRIPTOR if flags & flag_dd else end, name))
            pos = record_end
        if pos != cd_len:
            raise ContainerError(
                f"{cd_len - pos} bytes in the central directory after its {count} declared records",
                offset=base + pos,
            )

    def _central_extra(
        self,
        extra: bytes,
        name: str,
        where: int,
        usize: int,
        csize: int,
        offset: int,
        disk: int,
    ) -> tuple[int, int, int, int]:
        """Resolve ZIP64 values and check the Unicode-path copy of the name."""
        fields = _parse_extra(extra, name, where)
        _check_unicode_path(fields, name, where)
        z64 = fields.get(fmt.EXTRA_ZIP64)
        if fmt.U32_MAX not in (usize, csize, offset) and disk != fmt.U16_MAX:
            return usize, csize, offset, disk
        if z64 is None:
            raise ContainerError("saturated size or offset but no ZIP64 extra field", entry=name, offset=where)
        # APPNOTE 4.5.3: only the saturated fields appear, in this fixed order.
        pos = 0
        values = [usize, csize, offset]
        for i, value in enumerate(values):
            if value == fmt.U32_MAX:
                if pos + 8 > len(z64):
                    raise ContainerError("ZIP64 extra field is too short", entry=name, offset=where)
                values[i] = int.from_bytes(z64[pos : pos + 8], "little")
                pos += 8
        if disk == fmt.U16_MAX:
            if pos + 4 > len(z64):
                raise ContainerError("ZIP64 extra field is too short", entry=name, offset=where)
            disk = int.from_bytes(z64[pos : pos + 4], "little")
        return values[0], values[1], values[2], disk

    def _check_layout(self) -> None:
        """Overlap and stray-byte checks that the central directory alone allows."""
        layout = self._layout
        layout.sort(key=_first)
        self._by_offset = [name for _, _, name in layout]
        if not layout:
            return
        first_offset, _, first = layout[0]
        if first_offset != 0:
            raise StrayBytes(f"{first_offset} bytes before the first local header", entry=first, offset=0)
        next_start = self._next_start
        count = len(layout)
        for i in range(count):
            offset, end, name = layout[i]
            limit = layout[i + 1][0] if i + 1 < count else self._cd_offset
            if end > limit:
                if i + 1 == count:
                    raise OverlappingEntries(
                        f"entry spans [{offset}, {end}) into the central directory at {limit}",
                        entry=name,
                        offset=offset,
                    )
                raise OverlappingEntries(
                    f"entry spans [{offset}, {end}) and overlaps {layout[i + 1][2]!r} at "
                    f"{limit} (overlapping-entry zip bomb construction)",
                    entry=name,
                    offset=offset,
                )
            next_start[name] = limit
        del self._layout

    # ------------------------------------------------------------------ read-time checks

    def _span(self, info: EntryInfo) -> _Span:
        """Check the local header (and data descriptor) against the central directory."""
        cached = self._spans.get(info.name)
        if cached is not None:
            return cached
        name = info.name
        raw_name = name.encode("utf-8")
        limit = self._next_start[name]
        header = self._read_at(info.offset, fmt.LOCAL.size + len(raw_name), entry=name)
        (sig, _needed, flags, method, _time, _date, crc, csize, usize, name_len, extra_len) = fmt.LOCAL.unpack_from(
            header
        )
        if sig != fmt.SIG_LOCAL:
            raise HeaderMismatch(
                "no local file header where the central directory points",
                entry=name,
                offset=info.offset,
            )
        local_name = header[fmt.LOCAL.size :]
        if name_len != len(raw_name) or local_name != raw_name:
            shown = local_name[:name_len].decode("utf-8", "backslashreplace")
            raise HeaderMismatch(
                f"local header names {shown!r} ({name_len} bytes), the central directory {name!r}",
                entry=name,
                offset=info.offset,
            )
        if method != info.method:
            raise HeaderMismatch(
                f"local header says method {method}, central directory {info.method}",
                entry=name,
                offset=info.offset,
            )
        if flags != info.flags:
            raise HeaderMismatch(
                f"local header flags 0x{flags:04x} differ from central directory 0x{info.flags:04x}",
                entry=name,
                offset=info.offset,
            )
        extra_pos = info.offset + fmt.LOCAL.size + name_len
        data_offset = extra_pos + extra_len
        if data_offset + info.compressed_size > limit:
            raise OverlappingEntries(
                f"entry data with its {extra_len}-byte local extra field ends at "
                f"{data_offset + info.compressed_size}, past the next entry or the central "
                f"directory at {limit}",
                entry=name,
                offset=info.offset,
            )
        local_zip64 = False
        if extra_len:
            fields = _parse_extra(self._read_at(extra_pos, extra_len, entry=name), name, extra_pos)
            _check_unicode_path(fields, name, extra_pos)
            z64 = fields.get(fmt.EXTRA_ZIP64)
            local_zip64 = z64 is not None
            if z64 is not None:
                usize, csize = _local_zip64(z64, usize, csize, name, extra_pos)
        if fmt.U32_MAX in (usize, csize) and not local_zip64:
            raise HeaderMismatch(
                "local header has saturated sizes but no ZIP64 extra field",
                entry=name,
                offset=info.offset,
            )
        descriptor = 0
        if flags & fmt.FLAG_DATA_DESCRIPTOR:
            if (crc, csize, usize) not in (
                (0, 0, 0),
                (info.crc32, info.compressed_size, info.size),
            ):
                raise HeaderMismatch(
                    "local header CRC-32/sizes differ from the central directory",
                    entry=name,
                    offset=info.offset,
                )
            descriptor = self._check_descriptor(info, data_offset + info.compressed_size, limit, local_zip64)
        else:
            for what, local, central in (
                ("CRC-32", crc, info.crc32),
                ("compressed size", csize, info.compressed_size),
                ("size", usize, info.size),
            ):
                if local != central:
                    raise HeaderMismatch(
                        f"local header {what} {local} differs from the central directory's {central}",
                        entry=name,
                        offset=info.offset,
                    )
        span = _Span(data_offset, data_offset + info.compressed_size + descriptor)
        self._spans[name] = span
        return span

    def _check_descriptor(self, info: EntryInfo, pos: int, limit: int, zip64: bool) -> int:
        """Length of the data descriptor at `pos`, which must repeat the CD's values."""
        room = limit - pos
        if room < _MIN_DESCRIPTOR:
            raise OverlappingEntries(
                "no room for the data descriptor before the next entry", entry=info.name, offset=pos
            )
        body = fmt.DD64 if zip64 else fmt.DD32
        buf = self._read_at(pos, min(room, 4 + body.size), entry=info.name)
        expected = (info.crc32, info.compressed_size, info.size)
        has_sig = _sig(buf) == fmt.SIG_DATA_DESCRIPTOR
        for start in (4, 0) if has_sig else (0,):
            if len(buf) >= start + body.size and body.unpack_from(buf, start) == expected:
                return start + body.size
        raise HeaderMismatch(
            "data descriptor is missing or differs from the central directory",
            entry=info.name,
            offset=pos,
        )

    def _iter_data(self, info: EntryInfo) -> Iterator[bytes]:
        """Yield the entry's bytes in chunks; raise at the first size or CRC problem."""
        span = self._span(info)
        if info.method == fmt.STORED:
            chunks = self._iter_stored(info, span.data_offset)
        else:
            chunks = self._iter_inflated(info, span.data_offset)
        return self._checked(info, chunks)

    def _checked(self, info: EntryInfo, chunks: Iterator[_Chunk]) -> Iterator[_Chunk]:
        crc = 0
        produced = 0
        for chunk in chunks:
            crc = crc32(chunk, crc)
            produced += len(chunk)
            yield chunk
        if produced != info.size:
            raise CorruptEntry(
                f"entry holds {produced} bytes but declares {info.size}",
                entry=info.name,
                offset=info.offset,
            )
        if crc != info.crc32:
            raise CorruptEntry(
                f"CRC-32 mismatch: computed {crc:08x}, declared {info.crc32:08x}",
                entry=info.name,
                offset=info.offset,
            )

    def _iter_stored(self, info: EntryInfo, pos: int) -> Iterator[bytes]:
        remaining = info.compressed_size
        while remaining:
            n = min(_CHUNK, remaining)
            yield self._read_at(pos, n, entry=info.name)
            pos += n
            remaining -= n

    def _iter_stored_into(self, info: EntryInfo, pos: int, buffer: memoryview) -> Iterator[memoryview]:
        remaining = info.compressed_size
        fp = self._fp
        while remaining:
            view = buffer[: min(len(buffer), remaining)]
            fp.seek(pos)  # other readers of this reader may have moved the position in between
            got = 0
            while got < len(view):
                n = fp.readinto(view[got:])  # type: ignore[attr-defined]
                if not n:
                    raise ContainerError(f"file ended after {got} of {len(view)} bytes (changed while open?)",
                                         entry=info.name, offset=pos + got)
                got += n
            yield view
            pos += got
            remaining -= got

    def _iter_inflated(self, info: EntryInfo, pos: int) -> Iterator[bytes]:
        # Never trust the declared size: ask zlib for at most one byte more than is left, so
        # extra output is detected without ever being produced in bulk.
        cap = info.size
        if info.compressed_size == 0:
            return  # some writers store an empty entry as a zero-byte DEFLATE payload
        inflater = zlib.decompressobj(-zlib.MAX_WBITS)
        remaining_in = info.compressed_size
        produced = 0
        pending = b""
        while not inflater.eof:
            if pending:
                buf = pending
            elif remaining_in:
                n = min(_CHUNK, remaining_in)
                buf = self._read_at(pos, n, entry=info.name)
                pos += n
                remaining_in -= n
            else:
                buf = b""
            try:
                out = inflater.decompress(buf, min(cap - produced + 1, _CHUNK))
            except zlib.error as exc:
                raise CorruptEntry(f"invalid DEFLATE data: {exc}", entry=info.name, offset=info.offset) from None
            pending = inflater.unconsumed_tail
            if not out and not buf:
                raise CorruptEntry("DEFLATE stream is truncated", entry=info.name, offset=info.offset)
            produced += len(out)
            if produced > cap:
                if produced > self._limits.max_entry_size:
                    raise LimitExceeded(
                        "max_entry_size",
                        produced,
                        self._limits.max_entry_size,
                        f"entry {info.name!r}",
                    )
                raise CorruptEntry(
                    f"DEFLATE stream produces more than the declared {cap} bytes",
                    entry=info.name,
                    offset=info.offset,
                )
            if out:
                yield out
        if remaining_in or inflater.unused_data or pending:
            raise CorruptEntry("bytes after the end of the DEFLATE stream", entry=info.name, offset=info.offset)


class _ChunkStream(io.RawIOBase):
    """Raw stream over a chunk iterator; exceptions surface from `read`."""

    def __init__(self, chunks: Iterator[bytes]) -> None:
        self._chunks = chunks
        self._buf = memoryview(b"")

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: WriteableBuffer) -> int:
        while not self._buf:
            chunk = next(self._chunks, None)
            if chunk is None:
                return 0
            self._buf = memoryview(chunk)
        out = memoryview(buffer).cast("B")
        n = min(len(out), len(self._buf))
        out[:n] = self._buf[:n]
        self._buf = self._buf[n:]
        return n

    def close(self) -> None:
        close = getattr(self._chunks, "close", None)
        if callable(close):
            close()
        super().close()


def _open_source(source: Source) -> tuple[BinaryIO, bool]:
    if isinstance(source, bytes | bytearray | memoryview):
        return io.BytesIO(source), True
    if isinstance(source, str | os.PathLike):
        # Unbuffered: a buffered file would read ahead, costing bytes that partial access
        # is meant to save; every read here is already large.
        return open(source, "rb", buffering=0), True
    for attr in ("read", "seek", "tell"):
        if not callable(getattr(source, attr, None)):
            raise TypeError(f"ZipReader needs a path, bytes or a binary file; got {source!r}")
    seekable = getattr(source, "seekable", None)
    if callable(seekable) and not seekable():
        raise ValueError("ZipReader needs a seekable file object")
    return source, False


def _sig(buf: bytes) -> int:
    return int.from_bytes(buf[:4], "little")


def _first(item: tuple[int, int, str]) -> int:
    return item[0]


def _refused_flags_or_method(name: str, where: int, flags: int, method: int) -> ContainerError:
    if flags & (fmt.FLAG_ENCRYPTED | fmt.FLAG_STRONG_ENCRYPTION | fmt.FLAG_MASKED_HEADERS):
        return UnsupportedEntry("encrypted entry (zip encryption is not allowed)", entry=name, offset=where)
    if flags & fmt.FLAG_PATCHED:
        return UnsupportedEntry("patch data entry", entry=name, offset=where)
    if flags & _REFUSED_FLAGS:
        return UnsupportedEntry(f"unknown general purpose flags 0x{flags:04x}", entry=name, offset=where)
    return UnsupportedEntry(
        f"compression method {method} (only 0 STORE and 8 DEFLATE are allowed)",
        entry=name,
        offset=where,
    )


def _refused_kind(name: str, where: int, kind: int) -> ContainerError:
    what = {
        0o120000: "symbolic link",
        0o020000: "character device",
        0o060000: "block device",
        0o010000: "FIFO",
        0o140000: "socket",
        _S_IFDIR: "directory mode on a file name",
        _S_IFREG: "regular-file mode on a directory name",
    }.get(kind, f"file type 0o{kind:o}")
    return UnsupportedEntry(
        f"{what} entry (only regular files and directories are allowed)",
        entry=name,
        offset=where,
    )


def _parse_extra(extra: bytes, name: str, offset: int) -> dict[int, bytes]:
    try:
        return fmt.parse_extra(extra)
    except ValueError as exc:
        raise ContainerError(f"malformed extra field: {exc}", entry=name, offset=offset) from None


def _check_unicode_path(fields: dict[int, bytes], name: str, offset: int) -> None:
    """An Info-ZIP Unicode path record is a second name; it must not name another file."""
    field = fields.get(fmt.EXTRA_UNICODE_PATH)
    if field is None:
        return
    try:
        other = field[5:].decode("utf-8") if field[:1] == b"\x01" else None
    except UnicodeDecodeError:
        other = None
    if other != name:
        raise UnsafePath("Info-ZIP Unicode path extra field names a different file", entry=name, offset=offset)


def _local_zip64(z64: bytes, usize: int, csize: int, name: str, offset: int) -> tuple[int, int]:
    pos = 0
    values = [usize, csize]
    for i, value in enumerate(values):
        if value == fmt.U32_MAX:
            if pos + 8 > len(z64):
                raise HeaderMismatch("local ZIP64 extra field is too short", entry=name, offset=offset)
            values[i] = int.from_bytes(z64[pos : pos + 8], "little")
            pos += 8
    return values[0], values[1]
