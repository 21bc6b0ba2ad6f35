"""What the access flow shows a viewer: where they stand with a package and what they hold.

Read through the service calls the API's access routes use (`Sharing.standing`, the rule of
`take_licence`; `Sharing.access_info`, `GET /api/v1/access/OWNER/NAME`; `Sharing.licences`,
`GET /api/v1/licences`; `accounts.list_tokens`, `GET /api/v1/tokens`), so a page shows what the
API would answer the same account and decides nothing itself: a form a page offers is only an
offer, the service refuses what it refuses and the page renders that refusal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from registry import accounts
from registry.service import Principal, Registry

__all__ = ["AccessPanel", "Account", "access_panel", "account"]


@dataclass(frozen=True)
class AccessPanel:
    owner: str
    name: str
    version: str | None
    visibility: str
    signed_in: bool
    manager: bool
    request: str | None  # the viewer's own request: None (never asked), pending, approved, rejected
    may_license: bool  # whether take_licence would issue one to the viewer
    needs_licence: bool  # gated, or the version holds protected items: a download needs a live licence
    licences: list[dict[str, Any]] = field(default_factory=list)  # the viewer's live ones on this version
    requests: list[dict[str, Any]] = field(default_factory=list)  # for a manager, every request; else the own one

    @property
    def gated(self) -> bool:
        return self.visibility == "gated"

    @property
    def pending(self) -> list[dict[str, Any]]:
        return [r for r in self.requests if r["status"] == "pending"]


def access_panel(registry: Registry, viewer: Principal | None, owner: str, name: str,
                 version: dict[str, Any] | None) -> AccessPanel:
    """The viewer's standing with `owner/name` (and with `version`, when one is shown)."""
    sharing = registry.sharing
    standing = sharing.standing(viewer, owner, name)
    info = sharing.access_info(viewer, owner, name)
    held: list[dict[str, Any]] = []
    if viewer is not None and version is not None:
        held = [x for x in sharing.licences(viewer) if x["user"] == viewer.user and x["live"]
                and x["name"] == standing["name"] and x["version"] == version["version"]]
    protected = bool(version and version.get("protected"))
    return AccessPanel(owner, name, None if version is None else version["version"], standing["visibility"],
                       viewer is not None, standing["manager"], standing["request"], standing["mayLicense"],
                       standing["visibility"] == "gated" or protected, held, info["requests"])


@dataclass(frozen=True)
class Account:
    keys: list[dict[str, Any]]
    tokens: list[dict[str, Any]]
    held: list[dict[str, Any]]  # licences the viewer holds
    granted: list[dict[str, Any]]  # licences others hold on the viewer's packages


def account(registry: Registry, viewer: Principal) -> Account:
    licences = registry.sharing.licences(viewer)
    return Account(registry.list_keys(viewer.user), accounts.list_tokens(registry.db, viewer),
                   [x for x in licences if x["user"] == viewer.user],
                   [x for x in licences if x["user"] != viewer.user])
