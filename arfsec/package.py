"""An ARF package: the hardened container plus its parsed document.

`Package.open()` reads the central directory and `arf.json` only; data items are read on
demand, one entry at a time, so a client can fetch one LOD of a remote package through
HTTP Range without the rest. The document bytes are kept as received (signatures cover
them, never a re-serialisation).

```python
from arfsec import Package
with Package.open("avatar.arf") as pkg:
    lod = pkg.index.select(lod="high_quality")
    for item in pkg.index.lod_data_items(lod):
        data = pkg.read_item(item)
```
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

from arfsec.container import SECURITY_PREFIX, write_package
from arfsec.container.isobmff.detect import ContainerReader, open_container
from arfsec.errors import EntryNotFound, Problem, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import (
    DOCUMENT_ENTRY,
    DataItem,
    Document,
    DocumentIndex,
    Mode,
    parse_document,
    serialize_document,
)

__all__ = ["SECURITY_PREFIX", "STREAM_INDEX", "Package", "build_package", "pack_directory"]

#: Named sequences of stored animation tracks (ARF.md section 4).
STREAM_INDEX = "animations/index.json"

Source = str | os.PathLike[str] | bytes | bytearray | memoryview | BinaryIO


@dataclass
class Package:
    reader: ContainerReader  # zip or ISOBMFF, chosen by magic (format decision I7)
    document: Document
    document_bytes: bytes
    warnings: list[Problem]
    mode: Mode

    @classmethod
    def open(cls, source: Source, *, mode: Mode = "lenient", limits: Limits = DEFAULT_LIMITS) -> Package:
        """Open a package (zip or ISOBMFF, by magic): its index (central directory or
        `meta`), then `arf.json`, then the document checks.

        Raises:
            ContainerError: the container is malformed or hostile.
            JsonError, DocumentInvalid: the document is not valid ARF (in this mode).
        """
        reader = open_container(source, limits=limits)
        try:
            if DOCUMENT_ENTRY not in reader:
                raise EntryNotFound(f"no {DOCUMENT_ENTRY} in the package", entry=DOCUMENT_ENTRY)
            raw = reader.read(DOCUMENT_ENTRY)
            parsed = parse_document(raw, mode=mode, entry_names=set(reader.names()), limits=limits)
        except BaseException:
            reader.close()
            raise
        return cls(reader, parsed.document, raw, parsed.warnings, mode)

    def __enter__(self) -> Package:
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        self.reader.close()

    # The index is rebuilt on demand: it is cheap and keeps Package free of derived state.
    @property
    def index(self) -> DocumentIndex:
        return DocumentIndex(self.document)

    def read_entry(self, name: str) -> bytes:
        return self.reader.read(name)

    def read_item(self, item: DataItem | int) -> bytes:
        """The stored bytes of one data item (its whole entry, or its `offset`/`byteLength` slice)."""
        if isinstance(item, int):
            found = self.index.data_item(item)
            if found is None:
                raise UsageError(f"no data item with id {item}")
            item = found
        if item.offset is not None or item.byteLength is not None:
            info = self.reader.info(item.uri)
            start = item.offset or 0
            end = info.size if item.byteLength is None else start + item.byteLength
            if end > info.size:
                raise EntryNotFound(f"data item {item.id} spans bytes {start}..{end} of a {info.size}-byte entry",
                                    entry=item.uri)
            if info.method == 0:
                return self.reader.read_range(item.uri, start, end)
            return self.reader.read(item.uri)[start:end]
        return self.reader.read(item.uri)

    def data_entries(self) -> list[str]:
        """Entry names that are not arfsec security entries."""
        return [n for n in self.reader.names() if not n.startswith(SECURITY_PREFIX)]

    def unreferenced_entries(self) -> list[str]:
        uris = {d.uri for d in self.document.data}
        return [n for n in self.data_entries()
                if n != DOCUMENT_ENTRY and n not in uris and not n.endswith("/")]


def build_package(
    path: str | os.PathLike[str],
    document: Document,
    items: Mapping[str, bytes | Path],
    extra_entries: Mapping[str, bytes | Path] | None = None,
) -> None:
    """Write a canonical package atomically: `arf.json` from the model, then the items.

    Every data uri must be supplied and nothing else may be (except `extra_entries`, for
    stream indexes and security entries), so a built package always validates.
    """
    uris = {d.uri for d in document.data}
    missing = sorted(uris - set(items))
    if missing:
        raise UsageError(f"no bytes given for data uri(s): {', '.join(missing[:5])}")
    unknown = sorted(set(items) - uris)
    if unknown:
        raise UsageError(f"items not declared in the document: {', '.join(unknown[:5])}")
    entries: dict[str, bytes | Path] = {DOCUMENT_ENTRY: serialize_document(document)}
    entries.update(items)
    entries.update(extra_entries or {})
    write_package(Path(path), entries)


def _walk_files(root: Path) -> Iterator[tuple[str, Path]]:
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        dirnames.sort()
        for d in dirnames:
            if (Path(dirpath) / d).is_symlink():
                raise UsageError(f"{Path(dirpath) / d} is a symbolic link; pack refuses links")
        for f in sorted(filenames):
            p = Path(dirpath) / f
            if p.is_symlink() or not p.is_file():
                raise UsageError(f"{p} is not a regular file; pack refuses links and devices")
            yield p.relative_to(root).as_posix(), p


def pack_directory(
    directory: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    mode: Mode = "lenient",
    limits: Limits = DEFAULT_LIMITS,
    store: bool = False,
    deflate: bool = False,
) -> list[Problem]:
    """Pack a directory holding `arf.json` and its files; returns the document warnings.

    `arf.json` is stored byte for byte as found (it may carry members we do not know),
    after the same checks `Package.open` applies, so a packed file always opens. With
    `store`, no entry is compressed (`arf.json` is otherwise DEFLATEd): that is a signed
    package's form (S1), so signing it writes only the envelope and never copies the file.

    A directory holding `META-INF/arfsec/` (an unpacked signed package) is always packed
    stored, so unpack, pack, verify round-trips; `deflate=True` then raises `UsageError`
    rather than write a package whose signature cannot verify.
    """
    root = Path(directory)
    doc_path = root / DOCUMENT_ENTRY
    if not doc_path.is_file():
        raise UsageError(f"{doc_path} not found: a package directory needs {DOCUMENT_ENTRY}")
    files = dict(_walk_files(root))
    if any(name.startswith(SECURITY_PREFIX) for name in files):
        if deflate:
            raise UsageError(f"{root} holds {SECURITY_PREFIX} (a signature): a signed package stores every entry, "
                             f"so compressing would break it. Pack without --deflate, or remove {SECURITY_PREFIX} "
                             "to pack an unsigned package")
        store = True
    elif store and deflate:
        raise UsageError("give --store or --deflate, not both")
    out_path = Path(out).resolve()
    files = {k: v for k, v in files.items() if v.resolve() != out_path}
    parsed = parse_document(doc_path.read_bytes(), mode=mode, entry_names=set(files), limits=limits)
    entries: dict[str, bytes | Path] = {DOCUMENT_ENTRY: parsed.raw or b""}
    entries.update({k: v for k, v in files.items() if k != DOCUMENT_ENTRY})
    write_package(out_path, entries, compress=dict.fromkeys(entries, False) if store else None)
    return parsed.warnings
