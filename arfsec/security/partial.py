"""Write a canonical partial package: some of a signed package's entries, under its own envelope.

Why: a client that needs one LOD of a remote avatar fetches the central directory, `arf.json`,
the envelope and that LOD's entries (HTTP Range), and keeps them as a package it can verify
and load again offline. The envelope is copied byte for byte, so the signatures still cover
the manifest; the manifest still lists every entry, so `arf verify` reports the copy as
valid and *partial*, naming the entries it lacks, and never as complete (`arf verify
--complete` refuses it). Nothing is re-signed and nothing new is trusted.

The entries are read through a `VerifiedPackage` (each one checked against the signed
manifest as it is read, once) and written STORED in canonical order with the writer's headers
(`ZipWriter.add_raw`), atomically: a failure leaves no file and no temporary file behind.

Example:

    result = extract_partial(HttpRangeFile(url), "avatar-low.arf", policy=policy, lod="low_quality")
    result.entries, result.missing, result.envelope_sha256
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arfsec._internal.atomic import atomic_write
from arfsec.container import ZipWriter, canonical_order
from arfsec.errors import EntryNotFound, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.dsse import ENVELOPE_PATH
from arfsec.security.manifest import DOCUMENT_PATH, Manifest
from arfsec.security.trust import TrustPolicy
from arfsec.security.verified import VerifiedPackage
from arfsec.security.verify import Source

__all__ = ["PartialResult", "extract_partial", "lod_entries"]


@dataclass(frozen=True)
class PartialResult:
    path: Path
    manifest: Manifest
    #: Entries written, in file order (`arf.json` first, the envelope last).
    entries: tuple[str, ...]
    #: Signed entries the partial package does not hold.
    missing: tuple[str, ...]
    bytes_written: int
    envelope_sha256: str
    trusted_signers: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "package": {"name": self.manifest.name, "version": self.manifest.version},
                "entries": list(self.entries), "missing": list(self.missing), "bytes": self.bytes_written,
                "envelope_sha256": self.envelope_sha256, "trusted_signers": list(self.trusted_signers)}


def lod_entries(vp: VerifiedPackage, *, lod: str | int | None = None, asset: str | int | None = None) -> list[str]:
    """The entries one asset's LOD reads (its data items' uris), sorted, without duplicates."""
    ix = vp.index
    sel = ix.select(asset, lod)
    return sorted({item.uri for item in ix.lod_data_items(sel)})


def extract_partial(
    source: Source | VerifiedPackage,
    out: str | os.PathLike[str],
    *,
    policy: TrustPolicy,
    lod: str | int | None = None,
    asset: str | int | None = None,
    names: Iterable[str] | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> PartialResult:
    """Verify `source` (partially: only what is written is read) and write the chosen entries.

    Args:
        source: a path, bytes, a seekable file (an `HttpRangeFile`), or an open `VerifiedPackage`.
        lod, asset: write the entries of that LOD (as `Avatar.load` selects it).
        names: write these entries (with or without `lod`); both None: every held entry.
            `arf.json` and the envelope are always written.

    Raises:
        UsageError: a name the signed manifest does not list, or the package is not trusted.
        EntryNotFound: a requested entry the source does not hold (itself partial).
        MalformedError, VerificationError: as `VerifiedPackage.open`; `HashMismatch` when an
            entry read differs from the signed one (nothing is written).
    """
    if isinstance(source, VerifiedPackage):
        return _extract(source, Path(out), lod, asset, names, limits)
    vp = VerifiedPackage.open(source, policy=policy, limits=limits)
    try:
        return _extract(vp, Path(out), lod, asset, names, limits)
    finally:
        vp.close()


def _extract(vp: VerifiedPackage, out: Path, lod: str | int | None, asset: str | int | None,
             names: Iterable[str] | None, limits: Limits) -> PartialResult:
    signed = {e.path for e in vp.manifest.all_entries()}
    held = set(vp.reader.names())
    wanted: set[str] = set()
    if lod is not None or asset is not None:
        wanted.update(lod_entries(vp, lod=lod, asset=asset))
    if names is not None:
        for n in names:
            if n not in signed and n != ENVELOPE_PATH:
                raise UsageError(f"{n!r} is not an entry of the signed package")
            wanted.add(n)
    if lod is None and asset is None and names is None:
        wanted = held - {ENVELOPE_PATH}
    wanted |= {DOCUMENT_PATH}
    for n in sorted(wanted):
        if n not in held:
            raise EntryNotFound("the source does not hold this entry (it is itself partial)", entry=n)
    order = canonical_order([*wanted, ENVELOPE_PATH])
    reader = vp.reader
    with atomic_write(out, mode=0o644) as f:
        writer = ZipWriter(f, limits=limits)
        for n in order:
            # Each entry is read once, checked against the manifest, and copied as stored.
            writer.add_raw(reader.info(n), reader.iter_raw(n))
        writer.close()
        size = f.tell()
    missing = tuple(e.path for e in vp.manifest.all_entries() if e.path not in wanted)
    return PartialResult(out, vp.manifest, tuple(order), missing, size, vp.envelope_sha256,
                         vp.trust.trusted_signers)
