"""Who is asking: the FastAPI dependencies that turn a bearer token into a `Principal`.

`Auth` needs a valid token (401 otherwise); `MaybeAuth` is anonymous without an
Authorization header and needs a valid token with one (a bad token is never read as
anonymous). Each failed authentication counts against the source address
(`registry.ratelimit`, lockout).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from registry.accounts import Principal
from registry.errors import RegistryError

__all__ = ["Auth", "MaybeAuth", "authenticate_request", "maybe_principal"]


def _bearer(request: Request) -> str | None:
    header = request.headers.get("authorization")
    if header is None:
        return None
    scheme, _, token = header.partition(" ")
    return token.strip() if scheme.lower() == "bearer" else ""


def authenticate_request(request: Request, token: str | None) -> Principal:
    """`token`'s account; a failure is counted against the source address and audited. The API's
    dependencies and the pages' login form (`registry.web.routes`) both come here."""
    registry = request.app.state.registry
    try:
        principal: Principal = registry.authenticate(token)
        request.state.principal = principal  # for the audit line of a refusal (registry.app)
        return principal
    except RegistryError:
        from registry import audit

        request.app.state.limiter.note_auth_failure(request.client.host if request.client else "unknown")
        # bounded by the lockout (registry.ratelimit): a guesser cannot fill the log
        audit.append_alone(registry.db, "auth.failed", actor=None, route=request.url.path[:200],
                           method=request.method)
        raise


def _principal(request: Request) -> Principal:
    return authenticate_request(request, _bearer(request))


def maybe_principal(request: Request) -> Principal | None:
    """Reads: anonymous without an Authorization header; with one, it must be valid. The
    download routes call it inside their one worker-thread call, instead of as a dependency
    (which FastAPI runs in a thread hop of its own)."""
    token = _bearer(request)
    return None if token is None else authenticate_request(request, token)


Auth = Annotated[Principal, Depends(_principal)]
MaybeAuth = Annotated[Principal | None, Depends(maybe_principal)]
