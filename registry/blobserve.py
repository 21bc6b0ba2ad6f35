"""Serving a stored blob's bytes: one `bytes=` range or the whole body, the S3 presigned
redirect, and the sha256 check of the first whole-body download in a process.

Shared by the API's download and TUF target routes (`registry.app`) and the pages' session
download (`registry.web.routes`): each route decides who may have the blob (through
`Registry.blob_for` / `.blob_for_target`, the one place with the rules); this only sends it.
"""

from __future__ import annotations

import hashlib
import hmac
import re
from collections.abc import Iterator

from fastapi.responses import RedirectResponse, Response, StreamingResponse
from starlette.requests import Request

from registry.errors import RegistryError
from registry.service import Registry, corrupt_blob

__all__ = ["blob_response", "parse_range"]

CHUNK = 1 << 20  # bytes per read while streaming a blob
RANGE = re.compile(r"bytes=(\d{0,19})-(\d{0,19})")


def parse_range(header: str | None, size: int) -> tuple[int, int] | None:
    """One `bytes=` range -> (start, end inclusive); None for the whole body; 416 when unsatisfiable."""
    if header is None:
        return None
    m = RANGE.fullmatch(header.strip())
    if not m or (not m.group(1) and not m.group(2)):
        return None  # several ranges or another unit: RFC 9110 lets us send the whole body
    if not m.group(1):
        n = int(m.group(2))
        if n == 0:
            raise unsatisfiable(size)
        return max(0, size - n), size - 1
    start = int(m.group(1))
    end = int(m.group(2)) if m.group(2) else size - 1
    if start >= size or end < start:
        raise unsatisfiable(size)
    return start, min(end, size - 1)


def unsatisfiable(size: int) -> RegistryError:
    return RegistryError("BLOB_UPLOAD_INVALID", "the range is outside the package", status=416,
                         headers={"Content-Range": f"bytes */{size}"}, size=size)


def blob_response(registry: Registry, sha: str, size: int, request: Request, *, redirect: bool) -> Response:
    etag = f'"sha256:{sha}"'
    if redirect:
        url = registry.blobs.presign(sha, registry.settings.presign_seconds)
        if url is not None:
            return RedirectResponse(url, status_code=307, headers={"ETag": etag, "Cache-Control": "no-store"})
    rng = parse_range(request.headers.get("range"), size)
    headers = {"ETag": etag, "Accept-Ranges": "bytes"}
    if rng is None:
        if size <= CHUNK:
            return Response(_whole_small(registry, sha, size), media_type="application/octet-stream", headers=headers)
        headers["Content-Length"] = str(size)
        body: Iterator[bytes] = registry.blobs.iter_range(sha, 0, size - 1, CHUNK)
        if registry.needs_verification(sha):
            body = verifying(registry, sha, size, body)
        return StreamingResponse(body, media_type="application/octet-stream", headers=headers)
    start, end = rng
    headers["Content-Range"] = f"bytes {start}-{end}/{size}"
    if end - start < CHUNK:  # read here, in the route's worker thread: a stream costs two more thread hops
        return Response(b"".join(registry.blobs.iter_range(sha, start, end, CHUNK)), status_code=206,
                        media_type="application/octet-stream", headers=headers)
    headers["Content-Length"] = str(end - start + 1)
    return StreamingResponse(registry.blobs.iter_range(sha, start, end, CHUNK), status_code=206,
                             media_type="application/octet-stream", headers=headers)


def _whole_small(registry: Registry, sha: str, size: int) -> bytes:
    """A blob of at most one chunk, read at once; the first time in a process its sha256 is
    checked before a byte is sent, so a corrupt one is refused with `BLOB_CORRUPT` instead of
    cut short."""
    data = b"".join(registry.blobs.iter_range(sha, 0, size - 1, CHUNK))
    if registry.needs_verification(sha):
        if len(data) != size or not hmac.compare_digest(hashlib.sha256(data).hexdigest(), sha):
            registry.mark_corrupt(sha, "sha256 differs while serving")
            raise corrupt_blob(sha)
        registry.verified(sha, size)
    return data


def verifying(registry: Registry, sha: str, size: int, body: Iterator[bytes]) -> Iterator[bytes]:
    """Hash the blob as it is sent; a mismatch cuts the response short (the client sees a short
    body and its own length and hash checks fail) and marks the blob corrupt (SECURITY.md 10 E8)."""
    h = hashlib.sha256()
    sent = 0
    for data in body:
        h.update(data)
        sent += len(data)
        if sent >= size and not hmac.compare_digest(h.hexdigest(), sha):
            registry.mark_corrupt(sha, "sha256 differs while serving")
            raise RuntimeError(f"blob {sha} is corrupt; response aborted")
        yield data
    registry.verified(sha, size)
