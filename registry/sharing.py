"""Changing who has access: visibility, maintainers and the allow list, gated-access requests
(Hugging Face's model), and download licences (VRoid Hub's model).

Every change is one transaction with its audit line. Who may do what:
- visibility, members, approvals: the package's managers (owner, maintainers, administrators);
- an access request: any account that can see the package (a gated one, since private ones
  are invisible); one per account and package, re-opened when asked again after a rejection;
- a licence for one version: an account that can see the package and, when it is gated, is a
  manager, on the allow list, or was approved; it lives `days` (1 to `MAX_LICENCE_DAYS`);
- revoking a licence: its holder, or a manager of its package. An expired or revoked licence
  stops new downloads at once (every download looks for a live one, `access.live_licence`).
A package that ever had a version outside the private role cannot become private: its targets
are in the public TUF metadata, which is append-only (consistent snapshots keep every version
addressable), so hiding it now would be a promise the registry cannot keep.
"""

from __future__ import annotations

import datetime as dt
import re
import secrets
from typing import Any

import sqlalchemy as sa

from registry import audit, db
from registry.access import VISIBILITIES, PackageAccess, hidden, load_access
from registry.accounts import Principal
from registry.errors import RegistryError
from registry.names import check_name, check_part

__all__ = ["MAX_LICENCE_DAYS", "Sharing"]

MAX_LICENCE_DAYS = 365
_LICENCE_ID = re.compile(r"lic_[0-9a-f]{24}")
_MAX_MESSAGE = 1000


def _account_id(conn: Any, user: str) -> int:
    check_part(user, "user")
    row = conn.execute(sa.select(db.accounts.c.id).where(db.accounts.c.name == user)).first()
    if row is None:
        raise RegistryError("NAME_UNKNOWN", f"no account {user}", user=user)
    return int(row.id)


def _may_license(conn: Any, who: Principal, access: PackageAccess) -> bool:
    """A gated package licenses only its managers, its allow list and approved requesters."""
    if access.visibility != "gated" or access.is_manager(who) or who.user in access.allowed:
        return True
    r = db.access_requests
    return conn.execute(sa.select(r.c.id).where(r.c.package_id == access.package_id,
                                                r.c.account_id == who.account_id,
                                                r.c.status == "approved")).first() is not None


def check_visibility_change(conn: Any, who: Principal, access: PackageAccess, visibility: str) -> None:
    """Refuse a change `who` may not make (module docstring), before anything is written."""
    if visibility == access.visibility:
        return
    if not access.is_manager(who):
        raise RegistryError("DENIED", f"only the owner or a maintainer of {access.full} may change its "
                            "visibility", name=access.full)
    if visibility == "private":
        v = db.versions
        public = conn.execute(sa.select(v.c.id).where(v.c.package_id == access.package_id,
                                                      ~v.c.target_path.startswith("_p/")).limit(1)).first()
        if public is not None:
            raise RegistryError("MANIFEST_INVALID", f"{access.full} has versions in the public signed index; "
                                "a package that was ever public cannot become private (publish it under "
                                "another name)", field="visibility", name=access.full)


class Sharing:
    def __init__(self, database: db.Database) -> None:
        self.db = database

    def _package(self, conn: Any, who: Principal | None, owner: str, name: str, *, manage: bool) -> PackageAccess:
        check_name(owner, name)
        access = load_access(conn, owner, name)
        if access is None or not access.can_see(who):
            raise hidden(f"{owner}/{name}", name=f"{owner}/{name}")
        if manage and not access.is_manager(who):
            raise RegistryError("DENIED", f"only the owner or a maintainer of {access.full} may change its access",
                                name=access.full)
        return access

    # --- visibility and members --------------------------------------------------------------

    def access_info(self, who: Principal | None, owner: str, name: str) -> dict[str, Any]:
        r, a = db.access_requests, db.accounts
        with self.db.read() as conn:
            access = self._package(conn, who, owner, name, manage=False)
            q = sa.select(r, a.c.name.label("user")).join(a, a.c.id == r.c.account_id) \
                .where(r.c.package_id == access.package_id).order_by(r.c.id)
            if not access.is_manager(who):
                q = q.where(r.c.account_id == (who.account_id if who is not None else -1))
            requests = [{"user": x.user, "status": x.status, "message": x.message, "createdAt": x.created_at,
                         "decidedAt": x.decided_at, "decidedBy": x.decided_by} for x in conn.execute(q)]
        manager = access.is_manager(who)
        return {"name": access.full, "visibility": access.visibility,
                "maintainers": sorted(access.maintainers) if manager else [],
                "allow": sorted(access.allowed) if manager else [], "requests": requests}

    def standing(self, who: Principal | None, owner: str, name: str) -> dict[str, Any]:
        """Where `who` stands with a package, for the pages: whether it manages the package, its
        own access request's state (None: never asked) and whether a licence would be issued to
        it (the rule of `take_licence`, `_may_license`, not a second copy)."""
        r = db.access_requests
        with self.db.read() as conn:
            access = self._package(conn, who, owner, name, manage=False)
            status = None
            if who is not None:
                status = conn.execute(sa.select(r.c.status).where(r.c.package_id == access.package_id,
                                                                  r.c.account_id == who.account_id)).scalar()
            may = who is not None and who.can_read and _may_license(conn, who, access)
        return {"name": access.full, "visibility": access.visibility, "manager": access.is_manager(who),
                "request": status, "mayLicense": may}

    def set_visibility(self, conn: Any, who: Principal, access: PackageAccess, visibility: str) -> str | None:
        """Inside the caller's transaction (publish or the visibility route); returns the private role."""
        if visibility not in VISIBILITIES:
            raise RegistryError("MANIFEST_INVALID", "visibility is public, private or gated", field="visibility")
        if visibility == access.visibility:
            return access.private_role
        check_visibility_change(conn, who, access, visibility)
        p = db.packages
        role = access.private_role
        if visibility == "private":
            role = role or "p-" + secrets.token_hex(16)
        conn.execute(sa.update(p).where(p.c.id == access.package_id).values(visibility=visibility,
                                                                            private_role=role))
        audit.append(conn, "package.visibility", actor=who.user, package=access.full, before=access.visibility,
                     after=visibility)
        return role

    def change_visibility(self, who: Principal, owner: str, name: str, visibility: str) -> dict[str, Any]:
        with self.db.write() as conn:
            access = self._package(conn, who, owner, name, manage=True)
            self.set_visibility(conn, who, access, visibility)
        return self.access_info(who, owner, name)

    def set_member(self, who: Principal, owner: str, name: str, user: str, role: str, *, add: bool) -> dict[str, Any]:
        if role not in ("maintainer", "allow"):
            raise RegistryError("MANIFEST_INVALID", "role is maintainer or allow", field="role")
        acl = db.package_acl
        with self.db.write() as conn:
            access = self._package(conn, who, owner, name, manage=True)
            if role == "maintainer" and who.user != owner and not who.has_admin:
                raise RegistryError("DENIED", "only the owner names maintainers", name=access.full)
            account = _account_id(conn, user)
            where = sa.and_(acl.c.package_id == access.package_id, acl.c.account_id == account, acl.c.role == role)
            exists = conn.execute(sa.select(acl.c.role).where(where)).first() is not None
            if add and not exists:
                conn.execute(sa.insert(acl).values(package_id=access.package_id, account_id=account, role=role,
                                                   created_at=db.utcnow()))
            elif not add and exists:
                conn.execute(sa.delete(acl).where(where))
            if add != exists:
                audit.append(conn, "acl.add" if add else "acl.remove", actor=who.user, package=access.full,
                             user=user, role=role)
        return self.access_info(who, owner, name)

    # --- gated access requests ---------------------------------------------------------------

    def request(self, who: Principal, owner: str, name: str, message: str | None) -> dict[str, Any]:
        if message is not None and len(message) > _MAX_MESSAGE:
            raise RegistryError("MANIFEST_INVALID", f"a message is at most {_MAX_MESSAGE} characters", field="message")
        if message is not None and any((ord(c) < 0x20 and c not in "\n\t") or 0x7F <= ord(c) < 0xA0 for c in message):
            raise RegistryError("MANIFEST_INVALID", "a message holds no control characters", field="message")
        r = db.access_requests
        with self.db.write() as conn:
            access = self._package(conn, who, owner, name, manage=False)
            if access.visibility != "gated":
                raise RegistryError("MANIFEST_INVALID", f"{access.full} is {access.visibility}: access requests "
                                    "are for gated packages", name=access.full)
            row = conn.execute(sa.select(r.c.id, r.c.status).where(r.c.package_id == access.package_id,
                                                                    r.c.account_id == who.account_id)).first()
            now = db.utcnow()
            if row is None:
                conn.execute(sa.insert(r).values(package_id=access.package_id, account_id=who.account_id,
                                                 message=message, status="pending", created_at=now))
            elif row.status != "approved":
                conn.execute(sa.update(r).where(r.c.id == row.id).values(status="pending", message=message,
                                                                         created_at=now, decided_at=None,
                                                                         decided_by=None))
            audit.append(conn, "access.request", actor=who.user, package=access.full)
        return self.access_info(who, owner, name)

    def decide_request(self, who: Principal, owner: str, name: str, user: str, approve: bool) -> dict[str, Any]:
        r = db.access_requests
        with self.db.write() as conn:
            access = self._package(conn, who, owner, name, manage=True)
            account = _account_id(conn, user)
            row = conn.execute(sa.select(r.c.id).where(r.c.package_id == access.package_id,
                                                       r.c.account_id == account)).first()
            if row is None:
                raise RegistryError("NAME_UNKNOWN", f"{user} has not asked for access to {access.full}", user=user)
            conn.execute(sa.update(r).where(r.c.id == row.id).values(
                status="approved" if approve else "rejected", decided_at=db.utcnow(), decided_by=who.user))
            audit.append(conn, "access.approve" if approve else "access.reject", actor=who.user,
                         package=access.full, user=user)
        return self.access_info(who, owner, name)

    # --- licences ------------------------------------------------------------------------------

    def take_licence(self, who: Principal, owner: str, name: str, version: str, days: int) -> dict[str, Any]:
        if not 1 <= days <= MAX_LICENCE_DAYS:
            raise RegistryError("MANIFEST_INVALID", f"a licence lasts 1 to {MAX_LICENCE_DAYS} days", field="days")
        if not who.can_read:
            raise RegistryError("DENIED", "taking a licence needs a token with the read scope", scope="read")
        v = db.versions
        with self.db.write() as conn:
            access = self._package(conn, who, owner, name, manage=False)
            row = conn.execute(sa.select(v.c.id, v.c.sha256).where(v.c.package_id == access.package_id,
                                                                   v.c.version == version)).first()
            if row is None:
                raise hidden(f"{access.full}@{version}", name=access.full, version=version)
            refused = not _may_license(conn, who, access)
            if not refused:
                now = dt.datetime.now(dt.UTC)
                lid = "lic_" + secrets.token_hex(12)
                issued = now.strftime("%Y-%m-%dT%H:%M:%S.%fZ")
                expires = (now + dt.timedelta(days=days)).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
                conn.execute(sa.insert(db.licences).values(id=lid, account_id=who.account_id, version_id=row.id,
                                                           issued_at=issued, expires_at=expires))
                audit.append(conn, "licence.issue", actor=who.user, package=access.full, version=version,
                             digest=row.sha256, licence=lid, expiresAt=expires)
        if refused:  # audited outside the transaction: a refusal rolls nothing back, its line stays
            audit.append_alone(self.db, "access.denied", actor=who.user, package=access.full, version=version,
                               digest=row.sha256, rule="gated-needs-approval", request="licence")
            raise RegistryError("DENIED", f"licence denied by rule 'gated-needs-approval': {access.full} is "
                                "gated and the owner has not approved your access request",
                                rule="gated-needs-approval", reason="the owner has not approved your "
                                "access request", action="licence")
        return {"id": lid, "name": access.full, "version": version, "user": who.user, "issuedAt": issued,
                "expiresAt": expires, "revoked": False, "live": True}

    def licences(self, who: Principal) -> list[dict[str, Any]]:
        """Licences `who` holds, and licences on packages `who` manages."""
        lic, v, p, a, acl = db.licences, db.versions, db.packages, db.accounts, db.package_acl
        managed = sa.or_(p.c.owner == who.user, sa.exists().where(
            acl.c.package_id == p.c.id, acl.c.account_id == who.account_id, acl.c.role == "maintainer"))
        q = (sa.select(lic, v.c.version, p.c.owner, p.c.name, a.c.name.label("user"))
             .join(v, v.c.id == lic.c.version_id).join(p, p.c.id == v.c.package_id).join(a, a.c.id == lic.c.account_id)
             .order_by(lic.c.issued_at).limit(1000))
        if not who.has_admin:
            q = q.where(sa.or_(lic.c.account_id == who.account_id, managed))
        now = db.utcnow()
        with self.db.read() as conn:
            return [{"id": x.id, "name": f"{x.owner}/{x.name}", "version": x.version, "user": x.user,
                     "issuedAt": x.issued_at, "expiresAt": x.expires_at, "revoked": x.revoked_at is not None,
                     "live": x.revoked_at is None and str(x.expires_at) > now} for x in conn.execute(q)]

    def revoke_licence(self, who: Principal, licence_id: str) -> dict[str, Any]:
        lic, v = db.licences, db.versions
        if not _LICENCE_ID.fullmatch(licence_id):
            raise RegistryError("NAME_UNKNOWN", "no such licence", licence=licence_id[:40])
        with self.db.write() as conn:
            row = conn.execute(sa.select(lic, v.c.version, v.c.package_id, v.c.sha256)
                               .join(v, v.c.id == lic.c.version_id).where(lic.c.id == licence_id)).first()
            access = None
            if row is not None:
                from registry.access import load_access_by_id

                access = load_access_by_id(conn, int(row.package_id))
            if row is None or access is None or not (int(row.account_id) == who.account_id
                                                     or access.is_manager(who)):
                raise RegistryError("NAME_UNKNOWN", "no such licence", licence=licence_id)
            if row.revoked_at is None:
                conn.execute(sa.update(lic).where(lic.c.id == licence_id).values(revoked_at=db.utcnow(),
                                                                                 revoked_by=who.user))
                audit.append(conn, "licence.revoke", actor=who.user, package=access.full, version=row.version,
                             digest=row.sha256, licence=licence_id)
        return {"id": licence_id, "revoked": True, "name": access.full, "version": row.version}
