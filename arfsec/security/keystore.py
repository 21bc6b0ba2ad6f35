"""The local keystore: named keys under `$ARFSEC_HOME/keys` (default `~/.arfsec/keys`).

Each key is one JSON file, `NAME.key.json`, mode 0600 in a 0700 directory, written atomically
(temp file, fsync, rename). The public key is stored in clear, so `list` and `export` need no
passphrase; the 32 private bytes are sealed with AES-256-GCM under a key derived from the
passphrase with scrypt (N=2**15, r=8, p=1: about 0.1 s and 32 MiB per unlock, which is what
makes an offline guess expensive). The associated data binds the key type and key id, and an
unlocked key must reproduce the stored public key, so a file whose public half was swapped
is refused. A wrong passphrase and a tampered file give the same `BadPassphrase`.

Passphrases come from a prompt, `ARFSEC_PASSPHRASE`, or a file, never from a command-line
argument (visible in `ps` and shell history); see `passphrase_from_sources`.

Example:

    store = Keystore()                       # honours ARFSEC_HOME
    store.generate("alice", "ed25519", passphrase=b"correct horse")
    key = store.private_key("alice", b"correct horse")
    print(store.public_key("alice").keyid)
"""

from __future__ import annotations

import datetime as dt
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from arfsec._internal import strictjson
from arfsec._internal.atomic import atomic_write
from arfsec.errors import (
    ArfError,
    BadPassphrase,
    KeyExists,
    KeyNotFound,
    KeystoreError,
    LimitExceeded,
    UsageError,
    WeakPassphrase,
)
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.keys import KEY_TYPES, KeyType, PrivateKey, PublicKey, b64url_decode, b64url_encode
from arfsec.security.sealed import check_private_mode, check_scrypt_n, open_sealed, seal, zero

__all__ = ["MIN_PASSPHRASE_LENGTH", "PASSPHRASE_ENV", "KeyInfo", "Keystore", "arfsec_home", "check_new_passphrase",
           "passphrase_from_sources"]

HOME_ENV = "ARFSEC_HOME"
PASSPHRASE_ENV = "ARFSEC_PASSPHRASE"  # noqa: S105 (the variable's name, not a secret)
_TYPE = "arfsec/key/v1"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
_SUFFIX = ".key.json"
# scrypt cost. The default follows the `cryptography` docs' interactive-login guidance; the
# caps (Limits.max_scrypt_*) stop a planted key file from asking for gigabytes on unlock.
DEFAULT_SCRYPT_N = 2**15
_MAX_KEY_FILE = DEFAULT_LIMITS.max_key_file
# NIST SP 800-63B section 5.1.1.2 asks at least 8 characters of a memorized secret.
MIN_PASSPHRASE_LENGTH = 8


def arfsec_home(environ: Mapping[str, str] | None = None) -> Path:
    """`$ARFSEC_HOME`, else `~/.arfsec`: the keystore, trust store and key pins live here."""
    env = os.environ if environ is None else environ
    value = env.get(HOME_ENV)
    return Path(value).expanduser() if value else Path.home() / ".arfsec"


def check_new_passphrase(passphrase: bytes) -> None:
    """Refuse a new passphrase shorter than `MIN_PASSPHRASE_LENGTH` characters."""
    try:
        length = len(passphrase.decode("utf-8"))
    except UnicodeDecodeError:
        length = len(passphrase)
    if length < MIN_PASSPHRASE_LENGTH:
        raise WeakPassphrase(f"the passphrase has {length} characters; use at least {MIN_PASSPHRASE_LENGTH} "
                             "(a few words are easier to type and to remember)")


def passphrase_from_sources(
    file: Path | None = None, environ: Mapping[str, str] | None = None, *, limits: Limits = DEFAULT_LIMITS
) -> bytes | None:
    """The passphrase from `file` (one trailing newline stripped), else `$ARFSEC_PASSPHRASE`.

    Returns None when neither is given, so the caller can prompt. An empty passphrase is
    refused: it would leave the key readable by anyone who copies the file. A file over
    `limits.max_passphrase_file` is refused, never truncated (a truncated secret would unlock
    nothing, or worse, be stored as the new passphrase).
    """
    env = os.environ if environ is None else environ
    value: bytes | None = None
    if file is not None:
        try:
            with file.open("rb") as f:
                data = f.read(limits.max_passphrase_file + 1)
        except OSError as e:
            raise KeystoreError(f"cannot read passphrase file {file}: {e.strerror}") from None
        if len(data) > limits.max_passphrase_file:
            raise LimitExceeded("max_passphrase_file", len(data), limits.max_passphrase_file, where=str(file))
        value = data[:-1] if data.endswith(b"\n") else data
        value = value[:-1] if value.endswith(b"\r") else value
    elif env.get(PASSPHRASE_ENV) is not None:
        value = env[PASSPHRASE_ENV].encode("utf-8")
    if value is not None and not value:
        raise KeystoreError("empty passphrase: private keys are always encrypted at rest")
    return value


@dataclass(frozen=True)
class KeyInfo:
    """What the keystore shows about a key without unlocking it."""

    name: str
    type: KeyType
    keyid: str
    created: str
    public_key: PublicKey

    def to_dict(self) -> dict[str, str]:
        return {"name": self.name, "type": self.type, "keyid": self.keyid, "created": self.created}


class Keystore:
    """Named keys in one directory. Not a trust store: holding a key does not make it trusted.

    Args:
        home: the arfsec home; default `arfsec_home()`. Keys live in `home/keys`.
        scrypt_n: scrypt cost for newly written keys (tests lower it; files record their own).
    """

    def __init__(self, home: Path | None = None, *, scrypt_n: int = DEFAULT_SCRYPT_N) -> None:
        self.home = Path(home) if home is not None else arfsec_home()
        self.directory = self.home / "keys"
        check_scrypt_n(scrypt_n)
        self._scrypt_n = scrypt_n

    # --- writing -------------------------------------------------------------------------

    def generate(self, name: str, key_type: str = "ed25519", *, passphrase: bytes,
                 now: dt.datetime | None = None) -> KeyInfo:
        """Create a random key named `name`. Raises `KeyExists`, `KeystoreError`."""
        if key_type not in KEY_TYPES:
            raise UsageError(f"unknown key type {key_type!r} (use one of {', '.join(KEY_TYPES)})")
        return self.add(name, PrivateKey.generate(key_type), passphrase=passphrase, now=now)

    def add(self, name: str, key: PrivateKey, *, passphrase: bytes, now: dt.datetime | None = None) -> KeyInfo:
        """Store an existing private key under `name`, encrypted under `passphrase`.

        Raises `KeyExists`, `WeakPassphrase` (shorter than `MIN_PASSPHRASE_LENGTH`).
        """
        path = self._path(name)
        if not passphrase:
            raise KeystoreError("empty passphrase: private keys are always encrypted at rest")
        check_new_passphrase(passphrase)
        if path.exists():
            raise KeyExists(f"a key named {name!r} already exists in {self.directory}")
        created = (now or dt.datetime.now(dt.UTC)).strftime("%Y-%m-%dT%H:%M:%SZ")
        return self._write(path, name, key, passphrase, created)

    def delete(self, name: str) -> KeyInfo:
        """Remove a key's file (it cannot be undone: export the public key first if it signed anything)."""
        info = self.info(name)
        self._path(name).unlink()
        return info

    def change_passphrase(self, name: str, old: bytes, new: bytes) -> KeyInfo:
        """Re-encrypt a key under a new passphrase, atomically (the old file stays until the new
        one is complete). Raises `BadPassphrase` for a wrong `old`, `WeakPassphrase` for `new`."""
        check_new_passphrase(new)
        key = self.private_key(name, old)
        return self._write(self._path(name), name, key, new, self.info(name).created)

    def _write(self, path: Path, name: str, key: PrivateKey, passphrase: bytes, created: str) -> KeyInfo:
        pub = key.public_key
        secret = bytearray(key.private_bytes_raw())
        try:
            sealed = seal(secret, passphrase, _aad(pub), scrypt_n=self._scrypt_n)
        finally:
            zero(secret)
        record = {
            "_type": _TYPE, "name": name, "type": pub.type, "keyid": pub.keyid,
            "public": b64url_encode(pub.raw), "created": created, **sealed,
        }
        self._ensure_directory()
        with atomic_write(path, mode=0o600) as f:
            f.write(strictjson.dumps_canonical_form(record))
        return KeyInfo(name, pub.type, pub.keyid, created, pub)

    # --- reading -------------------------------------------------------------------------

    def list(self) -> list[KeyInfo]:
        """Every key, sorted by name; unreadable files are reported, not skipped silently."""
        if not self.directory.is_dir():
            return []
        out = []
        for path in sorted(self.directory.glob(f"*{_SUFFIX}")):
            out.append(self.info(path.name[: -len(_SUFFIX)]))
        return out

    def exists(self, name: str) -> bool:
        return self._path(name).exists()

    def info(self, name: str) -> KeyInfo:
        record = self._load(name)
        return _key_info(name, record)

    def public_key(self, name: str) -> PublicKey:
        return self.info(name).public_key

    def private_key(self, name: str, passphrase: bytes) -> PrivateKey:
        """Unlock a key. Raises `KeyNotFound`, `BadPassphrase` (wrong or tampered), `KeystoreError`."""
        path = self._path(name)
        record = self._load(name)
        check_private_mode(path)
        info = _key_info(name, record)
        secret = open_sealed(record, passphrase, _aad(info.public_key), what=f"key file {path}",
                             bad=BadPassphrase(f"cannot unlock key {name!r}: wrong passphrase or the key file was "
                                               "altered"))
        try:
            key = PrivateKey.from_raw(info.type, bytes(secret))
        except ArfError:
            raise BadPassphrase(f"key file for {name!r} is corrupt") from None
        finally:
            zero(secret)
        if key.public_key != info.public_key:
            raise BadPassphrase(f"key file for {name!r} holds a private key that does not match its public key")
        return key

    # --- internals -----------------------------------------------------------------------

    def _path(self, name: str) -> Path:
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            raise UsageError(f"invalid key name {name!r}: use letters, digits, '.', '_' or '-' "
                                "(at most 64, starting with a letter or digit)")
        return self.directory / f"{name}{_SUFFIX}"

    def _load(self, name: str) -> dict[str, Any]:
        return read_record(self._path(name), record_type=_TYPE, what="key file", max_size=_MAX_KEY_FILE,
                           missing=KeyNotFound(f"no key named {name!r} in {self.directory}"))

    def _ensure_directory(self) -> None:
        for d in (self.home, self.directory):
            if not d.exists():
                d.mkdir(mode=0o700, parents=True, exist_ok=True)
                d.chmod(0o700)  # mkdir's mode is masked by the umask


def read_record(path: Path, *, record_type: str, what: str, max_size: int, missing: ArfError) -> dict[str, Any]:
    """A bounded, strict-JSON record file of one `_type` (key files, grant files).

    Raises `missing` when the file does not exist, `KeystoreError` when it is unreadable,
    too large, not strict JSON, or of another type.
    """
    try:
        with open(path, "rb") as f:
            data = f.read(max_size + 1)
    except FileNotFoundError:
        raise missing from None
    except OSError as e:
        raise KeystoreError(f"cannot read {path}: {e.strerror}") from None
    if len(data) > max_size:
        raise KeystoreError(f"{path} is too large to be a {what}")
    try:
        record = strictjson.loads(data)
    except ArfError as e:
        raise KeystoreError(f"{what} {path} is not valid JSON: {e}") from None
    if not isinstance(record, dict) or record.get("_type") != record_type:
        raise KeystoreError(f"{path} is not an arfsec {what}")
    return cast(dict[str, Any], record)


def _key_info(name: str, record: dict[str, Any]) -> KeyInfo:
    try:
        pub = PublicKey.from_raw(str(record["type"]), b64url_decode(record["public"], what="public"))
        created = str(record.get("created", ""))
    except (KeyError, ValueError) as e:
        raise KeystoreError(f"key file for {name!r} is malformed ({e})") from None
    except ArfError as e:
        raise KeystoreError(f"key file for {name!r} holds an unreadable public key ({e})") from None
    if record.get("keyid") != pub.keyid or record.get("name") != name:
        raise KeystoreError(f"key file for {name!r} does not match its name or key id")
    return KeyInfo(name, pub.type, pub.keyid, created, pub)


def _aad(pub: PublicKey) -> bytes:
    return b"arfsec/key/v1\x00" + pub.type.encode() + b"\x00" + pub.keyid.encode()
