"""Incremental AAU parser for live streams (network, capture devices), in bounded memory.

Layout: ARF.md section 7 (`arfsec.stream.layout`). Bytes arrive in arbitrary chunks; units are
returned as soon as their last byte arrives. The parser runs the reference decoder's state
machine (`codec._Reader`), so a live stream and the same bytes decoded whole give the same units
and the same errors at the same offsets.

Memory is bounded by one unit: the declared length is checked against `max_unit_size` as soon as
the 5-byte header is complete, before any of the payload is buffered. Complete units inside a
chunk are decoded straight from the chunk, so large chunks are not copied. Reports are bounded
too (`report_cap`): a live stream has no end, so `warnings` keeps the first entries and counts
the rest, and skipped units are counted, not kept (pass `keep_unknown=True` to receive them).
After an error the parser refuses all further input: resynchronising on a hostile stream would
mean guessing where the next unit starts.

```python
>>> from arfsec.stream import ConfigUnit, LiveParser, encode_stream
>>> data = encode_stream([ConfigUnit(0, "arf-face-v1", 60.0)])
>>> p = LiveParser()
>>> [len(p.feed(data[i:i + 1])) for i in range(len(data))][-1]
1
>>> p.close()

```
"""

from __future__ import annotations

from arfsec.errors import ArfError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.stream import layout
from arfsec.stream.codec import _Reader, _truncated_header, _truncated_payload
from arfsec.stream.units import ConfigUnit, StreamConstraints, StreamWarning, Unit, UnknownUnit

__all__ = ["LiveParser"]


class LiveParser:
    """Feed bytes, get units.

    Args:
        constraints: the avatar's sets and entry counts (None: no avatar checks).
        max_unit_size: largest declared payload length accepted; bounds the buffer.
        keep_unknown: return units of unknown type from `feed` instead of only counting them.
        report_cap: how many warnings to keep (all are counted in `warning_count`).
    """

    def __init__(
        self,
        constraints: StreamConstraints | None = None,
        max_unit_size: int = DEFAULT_LIMITS.max_aau_payload,
        *,
        keep_unknown: bool = False,
        report_cap: int = 1000,
        limits: Limits = DEFAULT_LIMITS,
    ) -> None:
        if max_unit_size < 0 or report_cap < 0:
            raise ValueError("max_unit_size and report_cap must be >= 0")
        self._reader = _Reader(
            constraints, limits.with_(max_aau_payload=max_unit_size), report_cap=report_cap
        )
        self._keep_unknown = keep_unknown
        self._pending = bytearray()  # bytes of the incomplete unit, starting at _start
        self._length: int | None = None  # its declared payload length, once the header is in
        self._h = 0
        self._start = 0  # stream offset where the pending (or next) unit starts
        self._error: ArfError | None = None
        self._closed = False

    # --- reports ---------------------------------------------------------------------------
    @property
    def config(self) -> ConfigUnit | None:
        return self._reader.config

    @property
    def warnings(self) -> list[StreamWarning]:
        return self._reader.warnings

    @property
    def warning_count(self) -> int:
        return self._reader.warning_count

    @property
    def skipped_count(self) -> int:
        return self._reader.skipped_count

    @property
    def offset(self) -> int:
        """Stream bytes consumed into complete units so far."""
        return self._start

    @property
    def buffered(self) -> int:
        """Bytes held for the incomplete unit (at most 5 + max_unit_size)."""
        return len(self._pending)

    # --- input -----------------------------------------------------------------------------
    def feed(self, chunk: bytes | bytearray | memoryview) -> list[Unit]:
        """Take the next bytes; return the units they complete, in stream order.

        Raises:
            StreamError, LimitExceeded: as the whole-stream decoder would, at the same offset.
                Units completed earlier in the same chunk are not returned; the parser stays
                failed and raises the same error again.
            ValueError: after `close()`.
        """
        if self._error is not None:
            raise self._error
        if self._closed:
            raise ValueError("feed() after close()")
        data = bytes(chunk)
        out: list[Unit] = []
        try:
            i = self._fill(data, out)
            self._direct(data, i, out)
        except ArfError as e:
            self._error = e
            raise
        return out

    def close(self) -> None:
        """Declare the end of the stream.

        Raises:
            StreamError: the stream ended inside a unit; the offset is where that unit starts.
        """
        if self._error is not None:
            raise self._error
        self._closed = True
        if not self._pending:
            return
        u = self._reader.count
        if self._length is None:
            self._error = _truncated_header(len(self._pending), self._start, u)
        else:
            have = len(self._pending) - layout.HEADER_SIZE
            self._error = _truncated_payload(self._length, have, self._start, u)
        raise self._error

    # --- internals -------------------------------------------------------------------------
    def _fill(self, data: bytes, out: list[Unit]) -> int:
        """Complete the pending unit from the front of `data`; return bytes of `data` used."""
        if not self._pending:
            return 0
        i = 0
        if self._length is None:
            take = min(layout.HEADER_SIZE - len(self._pending), len(data))
            self._pending += data[:take]
            i = take
            if len(self._pending) < layout.HEADER_SIZE:
                return i
            self._header(bytes(self._pending), 0)
        assert self._length is not None
        total = layout.HEADER_SIZE + self._length
        take = min(total - len(self._pending), len(data) - i)
        self._pending += data[i : i + take]
        i += take
        if len(self._pending) == total:
            unit_bytes = bytes(self._pending)
            self._pending.clear()
            self._emit(unit_bytes, 0, out)
        return i

    def _direct(self, data: bytes, i: int, out: list[Unit]) -> None:
        """Decode complete units straight from `data[i:]`; keep the incomplete tail."""
        if self._pending:  # `data` ran out before the pending unit completed
            return
        n = len(data)
        while n - i >= layout.HEADER_SIZE:
            self._header(data, i)
            assert self._length is not None
            if n - i < layout.HEADER_SIZE + self._length:
                break
            i = self._emit(data, i, out)
        self._pending += data[i:]

    def _header(self, buf: bytes, pos: int) -> None:
        h, length = layout.HEADER.unpack_from(buf, pos)
        self._reader.begin(h, length, self._start)  # refuses an over-cap length right here
        self._h = h
        self._length = length

    def _emit(self, buf: bytes, pos: int, out: list[Unit]) -> int:
        assert self._length is not None
        unit = self._reader.unit(buf, pos, self._h, self._length, self._start)
        if self._keep_unknown or not isinstance(unit, UnknownUnit):
            out.append(unit)
        end = pos + layout.HEADER_SIZE + self._length
        self._reader.count += 1
        self._start += layout.HEADER_SIZE + self._length
        self._length = None
        return end
