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

Speed (<= 5 us per unit, issue 15): a complete sample unit inside a chunk first goes through a
fast path that runs the same checks in the same order but only confirms the good case. Per
(type, flags, entry count) it builds one decoder with everything bound in (entry dtype, columns,
a finiteness scratch per column, the slot setters), kept in a bounded table; a unit is then one
strided view, one `astype` per column, one `isfinite` per float column into its scratch, and the
index range checked once per distinct index list of a track. Whenever a check would fail or
report (reserved bits, an unknown set, a non-finite value, an index out of range, a decreasing
timestamp, a size mismatch, no CONFIG yet), it returns nothing and the reference reader decodes
that unit, so errors, warnings and offsets are the reference's by construction. CONFIG, unknown
and split units always take the reference path.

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

from typing import Any

import numpy as np

from arfsec.errors import ArfError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.stream import layout
from arfsec.stream.codec import _Reader, _shape, _truncated_header, _truncated_payload
from arfsec.stream.units import ConfigUnit, StreamConstraints, StreamWarning, Unit, UnknownUnit

__all__ = ["LiveParser"]

_U16 = np.dtype(np.uint16)
_F32 = np.dtype(np.float32)
_HEADER = layout.HEADER.unpack_from
_HEAD = layout.SAMPLE_HEAD.unpack_from
_HSIZE = layout.HEADER_SIZE
_SAMPLE_HEAD_SIZE = layout.SAMPLE_HEAD_SIZE
_SAMPLE_MIN = layout.HEADER_SIZE + _SAMPLE_HEAD_SIZE
_TYPE_SHIFT = layout.TYPE_SHIFT
_ENTRIES_AT = layout.SAMPLE_PREFIX_SIZE
_SAMPLE_TYPES = layout.SAMPLE_TYPES
_RESERVED = layout.RESERVED_HEADER_MASK
_ISFINITE = np.isfinite
# `ndarray(count, dtype, buffer, offset)` is the view `frombuffer` makes, without its argument
# parsing: 0.3 us against 1.3 per unit (the caller has checked that the entries fit).
_VIEW = np.ndarray
_U16_MAX = 0xFFFF
# Fast decoders kept per parser (one per type, flags and entry count seen; a live stream has a
# few). The table is emptied when full, so a stream varying its counts cannot grow it.
_MAX_DECODERS = 64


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
        #: The fast path for complete sample units (module docstring); off only to measure
        #: or test the reference path against it.
        self.fast = self._reader.max_units is None
        # (code << 8 | flags) << 16 | count - 1 -> the fast decoder of such units (`_decoder`)
        self._decoders: dict[int, _Decoder] = {}
        self._checked: dict[int, bytes] = {}  # code << 16 | set id -> last index list in range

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
        data = chunk if type(chunk) is bytes else bytes(chunk)
        if self.fast and not self._pending and len(data) >= _SAMPLE_MIN:
            # One whole sample unit per chunk, the live case (a frame's unit as it arrives):
            # no loop, no list growing, straight to the fast path.
            h, length = _HEADER(data, 0)
            if len(data) == _HSIZE + length and length <= self._reader.cap and not h & _RESERVED:
                unit = self._fast_sample(data, 0, h >> _TYPE_SHIFT, length)
                if unit is not None:
                    self._reader.count += 1
                    self._start += _HSIZE + length
                    return [unit]
        out: list[Unit] = []
        try:
            i = self._fill(data, out) if self._pending else 0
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
        fast = self.fast
        reader = self._reader
        while n - i >= layout.HEADER_SIZE:
            if fast:
                h, length = _HEADER(data, i)
                end = i + _HSIZE + length
                if end <= n and length <= reader.cap and not h & _RESERVED:
                    unit = self._fast_sample(data, i, h >> _TYPE_SHIFT, length)
                    if unit is not None:
                        out.append(unit)
                        reader.count += 1
                        self._start += _HSIZE + length
                        i = end
                        continue
            self._header(data, i)
            assert self._length is not None
            if n - i < layout.HEADER_SIZE + self._length:
                break
            i = self._emit(data, i, out)
        if i < n:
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

    def _fast_sample(self, buf: bytes, pos: int, code: int, length: int) -> Unit | None:
        """The unit at buf[pos:] when it is a sample that passes every check without a report;
        None (and no state changed) for anything else, which the reference reader then decodes."""
        reader = self._reader
        if code not in _SAMPLE_TYPES or reader.config is None or length < _SAMPLE_HEAD_SIZE:
            return None  # (unknown units never reach the decoder table, so cannot churn it)
        ts, sid, flags, cm1 = _HEAD(buf, pos + _HSIZE)
        key = (code << 8 | flags) << 16 | cm1
        decoder = self._decoders.get(key)
        if decoder is None:
            decoder = _decoder(code, flags, cm1 + layout.COUNT_BIAS, length, reader.constraints, self._checked)
            if decoder is None:
                return None  # a size mismatch: nothing built, and the reference refuses it
            if len(self._decoders) >= _MAX_DECODERS:
                self._decoders.clear()
            self._decoders[key] = decoder
        if length != decoder[0]:
            return None  # reserved flags, or a size mismatch
        track = code << 16 | sid
        last = reader.last.get(track)
        if last is not None and ts < last:
            return None
        unit: Unit | None = decoder[1](buf, pos + _ENTRIES_AT, ts, sid, track)
        if unit is not None:
            reader.last[track] = ts
        return unit


#: the unit's payload length, and `decode(buf, entries_at, ts, sid, track)`
_Decoder = tuple[int, Any]


def _decoder(
    code: int,
    flags: int,
    n: int,
    length: int,
    constraints: StreamConstraints | None,
    checked: dict[int, bytes],
) -> _Decoder | None:
    """The fast decoder of `n`-entry units of one (type, flags), everything it needs bound in:
    the entry dtype, the float columns present with a finiteness scratch each, the constraint
    check and a builder filling the unit's slots directly. A payload length of -1 (matching no
    unit) for reserved flags, which the reference reader reports. None when `length` is not
    that of `n` entries: nothing is built for a unit that does not carry them, so the scratch
    arrays are never larger than a quarter of a unit that arrived."""
    shape = _shape(code, flags)
    if shape.reserved:
        return -1, None
    if length != layout.SAMPLE_HEAD_SIZE + n * shape.itemsize:
        return None
    dtype = shape.dtype
    # Value slots after the index list, in the dataclass's order: (dtype field, scratch) or None.
    slots: list[tuple[str, Any, bytearray] | None] = []
    for name in shape.columns:
        if not name:
            slots.append(None)
            continue
        sub = dtype.fields[name][0]  # type: ignore[index]
        cells = (n, *sub.shape)
        # `isfinite` into a scratch array backed by a bytearray, then one C search for a False
        # byte: 0.6 us for a joint unit's 1,040 floats against 2.1 for `isfinite(col).all()`
        # (the reduction's Python-level wrapper costs more than the test itself), and no
        # arithmetic on the values (which would raise floating-point flags on hostile bits).
        backing = bytearray(int(np.prod(cells)))
        slots.append((name, np.ndarray(cells, np.bool_, backing), backing))
    new, cls, setters = object.__new__, shape.cls, shape.setters
    head: tuple[Any, ...] = (shape.is_3d,) if shape.landmark else ()
    first = next(slot for slot in slots if slot is not None)  # the main column is never optional
    single = sum(slot is not None for slot in slots) == 1 and slots[0] is first
    count_for = constraints.count_for_code if constraints is not None else None

    # A live track usually repeats its index list: each decoder compares the list's bytes with
    # the last list this track passed with, inline, and calls `admit` (the set look-up and the
    # maximum) only when it differs.
    def admit(indices: Any, raw: bytes, sid: int, track: int) -> bool:
        assert count_for is not None
        count = count_for(code, sid)
        if count is None or (count <= _U16_MAX and int(indices.max()) >= count):
            return False
        checked[track] = raw
        return True

    def build(values: tuple[Any, ...]) -> Any:
        obj = new(cls)
        for setter, value in zip(setters, values, strict=True):
            setter(obj, value)
        return obj

    if single:
        # The common case spelled out: one value column (weights, matrices or coordinates); a
        # landmark unit also has its 3-D flag and a second optional column.
        name, ok, ok_bytes = first
        landmark, is_3d = shape.landmark, shape.is_3d
        s_3d: Any = None
        s_opt2: Any = None
        if landmark:
            s_ts, s_sid, s_3d, s_idx, s_col, s_opt, s_opt2 = setters
        else:
            s_ts, s_sid, s_idx, s_col, s_opt = setters

        def decode(buf: bytes, at: int, ts: int, sid: int, track: int) -> Any:
            view = _VIEW(n, dtype, buf, at)
            indices = view["index"].astype(_U16)
            if count_for is not None:
                raw = indices.tobytes()
                if checked.get(track) != raw and not admit(indices, raw, sid, track):
                    return None
            col = view[name].astype(_F32)
            _ISFINITE(col, out=ok)
            if 0 in ok_bytes:
                return None  # a non-finite value: the reference reports it
            obj = new(cls)
            s_ts(obj, ts)
            s_sid(obj, sid)
            if landmark:
                s_3d(obj, is_3d)
            s_idx(obj, indices)
            s_col(obj, col)
            s_opt(obj, None)
            if landmark:
                s_opt2(obj, None)
            return obj

        return length, decode

    def decode_all(buf: bytes, at: int, ts: int, sid: int, track: int) -> Any:
        view = _VIEW(n, dtype, buf, at)
        indices = view["index"].astype(_U16)
        if count_for is not None:
            raw = indices.tobytes()
            if checked.get(track) != raw and not admit(indices, raw, sid, track):
                return None
        values: list[Any] = []
        for slot in slots:
            if slot is None:
                values.append(None)
                continue
            col = view[slot[0]].astype(_F32)
            _ISFINITE(col, out=slot[1])
            if 0 in slot[2]:
                return None
            values.append(col)
        return build((ts, sid, *head, indices, *values))

    return length, decode_all
