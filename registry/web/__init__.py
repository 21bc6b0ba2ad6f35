"""The registry's web pages: server-rendered HTML from the same FastAPI app as the API.

`mount(app, registry)` adds them (one call in `registry.app.create_app`): the page router
(`registry.web.routes`, excluded from the OpenAPI schema), the security headers on every
response (`registry.web.headers`) and the static files. Pages read through the same service
calls the API routes use (`registry.service.Registry.package`, `.version`, `.search`), so an
access rule added there applies to both; docs/registry.md "Web pages" lists the addresses.
"""

from registry.web.routes import mount

__all__ = ["mount"]
