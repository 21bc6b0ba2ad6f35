"""Convert a package between the zip and ISOBMFF containers (format decision I8).

Only the container changes: the document and every item are copied byte for byte, streamed a
chunk at a time (bounded memory for any item size), each read through the validated reader of
its source, and the output is written to a temporary file renamed into place. The zip written
is the canonical layout (`write_package`'s), so a package in that layout survives
zip -> ISOBMFF -> zip byte for byte. Zip directory entries hold no bytes and are not items.
"""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Literal, cast

from arfsec._internal import strictjson
from arfsec._internal.atomic import atomic_write
from arfsec.container.isobmff import _layout as lay
from arfsec.container.isobmff.cencform import SCHEME as CENC_SCHEME
from arfsec.container.isobmff.detect import Source, open_container
from arfsec.container.isobmff.magic import is_isobmff_source
from arfsec.container.isobmff.reader import IsobmffReader
from arfsec.container.isobmff.track import TrackPlan, plan_track
from arfsec.container.isobmff.writer import ItemSource, SizedChunks, build_isobmff, write_isobmff
from arfsec.container.reader import ZipReader
from arfsec.container.writer import SIGNATURE_ENTRY, ZipWriter, canonical_order
from arfsec.errors import ContainerNotCanonical, MalformedError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["ContainerKind", "ConvertResult", "container_kind", "convert_package", "plans_for", "rebuild_zip",
           "through_zip_form", "write_zip_form", "zip_form_of"]

ContainerKind = Literal["zip", "isobmff"]
#: Named sequences of stored tracks (ARF.md section 4; `arfsec.package.STREAM_INDEX`).
STREAM_INDEX = "animations/index.json"


@dataclass(frozen=True, slots=True)
class ConvertResult:
    source: ContainerKind
    target: ContainerKind
    output: str
    items: int
    item_bytes: int
    size: int


def container_kind(source: Source) -> ContainerKind:
    """`zip` or `isobmff`, by the first 8 bytes, as `open_container` picks its reader (nothing
    else is checked: opening the package does that)."""
    return "isobmff" if is_isobmff_source(source) else "zip"


def convert_package(source: Source, output: str | os.PathLike[str], *, to: ContainerKind | None = None,
                    fragmented: bool = False, limits: Limits = DEFAULT_LIMITS) -> ConvertResult:
    """Write `source`'s entries into `output` in the other container (or `to`); `fragmented`:
    the ISOBMFF form with its tracks in movie fragments (decision I15).

    Raises:
        ContainerError: the source container is malformed or hostile.
        UsageError: `to` is the source's own container.
    """
    with open_container(source, limits=limits) as reader:
        kind: ContainerKind = "isobmff" if isinstance(reader, IsobmffReader) else "zip"
        target: ContainerKind = to or ("zip" if kind == "isobmff" else "isobmff")
        if target == kind:
            raise UsageError(f"the package is already in the {kind} container")
        infos = [e for e in reader.entries if not e.is_dir]
        if target == "isobmff":
            assert isinstance(reader, ZipReader)
            items: dict[str, ItemSource] = {e.name: entry_source(reader, e.name, e.size) for e in infos}
            write_isobmff(output, items, limits=limits, tracks=reader_plans(reader, limits), fragmented=fragmented)
        else:
            assert isinstance(reader, IsobmffReader)
            write_zip_form(reader, output, limits=limits)
    return ConvertResult(kind, target, os.fspath(output), len(infos), sum(e.size for e in infos),
                         Path(output).stat().st_size)


def write_zip_form(reader: IsobmffReader, output: str | os.PathLike[str], *, limits: Limits = DEFAULT_LIMITS) -> None:
    """The zip form of an open ISOBMFF package into `output`, atomically (`_write_zip`)."""
    with atomic_write(output, mode=0o644) as out:
        _write_zip(reader, out, limits)


@contextmanager
def through_zip_form(dst: str | os.PathLike[str], *, fragmented: bool,
                     limits: Limits = DEFAULT_LIMITS) -> Iterator[Path]:
    """A temporary zip path beside `dst` for a rewriter of the ISOBMFF form (`PackageRewrite`,
    signing): when the body returns, what it left there is written over `dst` in the ISOBMFF
    form and layout (`fragmented`) the package had (decisions I13, I15, I16); the temporary
    file is removed either way, so a failed body leaves `dst` untouched."""
    target = Path(dst)
    fd, name = tempfile.mkstemp(prefix=".arfsec-zip-form-", suffix=".arf", dir=target.parent)
    os.close(fd)
    zipped = Path(name)
    try:
        yield zipped
        convert_package(zipped, target, to="isobmff", fragmented=fragmented, limits=limits)
    finally:
        zipped.unlink(missing_ok=True)


def _write_zip(reader: IsobmffReader, out: BinaryIO, limits: Limits) -> None:
    """The zip form in the canonical order; a signed package (one holding the envelope item)
    STORED throughout, which is the signed form (format decision I13), else `.json` DEFLATEd."""
    compress = False if SIGNATURE_ENTRY in reader else None
    writer = ZipWriter(out, limits=limits)
    for name in canonical_order(e.name for e in reader.entries if not e.is_dir):
        with reader.open(name) as stream:
            writer.add(name, stream, compress=compress)
    writer.close()


def rebuild_zip(source: Source, *, limits: Limits = DEFAULT_LIMITS) -> BinaryIO:
    """The zip form of the ISOBMFF package `source` in an anonymous temporary file, positioned
    at 0 (the caller closes it), for verification (`magic.zip_form`), after checking that a
    signed `source` is byte for byte the ISOBMFF form this converter writes from that
    zip form (`ContainerNotCanonical` at the first differing offset otherwise): the twin of the
    zip form's canonical-layout rule (S1), so no byte of a signed ISOBMFF file (a box, a sample
    table, padding) can differ from what the signature pins, and no other reader of the file
    can be shown other tracks or items. An unsigned file (no envelope item: a recording, I18,
    or any other) has nothing to pin: it is not checked, and verification then reports it
    unsigned. A rewriter reads items only: `zip_form_of`."""
    # the reader bounds the items' total by `max_total_size` at open, before a byte is copied
    with IsobmffReader(source, limits=limits) as reader:
        out = zip_form_of(reader, limits=limits)
        fragmented, signed = reader.fragmented, SIGNATURE_ENTRY in reader
    try:
        if signed:
            _check_canonical(source, out, fragmented, limits)
            out.seek(0)
        return out
    except BaseException:
        out.close()
        raise


def zip_form_of(reader: IsobmffReader, *, limits: Limits = DEFAULT_LIMITS) -> BinaryIO:
    """The zip form of an open ISOBMFF package in an anonymous temporary file at 0 (the caller
    closes it), with no canonical check: for rewriters, which read items only."""
    out: BinaryIO = tempfile.TemporaryFile()  # noqa: SIM115 (the caller closes it)
    try:
        _write_zip(reader, out, limits)
        out.seek(0)
        return out
    except BaseException:
        out.close()
        raise


def _check_canonical(source: Source, zip_file: BinaryIO, fragmented: bool, limits: Limits) -> None:
    """Write the ISOBMFF form of `zip_file` (the layout `source` has) into a sink that compares
    each byte with `source`."""
    with _reopen(source) as original, ZipReader(zip_file, limits=limits) as reader:
        sink = _Comparing(original)
        items: dict[str, ItemSource] = {e.name: entry_source(reader, e.name, e.size) for e in reader.entries
                                        if not e.is_dir}
        build_isobmff(cast(BinaryIO, sink), items, limits=limits, tracks=reader_plans(reader, limits),
                      fragmented=fragmented)
        sink.finish()
    zip_file.seek(0)


class _Comparing(io.RawIOBase):
    """A write-only file whose bytes must be `original`'s, in order, and all of them."""

    def __init__(self, original: BinaryIO) -> None:
        self._original = original
        self._at = 0

    def writable(self) -> bool:
        return True

    def write(self, data: bytes | bytearray | memoryview) -> int:  # type: ignore[override]
        want = data if isinstance(data, bytes) else bytes(data)  # bytes == bytes is one memcmp
        have = b""
        while len(have) < len(want):  # a raw or remote file may answer short
            more = self._original.read(len(want) - len(have))
            if not more:
                break
            have += more
        if have != want:
            first = next((i for i, (p, q) in enumerate(zip(have, want, strict=False)) if p != q),
                         min(len(have), len(want)))
            self._fail(self._at + first)
        self._at += len(want)
        return len(want)

    def finish(self) -> None:
        if self._original.read(1):
            self._fail(self._at)

    @staticmethod
    def _fail(offset: int) -> None:
        raise ContainerNotCanonical("the ISOBMFF file is not the form arfsec writes from its items (a box, sample "
                                    "table or padding differs, or bytes were appended)", offset=offset)


@contextmanager
def _reopen(source: Source) -> Iterator[BinaryIO]:
    """`source` from its first byte, as a file: a path is opened, bytes wrapped, a file object
    rewound (callers of `rebuild_zip` hand it nothing they still read from)."""
    if isinstance(source, str | os.PathLike):
        with open(source, "rb") as f:
            yield f
    elif isinstance(source, bytes | bytearray | memoryview):
        yield io.BytesIO(source)
    else:
        source.seek(0)
        yield source


def entry_source(reader: ZipReader | IsobmffReader, name: str, size: int) -> SizedChunks:
    """An entry streamed from `reader` when the writer gets to it (bounded memory for any size)."""
    return SizedChunks(size, lambda: reader.iter_data(name))


def reader_plans(reader: ZipReader | IsobmffReader, limits: Limits) -> list[TrackPlan]:
    """`plans_for` over the entries it reads: the streams (no larger than a stream of
    `max_aau_units` could be), the stream index and the document."""
    names = reader.names()
    wanted = [n for n in names if n.endswith(".aau") and reader.info(n).size <= limits.max_aau_units * 16]
    wanted += [n for n in (STREAM_INDEX, lay.DOCUMENT_ITEM) if n in reader]
    return plans_for({n: reader.read(n) for n in wanted}, limits)


def plans_for(entries: Mapping[str, bytes], limits: Limits = DEFAULT_LIMITS) -> list[TrackPlan]:
    """The tracks the ISOBMFF form gives these entries: one per `.aau` entry that is a
    CONFIG-first stream (I9; in the CENC form when the document protects it so, I17), its
    sequences from the stream index. A pure function of the entries, so the converter, the
    verifier and the recorder derive the same boxes."""
    seqs: list[tuple[str, str, int, int]] = []
    if STREAM_INDEX in entries:
        try:
            listed = strictjson.loads(entries[STREAM_INDEX], limits=limits)
        except MalformedError:
            listed = []
        for s in listed if isinstance(listed, list) else []:
            if isinstance(s, dict) and all(isinstance(s.get(k), t) for k, t in
                                           (("name", str), ("uri", str), ("start", int), ("end", int))):
                seqs.append((s["uri"], s["name"], s["start"], s["end"]))
    plans = []
    protected = _cenc_kids(entries.get(lay.DOCUMENT_ITEM, b""), limits)
    for name in canonical_order(n for n in entries if n.endswith(".aau")):
        if len(entries[name]) > limits.max_aau_units * 16:
            continue
        plan = plan_track(name, entries[name], [(n, a, b) for uri, n, a, b in seqs if uri == name],
                          kid=protected.get(name))
        if plan is not None:
            plans.append(plan)
    return plans


def _cenc_kids(document: bytes, limits: Limits) -> dict[str, bytes]:
    """uri -> kid of the items the document protects as `arfsec-cenc-v1` (decision I17). Read
    from the JSON as it stands (the converter and the verifier must derive the same boxes from
    the zip form alone); anything not shaped as the model says protects nothing here."""
    try:
        doc = strictjson.loads(document, limits=limits)
        configs = doc["structure"].get("protectionConfigurations") or []
        kids = {c["id"]: bytes.fromhex(c["kid"]) for c in configs
                if isinstance(c, dict) and c.get("scheme") == CENC_SCHEME and isinstance(c.get("kid"), str)}
        return {d["uri"]: kids[d["protection"]] for d in doc["data"]
                if isinstance(d, dict) and isinstance(d.get("uri"), str) and d.get("protection") in kids}
    except (MalformedError, KeyError, TypeError, ValueError, AttributeError):
        return {}
