"""Convert a package between the zip and ISOBMFF containers (format decision I8).

Only the container changes: the document and every item are copied byte for byte, streamed a
chunk at a time (bounded memory for any item size), each read through the validated reader of
its source, and the output is written to a temporary file renamed into place. The zip written
is the canonical layout (`write_package`'s), so a package in that layout survives
zip -> ISOBMFF -> zip byte for byte. Zip directory entries hold no bytes and are not items.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from arfsec._internal import strictjson
from arfsec._internal.atomic import atomic_write
from arfsec.container.isobmff.detect import Source, open_container
from arfsec.container.isobmff.reader import IsobmffReader
from arfsec.container.isobmff.track import TrackPlan, plan_track
from arfsec.container.isobmff.writer import ItemSource, SizedChunks, write_isobmff
from arfsec.container.reader import ZipReader
from arfsec.container.writer import ZipWriter, canonical_order
from arfsec.errors import MalformedError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["ContainerKind", "ConvertResult", "container_kind", "convert_package"]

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


def container_kind(source: Source, *, limits: Limits = DEFAULT_LIMITS) -> ContainerKind:
    """`zip` or `isobmff`, after the container's own open-time checks."""
    with open_container(source, limits=limits) as reader:
        return "isobmff" if isinstance(reader, IsobmffReader) else "zip"


def convert_package(source: Source, output: str | os.PathLike[str], *, to: ContainerKind | None = None,
                    limits: Limits = DEFAULT_LIMITS) -> ConvertResult:
    """Write `source`'s entries into `output` in the other container (or `to`).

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
            items: dict[str, ItemSource] = {e.name: _entry(reader, e.name, e.size) for e in infos}
            write_isobmff(output, items, limits=limits, tracks=_plans(reader, limits))
        else:
            with atomic_write(output, mode=0o644) as out:
                writer = ZipWriter(out, limits=limits)
                for name in canonical_order(e.name for e in infos):
                    with reader.open(name) as stream:
                        writer.add(name, stream)
                writer.close()
    return ConvertResult(kind, target, os.fspath(output), len(infos), sum(e.size for e in infos),
                         Path(output).stat().st_size)


def _entry(reader: ZipReader, name: str, size: int) -> SizedChunks:
    return SizedChunks(size, lambda: reader.iter_data(name))


def _plans(reader: ZipReader, limits: Limits) -> list[TrackPlan]:
    """A track per `.aau` entry that is a CONFIG-first stream, sequences from the stream index."""
    seqs: list[tuple[str, str, int, int]] = []
    if STREAM_INDEX in reader:
        try:
            listed = strictjson.loads(reader.read(STREAM_INDEX), limits=limits)
        except MalformedError:
            listed = []
        for s in listed if isinstance(listed, list) else []:
            if isinstance(s, dict) and all(isinstance(s.get(k), t) for k, t in
                                           (("name", str), ("uri", str), ("start", int), ("end", int))):
                seqs.append((s["uri"], s["name"], s["start"], s["end"]))
    plans = []
    for name in canonical_order(n for n in reader.names() if n.endswith(".aau")):
        if reader.info(name).size > limits.max_aau_units * 16:
            continue
        plan = plan_track(name, reader.read(name), [(n, a, b) for uri, n, a, b in seqs if uri == name])
        if plan is not None:
            plans.append(plan)
    return plans
