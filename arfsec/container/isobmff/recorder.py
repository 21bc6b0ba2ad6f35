"""Record a live AAU stream into the ISOBMFF form of a package as its units arrive (format
decision I18: recordings).

A recording is the fragmented ISOBMFF form (I15) of a base package plus compatible brand
`arfr`, whose `moov` ends with one more track, the recorded one: sample entry `arfa` holding
the stream's CONFIG unit, handler name the entry it stands for (`animations/NAME.aau`), empty
sample tables. Every `flush` (each `flush_every` samples, and at `close`) appends one movie
fragment for the samples received since: `moof` (`mfhd`, `traf` with `tfhd`
default-base-is-moof, `tfdt`, `trun` with each sample's duration and size and the data offset
of the `mdat` that follows) and that `mdat`, written with one call and, with `durable`, fsynced.
After each flush the file is a complete recording that every reader of packages opens: the
recorded track reads as the entry `animations/NAME.aau` (CONFIG, then the samples), so
`arf animate REC.mp4 NAME` plays what has arrived, and `arf convert` writes the canonical form.

Checked, in order, before anything is written for a unit: the framing (a 5-byte header whose
payload length is at most `Limits.max_aau_payload`), the first unit is CONFIG with a
whole-number timescale and no later unit is, no tag unit (type 127: decision I17's), a
timestamp opening every sample that never goes back, at most `Limits.max_aau_units` samples,
and no fragment that would take the file past `Limits.max_boxes` as a reader walks it (the head's
boxes, then `_FRAGMENT_BOXES` per fragment: a sample that would open one more is refused, so a
small `flush_every` cannot record a file that no reader opens; a larger one records longer).
Payloads are not decoded: a recorder keeps what arrives, players decode it with every check.
A unit that fails these checks (`StreamError` at its byte offset in the stream, or
`LimitExceeded`) ends the recording: the whole units before it are written as a last fragment
and nothing after; a failed write cuts the file back to its last whole fragment, so no box is
ever left half written.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, NoReturn

from arfsec.container._names import check_name
from arfsec.container.isobmff import cencform
from arfsec.container.isobmff.boxes import box, box_header, full_box
from arfsec.container.isobmff.convert import entry_source, reader_plans
from arfsec.container.isobmff.detect import Source, open_container
from arfsec.container.isobmff.reader import IsobmffReader
from arfsec.container.isobmff.track import (
    _CONFIG_TYPE,
    FRAGMENT_SAMPLES,
    TrackPlan,
    fragment_run,
    plan_track,
    sample_deltas,
)
from arfsec.container.isobmff.writer import ItemSource, build_isobmff
from arfsec.container.writer import SIGNATURE_ENTRY
from arfsec.errors import ArfError, LimitExceeded, StreamError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["RecordResult", "TrackRecorder"]

_HEADER = 5
#: Boxes a reader walks per fragment: `moof`, `mfhd`, `traf`, `tfhd`, `tfdt`, `trun`, `mdat`.
_FRAGMENT_BOXES = 7


@dataclass(frozen=True, slots=True)
class RecordResult:
    output: str
    entry: str
    samples: int
    fragments: int
    bytes: int
    #: The base package was signed: the recording adds an entry its signature does not cover.
    dropped_signature: bool


class TrackRecorder:
    """Append live units to a recording of `base` (zip or ISOBMFF) at `output` (which must not
    exist). Feed raw AAU bytes in any chunks (`feed`), or whole units (`append`); `close`
    flushes the last fragment. Use as a context manager.

    Args:
        name: the track's name: its entry is `animations/NAME.aau`.
        flush_every: samples per fragment (each fragment is durable once written).
        durable: fsync after each fragment (a power cut then loses at most one fragment).
    """

    def __init__(self, base: Source, output: str | os.PathLike[str], name: str, *, flush_every: int = 60,
                 durable: bool = True, limits: Limits = DEFAULT_LIMITS) -> None:
        if not 1 <= flush_every <= 65_536:
            raise UsageError(f"flush_every must be 1 .. 65536 samples, not {flush_every}")
        # the item-name rules every reader applies to a recorded track (I18); `arf record` also
        # holds the name to the track-name rule of `arf tracks add` (arfsec.tracks.check_track_name)
        if not name or "/" in name or not _encodable(name):
            raise UsageError(f"track name {name!r}: a non-empty UTF-8 name without '/'", field="name")
        self.entry = f"animations/{name}.aau"
        check_name(self.entry, limits)
        self._limits, self._flush_every, self._durable = limits, flush_every, durable
        self._base = base
        self._path = Path(output)
        self._out: BinaryIO | None = None
        self._pending = bytearray()  # raw bytes fed but not yet a whole unit
        self._at = 0  # stream offset of the next unit
        self._samples: list[tuple[bytes, int]] = []  # (unit, timestamp) not yet in a fragment
        self._config: bytes | None = None
        self._last_time: int | None = None
        self._count = self._fragments = self._sequence = 0
        self._track_id = 0
        self._good = 0  # file size after the last whole fragment
        self._boxes = 0  # boxes a reader walks in the file as written so far
        self._dropped = False
        self._failed = False
        self._result: RecordResult | None = None

    @property
    def samples(self) -> int:
        """Samples received so far (written or waiting for the next fragment)."""
        return self._count

    # ------------------------------------------------------------------ input

    def feed(self, data: bytes | bytearray | memoryview) -> int:
        """Take the next raw bytes of the stream; returns the units they completed."""
        self._pending += data
        done = 0
        while len(self._pending) >= _HEADER:
            length = int.from_bytes(self._pending[1:5], "big")
            if length > self._limits.max_aau_payload:
                self._refuse(LimitExceeded("max_aau_payload", length, self._limits.max_aau_payload,
                                           where=f"the unit at byte offset {self._at} of the recording"))
            if len(self._pending) < _HEADER + length:
                break
            unit = bytes(self._pending[:_HEADER + length])
            del self._pending[:_HEADER + length]
            self.append(unit)
            done += 1
        return done

    def append(self, unit: bytes) -> None:
        """One whole unit (header included): CONFIG first, then samples."""
        if self._failed:
            raise UsageError("the recording ended at an earlier error; its file keeps the units before it")
        at, unit_no = self._at, self._count + (self._config is not None)
        if len(unit) < _HEADER or len(unit) != _HEADER + int.from_bytes(unit[1:5], "big"):
            self._refuse(StreamError(f"a unit of {len(unit)} bytes whose header gives another length", offset=at,
                                     unit=unit_no))
        if len(unit) - _HEADER > self._limits.max_aau_payload:
            self._refuse(LimitExceeded("max_aau_payload", len(unit) - _HEADER, self._limits.max_aau_payload,
                                       where=f"the unit at byte offset {at} of the recording"))
        kind = unit[0] >> 1
        if self._config is None:
            self._start(unit)
            self._at += len(unit)
            return
        if kind == _CONFIG_TYPE:
            self._refuse(StreamError("a second CONFIG unit (a recorded track has one, in its sample entry)",
                                     offset=at, unit=unit_no))
        if kind == cencform.TAG_TYPE or len(unit) < _HEADER + 4:
            self._refuse(StreamError(f"not a sample (type {kind}, {len(unit)} bytes)", offset=at, unit=unit_no))
        ts = int.from_bytes(unit[5:9], "big")
        if self._last_time is not None and ts < self._last_time:
            self._refuse(StreamError(f"timestamp {ts} goes back from {self._last_time}", offset=at, unit=unit_no))
        if self._count >= self._limits.max_aau_units:
            self._refuse(LimitExceeded("max_aau_units", self._count + 1, self._limits.max_aau_units,
                                       where=self.entry))
        if not self._samples and self._boxes + _FRAGMENT_BOXES > self._limits.max_boxes:
            self._refuse(LimitExceeded(
                "max_boxes", self._boxes + _FRAGMENT_BOXES, self._limits.max_boxes,
                where=f"{self.entry}: fragment {self._fragments + 1} would take the file past what a reader "
                      f"walks (at {self._flush_every} sample(s) per fragment; more per fragment records longer)"))
        self._at += len(unit)
        self._last_time = ts
        self._samples.append((unit, ts))
        self._count += 1
        if len(self._samples) >= self._flush_every:
            self.flush()

    # ------------------------------------------------------------------ output

    def _start(self, config: bytes) -> None:
        """The head of the recording, once CONFIG gives the timescale."""
        plan = plan_track(self.entry, config, ())  # None unless a CONFIG with a whole-number timescale
        if plan is None:
            self._refuse(StreamError("the stream must open with a CONFIG unit whose timescale is a whole number",
                                     offset=0, unit=0))
        with open_container(self._base, limits=self._limits) as reader:
            if self.entry in reader:
                raise UsageError(f"the base package already holds {self.entry}; record under another name")
            self._dropped = SIGNATURE_ENTRY in reader
            infos = [e for e in reader.entries if not e.is_dir and e.name != SIGNATURE_ENTRY]
            # the base's items and tracks as the converter gives them (the same boxes)
            entries: dict[str, ItemSource] = {e.name: entry_source(reader, e.name, e.size) for e in infos}
            tracks = reader_plans(reader, self._limits)
            self._config = config
            self._track_id = len(tracks) + 1
            self._sequence = sum(-(-len(t.samples) // FRAGMENT_SAMPLES) for t in tracks)  # the base's fragments
            out = open(self._path, "xb")  # noqa: SIM115 (kept open while recording)
            try:
                build_isobmff(out, entries, limits=self._limits, tracks=tracks, fragmented=True,
                              recorded=[TrackPlan(self.entry, plan.timescale, config, [])])
                self._sync(out)
                with IsobmffReader(self._path, limits=self._limits) as head:  # as every reader will count it
                    self._boxes = head.boxes
            except BaseException:
                out.close()
                self._path.unlink(missing_ok=True)
                raise
        self._out = out
        self._good = out.tell()

    def flush(self) -> None:
        """Write the samples received since the last fragment as one fragment."""
        if self._out is None or not self._samples:
            return
        times = [t for _, t in self._samples]
        deltas = sample_deltas(times)
        self._sequence += 1
        sizes = [len(u) for u, _ in self._samples]

        def moof(data_offset: int) -> bytes:
            tfhd = full_box("tfhd", 0, 0x020000, struct.pack(">I", self._track_id))  # base: this moof
            tfdt, trun = fragment_run(times[0], deltas, sizes, data_offset)
            return box("moof", full_box("mfhd", 0, 0, struct.pack(">I", self._sequence)), box("traf", tfhd, tfdt, trun))

        payload = b"".join(u for u, _ in self._samples)
        mdat_head = box_header("mdat", len(payload))
        head = moof(0)
        head = moof(len(head) + len(mdat_head))  # the samples follow the moof and mdat's header
        try:
            self._out.write(head + mdat_head + payload)
            self._sync(self._out)
        except BaseException:
            self._fail()
            raise
        self._good = self._out.tell()
        self._samples.clear()
        self._fragments += 1
        self._boxes += _FRAGMENT_BOXES

    def close(self, *, drop_partial: bool = False) -> RecordResult:
        """Flush the last samples and close the file (again: the same result). Bytes of a unit
        that never completed are a `StreamError`, or, with `drop_partial` (the recording was
        stopped on purpose), dropped."""
        if self._result is not None:
            return self._result
        try:
            if self._out is None:
                if self._config is None and not self._failed:
                    raise UsageError("nothing was recorded: the stream never sent its CONFIG unit")
            elif not self._failed:
                if self._pending and not drop_partial:
                    self._refuse(StreamError(f"the stream ended inside a unit ({len(self._pending)} bytes of it)",
                                             offset=self._at))
                self.flush()
        finally:
            if self._out is not None:
                self._out.close()
                self._out = None
        self._result = RecordResult(str(self._path), self.entry, self._count - len(self._samples), self._fragments,
                                    self._good, self._dropped)
        return self._result

    def _refuse(self, error: ArfError) -> NoReturn:
        """End the recording at a bad unit: the whole units before it become the last fragment."""
        if not self._failed:
            try:
                self.flush()
            finally:
                self._failed = True
        raise error

    def _fail(self) -> None:
        """Cut the file back to its last whole fragment; refuse further input."""
        self._failed = True
        if self._out is not None:
            self._out.truncate(self._good)
            self._out.seek(self._good)
            self._sync(self._out)

    def _sync(self, out: BinaryIO) -> None:
        out.flush()
        if self._durable:
            os.fsync(out.fileno())

    def __enter__(self) -> TrackRecorder:
        return self

    def __exit__(self, kind: object, *_exc: object) -> None:
        """Closed as `close` does; after an exception, cut back to the last whole fragment."""
        if kind is None:
            self.close()
            return
        self._fail()
        if self._out is not None:
            self._out.close()
            self._out = None


def _encodable(name: str) -> bool:
    """Whether `name` is text UTF-8 can write (a command-line argument that was not valid UTF-8
    arrives with surrogates in it)."""
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True
