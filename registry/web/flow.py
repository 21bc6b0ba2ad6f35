"""The access flow's forms and the browser's download (issue 16 item 4), over the API's service calls.

Every action is a POST of an url-encoded form carrying the CSRF token, run by `Pages.act`
(CSRF first, then a signed-in viewer, then the work), and calls the method the API route for
the same action calls, with the viewer the session cookie names:

| page action | service call | API route |
|---|---|---|
| `POST /OWNER/NAME/-/request` (message) | `Sharing.request` | `POST /api/v1/access/OWNER/NAME/requests` |
| `POST /OWNER/NAME/-/request/USER/approve` or `reject` | `Sharing.decide_request` | `POST .../requests/USER/approve` |
| `POST /-/licence/OWNER/NAME/VERSION` (days) | `Sharing.take_licence` | `POST /api/v1/packages/.../licences` |
| `POST /-/licences/ID/revoke` | `Sharing.revoke_licence` | `POST /api/v1/licences/ID/revoke` |
| `POST /-/account/tokens` (name, scopes, days) | `accounts.create_token` | `POST /api/v1/tokens` |
| `POST /-/account/tokens/ID/revoke` | `accounts.revoke_token` | `DELETE /api/v1/tokens/ID` |
| `POST /-/account/keys` (name, pem) | `Registry.register_key` | `POST /api/v1/keys` |
| `POST /-/account/keys/KEYID/revoke` | `Registry.revoke_key` | `POST /api/v1/keys/KEYID/revoke` |
| `GET /-/download/OWNER/NAME/VERSION` | `Registry.blob_for` | `GET /api/v1/packages/OWNER/NAME/VERSION/download` |

So no rule has a second copy here: a refusal is the service's, rendered with its message and,
for a policy denial, its rule and reason. The download is the one GET: it changes nothing, and
it authenticates by the session cookie because a browser following a link sends no bearer
token; the API's routes never read the cookie (`registry.deps` reads only `Authorization`).
Form fields are parsed here (a whole number for days, scopes split on spaces and commas); every
bound on them is the service's.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated

from fastapi import APIRouter, Path, Request
from fastapi.responses import RedirectResponse, Response
from starlette.concurrency import run_in_threadpool

from registry import accounts
from registry.blobserve import blob_response
from registry.errors import RegistryError
from registry.service import Principal

if TYPE_CHECKING:
    from registry.web.routes import Pages

__all__ = ["routes"]

_NUMBER = re.compile(r"[0-9]{1,6}")
TokenId = Annotated[int, Path(ge=1, le=2**31 - 1)]


def _whole(fields: dict[str, str], name: str) -> int | None:
    """A form's whole-number field (None when left empty); its range is the service's to check."""
    value = fields.get(name, "").strip()
    if not value:
        return None
    if not _NUMBER.fullmatch(value):
        raise RegistryError("MANIFEST_INVALID", f"{name} is a whole number of days", field=name)
    return int(value)


def _see(path: str) -> Response:
    """After an action, the page that shows its result (POST, redirect, GET)."""
    return RedirectResponse(path, status_code=303)


def routes(router: APIRouter, pages: Pages, not_api: Callable[[str], None]) -> None:
    """Add the flow's routes to the pages' router; `not_api` refuses an owner that is an API prefix."""
    registry = pages.registry
    sharing = registry.sharing

    # --- access requests -----------------------------------------------------------------------

    @router.post("/{owner}/{name}/-/request")
    async def send_request(request: Request, owner: str, name: str) -> Response:
        not_api(owner)

        def run(viewer: Principal, fields: dict[str, str]) -> Response:
            message = fields.get("message", "").strip() or None
            sharing.request(viewer, owner, name, message)
            return _see(f"/{owner}/{name}#access")

        return await pages.act(request, run, back=f"/{owner}/{name}")

    @router.post("/{owner}/{name}/-/request/{user}/{decision}")
    async def decide(request: Request, owner: str, name: str, user: str, decision: str) -> Response:
        not_api(owner)
        if decision not in ("approve", "reject"):
            return pages.error(request, RegistryError("NAME_UNKNOWN", "no such action"), None)

        def run(viewer: Principal, fields: dict[str, str]) -> Response:
            sharing.decide_request(viewer, owner, name, user, decision == "approve")
            return _see(f"/{owner}/{name}/-/request")

        return await pages.act(request, run, back=f"/{owner}/{name}/-/request")

    # --- licences and the download -----------------------------------------------------------

    @router.post("/-/licence/{owner}/{name}/{version}")
    async def take_licence(request: Request, owner: str, name: str, version: str) -> Response:
        def run(viewer: Principal, fields: dict[str, str]) -> Response:
            days = _whole(fields, "days")
            sharing.take_licence(viewer, owner, name, version, 30 if days is None else days)
            return _see(f"/{owner}/{name}/{version}#access")

        return await pages.act(request, run, back=f"/{owner}/{name}/{version}")

    @router.post("/-/licences/{licence_id}/revoke")
    async def revoke_licence(request: Request, licence_id: str) -> Response:
        def run(viewer: Principal, fields: dict[str, str]) -> Response:
            sharing.revoke_licence(viewer, licence_id)
            return _see("/-/account#licences")

        return await on_account(request, run)

    @router.get("/-/download/{owner}/{name}/{version}")
    async def download(request: Request, owner: str, name: str, version: str) -> Response:
        def run() -> Response:
            viewer = pages.sessions.viewer(registry, request)
            try:
                sha, size = registry.blob_for(owner, name, version, viewer, route="web-download")
            except RegistryError as e:
                return pages.error(request, e, viewer, back=f"/{owner}/{name}/{version}")
            response = blob_response(registry, sha, size, request, redirect=True)
            response.headers["Content-Disposition"] = f'attachment; filename="{name}-{version}.arf"'
            response.headers["Cache-Control"] = "private, no-store"
            return response

        return await run_in_threadpool(run)

    # --- the account: tokens and keys ----------------------------------------------------------

    def _account_problem(request: Request, viewer: Principal, e: RegistryError) -> Response:
        problem = e.message
        if e.detail.get("rule"):
            problem += f" (rule {e.detail['rule']}: {e.detail.get('reason', '')})"
        return pages.account(request, viewer, status=e.status, problem=problem)

    async def on_account(request: Request, run: Callable[[Principal, dict[str, str]], Response]) -> Response:
        """An account action: a refusal is shown on the account page, where the form was."""
        return await pages.act(request, run, refused=lambda viewer, e: _account_problem(request, viewer, e))

    @router.post("/-/account/tokens")
    async def create_token(request: Request) -> Response:
        def run(viewer: Principal, fields: dict[str, str]) -> Response:
            scopes = [s for s in re.split(r"[\s,]+", fields.get("scopes", "")) if s]
            label = fields.get("name", "").strip() or None
            created = accounts.create_token(registry.db, viewer, scopes, label, _whole(fields, "days"))
            return pages.account(request, viewer, status=201, created=created)

        return await on_account(request, run)

    @router.post("/-/account/tokens/{token_id}/revoke")
    async def revoke_token(request: Request, token_id: TokenId) -> Response:
        def run(viewer: Principal, fields: dict[str, str]) -> Response:
            accounts.revoke_token(registry.db, viewer, token_id)
            return _see("/-/account#tokens")  # the session's own token: the account page sends to login

        return await on_account(request, run)

    @router.post("/-/account/keys")
    async def add_key(request: Request) -> Response:
        def run(viewer: Principal, fields: dict[str, str]) -> Response:
            added = registry.register_key(viewer, fields.get("name", "").strip(), fields.get("pem", ""))
            return pages.account(request, viewer, added=added)

        return await on_account(request, run)

    @router.post("/-/account/keys/{keyid}/revoke")
    async def revoke_key(request: Request, keyid: str) -> Response:
        def run(viewer: Principal, fields: dict[str, str]) -> Response:
            registry.revoke_key(viewer, keyid)
            return _see("/-/account#keys")

        return await on_account(request, run)

