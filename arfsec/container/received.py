"""SHA-256 and CRC-32 of a package's STORED entries, computed while its bytes arrive in order.

A server receiving a package (the registry's resumable upload) writes each chunk to its staging
file; fed the same bytes, `ReceivedScanner` follows the local file headers as they stream past
and hashes every STORED entry's data as it goes by, so verifying the package afterwards need not
read those entries again (`sign_package(..., received=...)`, `verify_reader(..., received=...)`).

What the scanner produces is only "SHA-256 and CRC-32 of bytes `offset`..`offset + size` of
the stream": the local headers it follows are hints for where data ranges start, never believed
otherwise. The verifier parses the package with the hardened reader as always and uses a digest
only for an entry whose data is exactly such a range (the reader's data offset, STORED, the
central directory's size); the CRC-32 is checked against the central directory as the reader
would. Anything the scanner cannot follow (a data descriptor, a ZIP64 size it cannot find, a
non-local signature: the central directory) ends the scan, and the entries after it are read
and hashed by the verifier as before. So the signature check uses hashes of exactly the bytes
that are stored, provided the caller's promise holds: the file's bytes in those ranges are still
the ones it fed (the registry's staging file is private to it and nothing rewrites it before
verification).

Memory is bounded: at most `max_ranges` digests (arfsec's `Limits.max_entries`), and a local
header's name and extra field (at most 128 KiB) held while it is parsed.
"""

from __future__ import annotations

import hashlib
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from arfsec.container import _format as fmt

__all__ = ["RangeDigest", "ReceivedScanner"]

_HEAD, _NAMES, _DATA, _SKIP, _DONE = range(5)


@dataclass(frozen=True, slots=True)
class RangeDigest:
    """SHA-256 and CRC-32 of `size` bytes from `offset` of one file, as it was written."""

    offset: int
    size: int
    sha256: bytes
    crc32: int


class ReceivedScanner:
    """Feed it a file's bytes from offset 0, in order (`feed`); `digests()` is what it saw."""

    def __init__(self, max_ranges: int = 100_000) -> None:
        self.max_ranges = max_ranges
        self.pos = 0
        self._done: list[RangeDigest] = []
        self._state = _HEAD
        self._buf = bytearray()
        self._want = fmt.LOCAL.size
        self._header: tuple[int, ...] = ()
        self._left = 0
        self._start = 0
        self._sha: Any = None
        self._crc = 0

    # --- state for a request that may be rolled back ----------------------------------------

    def snapshot(self) -> tuple[Any, ...]:
        """Everything `restore` needs to return here (the finished list is only appended to)."""
        return (self.pos, len(self._done), self._state, bytes(self._buf), self._want, self._header, self._left,
                self._start, self._sha.copy() if self._sha is not None else None, self._crc)

    def restore(self, snap: tuple[Any, ...]) -> None:
        (self.pos, done, self._state, buf, self._want, self._header, self._left, self._start, sha,
         self._crc) = snap
        del self._done[done:]
        self._buf = bytearray(buf)
        self._sha = sha.copy() if sha is not None else None

    def digests(self) -> Mapping[int, RangeDigest]:
        """The finished ranges by offset."""
        return {d.offset: d for d in self._done}

    # --- the scan ------------------------------------------------------------------------

    def feed(self, data: bytes | memoryview) -> None:
        view = memoryview(data).cast("B")
        while view and self._state != _DONE:
            if self._state in (_HEAD, _NAMES):
                take = min(len(view), self._want - len(self._buf))
                self._buf += view[:take]
                view = view[take:]
                self.pos += take
                if len(self._buf) == self._want:
                    self._parsed_head() if self._state == _HEAD else self._parsed_names()
            else:
                take = min(len(view), self._left)
                if self._state == _DATA:
                    part = view[:take]
                    self._sha.update(part)
                    self._crc = zlib.crc32(part, self._crc)
                view = view[take:]
                self.pos += take
                self._left -= take
                if not self._left:
                    self._entry_end()
        self.pos += len(view)  # after the scan ended: only counted

    def _parsed_head(self) -> None:
        head = fmt.LOCAL.unpack_from(self._buf)
        sig, flags, name_len, extra_len = head[0], head[2], head[9], head[10]
        if sig != fmt.SIG_LOCAL or flags & fmt.FLAG_DATA_DESCRIPTOR:
            self._state = _DONE  # the central directory, or sizes only a descriptor knows
            return
        self._header = head
        self._buf.clear()
        self._want = name_len + extra_len
        self._state = _NAMES
        if not self._want:
            self._parsed_names()

    def _parsed_names(self) -> None:
        _sig, _needed, _flags, method, _t, _d, _crc, csize, usize, name_len, _extra_len = self._header
        if fmt.U32_MAX in (csize, usize):
            sizes = _zip64_sizes(bytes(self._buf[name_len:]), usize, csize)
            if sizes is None:
                self._state = _DONE
                return
            usize, csize = sizes
        self._buf.clear()
        self._start, self._left = self.pos, csize
        if method == fmt.STORED and csize == usize and len(self._done) < self.max_ranges:
            self._state, self._sha, self._crc = _DATA, hashlib.sha256(), 0
        else:
            self._state = _SKIP
        if not self._left:
            self._entry_end()

    def _entry_end(self) -> None:
        if self._state == _DATA:
            self._done.append(RangeDigest(self._start, self.pos - self._start, self._sha.digest(), self._crc))
        self._sha = None
        self._state, self._want = _HEAD, fmt.LOCAL.size


def _zip64_sizes(extra: bytes, usize: int, csize: int) -> tuple[int, int] | None:
    """The local ZIP64 extra field's sizes (uncompressed, compressed), or None if it has none."""
    pos = 0
    while pos + 4 <= len(extra):
        kind = int.from_bytes(extra[pos:pos + 2], "little")
        size = int.from_bytes(extra[pos + 2:pos + 4], "little")
        body = extra[pos + 4:pos + 4 + size]
        if kind == fmt.EXTRA_ZIP64:
            values, at = [usize, csize], 0
            for i, value in enumerate(values):
                if value == fmt.U32_MAX:
                    if at + 8 > len(body):
                        return None
                    values[i] = int.from_bytes(body[at:at + 8], "little")
                    at += 8
            return values[0], values[1]
        pos += 4 + size
    return None
