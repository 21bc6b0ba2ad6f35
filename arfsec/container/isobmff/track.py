"""Animation tracks in the ISOBMFF form (format decisions I9-I12): one timed-metadata track per
stored AAU stream, one AAU per sample, sample groups naming sequences.

The container level must not import `arfsec.stream` (docs/architecture.md), so the AAU framing
walked here is the 5-byte unit header of ARF-RESEARCH.md section 4.2 only (type in the high 7
bits of byte 0, a big-endian u32 payload length, a u32 timestamp opening every payload) and the
CONFIG payload's timescale (4.3); payloads are never decoded. Samples are views: their chunk
offsets point into the stream item's own bytes in `mdat`, so a track costs its sample tables,
not a second copy of the stream, and the item stays byte-identical for the zip round trip.

Reading (`parse_moov`), in order, each error naming the box and offset: `moov` and each `trak`
walked by `boxes`; per track `tkhd`, `mdhd`, `hdlr`, `stsd`, `stsz`, `stco`/`co64`, `stts` present
and single; the sample count (`stsz`) at most `Limits.max_aau_units` and fitting its box before
anything is allocated; `co64` and `stts` agree with it; every sample lies inside an `mdat`
payload (`ExtentOutOfBounds`); `sgpd`/`sbgp` runs never cover more samples than the track has;
for an `encm` sample entry (CENC on the samples, decision I17) the checks of `cencform`, on the
sample tables' `senc`/`saiz`/`saio` or each fragment's.
"""

from __future__ import annotations

import bisect
import itertools
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from arfsec.container.isobmff import cencform
from arfsec.container.isobmff.boxes import (
    Box,
    BoxCounter,
    ReadAt,
    box,
    box_header,
    full_box,
    iter_children,
    read_full_header,
)
from arfsec.errors import DuplicateBox, ExtentOutOfBounds, IsobmffError, LimitExceeded, MalformedError, UnsupportedBox
from arfsec.limits import Limits

__all__ = ["FRAGMENT_SAMPLES", "SAMPLE_ENTRY", "SEQUENCE_GROUPING", "TrackInfo", "TrackPlan", "build_fragments",
           "build_moov", "parse_moov", "plan_track"]

#: Sample entry 4CC (a MetaDataSampleEntry) and its configuration box holding the CONFIG unit.
SAMPLE_ENTRY = "arfa"
CONFIG_BOX = "arfC"
#: Sample grouping type: "ARF sequence"; a group description entry is the sequence's UTF-8 name.
SEQUENCE_GROUPING = "arfs"
HANDLER = "meta"
MOVIE_TIMESCALE = 1000
#: Samples per movie fragment in the fragmented layout (decision I15): fixed, so the layout is a
#: function of the package alone and a verifier can write it again byte for byte.
FRAGMENT_SAMPLES = 256
_CONFIG_TYPE = 0


@dataclass(frozen=True, slots=True)
class TrackPlan:
    """A track over one stream item: samples as (offset in the item, size, timestamp)."""

    item: str
    timescale: int
    config: bytes  # the CONFIG unit, header included
    samples: list[tuple[int, int, int]]
    sequences: list[tuple[str, int, int]] = field(default_factory=list)  # name, first sample, count
    #: The kid of a stream protected as `arfsec-cenc-v1` (decision I17): its samples are CENC samples.
    kid: bytes | None = None


@dataclass(frozen=True, slots=True)
class TrackInfo:
    track_id: int
    item: str
    timescale: int
    config: bytes
    offsets: list[int]
    sizes: list[int]
    times: list[int]
    sequences: dict[str, tuple[int, int]]
    #: CENC on the samples (decision I17): kid, IVs and subsamples; None for a clear track.
    protection: cencform.TrackProtection | None = None
    #: File offset of the CONFIG unit's bytes (the `arfC` payload): a recorded track's entry
    #: begins there (decision I18).
    config_at: int = 0

    @property
    def sample_count(self) -> int:
        return len(self.sizes)


def plan_track(item: str, data: bytes, sequences: Sequence[tuple[str, int, int]],
               kid: bytes | None = None) -> TrackPlan | None:
    """A plan for a stream whose first unit is CONFIG with a whole-number timescale; None when
    the bytes are not such a stream (it then stays an item only). `sequences` are (name, start,
    end) inclusive tick ranges (`animations/index.json`). With `kid`, the item is a protected
    stream in the CENC form (`cencform`): its tag unit is not a sample, and the plan says so."""
    if kid is not None:
        try:
            data = data[:cencform.cenc_layout(data).tag_at]
        except MalformedError:
            return None
    pos, units = 0, []
    while pos + 5 <= len(data):
        kind, length = data[pos] >> 1, int.from_bytes(data[pos + 1:pos + 5], "big")
        if pos + 5 + length > len(data) or length < 4:
            return None
        if kind == cencform.TAG_TYPE and kid is None:
            return None  # a protected stream the document does not declare as one: not a track
        units.append((pos, 5 + length, kind, int.from_bytes(data[pos + 5:pos + 9], "big")))
        pos += 5 + length
    if pos != len(data) or not units or units[0][2] != _CONFIG_TYPE:
        return None
    cfg_off, cfg_size = units[0][0], units[0][1]
    cfg = data[cfg_off + 5:cfg_off + cfg_size]
    if len(cfg) < 5 or len(cfg) < 5 + cfg[4] + 4:
        return None
    (timescale,) = struct.unpack(">f", cfg[5 + cfg[4]:9 + cfg[4]])
    if not (timescale >= 1 and timescale == int(timescale) and timescale < 1 << 32):
        return None
    samples = [(o, n, ts) for o, n, _, ts in units[1:]]
    if any(b[2] < a[2] for a, b in itertools.pairwise(samples)):
        return None
    groups = []
    for name, start, end in sequences:
        idx = [i for i, s in enumerate(samples) if start <= s[2] <= end]
        if idx:
            groups.append((name, idx[0], idx[-1] - idx[0] + 1))
    return TrackPlan(item, int(timescale), data[cfg_off:cfg_off + cfg_size], samples, groups, kid)


def sample_deltas(times: Sequence[int]) -> list[int]:
    """Each sample's duration: the time to the next sample; the last repeats the one before
    (a single sample lasts 1)."""
    deltas = [b - a for a, b in itertools.pairwise(times)]
    deltas.append(deltas[-1] if deltas else 1)
    return deltas


def fragment_run(start_time: int, deltas: Sequence[int], sizes: Sequence[int], data_offset: int) -> tuple[bytes, bytes]:
    """A fragment's `tfdt` and `trun` (sample durations and sizes, `data_offset` from the base)."""
    rows = b"".join(struct.pack(">II", d, n) for d, n in zip(deltas, sizes, strict=True))
    return (full_box("tfdt", 1, 0, struct.pack(">Q", start_time)),
            full_box("trun", 0, 0x000301, struct.pack(">Ii", len(sizes), data_offset), rows))


def _durations(times: list[int]) -> list[tuple[int, int]]:
    runs: list[tuple[int, int]] = []
    for d in sample_deltas(times):
        if runs and runs[-1][1] == d:
            runs[-1] = (runs[-1][0] + 1, d)
        else:
            runs.append((1, d))
    return runs


def _sample_groups(plan: TrackPlan, first: int, n: int) -> bytes:
    """`sbgp` boxes (one per sequence, decision I11) mapping samples first..first+n-1."""
    out = b""
    for k, (_, start, count) in enumerate(plan.sequences, 1):
        lo, hi = max(start, first), min(start + count, first + n)
        if lo >= hi:
            continue
        runs = [(lo - first, 0), (hi - lo, k), (first + n - hi, 0)]
        runs = [r for r in runs if r[0]]
        out += full_box("sbgp", 1, 0, SEQUENCE_GROUPING.encode(), struct.pack(">II", k, len(runs)),
                        b"".join(struct.pack(">II", c, i) for c, i in runs))
    return out


def _trak(track_id: int, plan: TrackPlan, base: int, fragmented: bool = False) -> tuple[bytes, int, int]:
    times = [t for _, _, t in plan.samples]
    stts_runs = _durations(times) if times else []
    duration = sum(n * d for n, d in stts_runs) + (times[0] if times else 0)
    movie_duration = duration * MOVIE_TIMESCALE // plan.timescale
    name = plan.item.encode("utf-8") + b"\0"
    tkhd = full_box("tkhd", 0, 3, struct.pack(">IIIII", 0, 0, track_id, 0, movie_duration), bytes(8),
                    struct.pack(">hhhH", 0, 0, 0, 0),
                    struct.pack(">9I", 0x10000, 0, 0, 0, 0x10000, 0, 0, 0, 0x40000000), struct.pack(">II", 0, 0))
    mdhd = full_box("mdhd", 0, 0, struct.pack(">IIII", 0, 0, plan.timescale, duration),
                    struct.pack(">HH", 0x55C4, 0))  # language "und"
    hdlr = full_box("hdlr", 0, 0, struct.pack(">I", 0), HANDLER.encode(), bytes(12), name)
    if plan.kid is None:
        entry = box(SAMPLE_ENTRY, bytes(6), struct.pack(">H", 1), box(CONFIG_BOX, plan.config))
    else:
        entry = box(cencform.ENCRYPTED_ENTRY, bytes(6), struct.pack(">H", 1), box(CONFIG_BOX, plan.config),
                    cencform.sinf(plan.kid))
    stsd = full_box("stsd", 0, 0, struct.pack(">I", 1), entry)
    n = 0 if fragmented else len(plan.samples)  # fragmented: the samples are in the fragments (I15)
    runs_here = [] if fragmented else stts_runs
    stts = full_box("stts", 0, 0, struct.pack(">I", len(runs_here)),
                    b"".join(struct.pack(">II", c, d) for c, d in runs_here))
    stsc = full_box("stsc", 0, 0, struct.pack(">I", 0) if fragmented else struct.pack(">IIII", 1, 1, 1, 1))
    stsz = full_box("stsz", 0, 0, struct.pack(">II", 0, n),
                    b"".join(struct.pack(">I", s) for _, s, _ in plan.samples[:n]))
    co64 = full_box("co64", 0, 0, struct.pack(">I", n),
                    b"".join(struct.pack(">Q", base + o) for o, _, _ in plan.samples[:n]))
    groups = b""
    if plan.sequences:
        descs = b"".join(struct.pack(">I", len(s[0].encode()) + 1) + s[0].encode() + b"\0" for s in plan.sequences)
        groups += full_box("sgpd", 1, 0, SEQUENCE_GROUPING.encode(), struct.pack(">II", 0, len(plan.sequences)), descs)
        if not fragmented:
            groups += _sample_groups(plan, 0, n)
    cenc, senc_size = b"", 0
    if plan.kid is not None and not fragmented:
        cenc, senc_size = cencform.protection_boxes(0, [s for _, s, _ in plan.samples])
    stbl = box("stbl", stsd, stts, stsc, stsz, co64, groups, cenc)  # the CENC boxes last: patch_saio
    dinf = box("dinf", full_box("dref", 0, 0, struct.pack(">I", 1), full_box("url ", 0, 1)))
    minf = box("minf", full_box("nmhd", 0, 0), dinf, stbl)
    return box("trak", tkhd, box("mdia", mdhd, hdlr, minf)), movie_duration, senc_size


def build_moov(plans: Sequence[tuple[TrackPlan, int]], *, fragmented: bool = False, at: int = 0) -> bytes:
    """`moov` for (plan, absolute offset of the stream item's bytes) pairs, to be written at
    absolute offset `at`; `fragmented` leaves the sample tables empty and adds `mvex` (the
    samples are in `build_fragments`'s boxes)."""
    built, longest = [], 0
    for track_id, (plan, base) in enumerate(plans, 1):
        trak, dur, senc_size = _trak(track_id, plan, base, fragmented)
        built.append((trak, senc_size))
        longest = max(longest, dur)
    mvhd = full_box("mvhd", 0, 0, struct.pack(">IIII", 0, 0, MOVIE_TIMESCALE, longest),
                    struct.pack(">IH", 0x10000, 0x100), bytes(10),
                    struct.pack(">9I", 0x10000, 0, 0, 0, 0x10000, 0, 0, 0, 0x40000000), bytes(24),
                    struct.pack(">I", len(plans) + 1))
    mvex = b""
    if fragmented:
        mvex = box("mvex", *(full_box("trex", 0, 0, struct.pack(">IIIII", track_id, 1, 0, 0, 0))
                             for track_id in range(1, len(plans) + 1)))
    # each trak ends with its CENC boxes (plain layout, if protected): point its saio at its senc
    payload = len(mvhd) + sum(len(t) for t, _ in built) + len(mvex)
    traks, end = [], at + len(box_header("moov", payload)) + len(mvhd)
    for trak, senc_size in built:
        end += len(trak)
        traks.append(cencform.patch_saio(trak, senc_size, end, 0) if senc_size else trak)
    return box("moov", mvhd, *traks, mvex)


def build_fragments(plans: Sequence[tuple[TrackPlan, int]], *, at: int = 0) -> bytes:
    """The movie fragments of a fragmented layout (decision I15), to be written at absolute
    offset `at`: per track, in order, one `moof` per `FRAGMENT_SAMPLES` samples, whose `trun`
    points (by `tfhd`'s base data offset) at the samples inside the stream item's own bytes,
    with `tfdt` and per-sample durations and sizes, the fragment's share of each sequence's
    `sbgp`, and for a protected stream its `saiz`/`saio`/`senc` (last, `saio` counted from the
    base data offset)."""
    out, seq, end = [], 0, at
    for track_id, (plan, base) in enumerate(plans, 1):
        times = [t for _, _, t in plan.samples]
        deltas = sample_deltas(times)
        for first in range(0, len(plan.samples), FRAGMENT_SAMPLES):
            part = plan.samples[first:first + FRAGMENT_SAMPLES]
            seq += 1
            tfhd = full_box("tfhd", 0, 0x000001, struct.pack(">IQ", track_id, base + part[0][0]))
            tfdt, trun = fragment_run(part[0][2], deltas[first:first + len(part)], [size for _, size, _ in part], 0)
            cenc, senc_size = b"", 0
            if plan.kid is not None:
                cenc, senc_size = cencform.protection_boxes(first, [size for _, size, _ in part])
            traf = box("traf", tfhd, tfdt, trun, _sample_groups(plan, first, len(part)), cenc)
            moof = box("moof", full_box("mfhd", 0, 0, struct.pack(">I", seq)), traf)
            end += len(moof)
            out.append(cencform.patch_saio(moof, senc_size, end, base + part[0][0]) if senc_size else moof)
    return b"".join(out)


# ------------------------------------------------------------------ reading


def _kids(read: ReadAt, b: Box, counter: BoxCounter, depth: int, skip: int = 0) -> dict[str, Box]:
    out: dict[str, Box] = {}
    for c in iter_children(read, b.start + skip, b.end, b.path, depth, counter):
        if c.type in out and c.type != "trak":
            raise DuplicateBox("a second box of this type", box=c.path, offset=c.offset)
        out.setdefault(c.type, c)
    return out


def _kids_and_groups(read: ReadAt, b: Box, counter: BoxCounter, depth: int) -> tuple[dict[str, Box], list[Box]]:
    """`b`'s children: each type at most once (`DuplicateBox`), but `sbgp`, one per sequence (I11)."""
    kids: dict[str, Box] = {}
    sbgps: list[Box] = []
    for c in iter_children(read, b.start, b.end, b.path, depth, counter):
        if c.type == "sbgp":
            sbgps.append(c)
        elif c.type in kids:
            raise DuplicateBox("a second box of this type", box=c.path, offset=c.offset)
        else:
            kids[c.type] = c
    return kids, sbgps


def _need(kids: dict[str, Box], kind: str, parent: Box) -> Box:
    if kind not in kids:
        raise IsobmffError(f"no {kind} box", box=parent.path, offset=parent.offset)
    return kids[kind]


def _u32s(read: ReadAt, b: Box, at: int, count: int, width: int, what: str, limits: Limits) -> list[int]:
    if count > limits.max_aau_units:
        raise LimitExceeded("max_aau_units", count, limits.max_aau_units,
                            where=f"box {b.path!r} at byte offset {b.offset}")
    if at + count * width > b.end:
        raise IsobmffError(f"{what} count {count} cannot fit in the box", box=b.path, offset=b.offset)
    raw = read(at, count * width)
    fmt = f">{count}{'Q' if width == 8 else 'I'}"
    return list(struct.unpack(fmt, raw))


def parse_moov(read: ReadAt, moov: Box, mdats: list[tuple[int, int]], counter: BoxCounter,
               limits: Limits, moofs: Sequence[Box] = ()) -> list[TrackInfo]:
    tracks, fragmented, names = [], False, {}
    payloads = _Payloads(mdats)
    for trak in iter_children(read, moov.start, moov.end, moov.path, 1, counter):
        if trak.type == "mvex":
            fragmented = True
        if trak.type != "trak":
            continue
        t = _kids(read, trak, counter, 2)
        mdia = _kids(read, _need(t, "mdia", trak), counter, 3)
        minf = _kids(read, _need(mdia, "minf", t["mdia"]), counter, 4)
        stbl_box = _need(minf, "stbl", mdia["minf"])
        stbl, sbgps = _kids_and_groups(read, stbl_box, counter, 5)
        tkhd = _need(t, "tkhd", trak)
        v, _ = read_full_header(read, tkhd)
        track_id = int.from_bytes(read(tkhd.start + (20 if v == 1 else 12), 4), "big")
        hdlr = _need(mdia, "hdlr", t["mdia"])
        if read(hdlr.start + 8, 4) != HANDLER.encode():
            continue  # not a timed-metadata track: not ours to read, skipped as unknown
        name_raw = read(hdlr.start + 24, hdlr.end - hdlr.start - 24).split(b"\0", 1)[0]
        mdhd = _need(mdia, "mdhd", t["mdia"])
        v, _ = read_full_header(read, mdhd)
        timescale = int.from_bytes(read(mdhd.start + (20 if v == 1 else 12), 4), "big")
        stsd = _need(stbl, "stsd", stbl_box)
        entry = next(iter_children(read, stsd.start + 8, stsd.end, stsd.path, 6, counter), None)
        if entry is None or entry.type not in (SAMPLE_ENTRY, cencform.ENCRYPTED_ENTRY):
            raise UnsupportedBox(f"sample entry is not {SAMPLE_ENTRY!r} or {cencform.ENCRYPTED_ENTRY!r}", box=stsd.path,
                                 offset=stsd.offset)
        protection = None
        if entry.type == cencform.ENCRYPTED_ENTRY:  # decision I17: CENC on the samples
            protection = cencform.parse_sinf(read, entry, counter, 7)
        cfg = next(iter_children(read, entry.start + 8, entry.end, entry.path, 7, counter), None)
        if cfg is None or cfg.type != CONFIG_BOX:
            raise IsobmffError(f"no {CONFIG_BOX} in the sample entry", box=entry.path, offset=entry.offset)
        stsz = _need(stbl, "stsz", stbl_box)
        fixed, count = struct.unpack(">II", read(stsz.start + 4, 8)) if stsz.payload_size >= 12 else (0, -1)
        if count < 0:
            raise IsobmffError("too small", box=stsz.path, offset=stsz.offset)
        sizes = [fixed] * count if fixed else _u32s(read, stsz, stsz.start + 12, count, 4, "sample", limits)
        if fixed and count > limits.max_aau_units:
            raise LimitExceeded("max_aau_units", count, limits.max_aau_units, where=f"box {stsz.path!r}")
        co = stbl.get("co64") or _need(stbl, "stco", stbl_box)
        n_chunks = int.from_bytes(read(co.start + 4, 4), "big")
        if n_chunks != count:
            raise UnsupportedBox("only one sample per chunk is read", box=co.path, offset=co.offset)
        offsets = _u32s(read, co, co.start + 8, count, 8 if co.type == "co64" else 4, "chunk", limits)
        for i, (o, s) in enumerate(zip(offsets, sizes, strict=True)):
            if not payloads.hold(o, s):
                raise ExtentOutOfBounds(f"sample {i} at {o}..{o + s} lies outside every mdat payload",
                                        box=co.path, offset=co.offset)
        stts = _need(stbl, "stts", stbl_box)
        n_runs = int.from_bytes(read(stts.start + 4, 4), "big")
        runs = _u32s(read, stts, stts.start + 8, 2 * n_runs, 4, "stts entry", limits)
        times: list[int] = []
        now = 0
        for run, d in zip(runs[::2], runs[1::2], strict=True):
            if len(times) + run > count:
                raise IsobmffError("stts covers more samples than stsz", box=stts.path, offset=stts.offset)
            for _ in range(run):
                times.append(now)
                now += d
        if len(times) != count:
            raise IsobmffError("stts covers fewer samples than stsz", box=stts.path, offset=stts.offset)
        if protection is not None and (count or "senc" in stbl):
            cencform.parse_protection(read, stbl, stbl_box, sizes, 0, protection, limits)
        names[track_id] = _group_names(read, stbl.get("sgpd"), limits)
        sequences = _sequences(read, names[track_id], sbgps, count, limits)
        tracks.append(TrackInfo(track_id, name_raw.decode("utf-8", "replace"), timescale,
                                read(cfg.start, cfg.payload_size), offsets, sizes, times, sequences, protection,
                                cfg.start))
    if moofs and not fragmented:
        raise IsobmffError("movie fragments without mvex in moov", box=moofs[0].path, offset=moofs[0].offset)
    if fragmented:
        by_id = {t.track_id: t for t in tracks}
        for moof in moofs:
            _fragment(read, moof, by_id, names, payloads, counter, limits)
    return tracks


class _Payloads:
    """The file's `mdat` payloads, in file order, asked whether one holds a sample: by bisection,
    since a recording has one per fragment (a scan per sample made opening an hour recorded in
    fragments of 60 samples take 10 s)."""

    def __init__(self, mdats: list[tuple[int, int]]) -> None:
        self._mdats = sorted(mdats)
        self._starts = [lo for lo, _ in self._mdats]

    def hold(self, offset: int, size: int) -> bool:
        k = bisect.bisect_right(self._starts, offset) - 1
        return k >= 0 and offset + size <= self._mdats[k][1]


def _field(read: ReadAt, at: int, width: int) -> int:
    return int.from_bytes(read(at, width), "big")


def _fragment(read: ReadAt, moof: Box, tracks: dict[int, TrackInfo], names: dict[int, list[str]],
              payloads: _Payloads, counter: BoxCounter, limits: Limits) -> None:
    """One `moof` (decision I15): each `traf` appends its `trun`'s samples to its track, after
    the same checks as the sample tables (counts bounded before allocation, every sample inside
    an `mdat` payload, time never going back) plus its `sbgp` runs to the sequences."""
    for traf in iter_children(read, moof.start, moof.end, moof.path, 1, counter):
        if traf.type != "traf":
            continue
        kids, sbgps = _kids_and_groups(read, traf, counter, 2)
        tfhd, tfdt, trun = _need(kids, "tfhd", traf), _need(kids, "tfdt", traf), _need(kids, "trun", traf)
        if tfhd.payload_size < 8 or trun.payload_size < 8 or tfdt.payload_size < 8:
            raise IsobmffError("too small", box=traf.path, offset=traf.offset)
        _, flags = read_full_header(read, tfhd)
        t = tracks.get(_field(read, tfhd.start + 4, 4))
        if t is None:
            raise IsobmffError("a fragment of a track moov does not have", box=tfhd.path, offset=tfhd.offset)
        pos = tfhd.start + 8
        if flags & 0x000001:
            base, pos = _field(read, pos, 8), pos + 8
        elif flags & 0x020000:
            base = moof.offset
        else:
            raise UnsupportedBox("tfhd needs a base data offset or default-base-is-moof", box=tfhd.path,
                                 offset=tfhd.offset)
        pos += 4 if flags & 0x000002 else 0
        default_duration = _field(read, pos, 4) if flags & 0x000008 else None
        pos += 4 if flags & 0x000008 else 0
        default_size = _field(read, pos, 4) if flags & 0x000010 else None
        v, _ = read_full_header(read, tfdt)
        start_time = _field(read, tfdt.start + 4, 8 if v == 1 else 4)
        _, tflags = read_full_header(read, trun)
        count = _field(read, trun.start + 4, 4)
        pos = trun.start + 8
        data_offset = 0
        if tflags & 0x000001:
            data_offset = int.from_bytes(read(pos, 4), "big", signed=True)
            pos += 4
        pos += 4 if tflags & 0x000004 else 0
        per = [bit for bit in (0x100, 0x200, 0x400, 0x800) if tflags & bit]
        if len(t.sizes) + count > limits.max_aau_units:
            raise LimitExceeded("max_aau_units", len(t.sizes) + count, limits.max_aau_units,
                                where=f"box {trun.path!r} at byte offset {trun.offset}")
        values = _u32s(read, trun, pos, count * len(per), 4, "trun sample", limits)
        column = {bit: values[k::len(per)] for k, bit in enumerate(per)}
        sizes: list[int | None] = list(column[0x200]) if 0x200 in column else [default_size] * count
        durations: list[int | None] = list(column[0x100]) if 0x100 in column else [default_duration] * count
        if any(x is None for x in sizes) or any(x is None for x in durations):
            raise IsobmffError("a sample without a size or duration", box=trun.path, offset=trun.offset)
        if t.times and start_time < t.times[-1]:
            raise IsobmffError("a fragment starts before the previous one", box=tfdt.path, offset=tfdt.offset)
        if t.protection is not None:  # decision I17: each fragment carries its samples' senc
            cencform.parse_protection(read, kids, traf, [s for s in sizes if s is not None], base, t.protection,
                                      limits)
        first, offset, now = len(t.sizes), base + data_offset, start_time
        for i, (size, duration) in enumerate(zip(sizes, durations, strict=True)):
            assert size is not None and duration is not None
            if not payloads.hold(offset, size):
                raise ExtentOutOfBounds(f"sample {first + i} at {offset}..{offset + size} lies outside every mdat "
                                        "payload", box=trun.path, offset=trun.offset)
            t.offsets.append(offset)
            t.sizes.append(size)
            t.times.append(now)
            offset, now = offset + size, now + duration
        for name, (lo, n) in _sequences(read, names[t.track_id], sbgps, count, limits).items():
            if name in t.sequences:
                was_lo, was_n = t.sequences[name]
                if was_lo + was_n != first + lo:
                    raise IsobmffError(f"sequence {name!r} is not contiguous across fragments", box=traf.path,
                                       offset=traf.offset)
                t.sequences[name] = (was_lo, was_n + n)
            else:
                t.sequences[name] = (first + lo, n)


def _group_names(read: ReadAt, sgpd: Box | None, limits: Limits) -> list[str]:
    if sgpd is None or read(sgpd.start + 4, 4) != SEQUENCE_GROUPING.encode():
        return []
    _, n = struct.unpack(">II", read(sgpd.start + 8, 8))
    if n > limits.max_collection_items or n * 5 > sgpd.payload_size:
        raise IsobmffError(f"entry count {n} cannot fit", box=sgpd.path, offset=sgpd.offset)
    names, pos = [], sgpd.start + 16
    for _ in range(n):
        (length,) = struct.unpack(">I", read(pos, 4))
        if pos + 4 + length > sgpd.end:
            raise IsobmffError("group entry past the box", box=sgpd.path, offset=pos)
        names.append(read(pos + 4, length).rstrip(b"\0").decode("utf-8", "replace"))
        pos += 4 + length
    return names


def _sequences(read: ReadAt, names: list[str], sbgps: list[Box], count: int,
               limits: Limits) -> dict[str, tuple[int, int]]:
    if not names:
        return {}
    out: dict[str, tuple[int, int]] = {}
    for b in sbgps:
        if read(b.start + 4, 4) != SEQUENCE_GROUPING.encode():
            continue
        _param, n_runs = struct.unpack(">II", read(b.start + 8, 8))
        runs = _u32s(read, b, b.start + 16, 2 * n_runs, 4, "sbgp entry", limits)
        pos_s = 0
        for c, idx in zip(runs[::2], runs[1::2], strict=True):
            if pos_s + c > count:
                raise IsobmffError("sample group runs past the track's samples", box=b.path, offset=b.offset)
            if idx and idx <= len(names):
                out[names[idx - 1]] = (pos_s, c)
            pos_s += c
    return out
