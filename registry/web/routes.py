"""The page routes (docs/registry.md, "Web pages"), kept out of the OpenAPI schema.

Addresses: `/` (home: search box, recent avatars), `/search?q=TEXT`, `/OWNER` (owner page),
`/OWNER/NAME` (latest version), `/OWNER/NAME/VERSION`, `/OWNER/NAME/-/request` (access
requests and their approval; the forms are `registry.web.flow`'s), and everything else of the
site under `/-/` (`/-/login`, `/-/logout`, `/-/account`, `/-/download/...`, `/-/licence/...`,
`/-/static/...`, `/-/three/...`, `/-/preview/...`):
`-` cannot begin an owner name, so no owner is shadowed. The API's own prefixes (`api`, `tuf`)
and `search` are not owners here: `/api/...` and `/tuf/...` paths the API does not know get the
API's JSON 404, never a page. The routes are mounted after the API's, so an API path always
wins.

Every page is rendered by Jinja2 with autoescaping on for every template, so names and
descriptions from avatar metadata (untrusted: HTML, scripts, bidi overrides) are text.
Bidirectional-override characters are also isolated (`<bdi>` in the templates). Forms are
POSTs with a CSRF token (`registry.web.session`).
"""

from __future__ import annotations

import urllib.parse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from jinja2 import Environment, FileSystemLoader, select_autoescape
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from registry.deps import authenticate_request
from registry.errors import RegistryError
from registry.service import Principal, Registry
from registry.web import flow, preview, standing, vendor
from registry.web.headers import SecurityHeaders
from registry.web.session import CSRF_COOKIE, SESSION_COOKIE, SESSION_SECONDS, Sessions
from registry.web.views import Lookup, default_version, package_page

__all__ = ["RESERVED", "mount"]

HERE = Path(__file__).resolve().parent
STATIC = HERE / "static"
RESERVED = frozenset({"api", "tuf", "search", "-"})
_STATIC_TYPES = {".css": "text/css; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".svg": "image/svg+xml"}
_FORM_FIELDS = 20  # our forms have at most four; more is not one of our forms


def _environment() -> Environment:
    env = Environment(loader=FileSystemLoader(HERE / "templates"), autoescape=select_autoescape(default=True,
                      default_for_string=True), trim_blocks=True, lstrip_blocks=True)
    env.filters["size"] = _size
    return env


def _size(n: int) -> str:
    value = float(n)
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{int(value)} bytes" if unit == "bytes" else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


class Pages:
    def __init__(self, registry: Registry) -> None:
        self.registry = registry
        self.env = _environment()
        self.sessions = Sessions(registry.settings.keys_dir / "web-session.key")

    # --- rendering ---------------------------------------------------------------------------

    def render(self, request: Request, template: str, status: int = 200, viewer: Principal | None = None,
               **context: Any) -> Response:
        seed, new = self.sessions.csrf_seed(request)
        body = self.env.get_template(template).render(
            viewer=viewer, csrf=self.sessions.csrf_token(seed), three=vendor.three_dir() is not None,
            query=context.pop("query", ""), **context)
        response = HTMLResponse(body, status_code=status, headers={"Cache-Control": "no-store"})
        if new:
            self.sessions.set_cookie(response, request, CSRF_COOKIE, seed, max_age=SESSION_SECONDS, same_site="strict")
        return response

    def error(self, request: Request, e: RegistryError, viewer: Principal | None, back: str | None = None) -> Response:
        """An error page for a browser; for a client that does not ask for HTML (the API's
        clients, scripts), the API's OCI-shaped JSON body with the same status. A refusal shows
        the service's message and, for a policy denial, its rule and reason (`detail.rule`,
        `detail.reason`); a 404 says only "not found", as for an avatar never published."""
        if "text/html" not in request.headers.get("accept", ""):
            return JSONResponse(e.body(), status_code=e.status, headers=e.headers)
        status = 404 if e.oci_code in ("NAME_UNKNOWN", "NAME_INVALID", "BLOB_UNKNOWN") else e.status
        title = "Not found" if status == 404 else "Refused" if status in (401, 403) else "Error"
        message = "There is no such page or avatar here." if status == 404 else e.message
        rule = e.detail.get("rule") if status != 404 else None
        reason = e.detail.get("reason") if status != 404 else None
        return self.render(request, "error.html", status=status, viewer=viewer, title=title, message=message,
                           rule=rule, reason=reason, back=back, login=status == 401)

    def account(self, request: Request, viewer: Principal, status: int = 200, **context: Any) -> Response:
        """The account page: keys, tokens, licences; `context` adds a problem, a new token, a key."""
        context.setdefault("problem", None)
        return self.render(request, "account.html", status=status, viewer=viewer,
                           account=standing.account(self.registry, viewer), **context)

    def package(self, request: Request, viewer: Principal | None, owner: str, name: str, version: str | None,
                lod: int | None) -> Response:
        page = package_page(Lookup(self.registry, viewer), owner, name, version, _base_url(request), lod)
        panel = standing.access_panel(self.registry, viewer, owner, name, page.version)
        return self.render(request, "package.html", viewer=viewer, page=page, access=panel)

    def request_page(self, request: Request, viewer: Principal | None, owner: str, name: str,
                     status: int = 200) -> Response:
        """The access page of a package: the viewer's request, or (to a manager) every request."""
        pkg = Lookup(self.registry, viewer).package(owner, name)
        latest = default_version(pkg)
        panel = standing.access_panel(self.registry, viewer, owner, name, latest)
        return self.render(request, "request.html", status=status, viewer=viewer, owner=owner, name=name,
                           package=pkg, latest=latest, access=panel)

    async def page(self, request: Request, make: Callable[[Principal | None], Response]) -> Response:
        """Run a page's blocking work in the thread pool; a registry refusal is an HTML error page."""
        def run() -> Response:
            viewer = self.sessions.viewer(self.registry, request)
            try:
                return make(viewer)
            except RegistryError as e:
                return self.error(request, e, viewer)

        return await run_in_threadpool(run)

    async def form(self, request: Request) -> dict[str, str]:
        """An url-encoded form body, with its CSRF token checked. The body is bounded while it
        is read, by `registry_max_json_body` (`registry.app.BodyLimit`, every non-chunk body)."""
        if request.headers.get("content-type", "").split(";")[0].strip() != "application/x-www-form-urlencoded":
            raise RegistryError("UNSUPPORTED", "a form is sent as application/x-www-form-urlencoded", status=415)
        body = await request.body()
        try:
            fields = urllib.parse.parse_qs(body.decode("utf-8"), keep_blank_values=True, max_num_fields=_FORM_FIELDS,
                                           strict_parsing=False)
        except (UnicodeDecodeError, ValueError):
            raise RegistryError("MANIFEST_INVALID", "the form cannot be read", field="body") from None
        out = {k: v[0] for k, v in fields.items() if v}
        self.sessions.check_csrf(request, out.get("csrf"))
        return out

    async def act(self, request: Request, run: Callable[[Principal, dict[str, str]], Response], *,
                  back: str | None = None,
                  refused: Callable[[Principal, RegistryError], Response] | None = None) -> Response:
        """A form's action, in order: the form is read and its CSRF token checked (a refusal is
        an error page, nothing runs); the viewer is signed in (401 page otherwise); `run` does
        the work through the service. A refusal by the service is `refused`'s page when given,
        else an error page with its rule and reason and a link `back`."""
        try:
            fields = await self.form(request)
            problem = None
        except RegistryError as e:
            fields, problem = {}, e

        def work() -> Response:
            viewer = self.sessions.viewer(self.registry, request)
            if problem is not None:
                return self.error(request, problem, viewer, back)
            if viewer is None:
                return self.error(request, RegistryError("UNAUTHORIZED", "log in first: this needs a signed-in "
                                                         "account (your session ended or never began)"), None, back)
            try:
                return run(viewer, fields)
            except RegistryError as e:
                return refused(viewer, e) if refused is not None else self.error(request, e, viewer, back)

        return await run_in_threadpool(work)


def _not_api(*parts: str) -> None:
    """Paths under the API's prefixes are the API's: its JSON 404, never a page."""
    if parts and parts[0] in RESERVED:
        raise StarletteHTTPException(404, "no such route")


def _base_url(request: Request) -> str:
    return str(request.base_url).rstrip("/")


def mount(app: FastAPI, registry: Registry) -> None:
    """Add the pages, their static files and the security headers to `app` (after its API routes)."""
    pages = Pages(registry)
    router = APIRouter(include_in_schema=False)
    app.state.pages = pages

    @router.get("/", response_class=HTMLResponse)
    async def home(request: Request) -> Response:
        return await pages.page(request, lambda viewer: pages.render(
            request, "home.html", viewer=viewer, recent=Lookup(registry, viewer).recent()))

    @router.get("/search", response_class=HTMLResponse)
    async def search(request: Request, q: str = "") -> Response:
        def make(viewer: Principal | None) -> Response:
            try:
                results = Lookup(registry, viewer).search(q)
                problem = None
            except RegistryError as e:
                results, problem = [], e.message
            return pages.render(request, "search.html", status=400 if problem else 200, viewer=viewer, query=q,
                                results=results, problem=problem)

        return await pages.page(request, make)

    # --- session -------------------------------------------------------------------------------

    @router.get("/-/login", response_class=HTMLResponse)
    async def login_form(request: Request) -> Response:
        return await pages.page(request, lambda viewer: pages.render(request, "login.html", viewer=viewer,
                                                                     problem=None))

    @router.post("/-/login", response_class=HTMLResponse)
    async def login(request: Request) -> Response:
        try:
            fields = await pages.form(request)
        except RegistryError as e:
            return pages.error(request, e, None)
        token = fields.get("token", "").strip()

        def check() -> Response:
            try:
                authenticate_request(request, token)  # a failure counts towards the address's lockout
            except RegistryError as e:
                return pages.render(request, "login.html", status=401, viewer=None, problem=e.message)
            response = RedirectResponse("/-/account", status_code=303)
            pages.sessions.set_cookie(response, request, SESSION_COOKIE, pages.sessions.seal(token),
                                      max_age=SESSION_SECONDS)
            return response

        return await run_in_threadpool(check)

    @router.post("/-/logout")
    async def logout(request: Request) -> Response:
        try:
            await pages.form(request)
        except RegistryError as e:
            return pages.error(request, e, None)
        response = RedirectResponse("/", status_code=303)
        pages.sessions.clear_cookie(response, request, SESSION_COOKIE)
        return response

    @router.get("/-/account", response_class=HTMLResponse)
    async def account(request: Request) -> Response:
        def make(viewer: Principal | None) -> Response:
            if viewer is None:
                return RedirectResponse("/-/login", status_code=303)
            return pages.account(request, viewer)

        return await pages.page(request, make)

    flow.routes(router, pages, _not_api)

    # --- files ---------------------------------------------------------------------------------

    @router.get("/-/static/{filename}")
    def static(filename: str) -> Response:
        path = STATIC / filename
        kind = _STATIC_TYPES.get(path.suffix)
        if kind is None or "/" in filename or filename.startswith(".") or not path.is_file():
            raise StarletteHTTPException(404, "no such file")
        return Response(path.read_bytes(), media_type=kind, headers={"Cache-Control": "no-cache"})

    @router.get("/-/three/{path:path}")
    def three(path: str) -> Response:
        data = vendor.three_file(path)
        if data is None:
            raise StarletteHTTPException(404, "no such file")
        return Response(data, media_type="text/javascript; charset=utf-8",
                        headers={"Cache-Control": "public, max-age=86400"})

    def _preview(request: Request, owner: str, name: str, version: str) -> Principal | None:
        """A preview is of a version the viewer may see: the same lookup as the page's."""
        viewer = pages.sessions.viewer(registry, request)
        Lookup(registry, viewer).version(owner, name, version)
        return viewer

    @router.get("/-/preview/{owner}/{name}/{version}/{lod:int}.glb")
    def preview_glb(request: Request, owner: str, name: str, version: str, lod: int) -> Response:
        viewer = _preview(request, owner, name, version)
        data = preview.glb(registry, owner, name, version, lod, viewer)
        return Response(data, media_type="model/gltf-binary", headers={"Cache-Control": "private, max-age=3600"})

    @router.get("/-/preview/{owner}/{name}/{version}/{lod:int}-{view}.png")
    def preview_png(request: Request, owner: str, name: str, version: str, lod: int, view: str) -> Response:
        viewer = _preview(request, owner, name, version)
        data = preview.png(registry, owner, name, version, lod, view, viewer)
        return Response(data, media_type="image/png", headers={"Cache-Control": "private, max-age=3600"})

    # --- owners and packages (last: they take any first path segment) --------------------------

    @router.get("/{owner}", response_class=HTMLResponse)
    async def owner_page(request: Request, owner: str) -> Response:
        _not_api(owner)

        def make(viewer: Principal | None) -> Response:
            packages, keys, exists = Lookup(registry, viewer).owner(owner)
            if not packages and not exists:
                raise RegistryError("NAME_UNKNOWN", "no such owner")
            return pages.render(request, "owner.html", viewer=viewer, owner=owner, packages=packages, keys=keys)

        return await pages.page(request, make)

    @router.get("/{owner}/{name}/-/request", response_class=HTMLResponse)
    async def request_page(request: Request, owner: str, name: str) -> Response:
        _not_api(owner)
        return await pages.page(request, lambda viewer: pages.request_page(request, viewer, owner, name))

    @router.get("/{owner}/{name}", response_class=HTMLResponse)
    async def package(request: Request, owner: str, name: str, lod: int | None = None) -> Response:
        _not_api(owner)
        return await pages.page(request, lambda viewer: pages.package(request, viewer, owner, name, None, lod))

    @router.get("/{owner}/{name}/{version}", response_class=HTMLResponse)
    async def version(request: Request, owner: str, name: str, version: str, lod: int | None = None) -> Response:
        _not_api(owner)
        return await pages.page(request, lambda viewer: pages.package(request, viewer, owner, name, version, lod))

    app.include_router(router)
    app.add_middleware(SecurityHeaders)
