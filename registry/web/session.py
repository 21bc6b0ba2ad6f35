"""Browser sessions: an API token exchanged for a session cookie, and CSRF tokens for forms.

The session cookie (`arf_session`) holds the token sealed with AES-256-GCM under a key of the
registry's own (`DATA/keys/web-session.key`, 0600, made on first use; every server process
sharing `DATA` shares it). Every request opens it and authenticates the token again through
`Registry.authenticate`, the API's path, so a revoked token ends its sessions at once. The
cookie is `HttpOnly`, `SameSite=Lax`, `Path=/`, `Secure` when the request came over TLS, and
expires after `SESSION_SECONDS`.

CSRF: a random `arf_csrf` cookie (HttpOnly, SameSite=Strict) is set with the first page; every
form carries HMAC-SHA256(key, that cookie) and every POST is checked, in order:
1. the `Origin` header, when the browser sends one, names this host;
2. the form's `csrf` field equals HMAC(key, cookie) (constant-time comparison);
so a page of another site can neither read the token nor forge it. Logging in is a POST like
any other (login CSRF is refused too).
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import secrets
import time
from dataclasses import dataclass
from pathlib import Path

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers.aead import AESGCM
from starlette.requests import Request
from starlette.responses import Response

from registry.errors import RegistryError
from registry.service import Principal, Registry

__all__ = ["CSRF_COOKIE", "SESSION_COOKIE", "SESSION_SECONDS", "Sessions"]

SESSION_COOKIE = "arf_session"
CSRF_COOKIE = "arf_csrf"
SESSION_SECONDS = 12 * 3600
# a sealed token: Registry.authenticate refuses tokens over 512 characters, so no cookie we
# made is longer than this; a longer one is not ours and is not even decoded
_SEALED_LENGTH = 1024
_AAD = b"arfsec registry web session v1"


@dataclass(frozen=True)
class Session:
    token: str
    issued: int


class Sessions:
    """Seal and open session cookies; make and check CSRF tokens."""

    def __init__(self, key_path: Path) -> None:
        self._key = _load_or_create(key_path)
        self._aead = AESGCM(hashlib.sha256(b"seal" + self._key).digest())
        self._csrf_key = hashlib.sha256(b"csrf" + self._key).digest()

    # --- sessions ------------------------------------------------------------------------------

    def seal(self, token: str) -> str:
        nonce = secrets.token_bytes(12)
        body = json.dumps({"t": token, "iat": int(time.time())}).encode("utf-8")
        return base64.urlsafe_b64encode(nonce + self._aead.encrypt(nonce, body, _AAD)).decode("ascii").rstrip("=")

    def open(self, cookie: str | None) -> Session | None:
        if not cookie or len(cookie) > _SEALED_LENGTH:
            return None
        try:
            raw = base64.urlsafe_b64decode(cookie + "=" * (-len(cookie) % 4))
            body = json.loads(self._aead.decrypt(raw[:12], raw[12:], _AAD))
        except (ValueError, InvalidTag):
            return None
        if not isinstance(body, dict) or not isinstance(body.get("t"), str) or not isinstance(body.get("iat"), int):
            return None
        if not 0 <= time.time() - body["iat"] <= SESSION_SECONDS:
            return None
        return Session(body["t"], body["iat"])

    def viewer(self, registry: Registry, request: Request) -> Principal | None:
        """The logged-in account, authenticated again now; None for an anonymous viewer."""
        session = self.open(request.cookies.get(SESSION_COOKIE))
        if session is None:
            return None
        try:
            return registry.authenticate(session.token)
        except RegistryError:
            return None  # revoked since: the session is over

    def token_of(self, request: Request) -> str | None:
        session = self.open(request.cookies.get(SESSION_COOKIE))
        return session.token if session is not None else None

    # --- CSRF ----------------------------------------------------------------------------------

    def csrf_seed(self, request: Request) -> tuple[str, bool]:
        """(the request's CSRF cookie, whether it is new and must be set)."""
        seed = request.cookies.get(CSRF_COOKIE, "")
        if 20 <= len(seed) <= 64 and seed.isascii() and seed.replace("-", "").replace("_", "").isalnum():
            return seed, False
        return secrets.token_urlsafe(24), True

    def csrf_token(self, seed: str) -> str:
        return hmac.new(self._csrf_key, seed.encode("ascii"), hashlib.sha256).hexdigest()

    def check_csrf(self, request: Request, form_token: str | None) -> None:
        origin = request.headers.get("origin")
        host = request.headers.get("host", "")
        if origin is not None and origin.split("://", 1)[-1] != host:
            raise RegistryError("DENIED", "the form was sent from another site", field="Origin")
        seed = request.cookies.get(CSRF_COOKIE)
        if not seed or not form_token or not hmac.compare_digest(self.csrf_token(seed[:64]), form_token[:128]):
            raise RegistryError("DENIED", "the form's CSRF token is missing or wrong; reload the page", field="csrf")

    # --- cookies -------------------------------------------------------------------------------

    @staticmethod
    def set_cookie(response: Response, request: Request, name: str, value: str, *, max_age: int,
                   same_site: str = "lax") -> None:
        response.set_cookie(name, value, max_age=max_age, path="/", httponly=True, samesite=same_site,  # type: ignore[arg-type]
                            secure=request.url.scheme == "https")

    @staticmethod
    def clear_cookie(response: Response, request: Request, name: str) -> None:
        response.delete_cookie(name, path="/", httponly=True, samesite="lax", secure=request.url.scheme == "https")


def _load_or_create(path: Path) -> bytes:
    """The 32-byte key at `path`; made when absent (written in full to a temp file, then linked
    into place, which fails if another server made it first: then that one is read)."""
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(secrets.token_bytes(32))
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
        finally:
            tmp.unlink()
    data = path.read_bytes()
    if len(data) != 32:
        raise RuntimeError(f"{path} is not a 32-byte web session key")
    return data
