"""Adding a track: check first, store the bytes as given, rewrite the package atomically."""


from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arfsec._internal import strictjson
from arfsec.container import PackageRewrite
from arfsec.errors import StreamError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DOCUMENT_ENTRY, DataItem, DataType, Mode, parse_document, serialize_document
from arfsec.package import SECURITY_PREFIX, STREAM_INDEX, Package
from arfsec.stream import layout
from arfsec.tracks._checks import TrackCheck, _check_against
from arfsec.tracks._index import NamedSequence, _index_bytes, _sequence_name, _sequence_problems, _tick, read_index
from arfsec.tracks._names import _MAX_SEQUENCE_NAME, PROFILE_GROUPS, track_uri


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
    with PackageRewrite(package, limits=limits) as rw, Package.open(rw.handle, mode=mode, limits=limits) as pkg:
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
        rw.write(out, replace_entries=new_entries, security="drop")  # arf.json changed: a signature would not verify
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
