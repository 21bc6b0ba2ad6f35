"""Sealed records: secrets at rest under a passphrase (key files and grant files share it).

A sealed record is a JSON object whose secret part is `ct`, AES-256-GCM under a key derived
from the passphrase with scrypt; the clear members it is bound to go in the associated data,
so none can be swapped. The members this module reads and writes:

    "kdf": {"alg": "scrypt", "n", "r", "p", "salt"}, "aead": "AES-256-GCM", "nonce", "ct"

Opening checks, in order: the file is not readable by others (`check_private_mode`); the
algorithms are the ones above; the scrypt parameters are within `Limits` (a planted file
cannot ask for gigabytes); then the tag. A wrong passphrase and a tampered record raise the
same `BadPassphrase` the caller gives.

`cryptography` is imported by `seal` and `open_sealed`, not here: reading a key file's public
half (`arf keys list`) needs none of it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

from arfsec.errors import BadPassphrase, KeystoreError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.keys import b64url_decode, b64url_encode

__all__ = ["check_private_mode", "check_scrypt_n", "open_sealed", "seal", "zero"]


def zero(buf: bytearray) -> None:
    """Overwrite a secret we own (best effort: copies made by libraries are out of reach)."""
    buf[:] = bytes(len(buf))


def check_scrypt_n(n: int, limits: Limits = DEFAULT_LIMITS) -> None:
    if not 2 <= n <= limits.max_scrypt_n or n & (n - 1):
        raise ValueError(f"scrypt_n must be a power of two in 2..{limits.max_scrypt_n}")


def check_private_mode(path: Path) -> None:
    """Refuse a sealed file that group or others can read (as ssh refuses a private key)."""
    mode = path.stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeystoreError(f"{path} is readable by other users (mode {stat.S_IMODE(mode):o}); run chmod 600 on it")


def seal(plain: bytes | bytearray, passphrase: bytes, aad: bytes, *, scrypt_n: int) -> dict[str, Any]:
    """The sealed members of a record holding `plain`, bound to `aad`."""
    from cryptography.hazmat.primitives.ciphers.aead import AESGCM
    from cryptography.hazmat.primitives.kdf.scrypt import Scrypt

    salt, nonce = os.urandom(16), os.urandom(12)
    n, r, p = scrypt_n, 8, 1
    kek = bytearray(Scrypt(salt=salt, length=32, n=n, r=r, p=p).derive(passphrase))
    try:
        ct = AESGCM(bytes(kek)).encrypt(nonce, bytes(plain), aad)
    finally:
        zero(kek)
    return {"kdf": {"alg": "scrypt", "n": n, "r": r, "p": p, "salt": b64url_encode(salt)},
            "aead": "AES-256-GCM", "nonce": b64url_encode(nonce), "ct": b64url_encode(ct)}


def open_sealed(record: dict[str, Any], passphrase: bytes, aad: bytes, *, what: str, bad: BadPassphrase,
                limits: Limits = DEFAULT_LIMITS) -> bytearray:
    """The plaintext of a sealed record (the caller zeroes it), or `bad`.

    Raises `KeystoreError` naming `what` for a malformed record or out-of-range parameters.
    """
    from cryptography.exceptions import InvalidTag
    from cryptography.hazmat.primitives.ciphers.aead import AESGCM
    from cryptography.hazmat.primitives.kdf.scrypt import Scrypt

    try:
        kdf = record["kdf"]
        n, r, p = int(kdf["n"]), int(kdf["r"]), int(kdf["p"])
        if kdf["alg"] != "scrypt" or record["aead"] != "AES-256-GCM":
            raise ValueError("unsupported algorithm")
        if not (2 <= n <= limits.max_scrypt_n and n & (n - 1) == 0 and 1 <= r <= limits.max_scrypt_r
                and 1 <= p <= limits.max_scrypt_p):
            raise ValueError("scrypt parameters out of range")
        salt = b64url_decode(kdf["salt"], what="salt")
        nonce = b64url_decode(record["nonce"], what="nonce")
        ct = b64url_decode(record["ct"], what="ct")
    except (KeyError, TypeError, ValueError) as e:
        raise KeystoreError(f"{what} is malformed ({e})") from None
    kek = bytearray(Scrypt(salt=salt, length=32, n=n, r=r, p=p).derive(passphrase))
    try:
        return bytearray(AESGCM(bytes(kek)).decrypt(nonce, ct, aad))
    except (InvalidTag, ValueError):
        raise bad from None
    finally:
        zero(kek)
