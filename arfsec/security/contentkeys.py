"""Content keys, key ids, HPKE key wrapping and grant files (ARF.md section 5).

A protected data item is encrypted under a **content key**: 32 random bytes per protection
configuration, named by its **kid**, 16 random bytes written as lower-case hex. The kid is
public (it is in `arf.json`); the key never is. Keys travel in three ways:

- **wrappedKeys** (offline): the content key sealed with HPKE base mode (RFC 9180:
  DHKEM(X25519, HKDF-SHA256), HKDF-SHA256, AES-256-GCM, the suite `authfeatures` uses) to
  each listed recipient's X25519 key, with `info = "arfsec/cek/v1" 0x00 avatarId 0x00 kid-hex`
  and an empty aad. The `info` binds the wrap to this avatar and this kid, so a wrapped key
  copied into another configuration or another avatar does not open. `recipient` is the key
  id of ARF.md section 6 (`PublicKey.keyid`). Base mode says nothing about who sealed: the
  package signature, which covers `arf.json`, does.
- **keyUri** (online): the registry's licence endpoint (a later issue) releases keys after a
  policy check, for the kids an entitlement lists; the response lands in a `KeyRing`.
- **grant files** (at rest): the keys a user holds, encrypted under a passphrase exactly as
  the keystore encrypts private keys (see `write_grant`).

A `KeyRing` is what a consumer holds: kid -> key. Lookups scan every entry with
`hmac.compare_digest`, so the time taken does not depend on which kid matched; a missing key
is `NotLicensed(kid=...)`, a wrong or tampered one is the single `DecryptionError` of the
decryption step. Nothing here logs, prints or puts a key in an error message or `repr`.

Example:

    key = ContentKey.generate()
    wrapped = wrap_key(key, verifier.public_key, avatar_id)
    ring = KeyRing([unwrap_key(wrapped, verifier, avatar_id, key.kid)])
    write_grant("my.grant", ring, passphrase=b"correct horse", avatar_id=avatar_id)
    assert read_grant("my.grant", b"correct horse").get(key.kid) is not None
"""

from __future__ import annotations

import datetime as dt
import hmac
import os
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives import hpke

from arfsec._internal import strictjson
from arfsec._internal.atomic import atomic_write
from arfsec.errors import ArfError, BadPassphrase, DecryptionError, KeystoreError, NotLicensed, UsageError
from arfsec.limits import DEFAULT_LIMITS
from arfsec.security.keys import PrivateKey, PublicKey, b64url_decode, b64url_encode
from arfsec.security.keystore import DEFAULT_SCRYPT_N, read_record
from arfsec.security.sealed import check_private_mode, check_scrypt_n, open_sealed, seal, zero

if TYPE_CHECKING:
    from arfsec.model import DataItem, Document, ProtectionConfiguration
    from arfsec.package import Package

__all__ = [
    "CEK_INFO_LABEL",
    "GRANT_TYPE",
    "KEY_SIZE",
    "KID_SIZE",
    "ContentKey",
    "GrantInfo",
    "KeyRing",
    "NotLicensed",
    "cek_info",
    "check_kid",
    "find_wrapped",
    "grant_info",
    "read_grant",
    "unwrap_configuration",
    "unwrap_key",
    "wrap_key",
    "write_grant",
]

KEY_SIZE = 32
KID_SIZE = 16
CEK_INFO_LABEL = b"arfsec/cek/v1"
GRANT_TYPE = "arfsec/grant/v1"
_SUITE = hpke.Suite(hpke.KEM.X25519, hpke.KDF.HKDF_SHA256, hpke.AEAD.AES_256_GCM)
_ENC_SIZE = 32  # X25519 encapsulated key
_WRAPPED_CT_SIZE = KEY_SIZE + 16  # the content key plus the AES-256-GCM tag
_KID = re.compile(r"[0-9a-f]{32}")
# Same caps as the keystore: a planted file cannot ask for gigabytes of scrypt memory.
_MAX_GRANT_FILE = DEFAULT_LIMITS.max_grant_file
_MAX_GRANT_KEYS = DEFAULT_LIMITS.max_grant_keys


def check_kid(kid: object, *, what: str = "kid") -> str:
    """A kid as ARF.md section 5 writes it (32 lower-case hex digits), or `ValueError`."""
    if not isinstance(kid, str) or not _KID.fullmatch(kid):
        raise ValueError(f"{what} must be 16 bytes in lower-case hex")
    return kid


class ContentKey:
    """One content key and its kid. The key bytes are never part of `repr` or `str`.

    Held in a `bytearray` so `wipe()` can overwrite it (best effort: copies inside OpenSSL
    or made by callers are out of reach).
    """

    __slots__ = ("_key", "kid")

    def __init__(self, kid: str, key: bytes | bytearray) -> None:
        self.kid = check_kid(kid)
        if len(key) != KEY_SIZE:
            raise ValueError(f"a content key is {KEY_SIZE} bytes, not {len(key)}")
        self._key = bytearray(key)

    @classmethod
    def generate(cls) -> ContentKey:
        """A fresh key and kid from the operating system's CSPRNG."""
        return cls(os.urandom(KID_SIZE).hex(), os.urandom(KEY_SIZE))

    @property
    def kid_bytes(self) -> bytes:
        return bytes.fromhex(self.kid)

    def secret(self) -> bytes:
        """The raw key, for the AEAD and for wrapping. Handle with care; never log it."""
        if not any(self._key):
            raise ValueError(f"content key {self.kid} was wiped")
        return bytes(self._key)

    def same_as(self, other: ContentKey) -> bool:
        """Same kid and same key, compared in constant time."""
        return hmac.compare_digest(self.kid, other.kid) & hmac.compare_digest(self._key, other._key)

    def wipe(self) -> None:
        self._key[:] = bytes(len(self._key))

    def __repr__(self) -> str:
        return f"ContentKey(kid={self.kid})"


def cek_info(avatar_id: str, kid: str) -> bytes:
    """The HPKE `info` of ARF.md section 5: `"arfsec/cek/v1" 0x00 avatarId 0x00 kid-hex`."""
    if "\x00" in avatar_id:
        raise ValueError("avatar id must not contain NUL (it is NUL-separated in the HPKE info)")
    return CEK_INFO_LABEL + b"\x00" + avatar_id.encode("utf-8") + b"\x00" + check_kid(kid).encode("ascii")


# --- wrapping to recipients ----------------------------------------------------------------


def wrap_key(key: ContentKey, recipient: PublicKey, avatar_id: str) -> dict[str, str]:
    """A `wrappedKeys[]` member sealing `key` to `recipient` (an X25519 public key).

    Every call uses a fresh ephemeral key, so wrapping one key twice gives unrelated blobs.
    """
    if recipient.type != "x25519":
        raise UsageError(f"content keys are wrapped to X25519 keys, not {recipient.type} "
                         f"(key {recipient.keyid[:16]}...)")
    sealed = _SUITE.encrypt(key.secret(), cast(Any, recipient.crypto), info=cek_info(avatar_id, key.kid))
    return {"recipient": recipient.keyid, "enc": b64url_encode(sealed[:_ENC_SIZE]),
            "ct": b64url_encode(sealed[_ENC_SIZE:])}


def unwrap_key(wrapped: Any, private_key: PrivateKey, avatar_id: str, kid: str) -> ContentKey:
    """Open one `wrappedKeys[]` member (a mapping or the model) with the recipient's key.

    Raises:
        UsageError: `private_key` is not an X25519 key.
        DecryptionError: anything else (wrong key, another avatar's or kid's wrap, altered
            or truncated blob): one error for every cause, so it is no oracle.
    """
    if private_key.type != "x25519":
        raise UsageError(f"content keys are unwrapped with an X25519 key, not {private_key.type}")
    w = wrapped if isinstance(wrapped, Mapping) else wrapped.model_dump()
    failure = DecryptionError(f"cannot unwrap the content key for kid {kid}: wrong key, another avatar's or "
                              "kid's wrap, or an altered blob", kid=kid)
    try:
        enc = b64url_decode(w.get("enc", ""), what="enc")
        ct = b64url_decode(w.get("ct", ""), what="ct")
    except ValueError:
        raise failure from None
    if len(enc) != _ENC_SIZE or len(ct) != _WRAPPED_CT_SIZE:
        raise failure
    try:
        plain = _SUITE.decrypt(enc + ct, cast(Any, private_key.crypto), info=cek_info(avatar_id, kid))
    except (InvalidTag, ValueError):
        raise failure from None
    if len(plain) != KEY_SIZE:
        raise failure
    return ContentKey(kid, plain)


def find_wrapped(config: ProtectionConfiguration, keyid: str) -> Any | None:
    """The configuration's wrapped key for recipient `keyid`, compared in constant time.

    Every member is compared (no early exit), so timing says nothing about which matched.
    """
    found = None
    for w in config.wrappedKeys or []:
        if hmac.compare_digest(str(w.recipient).encode(), keyid.encode()) and found is None:
            found = w
    return found


def unwrap_configuration(config: ProtectionConfiguration, private_key: PrivateKey, avatar_id: str) -> ContentKey:
    """The content key of one configuration, from the wrapped key addressed to `private_key`.

    Raises `NotLicensed` when no wrapped key names this recipient, `DecryptionError` when the
    one that does cannot be opened.
    """
    wrapped = find_wrapped(config, private_key.keyid)
    if wrapped is None:
        raise NotLicensed(f"protection configuration {config.id} (kid {config.kid}) wraps no key to recipient "
                          f"{private_key.keyid}", kid=config.kid)
    return unwrap_key(wrapped, private_key, avatar_id, config.kid)


# --- the key ring ----------------------------------------------------------------------------


class KeyRing:
    """The content keys a consumer holds, by kid. Deny by default: no key, no plaintext.

    `Avatar.load(pkg, keys=ring)` and `open_protected_item(pkg, item, ring)` ask the ring for
    each protected item's kid; an absent kid is `NotLicensed` naming it and the item.
    """

    __slots__ = ("_keys",)

    def __init__(self, keys: Iterable[ContentKey] = ()) -> None:
        self._keys: list[ContentKey] = []
        for k in keys:
            self.add(k)

    @classmethod
    def from_document(cls, document: Document, private_key: PrivateKey) -> KeyRing:
        """Unwrap every configuration that wraps a key to `private_key` (the offline path).

        Configurations without a wrapped key for this recipient are left out; opening their
        items later reports `NotLicensed`. A wrapped key that names this recipient but does
        not open raises `DecryptionError`: it was altered, and silence would hide that.
        """
        avatar_id = document.metadata.id
        if not isinstance(avatar_id, str):
            raise UsageError("metadata.id is not a string: protected items cannot be bound to it")
        ring = cls()
        for config in document.structure.protectionConfigurations or []:
            if find_wrapped(config, private_key.keyid) is not None:
                ring.add(unwrap_configuration(config, private_key, avatar_id))
        return ring

    def add(self, key: ContentKey) -> None:
        """Hold `key`. The same kid with a different key is refused (one kid, one key)."""
        existing = self.get(key.kid)
        if existing is None:
            self._keys.append(key)
        elif not existing.same_as(key):
            raise UsageError(f"two different keys for kid {key.kid}: one of them is wrong")

    def update(self, other: KeyRing) -> None:
        for k in other:
            self.add(k)

    def get(self, kid: str) -> ContentKey | None:
        """The key for `kid`, scanning every entry in constant time per entry."""
        found = None
        want = kid.encode() if isinstance(kid, str) else b""
        for k in self._keys:
            if hmac.compare_digest(k.kid.encode(), want) and found is None:
                found = k
        return found

    def require(self, kid: str, *, item: int | None = None, uri: str | None = None) -> ContentKey:
        """The key for `kid`, or `NotLicensed` naming the kid (and the item, when given)."""
        key = self.get(kid)
        if key is None:
            what = f"data item {item} ({uri})" if item is not None else (uri or "the item")
            raise NotLicensed(f"{what} is protected under kid {kid}, and no key for it is held",
                              kid=kid, item=item, uri=uri)
        return key

    def open_item(self, pkg: Package, item: DataItem) -> bytearray:
        """The decrypted bytes of a protected item, in a new buffer the caller owns (the
        `itemkeys.ItemKeys` hook `Avatar.load(keys=...)` calls)."""
        # Deferred: the decrypt path needs the document model, which key handling does not.
        # `protected_read` never imports this module (itemkeys is the seam), so no cycle.
        from arfsec.security.protected_read import open_protected_item

        buf = open_protected_item(pkg, item, self)
        assert isinstance(buf, bytearray)  # no `out` given: a new buffer
        return buf

    def kids(self) -> list[str]:
        return sorted(k.kid for k in self._keys)

    def wipe(self) -> None:
        """Overwrite every key this ring holds and forget them."""
        for k in self._keys:
            k.wipe()
        self._keys.clear()

    def __contains__(self, kid: object) -> bool:
        return isinstance(kid, str) and self.get(kid) is not None

    def __iter__(self) -> Iterator[ContentKey]:
        return iter(list(self._keys))

    def __len__(self) -> int:
        return len(self._keys)

    def __repr__(self) -> str:
        return f"KeyRing({len(self._keys)} keys)"


# --- grant files -----------------------------------------------------------------------------
#
# A grant file is JSON, mode 0600, written atomically:
#
#   {"_type": "arfsec/grant/v1", "avatarId": str | null, "kids": [kid-hex, ...sorted],
#    "created": "YYYY-MM-DDTHH:MM:SSZ",
#    "kdf": {"alg": "scrypt", "n", "r", "p", "salt": b64url}, "aead": "AES-256-GCM",
#    "nonce": b64url(12), "ct": b64url}
#
# `ct` is AES-256-GCM, under scrypt(passphrase), of the canonical JSON
# `{"keys": [{"kty": "oct", "kid": kid-hex, "k": b64url(key)}, ...]}` (a JWK set, the shape of a
# ClearKey licence), with aad = "arfsec/grant/v1" 0x00 avatarId 0x00 kids joined by "," 0x00
# created. The clear members let `grant_info` list the kids without a passphrase; the aad
# binds them, and the decrypted kids must equal them, so editing them is detected.


@dataclass(frozen=True)
class GrantInfo:
    """What a grant file shows without its passphrase."""

    path: Path
    avatar_id: str | None
    kids: list[str]
    created: str

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "avatarId": self.avatar_id, "kids": self.kids, "created": self.created}


def _grant_aad(avatar_id: str | None, kids: list[str], created: str) -> bytes:
    return b"\x00".join((GRANT_TYPE.encode(), (avatar_id or "").encode("utf-8"), ",".join(kids).encode(),
                         created.encode()))


def write_grant(
    path: str | os.PathLike[str],
    keyring: KeyRing,
    *,
    passphrase: bytes,
    avatar_id: str | None = None,
    overwrite: bool = False,
    scrypt_n: int = DEFAULT_SCRYPT_N,
    now: dt.datetime | None = None,
) -> GrantInfo:
    """Write the keys of `keyring` to an encrypted grant file (mode 0600, atomic).

    Raises:
        KeystoreError: empty passphrase, or an empty key ring.
        UsageError: the file exists and `overwrite` is False (a grant is not silently replaced:
            the keys it held could be lost).
    """
    target = Path(path)
    if not passphrase:
        raise KeystoreError("empty passphrase: grant files are always encrypted at rest")
    if not len(keyring):
        raise KeystoreError("no keys to put in the grant")
    if len(keyring) > _MAX_GRANT_KEYS:
        raise KeystoreError(f"at most {_MAX_GRANT_KEYS} keys per grant file")
    if not target.absolute().parent.is_dir():
        raise UsageError(f"cannot write {target}: directory {target.absolute().parent} does not exist")
    if target.exists() and not overwrite:
        raise UsageError(f"{target} exists; remove it or choose another name (a grant is never overwritten silently)")
    check_scrypt_n(scrypt_n)
    created = (now or dt.datetime.now(dt.UTC)).strftime("%Y-%m-%dT%H:%M:%SZ")
    keys = sorted(keyring, key=lambda k: k.kid)
    kids = [k.kid for k in keys]
    plain = bytearray(strictjson.dumps_canonical_form(
        {"keys": [{"kty": "oct", "kid": k.kid, "k": b64url_encode(k.secret())} for k in keys]}))
    try:
        sealed = seal(plain, passphrase, _grant_aad(avatar_id, kids, created), scrypt_n=scrypt_n)
    finally:
        zero(plain)
    record = {"_type": GRANT_TYPE, "avatarId": avatar_id, "kids": kids, "created": created, **sealed}
    with atomic_write(target, mode=0o600) as f:
        f.write(strictjson.dumps_canonical_form(record))
    return GrantInfo(target, avatar_id, kids, created)


def _load_grant(path: Path) -> dict[str, Any]:
    return read_record(path, record_type=GRANT_TYPE, what="grant file", max_size=_MAX_GRANT_FILE,
                       missing=UsageError(f"{path} does not exist"))


def _info_of(path: Path, record: dict[str, Any]) -> GrantInfo:
    try:
        avatar_id = record["avatarId"]
        kids = record["kids"]
        created = record["created"]
        if avatar_id is not None and not isinstance(avatar_id, str):
            raise ValueError("avatarId must be a string or null")
        if not isinstance(kids, list) or not kids or len(kids) > _MAX_GRANT_KEYS:
            raise ValueError("kids must be a non-empty list")
        for kid in kids:
            check_kid(kid)
        if kids != sorted(set(kids)):
            raise ValueError("kids must be sorted and distinct")
        if not isinstance(created, str):
            raise ValueError("created must be a string")
    except (KeyError, ValueError) as e:
        raise KeystoreError(f"grant file {path} is malformed ({e})") from None
    return GrantInfo(path, avatar_id, list(kids), created)


def grant_info(path: str | os.PathLike[str]) -> GrantInfo:
    """The clear part of a grant file: avatar id, kids, creation time (no passphrase)."""
    p = Path(path)
    return _info_of(p, _load_grant(p))


def read_grant(path: str | os.PathLike[str], passphrase: bytes) -> KeyRing:
    """Unlock a grant file into a `KeyRing`.

    Raises:
        BadPassphrase: wrong passphrase, or a tampered file (the same error for both).
        KeystoreError: malformed, or readable by other users (like a private key file).
    """
    p = Path(path)
    record = _load_grant(p)
    check_private_mode(p)
    info = _info_of(p, record)
    bad = BadPassphrase(f"cannot unlock grant {p}: wrong passphrase or the grant file was altered")
    plain = open_sealed(record, passphrase, _grant_aad(info.avatar_id, info.kids, info.created),
                        what=f"grant file {p}", bad=bad)
    try:
        obj = strictjson.loads(bytes(plain))
        ring = KeyRing(ContentKey(check_kid(k["kid"]), b64url_decode(k["k"], what="k")) for k in obj["keys"])
    except (ArfError, KeyError, TypeError, ValueError):
        raise bad from None
    finally:
        zero(plain)
    if ring.kids() != info.kids:
        ring.wipe()
        raise bad
    return ring
