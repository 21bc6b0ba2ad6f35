"""Where the streams of a package are; listing and extracting them (partial reads)."""


from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arfsec.errors import UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DataItem, DataType
from arfsec.package import Package, Source
from arfsec.tracks._index import NamedSequence, read_index
from arfsec.tracks._names import _is_track_entry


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
