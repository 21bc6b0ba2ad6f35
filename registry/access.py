"""Who may see and use a package: visibility, the ACL, gated-access requests, and the policy
decision every read goes through.

A read of a version (its object, a download, an entry, its TUF role) is decided in this order:
1. **visibility**: a `private` package exists only for its owner, its maintainers, its allow
   list and administrators; for anyone else every route answers exactly what it answers for a
   package that does not exist (404 `NAME_UNKNOWN` / `BLOB_UNKNOWN`, same message), and the
   refusal is audited (`access.hidden`);
2. **token scope**: reading as an account needs a token with `read` (a token without it is
   refused, not silently treated as anonymous);
3. **policy**: `arfsec.policy.decide` with the version's signed metadata (stored at publish),
   the package's access settings (mode, owner, allow list = maintainers + allow list +
   administrators) and claims the server derives from the account: subject, `verified_age`
   (set by an administrator only), and `licenses` = the avatar id when the account holds a
   live download licence for this version. A refusal is 403 `DENIED` naming the rule and
   reason (`detail.rule`, `detail.reason`, `detail.action`) and is audited (`access.denied`);
4. **licence for protected content**: a version with protected items is downloaded only by
   the owner, a maintainer, an allowed account or the holder of a live licence (rule
   `protected-needs-licence`), even when public: its keys are what a licence buys.

Gated packages are visible to everyone; downloading one needs a licence, and a licence for a
gated package is issued only to an account whose access request the owner approved (or who is
on the allow list or a maintainer).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection

from arfsec.model import Metadata
from arfsec.policy import AccessSettings, Claims, Decision, Policy, decide
from registry import audit, db
from registry.accounts import Principal
from registry.errors import RegistryError

__all__ = ["PackageAccess", "Visibility", "decide_read", "load_access"]

VISIBILITIES = ("public", "private", "gated")
Visibility = str


@dataclass(frozen=True)
class PackageAccess:
    package_id: int
    owner: str
    name: str
    visibility: str
    maintainers: frozenset[str]
    allowed: frozenset[str]
    private_role: str | None

    @property
    def full(self) -> str:
        return f"{self.owner}/{self.name}"

    def is_manager(self, who: Principal | None) -> bool:
        """Owner, maintainer or administrator: may publish, change access and approve requests."""
        return who is not None and (who.user == self.owner or who.user in self.maintainers or who.has_admin)

    def can_see(self, who: Principal | None) -> bool:
        if self.visibility != "private":
            return True
        return who is not None and who.can_read and (self.is_manager(who) or who.user in self.allowed)

    def settings(self, who: Principal | None) -> AccessSettings:
        allow = sorted(self.maintainers | self.allowed | ({who.user} if who is not None and who.has_admin else set()))
        return AccessSettings(mode=self.visibility, owner=self.owner, allow=allow)  # type: ignore[arg-type]


_p, _acl, _a = db.packages, db.package_acl, db.accounts
# built once: the hot read path (every download) then skips SQLAlchemy's expression building
_PACKAGE = sa.select(_p.c.id, _p.c.visibility, _p.c.private_role).where(
    _p.c.owner == sa.bindparam("owner"), _p.c.name == sa.bindparam("name"))
_ACL = sa.select(_acl.c.role, _a.c.name).join(_a, _a.c.id == _acl.c.account_id).where(
    _acl.c.package_id == sa.bindparam("package_id"))
_LIVE_LICENCE = sa.select(db.licences.c.id).where(
    db.licences.c.account_id == sa.bindparam("account_id"), db.licences.c.version_id == sa.bindparam("version_id"),
    db.licences.c.revoked_at.is_(None), db.licences.c.expires_at > sa.bindparam("now")
).order_by(db.licences.c.expires_at.desc()).limit(1)


def load_access(conn: Connection, owner: str, name: str) -> PackageAccess | None:
    pkg = conn.execute(_PACKAGE, {"owner": owner, "name": name}).first()
    if pkg is None:
        return None
    rows = conn.execute(_ACL, {"package_id": pkg.id}).all()
    return PackageAccess(int(pkg.id), owner, name, str(pkg.visibility),
                         frozenset(str(r.name) for r in rows if r.role == "maintainer"),
                         frozenset(str(r.name) for r in rows if r.role == "allow"), pkg.private_role)


def load_access_by_id(conn: Connection, package_id: int) -> PackageAccess | None:
    p = db.packages
    row = conn.execute(sa.select(p.c.owner, p.c.name).where(p.c.id == package_id)).first()
    return None if row is None else load_access(conn, str(row.owner), str(row.name))


def visible_clause(who: Principal | None) -> Any:
    """SQL: the packages `who` can see (step 1), for search."""
    p, acl = db.packages, db.package_acl
    if who is not None and who.has_admin:
        return sa.true()
    public = p.c.visibility != "private"
    if who is None or not who.can_read:
        return public
    shared = sa.exists().where(acl.c.package_id == p.c.id, acl.c.account_id == who.account_id)
    return sa.or_(public, p.c.owner == who.user, shared)


def document_metadata(info: dict[str, Any], name: str) -> Metadata:
    """The version's signed metadata as stored at publish; a version stored before the document
    was kept gets the restrictive reading (unknown age, no licence)."""
    doc = info.get("document")
    if isinstance(doc, dict):
        try:
            return Metadata.model_validate(doc)
        except ValueError:
            pass
    return Metadata(name=name, id="", age=-1, gender="")


def live_licence(conn: Connection, account_id: int, version_id: int) -> str | None:
    row = conn.execute(_LIVE_LICENCE, {"account_id": account_id, "version_id": version_id,
                                       "now": db.utcnow()}).first()
    return None if row is None else str(row.id)


def claims_for(who: Principal | None, metadata: Metadata, licence_id: str | None) -> Claims:
    if who is None:
        return Claims()
    licensed = [metadata.id] if licence_id is not None and isinstance(metadata.id, str) and metadata.id else []
    return Claims(subject=who.user, roles=["admin"] if who.has_admin else [], verified_age=who.verified_age,
                  licenses=licensed)


def hidden(what: str, **detail: Any) -> RegistryError:
    """The answer for a package that does not exist, used for one the requester cannot see."""
    return RegistryError("NAME_UNKNOWN", f"{what} is not published", **detail)


def decide_read(database: db.Database, policy: Policy, conn: Connection, who: Principal | None,
                access: PackageAccess, version_row: Any, action: str) -> Decision:
    """Steps 2-4 of the module docstring for one version (step 1 is the caller's: it knows
    which 404 to give). Returns the allowing decision; raises `DENIED` otherwise."""
    full = access.full
    version = str(version_row.version)
    if who is not None and not who.can_read:
        _refuse(database, who, full, version, version_row.sha256, action, "token-scope",
                "the token lacks the read scope")
    info = json.loads(version_row.info)
    metadata = document_metadata(info, full)
    licence_id = live_licence(conn, who.account_id, int(version_row.id)) if who is not None else None
    decision = decide(policy, metadata, access.settings(who), claims_for(who, metadata, licence_id), action)
    if not decision.allowed:
        _refuse(database, who, full, version, version_row.sha256, action, decision.rule, decision.reason)
    if action in ("download", "get-key") and info.get("protected") and licence_id is None and not (
            access.is_manager(who) or (who is not None and who.user in access.allowed)):
        _refuse(database, who, full, version, version_row.sha256, action, "protected-needs-licence",
                "the version has protected items: downloading it needs a live download licence")
    return decision


def _refuse(database: db.Database, who: Principal | None, full: str, version: str, sha: str, action: str,
            rule: str, reason: str) -> None:
    audit.append_alone(database, "access.denied", actor=who.user if who else None, package=full, version=version,
                       digest=sha, rule=rule, reason=reason, request=action)
    raise RegistryError("DENIED", f"{action} denied by rule {rule!r}: {reason}", rule=rule, reason=reason,
                        action=action)


def audit_hidden(database: db.Database, who: Principal | None, full: str, version: str | None, route: str) -> None:
    audit.append_alone(database, "access.hidden", actor=who.user if who else None, package=full, version=version,
                       route=route)
