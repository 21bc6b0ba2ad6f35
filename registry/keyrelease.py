"""Key release: the `keyUri` endpoint of protected packages (docs/protection.md section 2;
SECURITY.md 4.2-4.3, the EME Clear Key / CENC licence-server model).

A publisher wraps the content keys to this registry's X25519 key-release key (`arf protect
--registry`, whose configurations then name this endpoint as `keyUri`). A request names a
version, the key ids wanted and the requester's X25519 key; the answer re-wraps each entitled
key to that key. In this order:
1. **the recipient** is an X25519 key registered to the requesting account and not revoked
   (`arf keys register`); anything else is 403 `DENIED`: keys are never released to a key the
   registry does not know belongs to the account;
2. **the version** is one the account can see (a private package it cannot see is 404, as
   everywhere);
3. **the policy**: `get-key` for this account on this version (`access.decide_read`, which also
   refuses protected content without a live licence); a refusal is 403 naming the rule, audited;
4. **the licence**: a live download licence for the version is required (rule
   `licence-required`; the owner, maintainers and the allow list are exempt, as for
   downloads, and get `licence: null`); the release is bound to it: the answer carries its id and expiry,
   which the client keeps in its grant file, and an expired or revoked licence stops the next
   release at once;
5. **per key id** (SECURITY.md 10 B13, partial entitlement): a kid that names no protection
   configuration of the stored document, or one whose keys are not wrapped to this registry,
   is listed under `refused` with its reason and released to nobody; the others are unwrapped
   with the key-release key and HPKE-wrapped to the recipient (`arfsec.security.wrap_key`,
   bound to the avatar id and kid), never sent in clear. Each released kid is one audit line
   (`key.release`, with the licence id).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa

from arfsec import ArfError, Package
from arfsec.security import load_public_key, unwrap_configuration, wrap_key
from registry import access as acc
from registry import audit, db
from registry.accounts import Principal
from registry.errors import RegistryError

if TYPE_CHECKING:
    from registry.service import Registry

__all__ = ["ENDPOINT", "release_keys"]

ENDPOINT = "/api/v1/key-release"
MAX_KIDS = 64
_KEYID = re.compile(r"[0-9a-f]{64}")


def release_keys(registry: Registry, who: Principal, owner: str, name: str, version: str, kids: list[str],
                 recipient: str) -> dict[str, Any]:
    """Steps 1-5 of the module docstring."""
    if not kids or len(kids) > MAX_KIDS or len(set(kids)) != len(kids):
        raise RegistryError("MANIFEST_INVALID", f"ask for 1 to {MAX_KIDS} distinct key ids", field="kids")
    k = db.signing_keys
    with registry.db.read() as conn:
        row = conn.execute(sa.select(k.c.public_key_pem, k.c.account_id, k.c.revoked)
                           .where(k.c.keyid == recipient)).first() if _KEYID.fullmatch(recipient) else None
    key = load_public_key(str(row.public_key_pem).encode("ascii")) if row is not None else None
    if row is None or int(row.account_id) != who.account_id or row.revoked or key is None or key.type != "x25519":
        audit.append_alone(registry.db, "access.denied", actor=who.user, package=f"{owner}/{name}", version=version,
                           rule="recipient-not-registered", request="get-key")
        raise RegistryError("DENIED", "keys are released only to an X25519 key registered to your account and not "
                            "revoked (arf keys register NAME)", recipient=recipient[:64])
    vrow = registry._readable_version(who, owner, name, version, "get-key", "key-release")
    full = f"{owner}/{name}"
    with registry.db.read() as conn:
        licence = acc.live_licence(conn, who.account_id, int(vrow.id))
        expires = None
        if licence is not None:
            expires = conn.execute(sa.select(db.licences.c.expires_at).where(db.licences.c.id == licence)).scalar()
    with registry.db.read() as conn:
        access = acc.load_access(conn, owner, name)
    exempt = access is not None and (access.is_manager(who) or who.user in access.allowed)
    if licence is None and not exempt:
        audit.append_alone(registry.db, "access.denied", actor=who.user, package=full, version=version,
                           digest=vrow.sha256, rule="licence-required", request="get-key")
        raise RegistryError("DENIED", "get-key denied by rule 'licence-required': content keys are released only "
                            "against a live download licence for this version (arf licence take)",
                            rule="licence-required", reason="no live download licence for this version",
                            action="get-key")
    keyrelease = registry.keys.ensure_keyrelease(registry.settings.keys_dir)
    document = _document(registry, str(vrow.sha256))
    avatar_id = str(document.metadata.id)
    configs = {c.kid: c for c in (document.structure.protectionConfigurations or [])}
    released: list[dict[str, Any]] = []
    refused: list[dict[str, str]] = []
    for kid in kids:
        config = configs.get(kid)
        if config is None:
            refused.append({"kid": kid[:64], "rule": "unknown-kid", "reason": "no protection configuration has "
                            "this key id"})
            continue
        try:
            content = unwrap_configuration(config, keyrelease, avatar_id)
        except ArfError:
            refused.append({"kid": kid, "rule": "not-deposited", "reason": "this key is not wrapped to the "
                            "registry's key-release key"})
            continue
        try:
            released.append({"kid": kid, "wrapped": wrap_key(content, key, avatar_id)})
        finally:
            content.wipe()
    with registry.db.write() as conn:
        for item in released:
            audit.append(conn, "key.release", actor=who.user, package=full, version=version, digest=vrow.sha256,
                         kid=item["kid"], licence=licence, recipient=recipient)
    return {"name": full, "version": version, "licence": licence, "expiresAt": expires, "recipient": recipient,
            "avatarId": avatar_id, "keys": released, "refused": refused}


def _document(registry: Registry, sha: str) -> Any:
    f = registry.blobs.open(sha)
    try:
        with Package.open(f, limits=registry.limits) as pkg:
            return pkg.document
    finally:
        f.close()
