"""Logging in and opening a registry: what `arf login` and the other registry commands share.

`login` is the only place a TUF root enters the client, and it takes it only from the user:
a file (`root=`) or a sha256 (`root_sha256=`) that the registry's `1.root.json` must match
(constant-time). The root must then carry the registry's current metadata through python-tuf's
whole update workflow, and the token must be accepted by `whoami`, before anything is stored:
a failed login leaves the previous state as it was.

`Session` holds one registry's API client and trusted index; the token is unsealed only when
a command needs it (`authenticated()`), so `arf pull` of a public package never asks for the
passphrase.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urljoin

from arfsec.client.credentials import Login, LoginStore, root_sha256
from arfsec.client.registry import RegistryClient
from arfsec.client.trusted_index import TrustedIndex, tuf_errors
from arfsec.client.tuf_fetcher import HttpxFetcher
from arfsec.errors import PolicyDenied, RegistryError, RepositoryRefused, TransportError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["REGISTRY_ENV", "Session", "login"]

REGISTRY_ENV = "ARFSEC_REGISTRY"


def _tuf_urls(url: str, info: dict[str, Any]) -> tuple[str, str]:
    raw = info.get("tuf")
    tuf: dict[str, Any] = raw if isinstance(raw, dict) else {}
    meta = urljoin(url, str(tuf.get("metadataUrl", "/tuf/metadata/")))
    targets = urljoin(url, str(tuf.get("targetsUrl", "/tuf/targets/")))
    for u in (meta, targets):
        if not u.startswith(("http://", "https://")):
            raise TransportError(f"the registry names TUF URL {u[:200]!r}, which is not http(s)")
    return meta.rstrip("/") + "/", targets.rstrip("/") + "/"


def login(url: str, token: str, passphrase: bytes, *, root: bytes | None = None, root_sha256_hex: str | None = None,
          home: Path | None = None, limits: Limits = DEFAULT_LIMITS) -> tuple[Login, dict[str, Any]]:
    """Check the token and the root against the registry, then store both. Returns the login
    and the `whoami` answer."""
    if (root is None) == (root_sha256_hex is None):
        raise UsageError("give exactly one of --root ROOT.json or --root-sha256 HEX (no trust on first use)")
    if root_sha256_hex is not None and not re.fullmatch(r"[0-9a-f]{64}", root_sha256_hex.lower()):
        raise UsageError("--root-sha256 must be 64 hex digits", field="root_sha256")
    store = LoginStore(home)
    with RegistryClient(url, token=token, limits=limits) as api:
        info = api.registry_info()
        who = api.whoami()
        meta, targets = _tuf_urls(api.url, info)
        fetcher = HttpxFetcher(limits=limits)
        try:
            if root is None:
                assert root_sha256_hex is not None
                with tuf_errors("1.root.json"):
                    root = fetcher.download_bytes(meta + "1.root.json", limits.tuf_max_root_bytes)
                if not hmac.compare_digest(hashlib.sha256(root).hexdigest(), root_sha256_hex.lower()):
                    raise RepositoryRefused("the registry's 1.root.json does not have the sha256 given with "
                                            "--root-sha256", reason="RootHashMismatch")
            if len(root) > limits.tuf_max_root_bytes:
                raise UsageError(f"the root file is larger than {limits.tuf_max_root_bytes} bytes", field="root")
            directory = store.path_for(api.url)
            TrustedIndex.bootstrap(directory / "tuf", root, meta, targets, limits=limits, fetcher=fetcher)
        finally:
            fetcher.close()
        user = who.get("user")
        record = Login(api.url, meta, targets, None if user is None else str(user), root_sha256(root), directory)
        store.save(record, token, passphrase)
    return record, who


@dataclass
class Session:
    """One registry: its login (if any), an API client, and the trusted index on demand."""

    login: Login
    api: RegistryClient
    store: LoginStore
    limits: Limits
    passphrase: Callable[[], bytes]
    _index: TrustedIndex | None = None
    _authed: bool = False

    @classmethod
    def open(cls, url: str | None, passphrase: Callable[[], bytes], *, home: Path | None = None,
             limits: Limits = DEFAULT_LIMITS) -> Session:
        store = LoginStore(home)
        url = url or os.environ.get(REGISTRY_ENV) or None
        record = store.load(url)
        return cls(record, RegistryClient(record.url, limits=limits), store, limits, passphrase)

    def close(self) -> None:
        self.api.close()
        if self._index is not None:
            self._index.fetcher.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def authenticated(self) -> RegistryClient:
        """The API client with the token (unsealed now, with the passphrase)."""
        if not self._authed:
            token = self.store.token(self.login, self.passphrase())
            self.api.close()
            self.api = RegistryClient(self.login.url, token=token, limits=self.limits)
            self._authed = True
            if self._index is not None:
                self._share_credentials(self._index)
        return self.api

    def _share_credentials(self, index: TrustedIndex) -> None:
        """Private packages' TUF roles need the account (tuf_fetcher, step 1): same origin only."""
        if self._authed:
            index.fetcher.credentials = (self.api.url, self.api.credential_headers(self.api.url))

    @property
    def has_token(self) -> bool:
        return (self.login.directory / "token.bin").exists()

    def read(self, call: Callable[[RegistryClient], Any]) -> Any:
        """A read without the token first; with it when the registry asks (401), or when the
        answer may depend on who asks (403, a policy refusal, or a 404 that a private package
        gives everyone who cannot see it) and a token is stored."""
        try:
            return call(self.api)
        except (RegistryError, PolicyDenied, UsageError) as e:
            if self._authed:
                raise
            status = e.status if isinstance(e, RegistryError) else (403 if isinstance(e, PolicyDenied) else 404)
            if isinstance(e, UsageError) and "signed index" not in e.message:
                raise
            if status != 401 and not (status in (403, 404) and self.has_token):
                raise
        return call(self.authenticated())

    @property
    def index(self) -> TrustedIndex:
        if self._index is None:
            self._index = TrustedIndex(self.login.tuf_dir, self.login.metadata_url, self.login.targets_url,
                                       limits=self.limits)
            self._share_credentials(self._index)
        return self._index
