"""Registry errors in the OCI distribution shape: `{"errors": [{"code", "message", "detail"}]}`.

Every refusal the HTTP API sends is a `RegistryError` with one of the codes below and the HTTP
status the OCI spec (and docs/registry.md) gives it; `detail` names the field, limit, offset or
key involved. Errors from arfsec's own checks (a hostile container, a bad signature) are mapped
to `MANIFEST_INVALID` with the arfsec error's code and context in `detail`.
"""

from __future__ import annotations

from typing import Any

from arfsec import ArfError

__all__ = ["CODES", "RegistryError"]

#: code -> HTTP status (OCI distribution-spec codes, plus the registry's own last two).
CODES: dict[str, int] = {
    "UNAUTHORIZED": 401,
    "DENIED": 403,
    "NAME_INVALID": 400,
    "NAME_UNKNOWN": 404,
    "BLOB_UNKNOWN": 404,
    "BLOB_UPLOAD_UNKNOWN": 404,
    "BLOB_UPLOAD_INVALID": 400,
    "DIGEST_INVALID": 400,
    "SIZE_INVALID": 400,
    "MANIFEST_INVALID": 400,
    "VERSION_EXISTS": 409,
    "TOOMANYREQUESTS": 429,
    "UNSUPPORTED": 415,
    # a stored blob no longer has the digest it was stored under (SECURITY.md 10 E8)
    "BLOB_CORRUPT": 503,
    # the repository's metadata is older than its high-water marks (a restored backup, 10 E9)
    "METADATA_ROLLBACK": 503,
}


class RegistryError(ArfError):
    """A refusal with an OCI code; `status` is the HTTP status sent with it."""

    code = "registry_error"

    def __init__(self, code: str, message: str, *, status: int | None = None,
                 headers: dict[str, str] | None = None, **detail: Any) -> None:
        if code not in CODES:
            raise ValueError(f"unknown registry error code {code}")
        super().__init__(message, **detail)
        self.oci_code = code
        self.status = status if status is not None else CODES[code]
        self.headers = headers or {}
        self.detail = {k: v for k, v in detail.items() if v is not None}

    def body(self) -> dict[str, Any]:
        return {"errors": [{"code": self.oci_code, "message": self.message, "detail": self.detail}]}
