"""Accounts and API tokens: who a request is, and what its token lets it do.

Tokens are `arfreg_` + 256 random bits (`secrets`), printed once and stored only as their
SHA-256. Authentication, in this order (each failure is 401 `UNAUTHORIZED`, the same answer
for every reason so a guesser learns nothing):
1. a bearer token of at most 512 characters is present;
2. a token row has its hash (an index lookup on a hash of 256 random bits: the lookup time
   says nothing about the token), and the stored hash equals it (`hmac.compare_digest`);
3. the token is not revoked and not past `expires_at` (revocation is a column read on every
   request: effective at once, on every server process sharing the database).

Scopes (docs/registry.md, "Tokens and scopes"): `read`; `publish:OWNER/*` or
`publish:OWNER/NAME`; `admin`. The first token of `arf registry init` keeps its historical
spelling `admin publish pull` (`publish` is every namespace the account may publish to,
`pull` is `read`). A token can only be created with scopes its creator's token holds (no
escalation), and publishing also needs the namespace: only `alice` (or a maintainer the
owner named, or an administrator) publishes under `alice/`.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import secrets
from dataclasses import dataclass
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from registry import audit, db
from registry.errors import RegistryError
from registry.names import check_part

__all__ = ["Principal", "create_token", "create_user", "new_token", "token_hash"]

MAX_TOKEN_DAYS = 366
DEFAULT_TOKEN_DAYS = 90
_SCOPES_COLUMN = 200


@dataclass(frozen=True)
class Principal:
    account_id: int
    user: str
    admin: bool
    scopes: tuple[str, ...]
    token_id: int = 0
    verified_age: int | None = None

    @property
    def has_admin(self) -> bool:
        return self.admin and "admin" in self.scopes

    @property
    def can_read(self) -> bool:
        return any(s in ("read", "pull", "admin") for s in self.scopes)

    def scope_covers(self, owner: str, name: str | None) -> bool:
        """Whether the token's scopes allow publishing `owner/name` (`name` None: any name)."""
        if self.has_admin:
            return True
        for s in self.scopes:
            if s == "publish" and (owner == self.user or self.admin):
                return True
            if s.startswith("publish:"):
                o, _, n = s[len("publish:"):].partition("/")
                if o == owner and (n == "*" or (name is not None and n == name)):
                    return True
        return False


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def new_token() -> str:
    return "arfreg_" + secrets.token_urlsafe(32)


def unauthorized(message: str) -> RegistryError:
    return RegistryError("UNAUTHORIZED", message, headers={"WWW-Authenticate": 'Bearer realm="arfsec"'})


_a, _t = db.accounts, db.tokens
# built once: every authenticated request runs it
_TOKEN_ROW = sa.select(_a.c.id, _a.c.name, _a.c.admin, _a.c.verified_age, _t.c.id.label("token_id"), _t.c.token_sha256,
                       _t.c.scopes, _t.c.revoked, _t.c.expires_at).join(_a, _a.c.id == _t.c.account_id).where(
    _t.c.token_sha256 == sa.bindparam("digest"))


def authenticate(conn: Connection, token: str | None) -> Principal:
    """Steps 1-3 of the module docstring."""
    if not token or len(token) > 512 or not token.isascii():
        raise unauthorized("a bearer token is required")
    digest = token_hash(token)
    row = conn.execute(_TOKEN_ROW, {"digest": digest}).first()
    if row is None or not hmac.compare_digest(str(row.token_sha256), digest):
        raise unauthorized("the token is not valid")
    if row.revoked or (row.expires_at is not None and str(row.expires_at) <= db.utcnow()):
        raise unauthorized("the token is not valid")
    return Principal(int(row.id), str(row.name), bool(row.admin), tuple(str(row.scopes).split()),
                     int(row.token_id), None if row.verified_age is None else int(row.verified_age))


def _check_scopes(scopes: list[str], creator: Principal | None) -> list[str]:
    """Valid spellings, and (with a creator) nothing the creator's token does not hold."""
    if not scopes or len(scopes) > 8:
        raise RegistryError("MANIFEST_INVALID", "a token has 1 to 8 scopes", field="scopes")
    out: list[str] = []
    for s in scopes:
        if s in ("read", "admin"):
            pass
        elif s.startswith("publish:"):
            owner, sep, name = s[len("publish:"):].partition("/")
            if not sep:
                raise RegistryError("MANIFEST_INVALID", f"scope {s[:80]!r}: publish:OWNER/* or publish:OWNER/NAME",
                                    field="scopes")
            check_part(owner, "owner")
            if name != "*":
                check_part(name, "name")
        else:
            raise RegistryError("MANIFEST_INVALID", f"unknown scope {s[:80]!r} (read, publish:OWNER/*, "
                                "publish:OWNER/NAME, admin)", field="scopes")
        if creator is not None:
            allowed = (creator.has_admin or (s == "read" and creator.can_read)
                       or (s.startswith("publish:") and _covers(creator, s)))
            if not allowed:
                raise RegistryError("DENIED", f"your token cannot grant the scope {s!r}", scope=s)
        if s not in out:
            out.append(s)
    if len(" ".join(out)) > _SCOPES_COLUMN:
        raise RegistryError("MANIFEST_INVALID", f"the scopes are at most {_SCOPES_COLUMN} characters", field="scopes")
    return out


def _covers(creator: Principal, scope: str) -> bool:
    owner, _, name = scope[len("publish:"):].partition("/")
    return creator.scope_covers(owner, None if name == "*" else name) and \
        (name != "*" or creator.scope_covers(owner, None))


def _expiry(days: int | None) -> str:
    days = DEFAULT_TOKEN_DAYS if days is None else days
    if not 1 <= days <= MAX_TOKEN_DAYS:
        raise RegistryError("MANIFEST_INVALID", f"a token lives 1 to {MAX_TOKEN_DAYS} days", field="expiresInDays")
    return (dt.datetime.now(dt.UTC) + dt.timedelta(days=days)).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def insert_token(conn: Connection, account_id: int, scopes: list[str], *, name: str | None,
                 days: int | None) -> tuple[str, dict[str, Any]]:
    token = new_token()
    expires = _expiry(days)
    now = db.utcnow()
    tid = conn.execute(sa.insert(db.tokens).values(account_id=account_id, token_sha256=token_hash(token),
                                                   scopes=" ".join(scopes), created_at=now, revoked=False,
                                                   name=name, expires_at=expires)
                       .returning(db.tokens.c.id)).scalar_one()
    return token, {"id": int(tid), "name": name, "scopes": scopes, "createdAt": now, "expiresAt": expires,
                   "revoked": False}


def create_user(database: db.Database, creator: Principal | None, name: str, *, verified_age: int | None = None,
                admin: bool = False) -> dict[str, Any]:
    """A new account and its first token (`read publish:NAME/*`); `creator` None: sign-up."""
    check_part(name, "name")
    if creator is not None and not creator.has_admin:
        raise RegistryError("DENIED", "creating accounts needs an administrator's token with the admin scope",
                            scope="admin")
    if creator is None and (admin or verified_age is not None):
        raise RegistryError("DENIED", "sign-up creates plain accounts only")
    if verified_age is not None and not 0 <= verified_age <= 150:
        raise RegistryError("MANIFEST_INVALID", "a verified age is 0 to 150", field="verifiedAge")
    a = db.accounts
    with database.write() as conn:
        if conn.execute(sa.select(a.c.id).where(a.c.name == name)).first() is not None:
            raise RegistryError("VERSION_EXISTS", f"the account {name} exists", user=name)
        account_id = conn.execute(sa.insert(a).values(name=name, admin=admin, created_at=db.utcnow(),
                                                      verified_age=verified_age).returning(a.c.id)).scalar_one()
        scopes = ["read", f"publish:{name}/*"] + (["admin"] if admin else [])
        token, info = insert_token(conn, int(account_id), scopes, name="first", days=MAX_TOKEN_DAYS)
        audit.append(conn, "user.create", actor=creator.user if creator else name, user=name, admin=admin,
                     verifiedAge=verified_age, signup=creator is None)
        audit.append(conn, "token.create", actor=creator.user if creator else name, user=name, tokenId=info["id"],
                     scopes=scopes)
    return {"user": name, "admin": admin, "verifiedAge": verified_age, "token": token, "tokenInfo": info}


def list_users(database: db.Database, who: Principal) -> list[dict[str, Any]]:
    if not who.has_admin:
        raise RegistryError("DENIED", "listing accounts needs the admin scope", scope="admin")
    a = db.accounts
    with database.read() as conn:
        return [{"user": r.name, "admin": bool(r.admin), "verifiedAge": r.verified_age, "createdAt": r.created_at}
                for r in conn.execute(sa.select(a).order_by(a.c.id))]


def set_verified_age(database: db.Database, who: Principal, name: str, age: int | None) -> dict[str, Any]:
    check_part(name, "user")
    if not who.has_admin:
        raise RegistryError("DENIED", "only an administrator sets a verified age", scope="admin")
    if age is not None and not 0 <= age <= 150:
        raise RegistryError("MANIFEST_INVALID", "a verified age is 0 to 150", field="verifiedAge")
    a = db.accounts
    with database.write() as conn:
        n = conn.execute(sa.update(a).where(a.c.name == name).values(verified_age=age)).rowcount
        if not n:
            raise RegistryError("NAME_UNKNOWN", f"no account {name}", user=name)
        audit.append(conn, "user.verified-age", actor=who.user, user=name, verifiedAge=age)
        row = conn.execute(sa.select(a).where(a.c.name == name)).one()
    return {"user": name, "admin": bool(row.admin), "verifiedAge": age, "createdAt": row.created_at}


def create_token(database: db.Database, who: Principal, scopes: list[str], name: str | None,
                 days: int | None) -> dict[str, Any]:
    if name is not None:
        check_part(name, "name")
    checked = _check_scopes(scopes, who)
    with database.write() as conn:
        token, info = insert_token(conn, who.account_id, checked, name=name, days=days)
        audit.append(conn, "token.create", actor=who.user, user=who.user, tokenId=info["id"], scopes=checked)
    return {"token": token, **info}


def list_tokens(database: db.Database, who: Principal) -> list[dict[str, Any]]:
    t = db.tokens
    with database.read() as conn:
        rows = conn.execute(sa.select(t).where(t.c.account_id == who.account_id).order_by(t.c.id))
        return [{"id": int(r.id), "name": r.name, "scopes": str(r.scopes).split(), "createdAt": r.created_at,
                 "expiresAt": r.expires_at, "revoked": bool(r.revoked), "current": int(r.id) == who.token_id}
                for r in rows]


def revoke_token(database: db.Database, who: Principal, token_id: int) -> dict[str, Any]:
    t = db.tokens
    with database.write() as conn:
        row = conn.execute(sa.select(t.c.id, t.c.account_id).where(t.c.id == token_id)).first()
        if row is None or (int(row.account_id) != who.account_id and not who.has_admin):
            raise RegistryError("NAME_UNKNOWN", "no such token", tokenId=token_id)
        conn.execute(sa.update(t).where(t.c.id == token_id).values(revoked=True))
        audit.append(conn, "token.revoke", actor=who.user, tokenId=token_id)
    return {"id": token_id, "revoked": True}
