"""Checking streams against a package: set sizes, one stream, every stored stream."""


from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from arfsec.animate.frameworks import FRAMEWORKS
from arfsec.avatar import Avatar
from arfsec.codec.tensor import tensor_header
from arfsec.errors import ArfError, Problem
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DataItem, LandmarkSet, Mode
from arfsec.model import Mapping as MappingModel
from arfsec.package import STREAM_INDEX, Package, Source
from arfsec.stream import ConfigUnit, StreamConstraints, StreamWarning, decode_track, decode_unit, layout
from arfsec.tracks._index import check_index
from arfsec.tracks._names import UNKNOWN_COUNT, WARNINGS_PER_STREAM
from arfsec.tracks._store import stored_streams


# --- avatar constraints -----------------------------------------------------------------------
def stream_constraints(
    source: Avatar | Package | Source,
    *,
    profile: str | None = None,
    strict: bool = True,
    limits: Limits = DEFAULT_LIMITS,
) -> StreamConstraints:
    """The sets a stream may address in this avatar, with their entry counts, for the decoder.

    A `Package` (or a path) gives every set of the document, whatever asset or LOD lists it:
    skeletons (joints), blendshape sets (shapes), landmark sets (names, else the length of the
    landmark tensor, read from its header only) and texture sets (targets). No geometry is read.
    An `Avatar` gives the sets of its loaded LOD. When `profile` (the stream's CONFIG profile) has
    a blendshape mapping in `components.mappings`, blendshape indices are framework parameters,
    so blendshape sets take the framework's parameter count, as `Animator` does.
    """
    if isinstance(source, Avatar):
        return _constraints(_avatar_sets(source), source.mappings, profile, strict)
    if isinstance(source, Package):
        return _constraints(_package_sets(source, limits), _mappings(source), profile, strict)
    with Package.open(source, limits=limits) as pkg:
        return _constraints(_package_sets(pkg, limits), _mappings(pkg), profile, strict)


def _constraints(
    sets: dict[tuple[str, int], int], mappings: Sequence[MappingModel], profile: str | None, strict: bool
) -> StreamConstraints:
    parameters = _framework_parameters(profile, mappings)
    if parameters is not None:
        sets = {k: (min(parameters, UNKNOWN_COUNT) if k[0] == "blendshape" else v) for k, v in sets.items()}
    return StreamConstraints(sets, strict=strict)


def _framework_parameters(profile: str | None, mappings: Sequence[MappingModel]) -> int | None:
    """Parameter count of a mapped framework profile (an unknown framework: its distinct targets)."""
    if profile is None:
        return None
    link = next((m for m in mappings if m.animationStandard == profile), None)
    if link is None:
        return None
    targets = [e.target for e in link.mappings if e.mappingType == "blendshape"]
    if not targets:
        return None
    fw = FRAMEWORKS.get(profile)
    return len(fw.parameters) if fw is not None else len(dict.fromkeys(targets))


def _mappings(pkg: Package) -> list[MappingModel]:
    c = pkg.document.components
    return list(c.mappings or []) + list(c.animationLinks or [])


def _put(sets: dict[tuple[str, int], int], kind: str, set_id: int, count: int) -> None:
    # A set whose id does not fit the stream's u16 cannot be addressed, so it constrains nothing.
    if 0 <= set_id <= layout.MAX_SET_ID:
        sets[(kind, set_id)] = max(0, min(count, UNKNOWN_COUNT))


def _package_sets(pkg: Package, limits: Limits) -> dict[tuple[str, int], int]:
    ix = pkg.index
    sets: dict[tuple[str, int], int] = {}
    for sid, skel in ix.skeletons.items.items():
        _put(sets, "joint", sid, len(skel.joints))
    for bid, bset in ix.blendshape_sets.items.items():
        delta = ix.shape_delta_item(bset)
        _put(sets, "blendshape", bid, len(bset.shapes) if delta is None else _first_dim(pkg, delta, limits))
    for lid, ls in ix.landmark_sets.items.items():
        _put(sets, "landmark", lid, _landmark_count(pkg, ls, limits))
    for tid, ts in ix.texture_sets.items.items():
        _put(sets, "texture", tid, len(ts.targets))
    return sets


def _landmark_count(pkg: Package, ls: LandmarkSet, limits: Limits) -> int:
    """Names if given, else the element count in the tensor header; unknown if unreadable."""
    if ls.names:
        return len(ls.names)
    ref = ls.vertices if ls.vertices is not None else ls.faces
    item = pkg.index.data.get(ref) if ref is not None else None
    if item is None or item.protection is not None or item.uri not in pkg.reader:
        return UNKNOWN_COUNT
    try:
        return tensor_header(_item_prefix(pkg, item, limits), limits=limits, where=item.uri).element_count
    except ArfError:
        return UNKNOWN_COUNT  # the item check reports the broken tensor itself


def _first_dim(pkg: Package, item: DataItem, limits: Limits) -> int:
    """A tensor's first dimension from its header (libarf's [S, V, 3] deltas); unknown if unreadable."""
    if item.protection is not None or item.uri not in pkg.reader:
        return UNKNOWN_COUNT
    try:
        dims = tensor_header(_item_prefix(pkg, item, limits), limits=limits, where=item.uri).dims
    except ArfError:
        return UNKNOWN_COUNT
    return dims[0] if dims else UNKNOWN_COUNT


def _item_prefix(pkg: Package, item: DataItem, limits: Limits) -> bytes:
    """Enough leading bytes of an item for a tensor header; only those when the entry is STORED."""
    need = 4 * (limits.max_tensor_dims + 2)
    info = pkg.reader.info(item.uri)
    start = item.offset or 0
    if info.method == 0 and item.byteLength is None:
        return pkg.reader.read_range(item.uri, min(start, info.size), min(start + need, info.size))
    return pkg.read_item(item)[:need]


def _avatar_sets(avatar: Avatar) -> dict[tuple[str, int], int]:
    sets: dict[tuple[str, int], int] = {}
    for sk in avatar.skeletons.values():
        _put(sets, "joint", sk.id, sk.joint_count)
    for m in avatar.meshes:
        if m.blendshapes is not None:
            _put(sets, "blendshape", m.blendshapes.id, len(m.blendshapes.names))
        for lm in m.landmarks:
            _put(sets, "landmark", lm.id, len(lm.names))
        for tx in m.textures:
            _put(sets, "texture", tx.id, len(tx.target_names))
    return sets


def peek_profile(data: bytes) -> str | None:
    """The profile of the stream's first unit if it is a well-formed CONFIG, else None.

    The profile decides the blendshape entry counts (framework parameters or ARF shapes), so it
    is needed before the decoder runs; a broken first unit is left for the decoder to report.
    """
    if len(data) < layout.HEADER_SIZE:
        return None
    _, length = layout.HEADER.unpack_from(data, 0)
    try:
        first = decode_unit(data[: layout.HEADER_SIZE + length])
    except ArfError:
        return None
    return first.profile if isinstance(first, ConfigUnit) else None


# --- checking one stream ----------------------------------------------------------------------
@dataclass
class TrackCheck:
    """What decoding a whole stream found; `error` is None when the stream is valid."""

    size: int
    units: int = 0
    config: ConfigUnit | None = None
    samples: dict[str, int] = field(default_factory=dict)
    #: First and last sample timestamps (ticks), None without samples.
    first: int | None = None
    last: int | None = None
    skipped: int = 0
    warnings: list[StreamWarning] = field(default_factory=list)
    error: ArfError | None = None
    #: Every warning found; `warnings` keeps the first `Limits.max_warnings_kept`.
    warning_count: int = 0

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def duration(self) -> float | None:
        """Seconds from the first to the last sample."""
        if self.config is None or self.first is None or self.last is None:
            return None
        return (self.last - self.first) / self.config.timescale

    @property
    def kinds(self) -> list[str]:
        return [k for k, n in self.samples.items() if n]

    def to_dict(self) -> dict[str, Any]:
        return {
            "valid": self.ok,
            "size": self.size,
            "units": self.units,
            "profile": self.config.profile if self.config else None,
            "timescale": self.config.timescale if self.config else None,
            "samples": self.samples,
            "first": self.first,
            "last": self.last,
            "duration": self.duration,
            "skipped": self.skipped,
            "warnings": [{"offset": w.offset, "unit": w.unit, "message": w.message} for w in self.warnings],
            "warning_count": max(self.warning_count, len(self.warnings)),
            "error": None if self.error is None else self.error.to_dict(),
        }


def check_stream(
    data: bytes, constraints: StreamConstraints | None = None, *, limits: Limits = DEFAULT_LIMITS
) -> TrackCheck:
    """Decode a whole stream (batch decoder) and summarise it; bad input becomes `.error`.

    The decoder's checks run in order: truncation, CONFIG first, lengths and counts, timestamps
    per (type, set), finite floats, then set ids and index ranges against `constraints` (errors
    when they are strict, warnings otherwise). The first failure is kept, with its byte offset.
    """
    try:
        track = decode_track(data, constraints=constraints, limits=limits)
    except ArfError as e:
        return TrackCheck(size=len(data), error=e)
    samples = {kind: len(kt) for kind, kt in track.kinds().items()}
    firsts = [int(kt.timestamps.min()) for kt in track.kinds().values() if len(kt)]
    lasts = [int(kt.timestamps.max()) for kt in track.kinds().values() if len(kt)]
    return TrackCheck(
        size=len(data), units=track.unit_count, config=track.config, samples=samples,
        first=min(firsts) if firsts else None, last=max(lasts) if lasts else None,
        skipped=len(track.skipped), warnings=list(track.warnings),
        warning_count=max(track.warning_count, len(track.warnings)),
    )


def _check_against(data: bytes, pkg: Package, strict: bool, limits: Limits) -> TrackCheck:
    constraints = stream_constraints(pkg, profile=peek_profile(data), strict=strict, limits=limits)
    return check_stream(data, constraints, limits=limits)



# --- validating every stored stream (used by arfsec.validate) ---------------------------------
@dataclass
class StreamFindings:
    errors: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)
    checked: int = 0
    #: Entries these checks account for (undeclared tracks, index.json): not "unreferenced".
    covered: set[str] = field(default_factory=set)


def check_stored_streams(pkg: Package, *, mode: Mode = "lenient", limits: Limits = DEFAULT_LIMITS) -> StreamFindings:
    """Check every stored stream against the package's sets, then index.json.

    Out-of-range set ids and indices are errors in strict mode and warnings in lenient mode
    (ARF.md section 9: libarf drops them); every other stream defect is an error. Problems are
    located by entry name, and their messages carry the byte offset. Protected tracks are
    skipped (the protection layer checks them with a key).
    """
    found = StreamFindings()
    ranges: dict[str, tuple[int | None, int | None] | None] = {}
    for s in stored_streams(pkg):
        ranges[s.entry] = None
        if s.protected:
            continue
        if not s.declared:
            found.covered.add(s.entry)
            found.warnings.append(Problem(s.entry, "undeclared animation track (libarf, ARF.md section 9); "
                                          "checked as a stream", "warning", "undeclared_track"))
        try:
            data = pkg.read_item(s.item) if s.item is not None else pkg.read_entry(s.entry)
        except ArfError as e:
            found.errors.append(Problem(s.entry, e.message, "error", e.code))
            continue
        check = _check_against(data, pkg, mode == "strict", limits)
        found.checked += 1
        _report(found, s.entry, check, strict=mode == "strict")
        if check.ok:
            ranges[s.entry] = (check.first, check.last)
    if STREAM_INDEX in pkg.reader:
        found.covered.add(STREAM_INDEX)
        try:
            raw = pkg.read_entry(STREAM_INDEX)
        except ArfError as e:
            found.errors.append(Problem(STREAM_INDEX, e.message, "error", e.code))
            return found
        _, problems = check_index(raw, ranges, mode=mode, limits=limits)
        found.errors += [p for p in problems if p.severity == "error"]
        found.warnings += [p for p in problems if p.severity != "error"]
    return found


#: Stream deviations a strict validation refuses although the decoder reads past them: a set
#: reserved header bit is not what a conforming writer emits (lenient: reported, not fatal).
_STRICT_REFUSES = frozenset({"reserved_header"})


def _report(found: StreamFindings, entry: str, check: TrackCheck, *, strict: bool = False) -> None:
    if check.error is not None:
        found.errors.append(Problem(entry, check.error.message, "error", check.error.code))
        return
    if strict:
        for w in check.warnings:
            if w.code in _STRICT_REFUSES:
                found.errors.append(Problem(entry, f"{w.message} at byte offset {w.offset} (unit {w.unit})",
                                            "error", w.code))
        check.warnings = [w for w in check.warnings if w.code not in _STRICT_REFUSES]
    if check.units == 0:
        found.warnings.append(Problem(entry, "empty track (no units)", "warning", "stream"))
    elif check.config is None:
        found.warnings.append(Problem(entry, "track has no CONFIG unit (no timescale)", "warning", "stream"))
    for w in check.warnings[:WARNINGS_PER_STREAM]:
        found.warnings.append(Problem(entry, f"{w.message} at byte offset {w.offset} (unit {w.unit})", "warning",
                                      "stream"))
    total = max(check.warning_count, len(check.warnings))
    if total > WARNINGS_PER_STREAM:
        found.warnings.append(Problem(entry, f"{total - WARNINGS_PER_STREAM} more warnings in this "
                                      "stream", "warning", "stream"))
