"""Stored animation tracks in a package: list, add, extract, named sequences, and their checks.

ARF.md section 4 stores a track at `animations/<name>.aau`, declared as a data item of type
`application/mpeg.arf.aau`, and lists named sequences ("smile", "wave", "dance") in
`animations/index.json` as `{name, uri, start, end}` tick ranges. libarf writes its tracks at
fixed, undeclared paths (`animations/joints.bin`, `face.bin`, `landmarks.bin`; ARF.md section 9):
they are found by name and checked like declared ones, since a player will read them.

Reading is partial: `list_tracks` reads the central directory, `arf.json` and `index.json`;
`extract_track` reads `arf.json` and that one entry. `add_track` decodes the stream against the
package *before* writing, stores the caller's bytes unchanged (no re-encoding), and rewrites the
package atomically. Rewriting changes `arf.json`, so a signature over the old document no longer
verifies: the rewrite drops `META-INF/arfsec/` and says so.

```python
from arfsec.tracks import add_track, extract_track, list_tracks
result = add_track("avatar.arf", "smile", open("smile.aau", "rb").read(), sequences=[("smile", 0, 60)])
print(result.notes)                      # signature dropped, profile listed, ...
[t.name for t in list_tracks("avatar.arf").tracks]
assert extract_track("avatar.arf", "smile") == open("smile.aau", "rb").read()
```
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from arfsec._internal import strictjson
from arfsec._internal.atomic import atomic_write
from arfsec.animate.frameworks import FRAMEWORKS
from arfsec.avatar import Avatar
from arfsec.codec.tensor import tensor_header
from arfsec.container import ZipReader, ZipWriter, canonical_order
from arfsec.errors import ArfError, MalformedError, Problem, StreamError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DOCUMENT_ENTRY, DataItem, DataType, LandmarkSet, Mode, parse_document, serialize_document
from arfsec.model import Mapping as MappingModel
from arfsec.package import SECURITY_PREFIX, STREAM_INDEX, Package, Source
from arfsec.stream import ConfigUnit, StreamConstraints, StreamWarning, decode_track, decode_unit, layout

__all__ = [
    "LIBARF_TRACKS",
    "PROFILE_GROUPS",
    "TRACK_DIR",
    "AddResult",
    "NamedSequence",
    "StoredStream",
    "StreamFindings",
    "TrackCheck",
    "TrackInfo",
    "TrackListing",
    "add_track",
    "check_index",
    "check_stored_streams",
    "check_stream",
    "check_track_name",
    "extract_track",
    "list_tracks",
    "parse_index",
    "parse_sequence_spec",
    "peek_profile",
    "read_index",
    "stored_streams",
    "stream_constraints",
    "track_uri",
]

TRACK_DIR = "animations/"
TRACK_SUFFIX = ".aau"
#: libarf's fixed, undeclared track paths (ARF.md section 9).
LIBARF_TRACKS = ("animations/face.bin", "animations/joints.bin", "animations/landmarks.bin")
#: The `preamble.supportedAnimations` group that lists a profile, by the kind of sample it drives.
PROFILE_GROUPS = {
    "blendshape": "faceAnimations",
    "joint": "bodyAnimations",
    "landmark": "landmarkAnimations",
    "texture": "textureAnimations",
}
#: Entry count used for a set whose size cannot be read: the set exists, its indices go unchecked.
UNKNOWN_COUNT = layout.MAX_COUNT
#: Warnings reported per stream by `check_stored_streams`; the rest are counted in one line.
WARNINGS_PER_STREAM = 20

# A file stem that is safe on every filesystem: no separators, dots, spaces or device names.
_STEM = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,63}")
_DEVICE_NAMES = {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)), *(f"lpt{i}" for i in range(10))}
_INDEX_KEYS = ("name", "uri", "start", "end")
_MAX_SEQUENCE_NAME = 256


# --- names ------------------------------------------------------------------------------------
def check_track_name(name: str) -> str:
    """Refuse a track name that is not a safe file stem (it becomes `animations/<name>.aau`).

    Raises:
        UsageError: the name has separators, dots, spaces, is a device name or is too long.
    """
    if not _STEM.fullmatch(name) or name.lower() in _DEVICE_NAMES:
        raise UsageError(f"track name {name!r} is not a safe file stem: use 1-64 letters, digits, '_' or '-', "
                         "starting with a letter, digit or '_'")
    return name


def track_uri(name: str) -> str:
    """The entry a track of this name is stored at (ARF.md section 4)."""
    return f"{TRACK_DIR}{check_track_name(name)}{TRACK_SUFFIX}"


def _is_track_entry(name: str) -> bool:
    """An entry directly under `animations/` that holds a stream (`.aau`, or libarf's `.bin`)."""
    if not name.startswith(TRACK_DIR):
        return False
    rest = name[len(TRACK_DIR):]
    return "/" not in rest and rest.endswith((TRACK_SUFFIX, ".bin")) and len(rest) > 4


# --- where the streams are --------------------------------------------------------------------
@dataclass(frozen=True)
class StoredStream:
    """One stream in a package: a declared data item, or an undeclared entry (libarf)."""

    entry: str
    item: DataItem | None = None

    @property
    def declared(self) -> bool:
        return self.item is not None

    @property
    def name(self) -> str:
        """The name `extract` and `arf animate` accept: the file stem of the entry."""
        return Path(self.entry).stem

    @property
    def protected(self) -> bool:
        return self.item is not None and self.item.protection is not None


def stored_streams(pkg: Package) -> list[StoredStream]:
    """Declared `application/mpeg.arf.aau` items, then undeclared stream entries under `animations/`.

    Undeclared means: an entry directly under `animations/` ending in `.bin` (libarf's fixed paths,
    and any other it may write) or `.aau`, that no data item names. Only the central directory
    and the already parsed document are consulted.
    """
    out: list[StoredStream] = []
    seen: set[str] = set()
    for item in pkg.document.data:
        if item.type == DataType.AAU and item.uri in pkg.reader and item.uri not in seen:
            out.append(StoredStream(item.uri, item))
            seen.add(item.uri)
    declared = {d.uri for d in pkg.document.data}
    out.extend(StoredStream(n) for n in sorted(pkg.reader.names()) if _is_track_entry(n) and n not in declared)
    return out


def _find(pkg: Package, name: str) -> StoredStream:
    for s in stored_streams(pkg):
        if name in (s.name, s.entry) or (s.item is not None and s.item.name == name):
            return s
    raise UsageError(f"no track {name!r} in the package (`arf tracks list` shows them)")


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
        _put(sets, "blendshape", bid, len(bset.shapes))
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
    )


def _check_against(data: bytes, pkg: Package, strict: bool, limits: Limits) -> TrackCheck:
    constraints = stream_constraints(pkg, profile=peek_profile(data), strict=strict, limits=limits)
    return check_stream(data, constraints, limits=limits)


# --- named sequences (animations/index.json) --------------------------------------------------
@dataclass(frozen=True)
class NamedSequence:
    """An inclusive tick range `[start, end]` of one track, in its CONFIG timescale."""

    name: str
    uri: str
    start: int
    end: int
    #: Members arfsec does not define, kept so a rewrite does not lose them.
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "uri": self.uri, "start": self.start, "end": self.end, **self.extra}


def _tick(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= layout.MAX_TIMESTAMP


def _shape_problems(obj: Any, mode: Mode) -> tuple[list[tuple[int, NamedSequence]], list[Problem]]:
    """Structure of index.json: an array of `{name, uri, start, end}` objects.

    Returns the well-formed sequences with their positions in the array, and the problems.
    """
    if not isinstance(obj, list):
        return [], [Problem(STREAM_INDEX, "must be a JSON array of {name, uri, start, end} objects", "error",
                            "index_invalid")]
    seqs: list[tuple[int, NamedSequence]] = []
    problems: list[Problem] = []
    for i, e in enumerate(obj):
        found = _entry_problems(f"{STREAM_INDEX}[{i}]", e, mode)
        problems += found
        if not any(p.severity == "error" for p in found):
            extra = {k: v for k, v in e.items() if k not in _INDEX_KEYS}
            seqs.append((i, NamedSequence(e["name"], e["uri"], e["start"], e["end"], extra)))
    return seqs, problems


def _entry_problems(path: str, e: Any, mode: Mode) -> list[Problem]:
    if not isinstance(e, dict):
        return [Problem(path, "must be an object", "error", "index_invalid")]
    problems = [Problem(f"{path}.{k}", f"required member {k!r} is missing", "error", "index_invalid")
                for k in _INDEX_KEYS if k not in e]
    if "name" in e and not _sequence_name(e["name"]):
        problems.append(Problem(f"{path}.name", f"must be a string of 1..{_MAX_SEQUENCE_NAME} characters",
                                "error", "index_invalid"))
    if "uri" in e and not isinstance(e["uri"], str):
        problems.append(Problem(f"{path}.uri", "must be a string", "error", "index_invalid"))
    for k in ("start", "end"):
        if k in e and not _tick(e[k]):
            problems.append(Problem(f"{path}.{k}", f"must be an integer tick in 0..{layout.MAX_TIMESTAMP}",
                                    "error", "index_invalid"))
    extra = sorted(k for k in e if k not in _INDEX_KEYS)
    if extra:
        severity = "error" if mode == "strict" else "warning"
        problems.append(Problem(path, f"unknown members {extra}", severity, "index_unknown_member"))
    return problems


def _sequence_name(value: Any) -> bool:
    return isinstance(value, str) and 0 < len(value) <= _MAX_SEQUENCE_NAME


def _sequence_problems(
    seqs: Sequence[NamedSequence],
    ranges: Mapping[str, tuple[int | None, int | None] | None] | None,
    path_of: Callable[[int], str],
) -> list[Problem]:
    """Semantics: unique (uri, name), start <= end, a known track, inside its sample timestamps.

    `ranges` maps each track uri to its (first, last) sample timestamps, or to None when the track
    could not be decoded (its own error is reported; its ranges are not checked).
    """
    problems: list[Problem] = []
    seen: set[tuple[str, str]] = set()
    for i, s in enumerate(seqs):
        path = path_of(i)
        if (s.uri, s.name) in seen:
            problems.append(Problem(path, f"sequence {s.name!r} of {s.uri} is listed twice", "error",
                                    "index_duplicate"))
        seen.add((s.uri, s.name))
        if s.start > s.end:
            problems.append(Problem(path, f"sequence {s.name!r} starts at {s.start}, after its end {s.end}",
                                    "error", "index_range"))
        if ranges is None:
            continue
        if s.uri not in ranges:
            problems.append(Problem(f"{path}.uri", f"{s.uri!r} is not a track of the package", "error",
                                    "index_unknown_uri"))
            continue
        span = ranges[s.uri]
        if span is None:
            continue
        first, last = span
        if first is None or last is None:
            problems.append(Problem(path, f"sequence {s.name!r}: track {s.uri} has no samples", "error",
                                    "index_range"))
        elif s.start < first or s.end > last:
            problems.append(Problem(path, f"sequence {s.name!r} [{s.start}, {s.end}] is outside the samples of "
                                    f"{s.uri}, [{first}, {last}]", "error", "index_range"))
    return problems


def check_index(
    raw: bytes,
    ranges: Mapping[str, tuple[int | None, int | None] | None] | None = None,
    *,
    mode: Mode = "strict",
    limits: Limits = DEFAULT_LIMITS,
) -> tuple[list[NamedSequence], list[Problem]]:
    """Parse `animations/index.json` and list every problem (strict I-JSON, shape, semantics).

    Args:
        ranges: track uri -> (first, last) sample timestamps; None checks shape only.
        mode: unknown members are errors in strict mode, warnings in lenient mode.

    Returns:
        The well-formed sequences, and the problems (paths like `animations/index.json[2].end`).
    """
    try:
        obj = strictjson.loads(raw, limits=limits)
    except ArfError as e:
        return [], [Problem(STREAM_INDEX, e.message, "error", e.code)]
    placed, problems = _shape_problems(obj, mode)
    seqs = [q for _, q in placed]
    problems += _sequence_problems(seqs, ranges, lambda k: f"{STREAM_INDEX}[{placed[k][0]}]")
    return seqs, problems


def parse_index(raw: bytes, *, limits: Limits = DEFAULT_LIMITS) -> list[NamedSequence]:
    """The sequences of an index.json, refusing a malformed one (unknown members are kept).

    Raises:
        MalformedError: not strict JSON, or not an array of well-formed `{name, uri, start, end}`.
    """
    seqs, problems = check_index(raw, None, mode="lenient", limits=limits)
    errors = [p for p in problems if p.severity == "error"]
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise MalformedError(f"{errors[0]}{more}")
    return seqs


def read_index(pkg: Package, *, limits: Limits = DEFAULT_LIMITS) -> list[NamedSequence]:
    """The package's named sequences; empty when it has no index.json."""
    if STREAM_INDEX not in pkg.reader:
        return []
    return parse_index(pkg.read_entry(STREAM_INDEX), limits=limits)


def _index_bytes(seqs: Iterable[NamedSequence]) -> bytes:
    return strictjson.dumps_canonical_form([s.to_json() for s in seqs])


def parse_sequence_spec(spec: str) -> tuple[str, int, int]:
    """`NAME:START:END` (the name may itself hold colons) as a (name, start, end) triple.

    Raises:
        UsageError: not three parts, or START/END are not non-negative integers.
    """
    parts = spec.rsplit(":", 2)
    if len(parts) != 3 or not parts[0] or not all(p.isascii() and p.isdigit() for p in parts[1:]):
        raise UsageError(f"sequence {spec!r} must be NAME:START:END with START and END in ticks")
    return parts[0], int(parts[1]), int(parts[2])


# --- listing and extracting -------------------------------------------------------------------
@dataclass(frozen=True)
class TrackInfo:
    name: str
    uri: str
    size: int
    declared: bool
    data_id: int | None
    protected: bool
    sequences: tuple[NamedSequence, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "uri": self.uri, "size": self.size, "declared": self.declared,
                "data_id": self.data_id, "protected": self.protected,
                "sequences": [{"name": s.name, "start": s.start, "end": s.end} for s in self.sequences]}


@dataclass(frozen=True)
class TrackListing:
    tracks: list[TrackInfo]
    #: Sequences of index.json that name no track of the package (`arf validate` reports them).
    unattached: list[NamedSequence]


def list_tracks(source: Package | Source, *, limits: Limits = DEFAULT_LIMITS) -> TrackListing:
    """Every stored track with its size and sequences; reads only arf.json and index.json.

    Raises:
        MalformedError: index.json is malformed (`check_index` lists every problem).
    """
    if isinstance(source, Package):
        return _listing(source, limits)
    with Package.open(source, limits=limits) as pkg:
        return _listing(pkg, limits)


def _listing(pkg: Package, limits: Limits) -> TrackListing:
    seqs = read_index(pkg, limits=limits)
    tracks = [
        TrackInfo(s.name, s.entry, pkg.reader.info(s.entry).size, s.declared,
                  s.item.id if s.item is not None else None, s.protected,
                  tuple(q for q in seqs if q.uri == s.entry))
        for s in stored_streams(pkg)
    ]
    uris = {t.uri for t in tracks}
    return TrackListing(tracks, [q for q in seqs if q.uri not in uris])


def extract_track(source: Package | Source, name: str, *, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """The stored bytes of one track (by name, item name or entry); reads arf.json and that entry.

    Raises:
        UsageError: no such track, or it is protected (decrypt the package first).
    """
    if isinstance(source, Package):
        return _extract(source, name)
    with Package.open(source, limits=limits) as pkg:
        return _extract(pkg, name)


def _extract(pkg: Package, name: str) -> bytes:
    s = _find(pkg, name)
    if s.item is None:
        return pkg.read_entry(s.entry)
    if s.protected:
        raise UsageError(f"track {name!r} is protected (encrypted); unprotect the package first")
    return pkg.read_item(s.item)


# --- adding -----------------------------------------------------------------------------------
@dataclass
class AddResult:
    output: str
    name: str
    uri: str
    data_id: int
    replaced: bool
    check: TrackCheck
    sequences: list[NamedSequence]
    #: Sequences of the replaced track that were removed with it.
    dropped_sequences: list[NamedSequence]
    #: `preamble.supportedAnimations` groups the profile was added to.
    listed_in: list[str]
    dropped_security_entries: list[str]
    notes: list[str]

    def to_dict(self) -> dict[str, Any]:
        return {
            "output": self.output, "name": self.name, "uri": self.uri, "data_id": self.data_id,
            "replaced": self.replaced, "stream": self.check.to_dict(),
            "sequences": [s.to_json() for s in self.sequences],
            "dropped_sequences": [s.to_json() for s in self.dropped_sequences],
            "listed_in": self.listed_in, "dropped_security_entries": self.dropped_security_entries,
            "signature_invalidated": True, "notes": self.notes,
        }


def add_track(
    package: str | os.PathLike[str],
    name: str,
    stream: bytes,
    *,
    sequences: Sequence[tuple[str, int, int]] = (),
    replace: bool = False,
    output: str | os.PathLike[str] | None = None,
    declare_profile: bool = True,
    mode: Mode = "lenient",
    limits: Limits = DEFAULT_LIMITS,
) -> AddResult:
    """Store `stream` as track `name` (`animations/<name>.aau`) and rewrite the package atomically.

    Steps: check the name; decode the stream against every set of the package (strict: an
    out-of-range index is refused); check the sequences against its sample timestamps; declare
    the data item (next free id, or the replaced item's id) and list the CONFIG profile URN in
    `preamble.supportedAnimations`; re-check the document; write everything to a temporary file
    that replaces `output` (default: the package). The stream's bytes are stored as given.

    Raises:
        UsageError: unsafe name, the track exists without `replace`, bad sequences.
        StreamError, LimitExceeded: the stream is invalid for this avatar (offset in the message);
            nothing is written.
        MalformedError: the package or its index.json is malformed.
    """
    uri = track_uri(name)
    data = bytes(stream)
    out = Path(output) if output is not None else Path(package)
    with Package.open(package, mode=mode, limits=limits) as pkg:
        existing = _existing_item(pkg, uri, replace)
        replaced = existing is not None or uri in pkg.reader
        check = _checked_stream(data, pkg, limits)
        new_seqs = [NamedSequence(n, uri, s, e) for n, s, e in sequences]
        index = read_index(pkg, limits=limits)
        kept = [q for q in index if q.uri != uri]
        dropped = [q for q in index if q.uri == uri]
        _check_new_sequences(kept, new_seqs, uri, check)
        obj = strictjson.loads(pkg.document_bytes, limits=limits)
        data_id = _declare_item(obj, uri, name, existing)
        listed = _declare_profile(obj, check) if declare_profile else []
        security = [n for n in pkg.reader.names() if n.startswith(SECURITY_PREFIX)]
        new_entries = {uri: data}
        if index or new_seqs or STREAM_INDEX in pkg.reader:
            new_entries[STREAM_INDEX] = _index_bytes(kept + new_seqs)
        kept_names = [n for n in pkg.reader.names()
                      if not n.startswith(SECURITY_PREFIX) and n not in new_entries and n != DOCUMENT_ENTRY]
        parsed = parse_document(obj, mode=mode, entry_names={*kept_names, *new_entries, DOCUMENT_ENTRY}, limits=limits)
        new_entries[DOCUMENT_ENTRY] = serialize_document(parsed.document)
        _rewrite(pkg.reader, out, kept_names, new_entries, limits)
    notes = _notes(check, listed, security, dropped, declare_profile)
    return AddResult(str(out), name, uri, data_id, replaced, check, new_seqs, dropped, listed, security, notes)


def _existing_item(pkg: Package, uri: str, replace: bool) -> DataItem | None:
    item = pkg.index.data_by_uri.get(uri)
    if (item is not None or uri in pkg.reader) and not replace:
        raise UsageError(f"the package already has {uri}; pass --replace (replace=True) to overwrite it")
    if item is not None and item.type != DataType.AAU:
        raise UsageError(f"{uri} is declared as {item.type!r}, not an animation track; refusing to replace it")
    return item


def _checked_stream(data: bytes, pkg: Package, limits: Limits) -> TrackCheck:
    check = _check_against(data, pkg, True, limits)
    if check.error is not None:
        raise check.error
    if check.config is None:
        raise StreamError("the stream has no CONFIG unit, so it has no timescale or profile", offset=0)
    return check


def _check_new_sequences(kept: list[NamedSequence], new: list[NamedSequence], uri: str, check: TrackCheck) -> None:
    """The caller's sequences must be well formed, new and inside the stream's samples."""
    messages = [f"sequence {s.name!r}: a name needs 1..{_MAX_SEQUENCE_NAME} characters and start and end must "
                f"be ticks in 0..{layout.MAX_TIMESTAMP}"
                for s in new if not (_sequence_name(s.name) and _tick(s.start) and _tick(s.end))]
    if not messages:
        problems = _sequence_problems([*kept, *new], None, lambda _k: STREAM_INDEX)
        problems += _sequence_problems(new, {uri: (check.first, check.last)}, lambda _k: STREAM_INDEX)
        messages = [p.message for p in problems]
    if messages:
        raise UsageError("; ".join(dict.fromkeys(messages)))


def _declare_item(obj: dict[str, Any], uri: str, name: str, existing: DataItem | None) -> int:
    """Add (or refresh) the data item; a replaced item keeps its id so references stay valid."""
    data: list[dict[str, Any]] = obj.setdefault("data", [])
    if existing is not None:
        for d in data:
            if d.get("uri") == uri:
                for stale in ("byteLength", "offset", "compression"):
                    d.pop(stale, None)
        return existing.id
    ids = [d["id"] for d in data if isinstance(d.get("id"), int)]
    new_id = max(ids) + 1 if ids else 0
    data.append({"id": new_id, "name": name, "type": DataType.AAU, "uri": uri})
    return new_id


def _declare_profile(obj: dict[str, Any], check: TrackCheck) -> list[str]:
    """List a URN profile in the group of each kind the stream drives, unless it is there already."""
    profile = check.config.profile if check.config else ""
    if not profile.startswith("urn:"):
        return []  # a producer's own string (libarf's `arf-body-v1`) is not a framework URN
    preamble = obj["preamble"]  # the document was parsed, so its shape is known
    supported = preamble.get("supportedAnimations")
    if not isinstance(supported, dict):
        supported = preamble["supportedAnimations"] = {}
    listed: list[str] = []
    for kind in check.kinds:
        group = PROFILE_GROUPS[kind]
        urns = supported.get(group)
        if not isinstance(urns, list):
            urns = supported[group] = []
        if profile not in urns:
            urns.append(profile)
            listed.append(group)
    return listed


def _rewrite(reader: ZipReader, out: Path, keep: list[str], new: Mapping[str, bytes], limits: Limits) -> None:
    """Kept entries streamed from the open package (CRC-checked as read), new ones from bytes.

    `atomic_write` writes a temporary file beside `out`, fsyncs and renames it, so `out` (which
    may be the package being read: the open file stays readable) is never half written.
    """
    with atomic_write(out, mode=0o644) as f:
        writer = ZipWriter(f, limits=limits)
        for n in canonical_order([*keep, *new]):
            if n in new:
                writer.add(n, new[n])
            elif n.endswith("/"):
                writer.add(n, b"")
            else:
                with reader.open(n) as src:
                    writer.add(n, src)
        writer.close()


def _notes(
    check: TrackCheck, listed: list[str], security: list[str], dropped: list[NamedSequence], declare: bool
) -> list[str]:
    notes = ["arf.json changed: a signature over the previous document no longer verifies; "
             "sign the package again"]
    if security:
        notes.append(f"removed {len(security)} security entries under {SECURITY_PREFIX} "
                     "(a stale signature must not remain)")
    profile = check.config.profile if check.config else None
    if listed:
        notes.append(f"listed {profile} in preamble.supportedAnimations ({', '.join(listed)})")
    elif declare and profile is not None and not profile.startswith("urn:"):
        notes.append(f"profile {profile!r} is not a URN: not listed in preamble.supportedAnimations")
    if dropped:
        notes.append(f"dropped the replaced track's sequences: {', '.join(s.name for s in dropped)}")
    if check.warnings:
        notes.append(f"the stream has {len(check.warnings)} warnings (unknown units or reserved bits)")
    return notes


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
        _report(found, s.entry, check)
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


def _report(found: StreamFindings, entry: str, check: TrackCheck) -> None:
    if check.error is not None:
        found.errors.append(Problem(entry, check.error.message, "error", check.error.code))
        return
    if check.units == 0:
        found.warnings.append(Problem(entry, "empty track (no units)", "warning", "stream"))
    elif check.config is None:
        found.warnings.append(Problem(entry, "track has no CONFIG unit (no timescale)", "warning", "stream"))
    for w in check.warnings[:WARNINGS_PER_STREAM]:
        found.warnings.append(Problem(entry, f"{w.message} at byte offset {w.offset} (unit {w.unit})", "warning",
                                      "stream"))
    if len(check.warnings) > WARNINGS_PER_STREAM:
        found.warnings.append(Problem(entry, f"{len(check.warnings) - WARNINGS_PER_STREAM} more warnings in this "
                                      "stream", "warning", "stream"))
