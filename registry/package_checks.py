"""What the registry checks in an uploaded package, and what it learns from it, in this order:

1. **hardened reader and strict validation** (`arfsec.validate_package(mode="strict")`): a hostile
   or malformed container or document is refused before any signature is looked at;
2. **trust** (`arfsec.security.verify_entry` of `arf.json`): the envelope's signatures over the
   manifest, with the trust policy made of the keys registered to the publishing account (not
   revoked); at least one must be by such a key (else `DENIED`), and every signature must verify;
3. **name binding**: the signed manifest's name and version must be the upload's;
4. **full verification and countersignature** (`arfsec.security.sign_package` with the registry's
   key): countersigning first verifies the container, every signature and every entry's sha256
   against the manifest, then writes the envelope in place: only the envelope and the end
   records are rewritten. The entries' sha256 were computed as the upload arrived
   (`registry.uploads`, `arfsec.container.received`): an entry whose data is exactly a range
   hashed on receipt is checked against that digest, so there is no second pass over the bytes;
5. **facts** for the version object and the TUF custom field: metadata and licence, LODs with
   their entries and bytes, protected items, the envelope entry's sha256.

Steps 2 and 4 together are `verify_package` with that policy, without hashing the entries twice.
Nothing here writes anything but the staging file (step 4); any refusal leaves the registry as it
was, and the caller removes the staging file.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from arfsec import ArfError, Limits, Package, validate_package
from arfsec.container import RangeDigest, ZipReader
from arfsec.errors import UntrustedSigner
from arfsec.security import ENVELOPE_PATH, PrivateKey, PublicKey, TrustPolicy, sign_package, verify_entry
from registry.errors import RegistryError

__all__ = ["Facts", "LodEntries", "check_and_countersign", "lod_entries"]

_MAX_PROBLEMS = 20
DOCUMENT_ENTRY = "arf.json"


@dataclass(frozen=True)
class Facts:
    signers: list[dict[str, Any]]
    metadata: dict[str, Any]
    description: str | None
    lods: list[dict[str, Any]]
    protected: list[str]
    envelope_sha256: str
    envelope_offset: int  # where the countersigned tail starts (bytes before it are as uploaded)
    in_place: bool
    # the document's whole signed metadata: what the server's policy decisions read (registry.access)
    document: dict[str, Any] = field(default_factory=dict)

    def custom(self, name: str, version: str, registry_keyid: str) -> dict[str, Any]:
        """The `arfsec` TUF custom field (docs/format-decisions.md, "Registry target")."""
        return {"arfsec": {
            "name": name, "version": version,
            "signers": [s["keyid"] for s in self.signers if s["role"] == "publisher"],
            "registryKeyid": registry_keyid,
            "envelope": {"name": ENVELOPE_PATH, "sha256": self.envelope_sha256},
            "lods": {f"{lod['asset']}/{lod['lod']}": {"entries": lod["entries"], "bytes": lod["bytes"]}
                     for lod in self.lods},
        }}


def _invalid(message: str, error: ArfError | None = None, **detail: Any) -> RegistryError:
    if error is not None:
        detail = {"error": error.code, **{k: _jsonable(v) for k, v in error.context.items()}, **detail}
    return RegistryError("MANIFEST_INVALID", message, **detail)


def _jsonable(value: Any) -> Any:
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value][:_MAX_PROBLEMS]
    return str(value)[:200]


def check_and_countersign(path: Path, *, name: str, version: str, registered: dict[str, PublicKey],
                          known_keys: dict[str, tuple[str, bool]], countersign: PrivateKey,
                          limits: Limits, received: Mapping[int, RangeDigest] | None = None) -> Facts:
    """Steps 1-5 on the staging file at `path` (see the module docstring).

    `received`: the STORED entries' digests computed as the upload arrived
    (`registry.uploads`); step 4 checks those entries against them instead of reading them.

    `registered`: the publishing account's usable keys by key id; `known_keys`: every key id the
    registry knows -> (account name, revoked), for the signers list.
    """
    # 1. container and document, strictly
    try:
        report = validate_package(path, mode="strict", limits=limits)
    except ArfError as e:
        raise _invalid(f"the package is malformed: {e.message}", e) from None
    if not report.ok:
        problems = [p.to_dict() for p in report.errors[:_MAX_PROBLEMS]]
        raise _invalid(f"the package is invalid: {report.errors[0]}", problems=problems)
    # 2. signatures over the manifest, trusting only the account's registered keys
    with ZipReader(path, limits=limits) as reader:
        if ENVELOPE_PATH not in reader:
            raise RegistryError("MANIFEST_INVALID", f"the package is not signed (no {ENVELOPE_PATH}); sign it with "
                                "`arf sign` first", error="not_signed", entry=ENVELOPE_PATH)
    policy = TrustPolicy(registered.values())
    try:
        verified = verify_entry(path, DOCUMENT_ENTRY, policy=policy, limits=limits)
    except UntrustedSigner:
        raise RegistryError("DENIED", "no signature is by a key registered to the publishing account "
                            "(register it with `arf keys register`)", keyids=_keyids(path, limits)) from None
    except ArfError as e:
        raise _invalid(f"the package's signature does not verify: {e.message}", e) from None
    manifest = verified.manifest
    result = verified
    # 3. the signed name and version are the upload's
    if manifest.name != name or manifest.version != version:
        raise _invalid(f"the package is signed as {manifest.name}@{manifest.version}, uploaded as "
                       f"{name}@{version}", field="manifest", signed=f"{manifest.name}@{manifest.version}")
    if any(s.keyid == countersign.keyid for s in result.signatures):
        raise _invalid("the package already carries this registry's countersignature", field="signatures")
    signers = []
    for s in result.signatures:
        user, revoked = known_keys.get(s.keyid, (None, False))
        signers.append({"keyid": s.keyid, "user": user, "registered": user is not None and not revoked,
                        "role": "publisher"})
    # 4. countersignature, in place when the package is in signed form (it is: it verified)
    try:
        signed = sign_package(path, countersign, limits=limits, received=received)
    except ArfError as e:
        raise _invalid(f"the package cannot be countersigned: {e.message}", e) from None
    signers.append({"keyid": countersign.keyid, "user": None, "registered": True, "role": "registry"})
    # 5. facts, from the central directory and arf.json
    with Package.open(path, limits=limits) as pkg:
        envelope = pkg.read_entry(ENVELOPE_PATH)
        envelope_offset = pkg.reader.info(ENVELOPE_PATH).offset
        metadata, description = _metadata(pkg)
        document = pkg.document.metadata.model_dump(mode="json", exclude_none=True)
        lods = _lods(pkg)
    return Facts(signers, metadata, description, lods, [str(p["id"]) for p in report.protected],
                 hashlib.sha256(envelope).hexdigest(), envelope_offset, signed.in_place, document)


def _keyids(path: Path, limits: Limits) -> list[str]:
    """The signers' key ids of a package refused as untrusted (for the error's detail)."""
    from arfsec.security import check_package

    result = check_package(path, limits=limits)
    return [s.keyid for s in result.signatures]


def _metadata(pkg: Package) -> tuple[dict[str, Any], str | None]:
    meta = pkg.document.metadata
    extra = meta.unknown_members()
    description = extra.get("description") if isinstance(extra.get("description"), str) else None
    lic = meta.license
    out: dict[str, Any] = {"name": meta.name,
                           "licence": lic.model_dump(mode="json", exclude_none=True) if lic else {}}
    if description is not None:
        out["description"] = description
    return out, description


@dataclass(frozen=True)
class LodEntries:
    """One LOD of a package: the entries it reads (what a partial pull fetches), their bytes,
    and which of them hold protected items."""

    asset: str
    lod: str
    entries: tuple[str, ...]
    bytes: int
    protected: tuple[str, ...]


def lod_entries(pkg: Package) -> list[LodEntries]:
    """Every asset's LODs in document order (the index the pages and previews name LODs by)."""
    size_of = {e.name: e.size for e in pkg.reader.entries}
    ix = pkg.index
    rows = []
    for asset in pkg.document.structure.assets:
        for li, lod in enumerate(asset.lods):
            items = ix.lod_data_items(ix.select(asset.id, li))
            entries = tuple(sorted({i.uri for i in items if i.uri in size_of}))
            locked = tuple(sorted({i.uri for i in items if i.protection is not None}))
            rows.append(LodEntries(asset.name, lod.name, entries, sum(size_of[e] for e in entries), locked))
    return rows


def _lods(pkg: Package) -> list[dict[str, Any]]:
    return [{"asset": r.asset, "lod": r.lod, "entries": list(r.entries), "bytes": r.bytes} for r in lod_entries(pkg)]
