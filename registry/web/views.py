"""What each page shows, gathered through the service calls the API uses.

`Lookup` is the one way pages reach packages: `package`, `version`, `search` and `recent` call
`Registry.package` / `.version` / `.search`, the same methods behind `GET /api/v1/packages/...`
and `GET /api/v1/search`, and carry the viewer (`Principal | None`). A package the API would
not show is a 404 page here, and every rule of those methods (visibility, the policy) applies to
the pages without a second copy.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import sqlalchemy as sa

from registry import db
from registry.errors import RegistryError
from registry.service import Principal, Registry
from registry.web import preview
from registry.web.licence import LicenceLine, licence_lines
from registry.web.stored import LodView, SequenceView, StoredView, Verification, stored_view, verification

__all__ = ["Lookup", "PackagePage"]

RECENT = 12


class Lookup:
    def __init__(self, registry: Registry, viewer: Principal | None) -> None:
        self.registry = registry
        self.viewer = viewer

    def package(self, owner: str, name: str) -> dict[str, Any]:
        return self.registry.package(owner, name, self.viewer)

    def version(self, owner: str, name: str, version: str) -> dict[str, Any]:
        return self.registry.version(owner, name, version, self.viewer)

    def search(self, query: str) -> list[dict[str, Any]]:
        return self.registry.search(query, self.viewer)

    def recent(self, limit: int = RECENT) -> list[dict[str, Any]]:
        """The newest published versions, each re-read through `version` (so it is what the API shows)."""
        p, v = db.packages, db.versions
        with self.registry.db.read() as conn:
            rows = conn.execute(sa.select(p.c.owner, p.c.name, v.c.version).join(p, p.c.id == v.c.package_id)
                                .where(v.c.yanked.is_(False)).order_by(v.c.id.desc()).limit(limit * 4)).all()
        out: list[dict[str, Any]] = []
        seen: set[tuple[str, str]] = set()
        for row in rows:
            if (row.owner, row.name) in seen:
                continue
            seen.add((row.owner, row.name))
            try:
                out.append(self.version(row.owner, row.name, row.version))
            except RegistryError:
                continue
            if len(out) >= limit:
                break
        return out

    def owner(self, owner: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]], bool]:
        """(the owner's packages, their registered keys, whether the account exists)."""
        from registry.names import check_part

        check_part(owner, "owner")
        p, a = db.packages, db.accounts
        with self.registry.db.read() as conn:
            names = [r.name for r in conn.execute(sa.select(p.c.name).where(p.c.owner == owner).order_by(p.c.name))]
            account = conn.execute(sa.select(a.c.id).where(a.c.name == owner)).first() is not None
        packages = []
        for n in names:
            try:
                packages.append(self.package(owner, n))
            except RegistryError:
                continue
        return packages, self.registry.list_keys(owner), account


@dataclass(frozen=True)
class LodRow:
    index: int
    lod: LodView
    previewable: bool


@dataclass(frozen=True)
class PackagePage:
    owner: str
    name: str
    full: str
    package: dict[str, Any]
    version: dict[str, Any]
    latest: bool
    stored: StoredView
    verification: Verification
    licence: list[LicenceLine]
    lods: list[LodRow]
    preview: LodRow | None
    sequences: list[SequenceView]
    pull: str
    login: str
    download: str


def default_version(package: dict[str, Any]) -> dict[str, Any]:
    """The newest version that is not yanked; the newest of all when every one is."""
    versions: list[dict[str, Any]] = package["versions"]
    live = [v for v in versions if not v["yanked"]]
    return (live or versions)[-1]


def package_page(lookup: Lookup, owner: str, name: str, version: str | None, base_url: str,
                 lod: int | None = None) -> PackagePage:
    """The package page's facts. The preview shows LOD number `lod` when it may be previewed,
    else the smallest previewable LOD (the quickest to load)."""
    pkg = lookup.package(owner, name)
    v = lookup.version(owner, name, version) if version is not None else default_version(pkg)
    registry = lookup.registry
    stored = stored_view(registry, owner, name, v["version"], lookup.viewer)
    checked = verification(registry, owner, name, v["version"], lookup.viewer)
    lods = [LodRow(i, row, preview.previewable(row)) for i, row in enumerate(stored.lods)]
    open_lods = [r for r in lods if r.previewable]
    shown = next((r for r in open_lods if r.index == lod), None) or min(open_lods, key=lambda r: r.lod.bytes,
                                                                       default=None)
    root = registry.metadata_file("1.root.json")
    login = f"arf login {base_url} --token-stdin --root-sha256 {hashlib.sha256(root).hexdigest()}"
    return PackagePage(
        owner, name, f"{owner}/{name}", pkg, v, version is None, stored, checked, licence_lines(stored.metadata),
        lods, shown, list(stored.sequences) if shown is not None else [],
        f"arf pull {owner}/{name}@{v['version']}", login,
        f"/-/download/{owner}/{name}/{v['version']}")
