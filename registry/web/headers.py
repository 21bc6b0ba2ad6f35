"""Security headers on every response of the app (pages, static files and the API alike).

- `Content-Security-Policy`: nothing but this origin's own scripts, styles, images and
  connections; no inline script or style, no `eval`, no plugins, no framing
  (`frame-ancestors 'none'`), forms post only here, no `<base>`. `blob:` is allowed for images
  and fetches because three.js's GLB loader hands embedded textures to the browser as blob
  URLs (the bytes are the served GLB's own).
- `X-Content-Type-Options: nosniff`: a JSON or octet-stream body is never run as script.
- `X-Frame-Options: DENY` for browsers without `frame-ancestors`; `Referrer-Policy: same-origin`;
  `Cross-Origin-Opener-Policy: same-origin`.
A header a route set itself is kept.
"""

from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

__all__ = ["CSP", "SecurityHeaders"]

CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
       "connect-src 'self' blob:; font-src 'self'; form-action 'self'; base-uri 'none'; "
       "frame-ancestors 'none'; object-src 'none'")
_HEADERS = [(b"content-security-policy", CSP.encode("ascii")), (b"x-content-type-options", b"nosniff"),
            (b"x-frame-options", b"DENY"), (b"referrer-policy", b"same-origin"),
            (b"cross-origin-opener-policy", b"same-origin")]


class SecurityHeaders:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                headers += [(n, v) for n, v in _HEADERS if n not in present]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, with_headers)
