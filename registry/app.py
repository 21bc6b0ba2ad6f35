"""The HTTP API (FastAPI on uvicorn): the routes of docs/registry.md over `registry.service`.

Every refusal is a JSON body in the OCI shape (`registry.errors`), including unknown routes,
wrong methods, malformed JSON and bodies over their bound, which `BodyLimit` stops while
reading (a request body is never read past its bound). Blocking work (database, files,
verification) runs in the thread pool; only the chunk upload is async, so it can read the
request body as it arrives.
"""

from __future__ import annotations

import functools
import gzip
import logging
import re
from typing import Annotated, Any

from fastapi import FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response, StreamingResponse
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from registry import api_models as m
from registry import audit
from registry.accounts import Principal
from registry.audit import client_address
from registry.blobserve import blob_response
from registry.deps import Auth, MaybeAuth, maybe_principal
from registry.errors import RegistryError
from registry.ratelimit import RateLimiter
from registry.service import Registry, crash_point
from registry.uploads import parse_content_range
from registry.web import mount as mount_pages

__all__ = ["create_app"]

logger = logging.getLogger("registry")

_CHUNK = 1 << 20  # bytes per read/write while streaming bodies
_UPLOAD_PATCH = re.compile(r"/api/v1/uploads/[^/]+")

ERR = {"model": m.ErrorBody}


def _errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    return {c: ERR for c in codes}


class BodyLimit:
    """Refuse a request body past its bound while reading it: a chunk PATCH may carry
    `registry_max_chunk_bytes`, everything else `registry_max_json_body`."""

    def __init__(self, app: ASGIApp, registry: Registry) -> None:
        self.app = app
        self.chunk = registry.limits.registry_max_chunk_bytes
        self.json = registry.limits.registry_max_json_body

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        is_chunk = scope["method"] == "PATCH" and _UPLOAD_PATCH.fullmatch(scope["path"]) is not None
        limit = self.chunk if is_chunk else self.json
        limit_name = "registry_max_chunk_bytes" if is_chunk else "registry_max_json_body"
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > limit or declared < 0:
                    await _send_error(send, RegistryError(
                        "SIZE_INVALID", f"a request body here is at most {limit} bytes ({limit_name})",
                        limit=limit_name, maximum=limit))
                    return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise _TooLarge(limit, limit_name)
            return message

        try:
            await self.app(scope, limited, send)
        except _TooLarge as e:
            await _send_error(send, RegistryError("SIZE_INVALID", f"a request body here is at most {e.limit} "
                                                  f"bytes ({e.name})", limit=e.name, maximum=e.limit))


class _TooLarge(Exception):
    def __init__(self, limit: int, name: str) -> None:
        self.limit = limit
        self.name = name


async def _send_error(send: Send, error: RegistryError) -> None:
    response = _error_response(error)
    try:
        await send({"type": "http.response.start", "status": response.status_code,
                    "headers": response.raw_headers})
        await send({"type": "http.response.body", "body": response.body})
    except Exception:  # the response had started: nothing more can be said
        logger.info("request body over its bound after the response started")


def _error_response(error: RegistryError) -> JSONResponse:
    return JSONResponse(error.body(), status_code=error.status, headers=error.headers)


#: refusals with a line of their own where they are decided (`auth.failed`, `access.denied`,
#: `access.hidden`) or that change nothing an account asked for (rate limits, not found)
_AUDITED_ELSEWHERE = frozenset({"UNAUTHORIZED", "DENIED", "TOOMANYREQUESTS"})


async def _audit_refusal(registry: Registry, request: Request, error: RegistryError) -> None:
    """A state-changing request an account made and the registry refused (a bad name, a size
    or digest over its limit, an immutable version: SECURITY.md 10 D5, D9, D10) gets one
    `request.refused` line: actor, token id, route, code and reason. Anonymous requests are
    refused at authentication (`auth.failed`); the rate limits bound how fast lines come."""
    who = getattr(request.state, "principal", None)
    if (who is None or request.method in ("GET", "HEAD", "OPTIONS") or error.oci_code in _AUDITED_ELSEWHERE
            or error.status == 404 or error.status >= 500):
        return
    name, version = error.detail.get("name"), error.detail.get("version")
    await run_in_threadpool(
        audit.append_alone, registry.db, "request.refused", actor=who.user,
        package=name[:200] if isinstance(name, str) else None,
        version=version[:64] if isinstance(version, str) else None,
        route=request.url.path[:200], method=request.method, code=error.oci_code, status=error.status,
        reason=error.message[:300], tokenId=who.token_id)


class AbuseLimit:
    """Rate limits and lockout before any route (registry.ratelimit); also records the source
    address for the audit log."""

    def __init__(self, app: ASGIApp, limiter: RateLimiter) -> None:
        self.app = app
        self.limiter = limiter

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        address = (scope.get("client") or ("unknown", 0))[0]
        token = None
        for name, value in scope.get("headers", []):
            if name == b"authorization":
                scheme, _, rest = value.decode("latin-1").partition(" ")
                token = rest.strip() if scheme.lower() == "bearer" else None
        wait = self.limiter.check(address, token)
        if wait:
            await _send_error(send, RegistryError("TOOMANYREQUESTS", f"too many requests; retry in {wait} s",
                                                  headers={"Retry-After": str(wait)}, retryAfter=wait))
            return
        client_address.set(address[:64])
        await self.app(scope, receive, send)




def create_app(registry: Registry) -> FastAPI:
    app = FastAPI(title="arfsec registry", version="1", summary="Publish and pull ARF avatars through a "
                  "TUF-signed index", openapi_url="/api/v1/openapi.json", docs_url=None, redoc_url=None)
    app.state.registry = registry
    settings = registry.settings
    app.state.limiter = RateLimiter(settings.rate_per_address, settings.rate_per_token,
                                    settings.auth_failures_per_minute)
    app.add_middleware(BodyLimit, registry=registry)
    app.add_middleware(AbuseLimit, limiter=app.state.limiter)

    @app.exception_handler(RegistryError)
    async def _registry_error(request: Request, exc: RegistryError) -> JSONResponse:
        await _audit_refusal(registry, request, exc)
        return _error_response(exc)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        first = exc.errors()[0] if exc.errors() else {}
        where = ".".join(str(p) for p in first.get("loc", ()))
        code = "NAME_INVALID" if any(p in ("name", "version", "owner") for p in first.get("loc", ())) \
            else "MANIFEST_INVALID"
        error = RegistryError(code, f"invalid request: {where}: {first.get('msg', 'invalid')}", field=where)
        await _audit_refusal(registry, request, error)
        return _error_response(error)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "NAME_UNKNOWN", 405: "UNSUPPORTED", 401: "UNAUTHORIZED", 403: "DENIED"}.get(exc.status_code,
                                                                                                "UNSUPPORTED")
        body = {"errors": [{"code": code, "message": str(exc.detail), "detail": {}}]}
        return JSONResponse(body, status_code=exc.status_code, headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _unexpected(_request: Request, exc: Exception) -> JSONResponse:
        logger.exception("internal error")
        body = {"errors": [{"code": "UNKNOWN", "message": "internal error; nothing was changed", "detail": {}}]}
        return JSONResponse(body, status_code=500)

    @app.get("/api/v1/registry", response_model=m.RegistryInfo)
    def registry_info() -> dict[str, Any]:
        return registry.registry_info()

    @app.get("/api/v1/whoami", response_model=m.WhoAmI, responses=_errors(401))
    def whoami(who: Auth) -> dict[str, Any]:
        return {"user": who.user, "scopes": list(who.scopes)}

    @app.post("/api/v1/keys", status_code=201, response_model=m.KeyCreated, responses=_errors(400, 401, 403))
    def register_key(body: m.KeyIn, who: Auth) -> dict[str, Any]:
        return registry.register_key(who, body.name, body.publicKeyPem)

    @app.get("/api/v1/keys", response_model=m.KeyList, responses=_errors(400))
    def list_keys(user: Annotated[str | None, Query(max_length=64)] = None) -> dict[str, Any]:
        return {"keys": registry.list_keys(user)}

    @app.get("/api/v1/keys/{keyid}", response_model=m.KeyOut, responses=_errors(404))
    def get_key(keyid: str) -> dict[str, Any]:
        return registry.get_key(keyid)

    @app.post("/api/v1/uploads", status_code=202, response_model=m.UploadOut, responses=_errors(400, 401, 403))
    def start_upload(body: m.UploadIn, who: Auth) -> dict[str, Any]:
        return registry.start_upload(who, body.name, body.version, body.size)

    @app.get("/api/v1/uploads/{upload_id}", response_model=m.UploadStatus, responses=_errors(401, 404))
    def upload_status(upload_id: str, who: Auth) -> dict[str, Any]:
        return registry.upload_status(who, upload_id)

    @app.patch("/api/v1/uploads/{upload_id}", status_code=202, response_model=m.UploadOffset,
               responses=_errors(400, 401, 404, 416),
               openapi_extra={"requestBody": {"required": True, "content": {
                   "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}})
    async def upload_chunk(upload_id: str, request: Request, who: Auth) -> Any:
        return await _chunk(registry, who, upload_id, request)

    @app.put("/api/v1/uploads/{upload_id}", status_code=201, response_model=m.VersionOut,
             responses=_errors(400, 401, 403, 404, 409, 503))
    def finalize(upload_id: str, who: Auth,
                 digest: Annotated[str | None, Query(max_length=80)] = None,
                 visibility: Annotated[m.Visibility | None, Query()] = None) -> dict[str, Any]:
        return registry.finalize(who, upload_id, digest, visibility)

    @app.delete("/api/v1/uploads/{upload_id}", status_code=204, responses=_errors(401, 404))
    def cancel_upload(upload_id: str, who: Auth) -> Response:
        registry.cancel_upload(who, upload_id)
        return Response(status_code=204)

    @app.get("/api/v1/search", response_model=m.SearchOut, responses=_errors(400))
    def search(who: MaybeAuth, q: Annotated[str, Query(max_length=256)] = "") -> dict[str, Any]:
        return {"results": registry.search(q, who)}

    @app.get("/api/v1/packages/{owner}/{name}", response_model=m.PackageOut, responses=_errors(400, 401, 403, 404))
    def package(owner: str, name: str, who: MaybeAuth) -> dict[str, Any]:
        return registry.package(owner, name, who)

    @app.get("/api/v1/packages/{owner}/{name}/{version}", response_model=m.VersionOut,
             responses=_errors(400, 401, 403, 404))
    def version(owner: str, name: str, version: str, who: MaybeAuth) -> dict[str, Any]:
        return registry.version(owner, name, version, who)

    @app.post("/api/v1/packages/{owner}/{name}/{version}/yank", response_model=m.VersionOut,
              responses=_errors(400, 401, 403, 404))
    def yank(owner: str, name: str, version: str, body: m.YankIn, who: Auth) -> dict[str, Any]:
        return registry.yank(who, owner, name, version, body.reason)

    @app.get("/api/v1/packages/{owner}/{name}/{version}/download", response_class=Response,
             responses={200: {"content": {"application/octet-stream": {}}}, 206: {"description": "a range"},
                        307: {"description": "redirect to a short-lived presigned URL"},
                        **_errors(400, 401, 403, 404, 416, 503)})
    async def download(owner: str, name: str, version: str, request: Request) -> Response:
        def run() -> Response:
            sha, size = registry.blob_for(owner, name, version, maybe_principal(request))
            return blob_response(registry, sha, size, request, redirect=True)

        return await run_in_threadpool(run)  # one worker-thread hop for the token, the checks and the bytes

    @app.get("/api/v1/packages/{owner}/{name}/{version}/entries/{entry:path}", response_class=Response,
             responses={200: {"content": {"application/octet-stream": {}}}, **_errors(400, 401, 403, 404, 503)})
    def entry(owner: str, name: str, version: str, entry: str, who: MaybeAuth) -> Response:
        length, body = registry.entry(owner, name, version, entry, who)
        return StreamingResponse(body, media_type="application/octet-stream",
                                 headers={"Content-Length": str(length)})

    @app.get("/tuf/metadata/{filename}", response_class=Response,
             responses={200: {"content": {"application/json": {}}}, **_errors(401, 403, 404)})
    def tuf_metadata(filename: str, request: Request, who: MaybeAuth) -> Response:
        data = registry.metadata_file(filename, who)
        headers = {"Cache-Control": "no-cache", "Vary": "Accept-Encoding"}
        if len(data) > 1024 and "gzip" in request.headers.get("accept-encoding", ""):
            # metadata is JSON full of hex and repeated names: gzip cuts what a client downloads
            # several times over; the client's length caps apply to the decoded bytes
            headers["Content-Encoding"] = "gzip"
            return Response(_gzip(data), media_type="application/json", headers=headers)
        return Response(data, media_type="application/json", headers=headers)

    @app.get("/tuf/targets/{path:path}", response_class=Response,
             responses={200: {"content": {"application/octet-stream": {}}}, 206: {"description": "a range"},
                        **_errors(401, 403, 404, 416, 503)})
    async def tuf_target(path: str, request: Request) -> Response:
        def run() -> Response:
            sha, size = registry.blob_for_target(path, maybe_principal(request))
            return blob_response(registry, sha, size, request, redirect=False)

        return await run_in_threadpool(run)

    from registry.routes_access import access_router

    app.include_router(access_router(registry))
    mount_pages(app, registry)  # the HTML pages (registry/web): after every API route, out of the schema
    return app


async def _chunk(registry: Registry, who: Principal, upload_id: str, request: Request) -> Any:
    row = await run_in_threadpool(registry.upload_row, who, upload_id)
    rng = parse_content_range(request.headers.get("content-range"))
    if rng.total != int(row.size):
        raise RegistryError("SIZE_INVALID", f"Content-Range total {rng.total} is not the upload's size {row.size}",
                            field="Content-Range", size=int(row.size))
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) != rng.length:
        raise RegistryError("SIZE_INVALID", f"Content-Length {declared} is not the Content-Range's {rng.length} "
                            "bytes", field="Content-Length")
    staged = await run_in_threadpool(registry.staging.acquire, upload_id)
    try:
        if rng.start != staged.offset:
            headers = {"Range": f"bytes=0-{staged.offset - 1}"} if staged.offset else {}
            raise RegistryError("BLOB_UPLOAD_INVALID", f"this chunk starts at {rng.start}; the upload is at "
                                f"{staged.offset}", status=416, headers=headers, offset=staged.offset)
        await run_in_threadpool(staged.begin)
        try:
            got = 0
            pending: list[bytes] = []
            held = 0
            first = True
            async for piece in request.stream():
                got += len(piece)
                if got > rng.length:
                    raise RegistryError("SIZE_INVALID", f"the body is longer than the Content-Range's {rng.length} "
                                        "bytes", field="Content-Range", maximum=rng.length)
                pending.append(piece)
                held += len(piece)
                if held >= _CHUNK:
                    data = b"".join(pending)
                    pending.clear()
                    held = 0
                    await run_in_threadpool(staged.write, data)
                    if first and rng.start > 0:  # a later chunk, part written (SECURITY.md 10 E1)
                        first = False
                        crash_point("chunk")
            if pending:
                await run_in_threadpool(staged.write, b"".join(pending))
            if got != rng.length:
                raise RegistryError("SIZE_INVALID", f"the body has {got} bytes; the Content-Range says "
                                    f"{rng.length}", field="Content-Range", offset=rng.start)
        except (RegistryError, ClientDisconnect, OSError):
            await run_in_threadpool(staged.rollback)
            raise
        offset = staged.offset
    finally:
        await run_in_threadpool(registry.staging.release, staged)
    return JSONResponse({"offset": offset}, status_code=202,
                        headers={"Range": f"bytes=0-{offset - 1}", "Location": f"/api/v1/uploads/{upload_id}"})


@functools.lru_cache(maxsize=256)
def _gzip(data: bytes) -> bytes:
    return gzip.compress(data, compresslevel=6, mtime=0)
