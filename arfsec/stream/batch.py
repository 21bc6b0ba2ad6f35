"""Stored-track batch decoder: a whole AAU stream into column arrays per sample type.

Layout: ARF.md section 7 (`arfsec.stream.layout`). A stored track (libarf's `animations/*.bin`,
our `animations/<name>.aau`) is decoded for playback, where what is wanted is `[frames, entries]`
arrays, not one object per frame. PERF.md sections 4 and 11 set the speed: >= 5 M entries/s on
homogeneous runs and >= 0.35 M units/s on mixed streams, without per-field `struct` calls.

How:
1. A serial header walk (one `struct.unpack_from` per unit: header byte, length, flags, count)
   finds the units and groups samples by shape (type, flags, count). The walk cannot be
   vectorised in general, since each length says where the next unit starts; but after a few
   equal units it switches to a vectorised probe that checks the next 64, 256, ... headers at
   once with one numpy view, so a homogeneous track (one unit per frame, as libarf writes) is
   walked in a handful of numpy calls.
2. Each shape group is one packed big-endian structured dtype (`layout.unit_dtype`). When its
   units sit at a constant stride (a homogeneous track, or a regularly interleaved one) the
   group is a zero-copy strided view of the input; otherwise its units are gathered with one
   `bytes.join` of memoryview slices and viewed in one `np.frombuffer`.
3. Columns are copied out to native arrays, and every check of the reference decoder runs
   vectorised: timestamps per (type, set), finiteness, avatar constraints.
4. Linear in the number of units: the walk books unit offsets as machine integers
   (`array("q")`, not lists of int objects), and the cyclic garbage collector is paused while
   the decode (or `to_units`) makes objects that all stay alive.

The result must equal the reference decoder's (`codec.decode_stream`), errors included: the first
failing unit in stream order is reported, with the same message and offset (tested).

```python
>>> from arfsec.stream import ConfigUnit, BlendshapeUnit, encode_stream, decode_track
>>> data = encode_stream([ConfigUnit(0, "arf-face-v1", 30.0)] +
...                      [BlendshapeUnit(f, 0, [0, 1], [0.5, 0.25]) for f in range(3)])
>>> track = decode_track(data)
>>> track.blendshape.runs[0].weights.shape, track.blendshape.times.tolist()
((3, 2), [0.0, 0.03333333333333333, 0.06666666666666667])

```
"""

from __future__ import annotations

import gc
from array import array
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from arfsec.errors import ArfError, StreamError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.stream import layout
from arfsec.stream.codec import (
    UNIT_FIELDS,
    _Reader,
    _truncated_header,
    _truncated_payload,
    first_nonfinite,
    msg_decrease,
    msg_index_range,
    msg_nonfinite,
    msg_reserved_flags,
    msg_unknown_set,
)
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

__all__ = ["JointRun", "KindTrack", "LandmarkRun", "Run", "Track", "WeightRun", "decode_track", "frame_count"]

_I64 = np.dtype(np.int64)
_MAX_PERIOD = 4  # longest repeating pattern of sample shapes the walk looks for
_MAX_HISTORY = 64  # forget older shapes when no period shows up
_PROBE_FIRST = 16  # periods checked by the first vectorised probe ...
_PROBE_GROWTH = 4  # ... and by how much each further probe grows
_PROBE_WORTH = 32  # units a probe must book to count as a hit
_GATHER_BYTES = 4 << 20  # unit bytes gathered at a time from an irregular group (`_columns`)
_BACKOFF_FIRST, _BACKOFF_MAX = 16, 4096  # units walked without probing after a miss

# Ranks order the checks applied to one unit after the walk, as codec's module docstring lists
# them (7 timestamp, 8 finiteness, 9 set id then index); the walk's own checks come earlier.
_RANK_DECREASE, _RANK_NONFINITE, _RANK_SET, _RANK_INDEX = 7, 8, 9, 10


# --- result types -----------------------------------------------------------------------------
@dataclass(eq=False)
class Run:
    """Every sample of one kind with the same (set, flags, count): one block of columns.

    A libarf-style track (every frame lists every joint) is a single run covering all frames.
    `rows` says which samples of the kind (positions in the `KindTrack` arrays) the run holds.
    """

    kind: str
    set_id: int
    flags: int
    rows: NDArray[np.intp]
    timestamps: NDArray[np.int64]  # [R]
    times: NDArray[np.float64]  # [R] seconds
    indices: NDArray[np.uint16]  # [R, n]

    @property
    def count(self) -> int:
        return int(self.indices.shape[1])

    def __len__(self) -> int:
        return int(self.rows.shape[0])


@dataclass(eq=False)
class WeightRun(Run):
    """Blendshape or texture samples: weights [R, n], confidences [R, n] or None."""

    weights: NDArray[np.float32]
    confidences: NDArray[np.float32] | None


@dataclass(eq=False)
class JointRun(Run):
    """Joint samples: row-major matrices [R, n, 16], velocities [R, n, 16] or None."""

    matrices: NDArray[np.float32]
    velocities: NDArray[np.float32] | None


@dataclass(eq=False)
class LandmarkRun(Run):
    """Landmark samples: coords [R, n, 2|3], velocities [R, n], confidences [R, n] or None."""

    is_3d: bool
    coords: NDArray[np.float32]
    velocities: NDArray[np.float32] | None
    confidences: NDArray[np.float32] | None


@dataclass(eq=False)
class KindTrack:
    """All samples of one type, in stream order, and their shape runs."""

    kind: str
    timestamps: NDArray[np.int64]  # [F] ticks
    times: NDArray[np.float64]  # [F] seconds = timestamp / timescale
    set_ids: NDArray[np.uint16]  # [F]
    offsets: NDArray[np.int64]  # [F] byte offset of each unit, for diagnostics
    units: NDArray[np.int64]  # [F] position of each unit in the stream
    runs: list[Run] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.timestamps.shape[0])


@dataclass(eq=False)
class Track:
    """A decoded stored track; `to_units()` gives the reference decoder's unit list back."""

    config: ConfigUnit | None
    blendshape: KindTrack
    joint: KindTrack
    landmark: KindTrack
    texture: KindTrack
    #: Stream positions of CONFIG units. Repeats match `config` in profile and timescale;
    #: their timestamps may differ, so each unit is kept as read.
    config_units: list[int]
    configs: list[ConfigUnit]
    skipped: list[UnknownUnit]
    #: Stream positions of the skipped units.
    skipped_units: list[int]
    warnings: list[StreamWarning]
    unit_count: int
    #: All warnings found; `warnings` keeps the first `Limits.max_warnings_kept` in stream order.
    warning_count: int = 0

    @property
    def profile(self) -> str | None:
        return self.config.profile if self.config else None

    @property
    def timescale(self) -> float | None:
        return self.config.timescale if self.config else None

    def kinds(self) -> dict[str, KindTrack]:
        return {
            "blendshape": self.blendshape,
            "joint": self.joint,
            "landmark": self.landmark,
            "texture": self.texture,
        }

    def to_units(self, *, keep_unknown: bool = False) -> list[Unit]:
        """Per-unit objects in stream order, as `decode_stream` returns them."""
        with _gc_paused():
            return self._to_units(keep_unknown)

    def _to_units(self, keep_unknown: bool) -> list[Unit]:
        placed: list[tuple[int, Unit]] = []
        placed.extend(zip(self.config_units, self.configs, strict=True))
        if keep_unknown:
            placed.extend(zip(self.skipped_units, self.skipped, strict=True))
        for kt in self.kinds().values():
            for run in kt.runs:
                placed.extend(zip(kt.units[run.rows].tolist(), _run_units(run), strict=True))
        placed.sort(key=lambda pu: pu[0])
        return [u for _, u in placed]


@contextmanager
def _gc_paused() -> Iterator[None]:
    """No cyclic collection while a decode makes objects that all stay alive: each collection
    walks every unit made so far, so a million units cost more than ten times 100k (issue 15:
    36% of `to_units` at 300k units went to the collector). Units hold no cycles; reference
    counting still frees everything, and the collector runs again afterwards."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _run_units(run: Run) -> list[Unit]:
    out: list[Unit] = []
    ts = run.timestamps.tolist()
    for r in range(len(run)):
        common: dict[str, Any] = {
            "timestamp": ts[r],
            "set_id": run.set_id,
            "indices": run.indices[r],
        }
        if isinstance(run, WeightRun):
            cls = TextureUnit if run.kind == "texture" else BlendshapeUnit
            conf = None if run.confidences is None else run.confidences[r]
            out.append(cls._trusted(**common, weights=run.weights[r], confidences=conf))
        elif isinstance(run, JointRun):
            vel = None if run.velocities is None else run.velocities[r]
            out.append(JointUnit._trusted(**common, matrices=run.matrices[r], velocities=vel))
        elif isinstance(run, LandmarkRun):
            lvel = None if run.velocities is None else run.velocities[r]
            lconf = None if run.confidences is None else run.confidences[r]
            out.append(
                LandmarkUnit._trusted(
                    **common,
                    is_3d=run.is_3d,
                    coords=run.coords[r],
                    velocities=lvel,
                    confidences=lconf,
                )
            )
    return out


# --- decoding ---------------------------------------------------------------------------------
def decode_track(
    data: bytes | bytearray | memoryview,
    *,
    constraints: StreamConstraints | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> Track:
    """Decode a stored stream into per-type column arrays.

    Args:
        constraints: the avatar's sets and entry counts; None skips those checks.

    Raises:
        StreamError, LimitExceeded: exactly as `decode_stream` would on the same bytes.
    """
    with _gc_paused():
        return _decode_track(data, constraints, limits)


def _decode_track(
    data: bytes | bytearray | memoryview, constraints: StreamConstraints | None, limits: Limits
) -> Track:
    buf = data if isinstance(data, bytes) else bytes(data)  # a private, immutable copy
    reader = _Reader(constraints, limits)
    walk = _Walk(buf, reader)
    failure: ArfError | None = None
    try:
        walk.run()
    except ArfError as e:
        failure = e
    check = _Checks(reader)
    if failure is not None:
        check.error(walk.unit, -1, failure)
    timescale = reader.config.timescale if reader.config is not None else 1.0
    by_code: dict[int, list[_Decoded]] = {code: [] for code in layout.KIND_OF}
    for g in walk.groups.values():
        if not (g.units or g.blocks):
            continue  # created for the unit the walk then refused
        by_code[g.code].append(_decode_group(buf, g, check))
    kinds = {
        code: _kind_track(code, decoded, timescale, check) for code, decoded in by_code.items()
    }
    check.raise_first()
    return Track(
        config=reader.config,
        blendshape=kinds[layout.BLENDSHAPE],
        joint=kinds[layout.JOINT],
        landmark=kinds[layout.LANDMARK],
        texture=kinds[layout.TEXTURE],
        config_units=walk.config_units,
        configs=walk.configs,
        skipped=reader.skipped,
        skipped_units=walk.skipped_units,
        warnings=check.sorted_warnings(),
        unit_count=walk.unit,
        warning_count=check.count,
    )


class _Group:
    """Units of one shape (type, flags, count), found by the walk: singles and probed blocks."""

    __slots__ = ("blocks", "code", "count", "flags", "length", "offsets", "size", "units")

    def __init__(self, code: int, flags: int, count: int) -> None:
        self.code = code
        self.flags = flags
        self.count = count
        self.length = layout.SAMPLE_HEAD_SIZE + count * layout.entry_size(code, flags)
        self.size = layout.HEADER_SIZE + self.length
        # Machine integers, not lists of int objects: a million units would otherwise leave two
        # million objects for the allocator (and a list-to-array conversion) to walk, which made
        # the decode grow faster than the stream (issue 15).
        self.offsets = array("q")
        self.units = array("q")
        # Probed blocks: (first offset, units, first unit number, unit step, byte stride).
        self.blocks: list[tuple[int, int, int, int, int]] = []

    def positions(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        offsets = np.frombuffer(self.offsets, dtype=_I64).copy() if self.offsets else np.empty(0, _I64)
        units = np.frombuffer(self.units, dtype=_I64).copy() if self.units else np.empty(0, _I64)
        if self.blocks:
            offsets = np.concatenate(
                [offsets] + [o + np.arange(m, dtype=_I64) * s for o, m, _, _, s in self.blocks]
            )
            units = np.concatenate(
                [units] + [u + np.arange(m, dtype=_I64) * p for _, m, u, p, _ in self.blocks]
            )
            order = np.argsort(units, kind="stable")
            offsets, units = offsets[order], units[order]
        return offsets, units


class _Walk:
    """The serial header walk; its state survives an error so earlier units are still checked.

    Besides the per-unit loop, it watches for a repeating period of 1 to `_MAX_PERIOD` sample
    shapes (a homogeneous track, or face/body/landmark muxed frame by frame). After two equal
    periods it checks the following periods' headers with one numpy view per probe and books
    them as blocks, so a regular stream costs a few numpy calls instead of a loop per unit.
    """

    def __init__(self, buf: bytes, reader: _Reader) -> None:
        self.buf = buf
        self.reader = reader
        self.groups: dict[int, _Group] = {}
        self.config_units: list[int] = []
        self.configs: list[ConfigUnit] = []
        self.skipped_units: list[int] = []
        self.unit = 0  # units walked; on error, the failing unit's number

    def run(self) -> None:
        buf, reader, groups = self.buf, self.reader, self.groups
        n = len(buf)
        prefix = layout.SAMPLE_PREFIX.unpack_from
        header = layout.HEADER.unpack_from
        cap = reader.cap
        max_units = reader.max_units if reader.max_units is not None else n + 1
        samples = layout.SAMPLE_TYPES
        config_seen = False
        pos = u = 0
        hist: list[int] = []  # shape keys of the consecutive samples since the last probe
        probe_at = backoff = 0  # no probing before unit `probe_at`
        seen: dict[int, int] = {}  # key -> its latest position in hist
        try:
            while pos < n:
                if n - pos >= layout.SAMPLE_PREFIX_SIZE:
                    h, length, flags, cm1 = prefix(buf, pos)
                elif n - pos >= layout.HEADER_SIZE:
                    h, length = header(buf, pos)
                    flags = cm1 = 0
                else:
                    raise _truncated_header(n - pos, pos, u)
                if length > cap or u >= max_units or h & layout.RESERVED_HEADER_MASK:
                    reader.count = u
                    reader.begin(h, length, pos)
                end = pos + layout.HEADER_SIZE + length
                if end > n:
                    raise _truncated_payload(length, n - pos - layout.HEADER_SIZE, pos, u)
                code = h >> layout.TYPE_SHIFT
                if code in samples:
                    key = code << 24 | flags << 16 | cm1
                    g = groups.get(key) if length >= layout.SAMPLE_HEAD_SIZE else None
                    if g is None and config_seen and length >= layout.SAMPLE_HEAD_SIZE:
                        g = groups[key] = _Group(code, flags, cm1 + layout.COUNT_BIAS)
                    if g is None or g.length != length:
                        # The reference decoder raises the exact error (before CONFIG, short
                        # head, count against length) for this unit.
                        reader.count = u
                        reader.sample(buf, pos, code, length, pos)
                        raise AssertionError("unreachable: the unit was malformed")
                    g.offsets.append(pos)
                    g.units.append(u)
                    if u >= probe_at:
                        k = len(hist)
                        prev = seen.get(key)
                        hist.append(key)
                        seen[key] = k
                        if prev is not None and not h & layout.RESERVED_HEADER_MASK:
                            p = k - prev
                            k += 1
                            if p <= _MAX_PERIOD and k >= 2 * p and hist[k - p :] == hist[k - 2 * p : k - p]:
                                members = [groups[m] for m in hist[k - p :]]
                                blocks, whole = self._probe(end, members, (max_units - u - 1) // p)
                                if blocks:
                                    at, first = end, u + 1
                                    period = sum(m.size for m in members)
                                    for m in members:
                                        m.blocks.append((at, blocks, first, p, period))
                                        at += m.size
                                        first += 1
                                    u += blocks * p
                                    end += blocks * period
                                # A probe that finds little means the repetition was chance:
                                # back off exponentially so irregular streams pay almost nothing.
                                if whole or blocks * p >= _PROBE_WORTH:
                                    backoff = 0
                                else:
                                    backoff = min(max(2 * backoff, _BACKOFF_FIRST), _BACKOFF_MAX)
                                    probe_at = u + 1 + backoff
                                hist.clear()
                                seen.clear()
                            elif k > _MAX_HISTORY:
                                hist.clear()
                                seen.clear()
                elif code == layout.CONFIG:
                    reader.count = u
                    self.configs.append(reader.config_unit(buf, pos, length, pos))
                    config_seen = True
                    self.config_units.append(u)
                    hist.clear()
                    seen.clear()
                else:
                    reader.count = u
                    reader.unit(buf, pos, h, length, pos)
                    self.skipped_units.append(u)
                    hist.clear()
                    seen.clear()
                pos = end
                u += 1
        finally:
            self.unit = u

    def _probe(self, start: int, members: list[_Group], limit: int) -> tuple[int, bool]:
        """How many whole periods of `members` follow `start` with exactly these headers.

        Checked in growing blocks so that a run which soon ends costs little. Also says whether
        every period that fits was checked (the probe was stopped by the data, not a mismatch).
        """
        sizes = tuple(m.size for m in members)
        period = sum(sizes)
        avail = min((len(self.buf) - start) // period, limit)
        dt = layout.prefix_dtype(sizes)
        expect = [
            (f"{field}{i}", value)
            for i, m in enumerate(members)
            for field, value in (
                ("header", layout.header_byte(m.code)),
                ("length", m.length),
                ("flags", m.flags),
                ("count_minus1", m.count - layout.COUNT_BIAS),
            )
        ]
        total, chunk = 0, _PROBE_FIRST
        while total < avail:
            k = min(chunk, avail - total)
            v = np.frombuffer(self.buf, dtype=dt, count=k, offset=start + total * period)
            ok = v[expect[0][0]] == expect[0][1]
            for name, value in expect[1:]:
                ok &= v[name] == value
            if not ok.all():
                return total + int(ok.argmin()), False
            total += k
            chunk *= _PROBE_GROWTH
        return total, True


class _Checks:
    """Collects findings so the first one in stream order wins, as in the reference decoder."""

    def __init__(self, reader: _Reader) -> None:
        self.strict = reader.constraints.strict if reader.constraints is not None else True
        self.constraints = reader.constraints
        self.first: tuple[int, int, ArfError] | None = None
        self.warnings: list[tuple[int, int, StreamWarning]] = [
            (w.unit, w.offset, w) for w in reader.warnings
        ]
        self.keep = reader.keep
        self.count = reader.warning_count

    def error(self, unit: int, rank: int, err: ArfError) -> None:
        if self.first is None or (unit, rank) < self.first[:2]:
            self.first = (unit, rank, err)

    def warn(self, unit: int, offset: int, message: str) -> None:
        self.count += 1
        self.warnings.append((unit, offset, StreamWarning(offset, unit, message)))
        if len(self.warnings) >= 2 * self.keep:
            self._trim()

    def _trim(self) -> None:
        # Bounded memory, and still the first `keep` in stream order: sort, keep, repeat.
        self.warnings.sort(key=lambda t: (t[0], t[1]))
        del self.warnings[self.keep :]

    def problem(self, unit: int, rank: int, offset: int, message: str) -> None:
        if self.strict:
            self.error(unit, rank, StreamError(message, offset=offset, unit=unit))
        else:
            self.warn(unit, offset, message)

    def raise_first(self) -> None:
        if self.first is not None:
            raise self.first[2]

    def sorted_warnings(self) -> list[StreamWarning]:
        # Stable: within a unit the reference decoder reports in byte order, and equal offsets
        # (a reserved header bit on a skipped unit) keep the walk's order.
        return [w for _, _, w in sorted(self.warnings, key=lambda t: (t[0], t[1]))[: self.keep]]


@dataclass(eq=False)
class _Decoded:
    group: _Group
    offsets: NDArray[np.int64]
    units: NDArray[np.int64]
    timestamps: NDArray[np.int64]
    set_ids: NDArray[np.uint16]
    indices: NDArray[np.uint16]
    floats: dict[str, NDArray[np.float32]]


def _field(records: np.ndarray[Any, Any], path: tuple[str, ...]) -> np.ndarray[Any, Any]:
    x: np.ndarray[Any, Any] = records[path[0]]
    return x if len(path) == 1 else x[path[1]]


def _columns(buf: bytes, g: _Group, offsets: NDArray[np.int64],
             paths: list[tuple[str, ...]]) -> dict[tuple[str, ...], np.ndarray[Any, Any]]:
    """Native copies of a group's fields at `paths`.

    Units at a constant stride (a homogeneous track, a regular interleave) are one zero-copy
    strided view, and each column is one `astype` pass. Otherwise the units are gathered whole,
    `_GATHER_BYTES` at a time, by fancy indexing an overlapping view (one record starting at
    every byte), and every column is taken from that copy: one pass of scattered reads over
    the stream instead of one per column, which had made a million units in random order
    cost 1.3-1.6x per unit what ten thousand did (the stream no longer fits the caches).
    """
    dt = layout.unit_dtype(g.code, g.flags, g.count)
    n = offsets.shape[0]
    stride = g.size
    regular = True
    if n > 1:
        d = np.diff(offsets)
        stride = int(d[0])
        regular = bool((d == stride).all())
    if regular:
        v = np.ndarray(shape=(n,), dtype=dt, buffer=buf, offset=int(offsets[0]), strides=(stride,))
        return {p: (x := _field(v, p)).astype(x.dtype.newbyteorder("=")) for p in paths}
    every = np.ndarray(shape=(len(buf) - dt.itemsize + 1,), dtype=dt, buffer=buf, strides=(1,))
    out = {}
    for p in paths:
        x = _field(every[:1], p)
        out[p] = np.empty((n, *x.shape[1:]), dtype=x.dtype.newbyteorder("="))
    step = max(1, _GATHER_BYTES // dt.itemsize)
    for lo in range(0, n, step):
        rows = every[offsets[lo:lo + step]]
        for p, o in out.items():
            o[lo:lo + len(rows)] = _field(rows, p)
    return out


def _decode_group(buf: bytes, g: _Group, check: _Checks) -> _Decoded:
    offsets, units = g.positions()
    edt = layout.entry_dtype(g.code, g.flags)
    names = [name for name in UNIT_FIELDS[g.code] if name in edt.fields]  # type: ignore[operator]
    column = _columns(buf, g, offsets, [("timestamp",), ("set",), ("entries", "index")]
                      + [("entries", name) for name in names])
    floats = {name: column["entries", name] for name in names}
    d = _Decoded(
        group=g,
        offsets=offsets,
        units=units,
        timestamps=column["timestamp",].astype(_I64),
        set_ids=column["set",],
        indices=column["entries", "index"],
        floats=floats,
    )
    entries_at = layout.HEADER_SIZE + layout.SAMPLE_HEAD_SIZE
    bad = first_nonfinite(list(floats.items()), edt, len(units))
    if bad is not None:
        row, off, name, value = bad
        u = int(units[row])
        err = StreamError(
            msg_nonfinite(g.code, name, value), offset=int(offsets[row]) + entries_at + off, unit=u
        )
        check.error(u, _RANK_NONFINITE, err)
    if check.constraints is not None:
        _check_constraints(d, check.constraints, check)
    if g.flags & ~layout.DEFINED_FLAGS[g.code]:
        message = msg_reserved_flags(g.code, g.flags)
        flags_at = layout.HEADER_SIZE + layout.FLAGS_AT
        for u, o in zip(units.tolist(), offsets.tolist(), strict=True):
            check.warn(u, o + flags_at, message)
    return d


def _check_constraints(d: _Decoded, constraints: StreamConstraints, check: _Checks) -> None:
    g = d.group
    set_at = layout.HEADER_SIZE + layout.SET_AT
    entries_at = layout.HEADER_SIZE + layout.SAMPLE_HEAD_SIZE
    esize = layout.entry_size(g.code, g.flags)
    for sid in np.unique(d.set_ids).tolist():
        rows = np.flatnonzero(d.set_ids == sid)
        count = constraints.count_for_code(g.code, sid)
        if count is None:
            message = msg_unknown_set(g.code, sid)
            for r in rows[:1].tolist() if check.strict else rows.tolist():
                u, o = int(d.units[r]), int(d.offsets[r])
                check.problem(u, _RANK_SET, o + set_at, message)
            continue
        out = d.indices[rows] >= count
        hit = out.any(axis=1)
        if not hit.any():
            continue
        bad_rows = np.flatnonzero(hit)
        if check.strict:
            bad_rows = bad_rows[:1]
        for k in bad_rows.tolist():
            r = int(rows[k])
            col = int(out[k].argmax())
            message = msg_index_range(g.code, sid, int(d.indices[r, col]), count, int(out[k].sum()))
            offset = int(d.offsets[r]) + entries_at + col * esize
            check.problem(int(d.units[r]), _RANK_INDEX, offset, message)


def _kind_track(code: int, decoded: list[_Decoded], timescale: float, check: _Checks) -> KindTrack:
    kind = layout.KIND_OF[code]
    if not decoded:
        empty_i = np.zeros(0, dtype=_I64)
        return KindTrack(
            kind, empty_i, np.zeros(0), np.zeros(0, np.uint16), empty_i, empty_i.copy()
        )
    units = np.concatenate([d.units for d in decoded])
    order = np.argsort(units, kind="stable")
    units = units[order]
    ts = np.concatenate([d.timestamps for d in decoded])[order]
    sids = np.concatenate([d.set_ids for d in decoded])[order]
    offsets = np.concatenate([d.offsets for d in decoded])[order]
    _check_order(code, units, ts, sids, offsets, check)
    times = ts / timescale
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.shape[0])
    runs: list[Run] = []
    start = 0
    for d in decoded:
        f = d.units.shape[0]
        rows_all = inverse[start : start + f]
        start += f
        sid_values = np.unique(d.set_ids)
        for sid in sid_values.tolist():
            local: slice | NDArray[np.intp] = (
                slice(None) if sid_values.shape[0] == 1 else np.flatnonzero(d.set_ids == sid)
            )
            runs.append(_make_run(code, kind, sid, d, local, rows_all[local], timescale))
    runs.sort(key=lambda r: int(r.rows[0]))
    return KindTrack(kind, ts, times, sids, offsets, units, runs)


def _check_order(
    code: int,
    units: NDArray[np.int64],
    ts: NDArray[np.int64],
    sids: NDArray[np.uint16],
    offsets: NDArray[np.int64],
    check: _Checks,
) -> None:
    """Timestamps must not decrease within one (type, set) track; report the first that does."""
    if ts.shape[0] < 2:
        return
    # Group by set, keeping stream order within a set (the arrays are in stream order already).
    single = bool((sids == sids[0]).all())
    order = np.arange(ts.shape[0]) if single else np.lexsort((units, sids))
    t = ts[order]
    s = sids[order]
    bad = np.flatnonzero((t[1:] < t[:-1]) & (s[1:] == s[:-1]))
    if bad.shape[0] == 0:
        return
    cand = order[bad + 1]
    k = int(np.argmin(units[cand]))
    i, prev = int(cand[k]), int(order[bad[k]])
    err = StreamError(
        msg_decrease(code, int(sids[i]), int(ts[i]), int(ts[prev])),
        offset=int(offsets[i]) + layout.HEADER_SIZE + layout.TIMESTAMP_AT,
        unit=int(units[i]),
    )
    check.error(int(units[i]), _RANK_DECREASE, err)


def _make_run(
    code: int,
    kind: str,
    sid: int,
    d: _Decoded,
    local: slice | NDArray[np.intp],
    rows: NDArray[np.intp],
    timescale: float,
) -> Run:
    g = d.group
    ts = d.timestamps[local]
    common: dict[str, Any] = {
        "kind": kind,
        "set_id": sid,
        "flags": g.flags,
        "rows": rows,
        "timestamps": ts,
        "times": ts / timescale,
        "indices": d.indices[local],
    }
    f = {name: arr[local] for name, arr in d.floats.items()}
    if code == layout.JOINT:
        return JointRun(**common, matrices=f["matrix"], velocities=f.get("velocity"))
    if code == layout.LANDMARK:
        return LandmarkRun(
            **common,
            is_3d=bool(g.flags & layout.LANDMARK_3D),
            coords=f["coord"],
            velocities=f.get("velocity"),
            confidences=f.get("confidence"),
        )
    return WeightRun(**common, weights=f["weight"], confidences=f.get("confidence"))


def frame_count(data: bytes | bytearray | memoryview, at_most: int | None = None) -> int:
    """Frames a player would make of `data` (a new frame at each change of sample timestamp),
    from the unit headers alone, stopping at `at_most`: a cheap estimate of the work ahead
    (the skinning backend's choice), not a check. Stops quietly at a malformed header; the
    decoder reports it."""
    buf = memoryview(data)
    n, pos, frames = len(buf), 0, 0
    last: int | None = None
    head, size = layout.HEADER.unpack_from, layout.HEADER_SIZE
    while n - pos >= size + 4 and (at_most is None or frames < at_most):
        h, length = head(buf, pos)
        if h >> layout.TYPE_SHIFT in layout.SAMPLE_TYPES:
            ts = int.from_bytes(buf[pos + size : pos + size + 4], "big")
            if ts != last:
                frames += 1
                last = ts
        pos += size + length
    return frames
