"""Unprotect a package: decrypt its protected items with the keys you hold (`arf unprotect`).

The inverse of `protect_package`, in order:

1. open the source with the hardened reader under the write lock (`PackageRewrite`) and
   `verify_layout()`; parse `arf.json` the way every consumer does; at least one item must
   be protected;
2. for each protected item: its configuration must exist and name a known scheme; its kid must
   be held (else `NotLicensed`, or the item stays protected with `partial=True`); it must own
   its entry; its header and exact size are checked (`item_reader`) before any
   decryption; at least one item must be decryptable;
3. write the new `arf.json`: `protection` and `byteLength` leave the decrypted items, and
   configurations nobody references any more are removed (with the member itself when none
   is left); it must still parse as ARF;
4. write the package through the rewrite primitive: each item decrypted a batch of records
   at a time into one reused buffer and streamed into its new entry (written once,
   `protected_entries`); every other entry copied CRC-checked; `META-INF/arfsec/` dropped
   (the signature covered the protected bytes). A record that fails to authenticate aborts
   the atomic write: no partly decrypted package is ever produced, the source is untouched.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arfsec._internal import strictjson
from arfsec.container import PackageRewrite
from arfsec.container.rewrite import EntryWriter
from arfsec.errors import NotLicensed, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DOCUMENT_ENTRY, parse_document
from arfsec.package import Package
from arfsec.security._package_io import read_for_rewrite
from arfsec.security.itemkeys import KeySource
from arfsec.security.protected_entries import check_output, decrypting_entry
from arfsec.security.protected_read import ItemReader, item_reader, protection_configuration

__all__ = ["UnprotectResult", "unprotect_package"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class UnprotectResult:
    path: Path
    items: list[int]
    #: Items left protected because no key was held for them (`partial=True` only).
    kept: list[int]
    removed_signature: bool

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "items": self.items, "kept": self.kept,
                "removed_signature": self.removed_signature}


def unprotect_package(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str],
    keyring: KeySource,
    *,
    partial: bool = False,
    limits: Limits = DEFAULT_LIMITS,
) -> UnprotectResult:
    """Decrypt every protected item with the keys in `keyring` and write a clear package.

    Args:
        partial: keep items whose key is not held protected instead of refusing.

    Raises:
        NotLicensed: a protected item whose kid `keyring` does not hold (unless `partial`).
        DecryptionError, ProtectedItemMalformed: as `open_protected_item`.
        UsageError: nothing in the package is protected, or nothing could be decrypted.
    """
    source, dst = Path(src), Path(out)
    check_output(dst)
    with PackageRewrite(source, limits=limits) as rw:
        # Step 1: container and document.
        reader = rw.reader
        raw, names, parsed = read_for_rewrite(reader, limits)
        doc = parsed.document
        pkg = Package(reader, doc, raw, [], "lenient")
        protected = [d for d in doc.data if d.protection is not None]
        if not protected:
            raise UsageError(f"{source} has no protected items")
        # Step 2: what can be decrypted.
        plan: dict[str, ItemReader] = {}
        kept: list[int] = []
        for item in protected:
            config = protection_configuration(pkg, item)
            key = keyring.get(config.kid)
            if key is None:
                if partial:
                    kept.append(item.id)
                    continue
                key = keyring.require(config.kid, item=item.id, uri=item.uri)
            if item.offset is not None or item.uri not in reader:
                raise UsageError(f"data item {item.id} ({item.uri}) does not own its entry; cannot unprotect it")
            plan[item.uri] = item_reader(pkg, item, key)
        if not plan:
            raise NotLicensed(f"no key is held for any protected item of {source}",
                              kid=str(protection_configuration(pkg, protected[0]).kid), item=protected[0].id,
                              uri=protected[0].uri)
        # Step 3: the document.
        obj = strictjson.loads(raw, limits=limits)
        position = {id(d): i for i, d in enumerate(doc.data)}
        for r in plan.values():
            entry = obj["data"][position[id(r.item)]]
            entry.pop("protection", None)
            entry.pop("byteLength", None)
        still = {d.protection for d in protected if d.id in kept}
        configs = [c for c in obj["structure"].get("protectionConfigurations") or [] if c.get("id") in still]
        if configs:
            obj["structure"]["protectionConfigurations"] = configs
        else:
            obj["structure"].pop("protectionConfigurations", None)
        new_doc = strictjson.dumps_canonical_form(obj)
        parse_document(new_doc, mode="lenient", entry_names=set(names), limits=limits)
        # Step 4: write.
        decrypted: dict[str, bytes | EntryWriter] = {DOCUMENT_ENTRY: new_doc}
        for n, r in plan.items():
            decrypted[n] = decrypting_entry(r)
        drop = rw.write(dst, replace_entries=decrypted, security="drop").dropped_security
    logger.info("unprotected %d item(s) of %s into %s", len(plan), source, dst)
    return UnprotectResult(dst, sorted(r.item.id for r in plan.values()), sorted(kept), bool(drop))
