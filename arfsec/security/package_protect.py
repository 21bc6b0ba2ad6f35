"""Protect data items of a package (`arf protect`), and the facade of the protection modules.

ISO/IEC 21320-1 forbids zip encryption, so protection is per data item, inside ordinary
STORED entries (ARF.md section 5): the entry's bytes are replaced by the
`arfsec-aes256gcm-stream-v1` form of `protect.py`, the item names its configuration in
`data[].protection`, `data[].byteLength` becomes the protected length, and
`structure.protectionConfigurations[]` gains `{id, scheme, kid, keyUri?, wrappedKeys?}`.
Everything else is copied as stored, so a reader without keys still reads the document,
every clear item and every LOD that does not need a protected one.

`protect_package`, in order:

1. open the source with the hardened reader and `verify_layout()`; parse `arf.json` the way
   every consumer does; `metadata.id` (bound into every record's AAD and every wrap's HPKE
   `info`) must be a non-empty string;
2. resolve the selector (`protect_select.select_items`) and refuse what cannot be
   protected safely: an external uri, an item sharing its entry (`offset`, or two items on
   one uri), an item already protected;
3. draw one random content key and kid per item, or one for all of them (`group=True`),
   and wrap each key to every recipient (`protect_keys`); an AAU stream item gets the
   `arfsec-cenc-v1` scheme (`cenc.py`: its samples stay a track in the ISOBMFF form, CENC
   samples there) unless `stream_scheme="records"`, every other item the segmented AEAD;
4. write a new container through the rewrite primitive (`container/rewrite.py`): the new
   `arf.json`; each selected entry encrypted from `ZipReader.open(entry)` straight into its
   new STORED entry (`protected_entries`: bounded memory, one record at a time, written
   once; the CRC-32 of the source is checked as it streams; a CENC stream is read through
   once before anything is written, for its framing, then encrypted window by window of
   whole units, its tag computed as the windows pass); every other entry copied as
   stored after its CRC-32 is checked. `META-INF/arfsec/` is dropped: a signature over
   the old bytes is void, so sign again (protect, then sign: the signature then covers the
   encrypted bytes, SECURITY.md 0 rule 4). The source must be the
   same file at the end as at the start, or nothing is written.

On any error the original is untouched and no temporary file is left behind. The content
keys are returned in `ProtectResult.keys` (a `KeyRing`, whose `repr` shows kids only) for the
caller to deposit with a key service (`keyUri`) or to keep in a grant file.

The other jobs live in their own modules, re-exported here so `package_protect`'s names
keep working: `protect_select` (selectors), `protect_keys` (keys, configurations,
wrapping), `protected_entries` (entries written once, encrypted or decrypted),
`protected_read` (`open_protected_item` and `ProtectedItemReader`: the one decrypt path,
random access over a STORED entry with every returned byte authenticated) and
`package_unprotect` (`unprotect_package`).

Example:

    result = protect_package("avatar.arf", "paid.arf", "lod:high_quality",
                             recipients=[buyer_x25519_public])
    ring = KeyRing.from_document(Package.open("paid.arf").document, buyer_x25519_private)
    avatar = Avatar.load("paid.arf", lod="high_quality", keys=ring)
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from arfsec._internal import strictjson
from arfsec.container import PackageRewrite, ZipReader
from arfsec.container.rewrite import EntryWriter
from arfsec.errors import NotLicensed, ProtectedItemMalformed, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DOCUMENT_ENTRY, DataItem, DataType, Document, parse_document
from arfsec.security import cenc
from arfsec.security._package_io import read_for_rewrite
from arfsec.security.contentkeys import KeyRing
from arfsec.security.keys import PublicKey
from arfsec.security.package_unprotect import UnprotectResult, unprotect_package
from arfsec.security.protect import DEFAULT_SEGMENT, SCHEME, protected_size
from arfsec.security.protect_keys import check_key_uri, check_recipients, plan_keys
from arfsec.security.protect_select import COMPONENT_KINDS, select_items
from arfsec.security.protected_entries import cenc_entry, check_output, encrypting_entry
from arfsec.security.protected_read import ProtectedItemReader, open_protected_item

__all__ = [
    "COMPONENT_KINDS",
    "NotLicensed",
    "ProtectResult",
    "ProtectedItem",
    "ProtectedItemReader",
    "UnprotectResult",
    "open_protected_item",
    "protect_package",
    "select_items",
    "unprotect_package",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ProtectedItem:
    id: int
    uri: str
    configuration: int
    kid: str
    size: int
    protected_size: int
    scheme: str = SCHEME

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "uri": self.uri, "configuration": self.configuration, "kid": self.kid,
                "size": self.size, "protected_size": self.protected_size, "scheme": self.scheme}


@dataclass(frozen=True)
class ProtectResult:
    """What `protect_package` did. `keys` holds the content keys: never print or log them."""

    path: Path
    avatar_id: str
    items: list[ProtectedItem]
    recipients: list[str]
    key_uri: str | None
    group: bool
    seg_size: int
    #: The package was signed; that signature covered the clear bytes and was removed. Sign again.
    removed_signature: bool
    keys: KeyRing = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        configs = sorted({i.configuration: i.kid for i in self.items}.items())
        return {"path": str(self.path), "avatarId": self.avatar_id, "items": [i.to_dict() for i in self.items],
                "configurations": [{"id": c, "kid": k} for c, k in configs], "recipients": self.recipients,
                "keyUri": self.key_uri, "group": self.group, "seg_size": self.seg_size,
                "removed_signature": self.removed_signature}


# --- protecting ----------------------------------------------------------------------------------


def _avatar_id(doc: Document) -> str:
    avatar_id = doc.metadata.id
    if not isinstance(avatar_id, str) or not avatar_id or "\x00" in avatar_id:
        raise UsageError("metadata.id must be a non-empty string without NUL: every record is bound to it")
    return avatar_id


def _check_protectable(doc: Document, items: list[DataItem], reader: ZipReader) -> None:
    by_uri: dict[str, list[int]] = {}
    for d in doc.data:
        by_uri.setdefault(d.uri, []).append(d.id)
    for item in items:
        what = f"data item {item.id} ({item.uri})"
        if item.protection is not None:
            raise UsageError(f"{what} is already protected by configuration {item.protection}")
        if item.uri not in reader:
            raise UsageError(f"{what}: the package holds no entry {item.uri!r} (external items cannot be protected)")
        if item.offset is not None or len(by_uri[item.uri]) > 1:
            raise UsageError(f"{what} shares its entry with other items ({', '.join(map(str, by_uri[item.uri]))}); "
                             "protection replaces a whole entry, so such items cannot be protected")
        if reader.info(item.uri).is_dir:
            raise UsageError(f"{what} names a directory entry")


def protect_package(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str] | None,
    selector: str | Sequence[str],
    *,
    recipients: Sequence[PublicKey] = (),
    key_uri: str | None = None,
    group: bool = False,
    seg_size: int = DEFAULT_SEGMENT,
    stream_scheme: str = "cenc",
    limits: Limits = DEFAULT_LIMITS,
) -> ProtectResult:
    """Encrypt the items `selector` names (see `select_items`) and write the package to `out`.

    Args:
        out: the protected package; None re-writes `src` in place (atomically).
        recipients: X25519 public keys that get the content keys wrapped (`wrappedKeys`).
        key_uri: the licence endpoint (`https://...`) that releases the keys online.
        group: one content key and configuration for all selected items, instead of one each
            (fewer keys to license; but one licence then opens all of them).
        seg_size: plaintext bytes per record, 4096 .. 16 MiB.
        stream_scheme: `cenc` (AAU stream items as `arfsec-cenc-v1`: format decision I17) or
            `records` (the segmented AEAD, as every other item).

    Raises:
        UsageError: no recipient and no key_uri (nobody could ever decrypt), a selector term
            naming nothing, an item that cannot be protected, a non-X25519 recipient.
        MalformedError: the package is broken or hostile (nothing is written).
    """
    if not recipients and key_uri is None:
        raise UsageError("give at least one --recipient (X25519) or a --key-uri: otherwise nobody can ever decrypt")
    check_key_uri(key_uri)
    keys_to = check_recipients(recipients)
    if stream_scheme not in ("cenc", "records"):
        raise UsageError(f"stream scheme must be cenc or records, not {stream_scheme!r}")
    if not 4096 <= seg_size <= 16 << 20:
        raise UsageError(f"segment size must be 4096 .. {16 << 20} bytes, not {seg_size}")
    source = Path(src)
    dst = Path(out) if out is not None else source
    check_output(dst)
    with PackageRewrite(source, limits=limits) as rw:
        reader = rw.reader
        # Step 1: container and document, read as every consumer reads them.
        raw, names, parsed = read_for_rewrite(reader, limits)
        doc = parsed.document
        avatar_id = _avatar_id(doc)
        # Step 2: what to protect.
        items = select_items(doc, selector)
        _check_protectable(doc, items, reader)
        # Step 3: keys and configurations.
        obj = strictjson.loads(raw, limits=limits)
        def scheme_of(item: DataItem) -> str:
            return cenc.SCHEME if stream_scheme == "cenc" and item.type == DataType.AAU else SCHEME

        ring, plan = plan_keys(doc, obj, items, recipients=keys_to, key_uri=key_uri, group=group,
                               avatar_id=avatar_id, scheme_of=scheme_of)
        position = {id(d): i for i, d in enumerate(doc.data)}
        done: list[ProtectedItem] = []
        for item, key, cid in plan.values():
            size, scheme = reader.info(item.uri).size, scheme_of(item)
            if scheme == cenc.SCHEME:
                try:  # read through once here, so that a stream this scheme cannot take writes nothing
                    with reader.open(item.uri) as plain:
                        cenc.check_cenc_stream(plain, size, limits=limits)
                except ProtectedItemMalformed as e:
                    raise UsageError(f"data item {item.id} ({item.uri}) is not a CONFIG-first AAU stream "
                                     f"({e.message}); protect it with stream_scheme='records' (--stream-scheme "
                                     "records)") from None
                psize = size + cenc.TAG_UNIT_SIZE
            else:
                psize = protected_size(size, seg_size)
            entry = obj["data"][position[id(item)]]
            entry["protection"] = cid
            entry["byteLength"] = psize
            done.append(ProtectedItem(item.id, item.uri, cid, key.kid, size, psize, scheme))
        new_doc = strictjson.dumps_canonical_form(obj)
        parse_document(new_doc, mode="lenient", entry_names=set(names), limits=limits)  # still valid ARF
        # Step 4: write.
        new_entries: dict[str, bytes | EntryWriter] = {DOCUMENT_ENTRY: new_doc}
        for n, (item, key, _cid) in plan.items():
            new_entries[n] = (cenc_entry(reader, key, avatar_id, limits) if scheme_of(item) == cenc.SCHEME
                              else encrypting_entry(reader, key, avatar_id, seg_size))
        # The signature covered the clear bytes: it goes (the caller signs the protected package).
        outcome = rw.write(dst, replace_entries=new_entries, security="drop")
        drop = outcome.dropped_security
    logger.info("protected %d item(s) of %s into %s under %d kid(s)", len(done), source, dst, len(ring))
    return ProtectResult(dst, avatar_id, done, [r.keyid for r in keys_to], key_uri, group, seg_size,
                         bool(drop), ring)
