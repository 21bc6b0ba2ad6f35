"""Encode and decode AAU units one at a time, and whole streams.

Layout: ARF.md section 7, constants in `arfsec.stream.layout` (a bare concatenation of
`u8 (type << 1) | reserved, u32 BE length, payload` units, CONFIG first). This module holds the
reference decoder: it walks the stream unit by unit, and the live parser (`live.py`) feeds it
the same state machine, so both refuse the same bytes at the same offset. The batch decoder
(`batch.py`) is a vectorised twin tested to agree with it.

Checks, in the order a unit is examined; the first failure is raised as `StreamError` with the
byte offset (from the start of the stream) of the field at fault:

1. header complete (offset of the unit); 2. declared length within `Limits.max_aau_payload`
   (`LimitExceeded`, as soon as the header is known); 3. payload complete (offset of the unit:
   the unit is what is cut short, and the live parser can only say where it began);
4. CONFIG seen before any sample (offset of the unit);
5. payload holds the 9-byte sample head (offset of the length field);
6. declared length equals head + count x entry size: too short is blamed on the count field,
   too long on the first leftover byte;
7. timestamp not below the previous one of the same type and set id (offset of the timestamp):
   each (type, set) is one track, and interleaved tracks from separate trackers may be muxed
   slightly out of step, but one track's times must be sorted for playback to binary-search them;
8. every float finite (offset of the first NaN/Inf);
9. with `StreamConstraints`: set id known (offset of the set id), then every index < count
   (offset of the first bad index, one report per unit); errors when strict, warnings otherwise.
   Out-of-range entries are kept as decoded: the reader reports, it does not repair.

CONFIG: profile must fit and be UTF-8, timescale finite and > 0, nothing left over. A repeated
CONFIG (IDCC allows one anywhere, for tune-in) must repeat the first exactly: a new time base or
profile mid-stream would silently reinterpret every later sample. With lenient constraints (a
stored stream read leniently) a differing one is reported instead and replaced by the first, as
libarf's reader ignores it. Unknown types are skipped by
their length and reported in `skipped` and `warnings`. Reserved bits (header bit 0, undefined
flag bits) are warned about, not refused, so a producer that sets them is still read; a bit that
added fields would change the entry size, which check 6 catches. Within a unit, warnings come in
byte order.

```python
>>> from arfsec.stream import ConfigUnit, BlendshapeUnit, encode_stream, decode_stream
>>> data = encode_stream([ConfigUnit(0, "arf-face-v1", 30.0),
...                       BlendshapeUnit(1, 0, [0, 1], [0.5, 1.0])])
>>> decode_stream(data).units[1].weights.tolist()
[0.5, 1.0]

```
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from arfsec.errors import LimitExceeded, StreamError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.stream import layout
from arfsec.stream.units import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    StreamConstraints,
    StreamWarning,
    TextureUnit,
    Unit,
    UnknownUnit,
)

__all__ = ["DecodeResult", "decode_stream", "decode_unit", "encode_stream", "encode_unit", "unit_offsets"]

_SAMPLE_CLASSES: dict[int, Any] = {
    layout.BLENDSHAPE: BlendshapeUnit,
    layout.JOINT: JointUnit,
    layout.LANDMARK: LandmarkUnit,
    layout.TEXTURE: TextureUnit,
}
# (JSON/dtype field name) -> (unit attribute) per sample type; the order is the entry byte order.
UNIT_FIELDS: dict[int, dict[str, str]] = {
    layout.BLENDSHAPE: {"weight": "weights", "confidence": "confidences"},
    layout.TEXTURE: {"weight": "weights", "confidence": "confidences"},
    layout.JOINT: {"matrix": "matrices", "velocity": "velocities"},
    layout.LANDMARK: {"coord": "coords", "velocity": "velocities", "confidence": "confidences"},
}
_F32 = np.dtype(np.float32)
_U16 = np.dtype(np.uint16)


# --- encoding ---------------------------------------------------------------------------------
def encode_unit(unit: Unit, *, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """The unit's bytes, header included.

    Raises:
        LimitExceeded: the payload exceeds `limits.max_aau_payload`; arfsec never writes a unit
            its own reader would refuse.
    """
    if isinstance(unit, ConfigUnit):
        profile = unit.profile.encode("utf-8")
        payload = (
            unit.timestamp.to_bytes(4, "big")
            + bytes([len(profile)])
            + profile
            + layout.TIMESCALE.pack(unit.timescale)
        )
        code = layout.CONFIG
    elif isinstance(unit, UnknownUnit):
        payload = unit.payload
        code = unit.type_code
    else:
        code = unit.type_code
        flags = unit.flags
        n = unit.count
        entries = np.empty(n, dtype=layout.entry_dtype(code, flags))
        entries["index"] = unit.indices
        for name, attr in UNIT_FIELDS[code].items():
            value = getattr(unit, attr)
            if value is not None:
                entries[name] = value
        head = layout.SAMPLE_HEAD.pack(unit.timestamp, unit.set_id, flags, n - layout.COUNT_BIAS)
        payload = head + entries.tobytes()
    if len(payload) > limits.max_aau_payload:
        raise LimitExceeded("max_aau_payload", len(payload), limits.max_aau_payload)
    return layout.HEADER.pack(layout.header_byte(code), len(payload)) + payload


def encode_stream(units: Iterable[Unit], *, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """Concatenate encoded units; the caller puts the CONFIG first (the decoder insists)."""
    return b"".join(encode_unit(u, limits=limits) for u in units)


# --- decoding ---------------------------------------------------------------------------------
@dataclass
class DecodeResult:
    """Units in stream order, plus what the reader accepted with a remark."""

    units: list[Unit]
    #: The first CONFIG (later ones must repeat it), or None for a stream without samples.
    config: ConfigUnit | None
    #: Units of unknown type, skipped by their length (also listed in `units` when
    #: `keep_unknown=True`).
    skipped: list[UnknownUnit] = field(default_factory=list)
    warnings: list[StreamWarning] = field(default_factory=list)


def decode_stream(
    data: bytes | bytearray | memoryview,
    *,
    constraints: StreamConstraints | None = None,
    keep_unknown: bool = False,
    limits: Limits = DEFAULT_LIMITS,
) -> DecodeResult:
    """Decode a whole stream unit by unit (the reference decoder).

    Args:
        constraints: the avatar's sets and their entry counts; None skips those checks.
        keep_unknown: also put skipped units in `units`, so `encode_stream` reproduces the input.

    Raises:
        StreamError: malformed stream; `.offset` locates the problem (see the module docstring).
        LimitExceeded: a unit's declared length or the unit count is over the limit.
    """
    # An immutable private copy: a caller's bytearray cannot change between check and use.
    buf = data if isinstance(data, bytes) else bytes(data)
    reader = _Reader(constraints, limits)
    units: list[Unit] = []
    n = len(buf)
    pos = 0
    while pos < n:
        if n - pos < layout.HEADER_SIZE:
            raise _truncated_header(n - pos, pos, reader.count)
        h, length = layout.HEADER.unpack_from(buf, pos)
        reader.begin(h, length, pos)
        end = pos + layout.HEADER_SIZE + length
        if end > n:
            raise _truncated_payload(length, n - pos - layout.HEADER_SIZE, pos, reader.count)
        unit = reader.unit(buf, pos, h, length, pos)
        if keep_unknown or not isinstance(unit, UnknownUnit):
            units.append(unit)
        reader.count += 1
        pos = end
    return DecodeResult(units, reader.config, reader.skipped, reader.warnings)


def decode_unit(data: bytes | bytearray | memoryview) -> Unit:
    """Decode exactly one unit with no stream context (no CONFIG-first or ordering checks).

    Unknown types come back as `UnknownUnit`. Useful for a unit taken out of a stream, such as a
    vector's `unit_hex`.
    """
    buf = data if isinstance(data, bytes) else bytes(data)
    reader = _Reader(None, DEFAULT_LIMITS, standalone=True)
    if len(buf) < layout.HEADER_SIZE:
        raise _truncated_header(len(buf), 0, 0)
    h, length = layout.HEADER.unpack_from(buf, 0)
    reader.begin(h, length, 0)
    if len(buf) < layout.HEADER_SIZE + length:
        raise _truncated_payload(length, len(buf) - layout.HEADER_SIZE, 0, 0)
    if len(buf) > layout.HEADER_SIZE + length:
        raise StreamError(
            f"{len(buf) - layout.HEADER_SIZE - length} bytes follow the unit",
            offset=layout.HEADER_SIZE + length,
            unit=0,
        )
    return reader.unit(buf, 0, h, length, 0)


# --- shared state machine ----------------------------------------------------------------------
def _truncated_header(have: int, at: int, unit: int) -> StreamError:
    return StreamError(
        f"stream ends inside a unit header ({have} of {layout.HEADER_SIZE} bytes)",
        offset=at,
        unit=unit,
    )


def _truncated_payload(length: int, have: int, at: int, unit: int) -> StreamError:
    return StreamError(
        f"unit declares {length} payload bytes (length field at offset {at + 1}) "
        f"but only {have} follow",
        offset=at,
        unit=unit,
    )


def type_name(code: int) -> str:
    return layout.TYPE_NAMES.get(code, f"type {code}")


def msg_reserved_header(h: int) -> str:
    return f"reserved bit set in header byte 0x{h:02x}"


def msg_reserved_flags(code: int, flags: int) -> str:
    extra = flags & ~layout.DEFINED_FLAGS[code] & 0xFF
    return f"{type_name(code)} flags 0x{flags:02x} set reserved bits 0x{extra:02x}"


def msg_skipped(code: int, length: int) -> str:
    return f"skipped unit of unknown type {code} ({length} payload bytes)"


def msg_unknown_set(code: int, sid: int) -> str:
    return f"{layout.KIND_OF[code]} set {sid} is not in the avatar"


def msg_index_range(code: int, sid: int, index: int, count: int, nbad: int) -> str:
    more = f" (and {nbad - 1} more in this unit)" if nbad > 1 else ""
    return f"{layout.KIND_OF[code]} index {index} out of range for set {sid} of {count}{more}"


def msg_nonfinite(code: int, name: str, value: float) -> str:
    return f"{type_name(code)} {name} is {value} (NaN and Inf are refused)"


def msg_decrease(code: int, sid: int, ts: int, last: int) -> str:
    return f"{type_name(code)} set {sid} timestamp {ts} is below the previous {last}"


def msg_count_overflow(code: int, count: int, need: int, length: int) -> str:
    return (
        f"{type_name(code)} count {count} needs a {need}-byte payload "
        f"but the unit declares {length}"
    )


def msg_leftover(code: int, extra: int) -> str:
    return f"{extra} bytes left over after the {type_name(code)} payload"


def msg_short_head(code: int, length: int) -> str:
    return (
        f"{type_name(code)} payload of {length} bytes cannot hold the "
        f"{layout.SAMPLE_HEAD_SIZE}-byte sample head"
    )


def first_nonfinite(
    arrays: list[tuple[str, np.ndarray[Any, Any]]], dtype: np.dtype[np.void], rows: int
) -> tuple[int, int, str, float] | None:
    """Locate the first NaN/Inf in stream order across a block of `rows` samples.

    `arrays` are native copies of an entry dtype's float fields, each shaped [rows, n, ...].
    Returns (row, byte offset within the row's entries, field, value) or None. The fast path is
    one `isfinite().all()` per field; locating only runs on bad input.
    """
    best: tuple[int, int, str, float] | None = None
    for name, arr in arrays:
        ok = np.isfinite(arr)
        if ok.all():
            continue
        flat = ok.reshape(rows, -1)
        row = int((~flat).any(axis=1).argmax())
        k = int((~flat[row]).argmax())
        n_entries = arr.shape[1]
        per_entry = flat.shape[1] // n_entries
        entry, comp = divmod(k, per_entry)
        fld = dtype.fields[name]  # type: ignore[index]
        off = entry * dtype.itemsize + fld[1] + comp * 4
        value = float(arr.reshape(rows, -1)[row, k])
        if best is None or (row, off) < best[:2]:
            best = (row, off, name, value)
    return best


class _Shape:
    """Everything the per-unit decoder needs for one (type, flags), computed once."""

    __slots__ = (
        "cls",
        "columns",
        "dtype",
        "is_3d",
        "itemsize",
        "landmark",
        "reserved",
        "setters",
    )

    def __init__(self, code: int, flags: int) -> None:
        self.dtype = layout.entry_dtype(code, flags)
        self.itemsize = self.dtype.itemsize
        present: Mapping[str, Any] = self.dtype.fields or {}
        # Dtype field per unit attribute after `indices`, in the dataclass's field order;
        # "" for an optional column this flags byte leaves out.
        self.columns = [name if name in present else "" for name in UNIT_FIELDS[code]]
        self.reserved = bool(flags & ~layout.DEFINED_FLAGS[code])
        self.landmark = code == layout.LANDMARK
        self.is_3d = self.landmark and bool(flags & layout.LANDMARK_3D)
        cls = _SAMPLE_CLASSES[code]
        self.cls = cls
        # Bound slot-descriptor setters: the cheapest way to fill a frozen slots dataclass.
        self.setters = tuple(getattr(cls, f).__set__ for f in _SAMPLE_SLOTS[code])

    def build(self, ts: int, sid: int, indices: Any, values: list[Any]) -> Unit:
        """The unit without re-validation (every field was just checked); slot setters directly."""
        obj = object.__new__(self.cls)
        if self.landmark:
            fields: tuple[Any, ...] = (ts, sid, self.is_3d, indices, *values)
        else:
            fields = (ts, sid, indices, *values)
        for setter, value in zip(self.setters, fields, strict=True):
            setter(obj, value)
        return obj  # type: ignore[no-any-return]


_SAMPLE_SLOTS: dict[int, tuple[str, ...]] = {
    layout.BLENDSHAPE: ("timestamp", "set_id", "indices", "weights", "confidences"),
    layout.TEXTURE: ("timestamp", "set_id", "indices", "weights", "confidences"),
    layout.JOINT: ("timestamp", "set_id", "indices", "matrices", "velocities"),
    layout.LANDMARK: (
        "timestamp",
        "set_id",
        "is_3d",
        "indices",
        "coords",
        "velocities",
        "confidences",
    ),
}
_SHAPES: dict[int, _Shape] = {}


def _shape(code: int, flags: int) -> _Shape:
    key = code << 8 | flags
    shape = _SHAPES.get(key)
    if shape is None:
        shape = _SHAPES[key] = _Shape(code, flags)
    return shape


class _Reader:
    """Per-stream decoding state; one instance per stream, fed one complete unit at a time."""

    def __init__(
        self,
        constraints: StreamConstraints | None,
        limits: Limits,
        *,
        standalone: bool = False,
        report_cap: int | None = None,
    ) -> None:
        self.constraints = constraints
        self.cap = limits.max_aau_payload
        self.max_units: int | None = None if report_cap is not None else limits.max_aau_units
        self.standalone = standalone
        self.config: ConfigUnit | None = None
        self.last: dict[int, int] = {}  # (type << 16 | set id) -> last timestamp
        self.count = 0  # units begun so far = index of the current unit
        self.skipped: list[UnknownUnit] = []
        self.warnings: list[StreamWarning] = []
        self.warning_count = 0
        self.skipped_count = 0
        self.report_cap = report_cap
        # Warnings kept: the live cap, else the stream budget; every warning is counted.
        self.keep = report_cap if report_cap is not None else limits.max_warnings_kept
        self.max_skipped = limits.max_aau_skipped_units

    # Reports are bounded (a hostile stream could hold millions of warnings, a live one forever).
    def warn(self, offset: int, message: str, code: str = "stream") -> None:
        self.warning_count += 1
        if len(self.warnings) < self.keep:
            self.warnings.append(StreamWarning(offset, self.count, message, code))

    def problem(self, offset: int, message: str) -> None:
        """A constraint finding: an error when strict, a warning otherwise."""
        assert self.constraints is not None
        if self.constraints.strict:
            raise StreamError(message, offset=offset, unit=self.count)
        self.warn(offset, message)

    def begin(self, h: int, length: int, at: int) -> None:
        """Checks that need only the header, so the live parser can run them before buffering."""
        if length > self.cap:
            raise LimitExceeded(
                "max_aau_payload",
                length,
                self.cap,
                where=f"byte offset {at + 1} (unit {self.count})",
            )
        if self.max_units is not None and self.count >= self.max_units:
            raise LimitExceeded(
                "max_aau_units", self.count + 1, self.max_units, where=f"byte offset {at}"
            )
        if h & layout.RESERVED_HEADER_MASK:
            self.warn(at, msg_reserved_header(h), "reserved_header")

    def unit(self, buf: bytes, pos: int, h: int, length: int, at: int) -> Unit:
        """Decode the complete unit at buf[pos:]; `at` is its offset in the whole stream."""
        code = h >> layout.TYPE_SHIFT
        if code in layout.SAMPLE_TYPES:
            return self.sample(buf, pos, code, length, at)
        if code == layout.CONFIG:
            return self.config_unit(buf, pos, length, at)
        if self.report_cap is None and self.skipped_count >= self.max_skipped:
            # Kept units cost an object each, skipping costs Python time per unit: bounded.
            raise LimitExceeded("max_aau_skipped_units", self.skipped_count + 1, self.max_skipped,
                                where=f"byte offset {at} (unit {self.count})")
        payload = bytes(buf[pos + layout.HEADER_SIZE : pos + layout.HEADER_SIZE + length])
        skipped = UnknownUnit._trusted(type_code=code, offset=at, payload=payload)
        self.skipped_count += 1
        if self.report_cap is None:
            self.skipped.append(skipped)
        self.warn(at, msg_skipped(code, length))
        return skipped  # type: ignore[no-any-return]

    def config_unit(self, buf: bytes, pos: int, length: int, at: int) -> ConfigUnit:
        p = pos + layout.HEADER_SIZE
        base = at + layout.HEADER_SIZE - p  # absolute offset = base + local position
        if length < layout.PROFILE_AT:
            raise StreamError(
                f"CONFIG payload of {length} bytes cannot hold timestamp and profile length",
                offset=at + 1,
                unit=self.count,
            )
        ts = int.from_bytes(buf[p : p + 4], "big")
        plen = buf[p + layout.PROFILE_LENGTH_AT]
        need = layout.PROFILE_AT + plen + layout.TIMESCALE_SIZE
        if need > length:
            raise StreamError(
                f"CONFIG profile length {plen} leaves no room for the timescale "
                f"in a {length}-byte payload",
                offset=base + p + layout.PROFILE_LENGTH_AT,
                unit=self.count,
            )
        if need < length:
            raise StreamError(
                msg_leftover(layout.CONFIG, length - need), offset=base + p + need, unit=self.count
            )
        raw = bytes(buf[p + layout.PROFILE_AT : p + layout.PROFILE_AT + plen])
        try:
            profile = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise StreamError(
                f"CONFIG profile is not UTF-8 ({e.reason})",
                offset=base + p + layout.PROFILE_AT + e.start,
                unit=self.count,
            ) from None
        ts_at = p + layout.PROFILE_AT + plen
        (timescale,) = layout.TIMESCALE.unpack_from(buf, ts_at)
        if not (math.isfinite(timescale) and timescale > 0):
            raise StreamError(
                f"CONFIG timescale is {timescale}; it must be finite and > 0",
                offset=base + ts_at,
                unit=self.count,
            )
        unit: ConfigUnit = ConfigUnit._trusted(timestamp=ts, profile=profile, timescale=timescale)
        if self.config is None:
            self.config = unit
            return unit
        change: tuple[str, int] | None = None
        if profile != self.config.profile:
            change = (f"repeated CONFIG changes the profile from {self.config.profile!r} to {profile!r}",
                      base + p + layout.PROFILE_LENGTH_AT)
        elif timescale != self.config.timescale:
            change = (f"repeated CONFIG changes the timescale from {self.config.timescale} to {timescale}",
                      base + ts_at)
        if change is None:
            return unit
        if self.constraints is None or self.constraints.strict:
            raise StreamError(change[0], offset=change[1], unit=self.count)
        # Lenient reading of a stored stream follows libarf's reader: the first CONFIG governs,
        # and the later one is reported and replaced by it, so no consumer sees two time bases.
        self.warn(change[1], f"{change[0]}; ignored, the first CONFIG governs (libarf's reader)", "later_config")
        return self.config

    def sample(self, buf: bytes, pos: int, code: int, length: int, at: int) -> Unit:
        u = self.count
        if self.config is None and not self.standalone:
            raise StreamError(f"{type_name(code)} sample before the CONFIG unit", offset=at, unit=u)
        if length < layout.SAMPLE_HEAD_SIZE:
            raise StreamError(msg_short_head(code, length), offset=at + 1, unit=u)
        head = at + layout.HEADER_SIZE
        ts, sid, flags, cm1 = layout.SAMPLE_HEAD.unpack_from(buf, pos + layout.HEADER_SIZE)
        n = cm1 + layout.COUNT_BIAS
        shape = _shape(code, flags)
        dtype = shape.dtype
        need = layout.SAMPLE_HEAD_SIZE + n * shape.itemsize
        if length < need:
            raise StreamError(
                msg_count_overflow(code, n, need, length), offset=head + layout.COUNT_AT, unit=u
            )
        if length > need:
            raise StreamError(msg_leftover(code, length - need), offset=head + need, unit=u)
        key = code << 16 | sid
        if not self.standalone:
            last = self.last.get(key)
            if last is not None and ts < last:
                raise StreamError(msg_decrease(code, sid, ts, last), offset=head, unit=u)
        entries_at = head + layout.SAMPLE_HEAD_SIZE
        view = np.frombuffer(buf, dtype=dtype, count=n, offset=pos + layout.SAMPLE_PREFIX_SIZE)
        indices = view["index"].astype(_U16)
        values: list[Any] = [view[nm].astype(_F32) if nm else None for nm in shape.columns]
        for arr in values:
            if arr is not None and not np.isfinite(arr).all():
                floats = [(nm, a[None]) for nm, a in zip(shape.columns, values, strict=True) if nm]
                bad = first_nonfinite(floats, dtype, 1)
                assert bad is not None
                raise StreamError(
                    msg_nonfinite(code, bad[2], bad[3]), offset=entries_at + bad[1], unit=u
                )
        # Reports go out in byte order within a unit (set id, flags, then entries), which lets
        # the batch decoder reproduce this list by sorting on (unit, offset).
        count = None
        if self.constraints is not None:
            count = self.constraints.count_for_code(code, sid)
            if count is None:
                self.problem(head + layout.SET_AT, msg_unknown_set(code, sid))
        if shape.reserved:
            self.warn(head + layout.FLAGS_AT, msg_reserved_flags(code, flags))
        if count is not None:
            out = indices >= count
            if out.any():
                k = int(out.argmax())
                self.problem(
                    entries_at + k * shape.itemsize,
                    msg_index_range(code, sid, int(indices[k]), count, int(out.sum())),
                )
        self.last[key] = ts
        return shape.build(ts, sid, indices, values)


def unit_offsets(data: bytes) -> list[int]:
    """Where each unit of `data` starts (for listings such as `arf stream dump`).

    Only headers are read, so call it on a stream that decoded: a truncated last header
    ends the list rather than raising.
    """
    offsets, pos = [], 0
    while pos + layout.HEADER_SIZE <= len(data):
        offsets.append(pos)
        pos += layout.HEADER_SIZE + layout.HEADER.unpack_from(data, pos)[1]
    return offsets
