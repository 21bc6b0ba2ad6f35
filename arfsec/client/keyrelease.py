"""The client side of key release (registry.keyrelease; docs/protection.md section 2).

- `registry_recipient`: the logged-in registry's X25519 key-release key and endpoint, for
  `arf protect --registry`, taken only from its TUF-signed index (`TrustedIndex.keyrelease`,
  from the root `arf login` was given): what `GET /api/v1/registry` says is never consulted,
  so a server or a party in the middle cannot substitute its own key (decision A7).
- `fetch_grant`: after a pull, the content keys the account is entitled to, in this order:
  1. the package's protection configurations whose `keyUri` is this registry's endpoint (none:
     nothing to fetch);
  2. an X25519 key held in the local keystore that is registered to the account (none: a
     `UsageError` saying how to register one);
  3. the release request (the server checks policy `get-key` and the licence per kid);
  4. each answer is unwrapped with the local private key (HPKE, bound to the avatar id and kid)
     and the keys go into `FILE.grant`, encrypted at rest under the keystore passphrase
     (`arfsec.security.write_grant`); kids the server refused are reported, never guessed.
"""

from __future__ import annotations

import hmac
from pathlib import Path
from typing import Any

from arfsec.client.registry import RegistryClient
from arfsec.client.trusted_index import TrustedIndex
from arfsec.errors import KeyPinMismatch, UsageError

__all__ = ["fetch_grant", "registry_recipient"]


def registry_recipient(index: TrustedIndex, url: str) -> tuple[Any, str]:
    """(the key-release public key, the keyUri to record), from the signed index only."""
    from arfsec.security import load_public_key

    release = index.keyrelease()
    key = load_public_key(release["publicKeyPem"].encode("utf-8"))
    if key.type != "x25519" or not hmac.compare_digest(key.keyid, release["keyid"]):
        raise KeyPinMismatch(f"the signed key-release key is {key.type} {key.keyid}, not the X25519 key "
                             f"{release['keyid'][:64]!r} it names", uri=url)
    endpoint = release["endpoint"]
    if not endpoint.startswith("/api/") or ".." in endpoint or len(endpoint) > 200:
        raise UsageError(f"the registry names a key-release endpoint {endpoint[:80]!r} outside its API")
    return key, url.rstrip("/") + endpoint


def _configs_for(package: Path, key_uri: str) -> tuple[str, list[str]]:
    """The avatar id and the kids released at `key_uri`, from the document's shape alone (a
    partial package lacks entries its document names; the pull has verified it already)."""
    from arfsec._internal import strictjson
    from arfsec.container.reader import ZipReader
    from arfsec.model import DOCUMENT_ENTRY, Document

    with open(package, "rb") as f:
        doc = Document.model_validate(strictjson.loads(ZipReader(f).read(DOCUMENT_ENTRY)))
    kids = [c.kid for c in (doc.structure.protectionConfigurations or []) if c.keyUri == key_uri]
    return str(doc.metadata.id), kids


def fetch_grant(api: RegistryClient, name: str, version: str, package: Path,
                passphrase: bytes) -> dict[str, Any] | None:
    """Steps 1-4 of the module docstring; None when the package names no key release here."""
    from arfsec.security import KeyRing, Keystore, unwrap_key, write_grant

    key_uri = api.url.rstrip("/") + "/api/v1/key-release"
    avatar_id, kids = _configs_for(package, key_uri)
    if not kids:
        return None
    user = api.whoami().get("user")
    registered = {str(k.get("keyid")) for k in api.keys(str(user)).get("keys", []) if not k.get("revoked")}
    store = Keystore()
    mine = [k for k in store.list() if k.type == "x25519" and k.keyid in registered]
    if not mine:
        raise UsageError("the package's keys are released to a registered X25519 key: run `arf keys generate NAME "
                         "--type x25519` and `arf keys register NAME`")
    held = mine[0]
    answer = api.release_keys(name, version, sorted(set(kids)), held.keyid)
    private = store.private_key(held.name, passphrase)
    ring = KeyRing()
    try:
        for item in answer.get("keys", []):
            ring.add(unwrap_key(item["wrapped"], private, avatar_id, str(item["kid"])))
        grant = package.with_name(package.name + ".grant")
        if len(ring):
            write_grant(grant, ring, passphrase=passphrase, avatar_id=avatar_id, overwrite=True)
        return {"grant": str(grant) if len(ring) else None, "kids": ring.kids(), "licence": answer.get("licence"),
                "expiresAt": answer.get("expiresAt"), "refused": answer.get("refused", [])}
    finally:
        ring.wipe()
