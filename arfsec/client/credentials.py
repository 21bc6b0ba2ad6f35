"""Logins: one directory per registry under `$ARFSEC_HOME/registries/<host>_<port>/`.

```
login.json          the registry URL, its TUF URLs, the user, the sha256 of the root given at login
token.grant.json    a random 256-bit key, sealed by the keystore's grant code (scrypt + AES-256-GCM,
                    under the user's passphrase; arfsec.security.write_grant)
token.bin           the token, encrypted under that key with arfsec's segmented AES-GCM, bound to
                    the registry URL (a token file copied next to another registry does not open)
tuf/                python-tuf's trusted metadata (arfsec.client.trusted_index)
```

Why not a plain file like `~/.npmrc`: a token is a credential, and SECURITY.md 0 says secrets are
encrypted at rest; the passphrase comes from `$ARFSEC_PASSPHRASE`, a file or a prompt, exactly
as for signing keys. Nothing here ever logs or prints the token. `arf logout` removes the
directory's token files and trusted metadata.

The default registry is the one logged into last (`$ARFSEC_HOME/registries/default`, holding its
directory name), so `arf pull NAME` needs no URL.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from arfsec._internal import strictjson
from arfsec._internal.atomic import atomic_write
from arfsec.errors import KeystoreError, NotLoggedIn, UsageError
from arfsec.limits import DEFAULT_LIMITS
from arfsec.security.contentkeys import ContentKey, KeyRing, read_grant, write_grant
from arfsec.security.keystore import DEFAULT_SCRYPT_N, arfsec_home, read_record
from arfsec.security.protect import decrypt_bytes, encrypt_bytes

__all__ = ["Login", "LoginStore", "registry_dir_name"]

_LOGIN_TYPE = "arfsec/registry-login/v1"
_TOKEN_CONTEXT = "arfsec/registry-token/v1"  # noqa: S105 (an AEAD context label, not a secret)
_MAX_LOGIN = DEFAULT_LIMITS.registry_login_file
_MAX_TOKEN_FILE = DEFAULT_LIMITS.registry_token_file
_DIR = re.compile(r"[a-z0-9.-]{1,253}_[0-9]{1,5}")


def registry_dir_name(url: str) -> str:
    """`<host>_<port>` of a registry URL (the contract's directory name)."""
    parts = urlsplit(url)
    host = (parts.hostname or "").lower()
    port = parts.port or {"http": 80, "https": 443}.get(parts.scheme, 0)
    name = f"{host}_{port}"
    if not _DIR.fullmatch(name):
        raise UsageError(f"registry URL {url!r} has no usable host name", field="url")
    return name


@dataclass(frozen=True)
class Login:
    """What is stored about one registry (the token itself only via `LoginStore.token`)."""

    url: str
    metadata_url: str
    targets_url: str
    user: str | None
    root_sha256: str
    directory: Path

    @property
    def tuf_dir(self) -> Path:
        return self.directory / "tuf"

    def to_dict(self) -> dict[str, Any]:
        return {"registry": self.url, "user": self.user, "rootSha256": self.root_sha256,
                "metadataUrl": self.metadata_url, "targetsUrl": self.targets_url}


class LoginStore:
    def __init__(self, home: Path | None = None, *, scrypt_n: int = DEFAULT_SCRYPT_N) -> None:
        self.home = Path(home) if home is not None else arfsec_home()
        self.directory = self.home / "registries"
        self._scrypt_n = scrypt_n

    def path_for(self, url: str) -> Path:
        return self.directory / registry_dir_name(url)

    def save(self, login: Login, token: str, passphrase: bytes) -> None:
        """Seal `token` and record `login` (the TUF directory is already in place)."""
        if not token or len(token) > 8192 or any(c in token for c in "\r\n\x00"):
            raise UsageError("the token must be one line of at most 8192 characters")
        d = login.directory
        _private_dir(self.home)
        _private_dir(self.directory)
        _private_dir(d)
        key = ContentKey.generate()
        try:
            sealed = encrypt_bytes(token.encode("utf-8"), key.secret(), avatar_id=_TOKEN_CONTEXT, uri=login.url,
                                   kid=key.kid_bytes)
            write_grant(d / "token.grant.json", KeyRing([key]), passphrase=passphrase, avatar_id=_TOKEN_CONTEXT,
                        overwrite=True, scrypt_n=self._scrypt_n)
        finally:
            key.wipe()
        with atomic_write(d / "token.bin", mode=0o600) as f:
            f.write(sealed)
        record = {"_type": _LOGIN_TYPE, "created": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                  **login.to_dict()}
        with atomic_write(d / "login.json", mode=0o600) as f:
            f.write(strictjson.dumps_canonical_form(record))
        with atomic_write(self.directory / "default", mode=0o600) as f:
            f.write(d.name.encode())

    def load(self, url: str | None = None) -> Login:
        """The login for `url`, else for the default registry; `NotLoggedIn` when there is none."""
        d = self._resolve(url)
        record = read_record(d / "login.json", record_type=_LOGIN_TYPE, what="registry login", max_size=_MAX_LOGIN,
                             missing=NotLoggedIn(f"not logged in to {url or 'any registry'}: run "
                                                 "`arf login URL --token-stdin --root ROOT.json`"))
        try:
            return Login(str(record["registry"]), str(record["metadataUrl"]), str(record["targetsUrl"]),
                         None if record.get("user") is None else str(record["user"]), str(record["rootSha256"]), d)
        except KeyError as e:
            raise KeystoreError(f"{d / 'login.json'} is missing {e}") from None

    def token(self, login: Login, passphrase: bytes) -> str:
        """Unseal the token (`BadPassphrase` for a wrong passphrase or a tampered file)."""
        d = login.directory
        if not (d / "token.bin").exists():
            raise NotLoggedIn(f"no token stored for {login.url}: run `arf login {login.url} --token-stdin ...`")
        ring = read_grant(d / "token.grant.json", passphrase)
        try:
            keys = list(ring)
            if len(keys) != 1:
                raise KeystoreError(f"{d / 'token.grant.json'} must hold exactly one key")
            data = (d / "token.bin").read_bytes()[: _MAX_TOKEN_FILE + 1]
            if len(data) > _MAX_TOKEN_FILE:
                raise KeystoreError(f"{d / 'token.bin'} is too large to be a token")
            plain = decrypt_bytes(data, keys[0].secret(), avatar_id=_TOKEN_CONTEXT, uri=login.url,
                                  kid=keys[0].kid_bytes)
        finally:
            ring.wipe()
        return plain.decode("utf-8")

    def remove(self, url: str | None = None) -> Login:
        """Forget the token and the trusted metadata of one registry."""
        login = self.load(url)
        shutil.rmtree(login.directory)
        default = self.directory / "default"
        if default.exists() and default.read_text(encoding="utf-8", errors="replace").strip() == login.directory.name:
            default.unlink()
        return login

    def _resolve(self, url: str | None) -> Path:
        if url is not None:
            return self.path_for(url)
        default = self.directory / "default"
        try:
            name = default.read_text(encoding="utf-8")[:300].strip()
        except FileNotFoundError:
            raise NotLoggedIn("not logged in to any registry: run `arf login URL --token-stdin --root ROOT.json`",
                              ) from None
        if not _DIR.fullmatch(name):
            raise KeystoreError(f"{default} does not name a registry directory")
        return self.directory / name


def root_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _private_dir(d: Path) -> None:
    if not d.exists():
        d.mkdir(mode=0o700, parents=True, exist_ok=True)
        d.chmod(0o700)
