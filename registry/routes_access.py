"""The access-control routes (issue 14): accounts, tokens, key revocation, visibility,
members, gated-access requests, download licences and the audit log.

A separate router so the publish/pull routes of `registry.app` stay as they were; the work is
in `registry.accounts`, `registry.sharing` and `registry.audit`, this only maps HTTP onto it.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query

from registry import accounts, audit
from registry import api_models as m
from registry.deps import Auth, MaybeAuth
from registry.errors import RegistryError
from registry.service import Registry

__all__ = ["access_router"]

ERR = {"model": m.ErrorBody}


def _errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    return {c: ERR for c in codes}


def access_router(registry: Registry) -> APIRouter:
    r = APIRouter()
    database = registry.db
    sharing = registry.sharing

    # --- accounts ------------------------------------------------------------------------------

    @r.post("/api/v1/users", status_code=201, response_model=m.UserCreated, responses=_errors(400, 401, 403, 409))
    def create_user(body: m.UserIn, who: Auth) -> dict[str, Any]:
        return accounts.create_user(database, who, body.name, verified_age=body.verifiedAge, admin=body.admin)

    @r.get("/api/v1/users", response_model=m.UserList, responses=_errors(401, 403))
    def list_users(who: Auth) -> dict[str, Any]:
        return {"users": accounts.list_users(database, who)}

    @r.patch("/api/v1/users/{user}", response_model=m.UserOut, responses=_errors(400, 401, 403, 404))
    def patch_user(user: str, body: m.UserPatch, who: Auth) -> dict[str, Any]:
        return accounts.set_verified_age(database, who, user, body.verifiedAge)

    @r.post("/api/v1/signup", status_code=201, response_model=m.UserCreated, responses=_errors(400, 403, 409, 429))
    def signup(body: m.SignupIn) -> dict[str, Any]:
        if not registry.settings.allow_signup:
            raise RegistryError("DENIED", "self-service sign-up is off on this registry (an administrator creates "
                                "accounts: arf user create NAME)")
        return accounts.create_user(database, None, body.name)

    # --- tokens --------------------------------------------------------------------------------

    @r.post("/api/v1/tokens", status_code=201, response_model=m.TokenCreated, responses=_errors(400, 401, 403))
    def create_token(body: m.TokenIn, who: Auth) -> dict[str, Any]:
        return accounts.create_token(database, who, body.scopes, body.name, body.expiresInDays)

    @r.get("/api/v1/tokens", response_model=m.TokenList, responses=_errors(401))
    def list_tokens(who: Auth) -> dict[str, Any]:
        return {"tokens": accounts.list_tokens(database, who)}

    @r.delete("/api/v1/tokens/{token_id}", response_model=m.TokenInfo, responses=_errors(401, 404))
    def revoke_token(token_id: Annotated[int, Path(ge=1, le=2**31 - 1)], who: Auth) -> dict[str, Any]:
        accounts.revoke_token(database, who, token_id)
        for t in accounts.list_tokens(database, who):
            if t["id"] == token_id:
                return t
        return {"id": token_id, "name": None, "scopes": [], "createdAt": "", "expiresAt": None, "revoked": True}

    # --- signing keys --------------------------------------------------------------------------

    @r.post("/api/v1/keys/{keyid}/revoke", response_model=m.KeyOut, responses=_errors(401, 404))
    def revoke_key(keyid: str, who: Auth) -> dict[str, Any]:
        return registry.revoke_key(who, keyid)

    # --- access --------------------------------------------------------------------------------

    base = "/api/v1/access/{owner}/{name}"

    @r.get(base, response_model=m.AccessOut, responses=_errors(400, 401, 404))
    def access_info(owner: str, name: str, who: MaybeAuth) -> dict[str, Any]:
        return sharing.access_info(who, owner, name)

    @r.put(base + "/visibility", response_model=m.AccessOut, responses=_errors(400, 401, 403, 404))
    def set_visibility(owner: str, name: str, body: m.VisibilityIn, who: Auth) -> dict[str, Any]:
        return sharing.change_visibility(who, owner, name, body.visibility)

    @r.post(base + "/members", response_model=m.AccessOut, responses=_errors(400, 401, 403, 404))
    def add_member(owner: str, name: str, body: m.MemberIn, who: Auth) -> dict[str, Any]:
        return sharing.set_member(who, owner, name, body.user, body.role, add=True)

    @r.delete(base + "/members/{role}/{user}", response_model=m.AccessOut, responses=_errors(400, 401, 403, 404))
    def remove_member(owner: str, name: str, role: str, user: str, who: Auth) -> dict[str, Any]:
        return sharing.set_member(who, owner, name, user, role, add=False)

    @r.post(base + "/requests", status_code=201, response_model=m.AccessOut, responses=_errors(400, 401, 404))
    def request_access(owner: str, name: str, body: m.AccessRequestIn, who: Auth) -> dict[str, Any]:
        return sharing.request(who, owner, name, body.message)

    @r.post(base + "/requests/{user}/approve", response_model=m.AccessOut, responses=_errors(400, 401, 403, 404))
    def approve(owner: str, name: str, user: str, who: Auth) -> dict[str, Any]:
        return sharing.decide_request(who, owner, name, user, True)

    @r.post(base + "/requests/{user}/reject", response_model=m.AccessOut, responses=_errors(400, 401, 403, 404))
    def reject(owner: str, name: str, user: str, who: Auth) -> dict[str, Any]:
        return sharing.decide_request(who, owner, name, user, False)

    # --- licences ------------------------------------------------------------------------------

    @r.post("/api/v1/packages/{owner}/{name}/{version}/licences", status_code=201, response_model=m.LicenceOut,
            responses=_errors(400, 401, 403, 404))
    def take_licence(owner: str, name: str, version: str, body: m.LicenceIn, who: Auth) -> dict[str, Any]:
        return sharing.take_licence(who, owner, name, version, body.days)

    @r.get("/api/v1/licences", response_model=m.LicenceList, responses=_errors(401))
    def list_licences(who: Auth) -> dict[str, Any]:
        return {"licences": sharing.licences(who)}

    @r.post("/api/v1/licences/{licence_id}/revoke", response_model=m.LicenceRevoked, responses=_errors(401, 404))
    def revoke_licence(licence_id: str, who: Auth) -> dict[str, Any]:
        return sharing.revoke_licence(who, licence_id)

    # --- key release (registry.keyrelease) -----------------------------------------------------

    @r.post("/api/v1/key-release", response_model=m.KeyReleaseOut, responses=_errors(400, 401, 403, 404))
    def key_release(body: m.KeyReleaseIn, who: Auth) -> dict[str, Any]:
        from registry.keyrelease import release_keys
        from registry.names import split_name

        owner, short = split_name(body.name)
        return release_keys(registry, who, owner, short, body.version, body.kids, body.recipient)

    # --- audit ---------------------------------------------------------------------------------

    @r.get("/api/v1/audit", response_model=m.AuditOut, responses=_errors(400, 401, 403))
    def audit_lines(who: Auth, package: str | None = Query(None, max_length=140),
                    limit: int = Query(1000, ge=1, le=1000)) -> dict[str, Any]:
        if not who.has_admin:
            raise RegistryError("DENIED", "reading the audit log needs the admin scope", scope="admin")
        if package is not None:
            from registry.names import split_name

            split_name(package)  # OWNER/NAME or NAME_INVALID: nothing else (a NUL included) reaches SQL
        with database.read() as conn:
            return {"lines": audit.lines(conn, package=package, limit=limit)}

    return r
