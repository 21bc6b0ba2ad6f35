"""A read-only, seekable file over HTTP Range requests, so `ZipReader` works on a URL.

Partial transport is an ARF requirement: a client reads the central directory, then
`arf.json`, then only the entries of the LOD it wants. `ZipReader` needs nothing but
`seek`, `tell` and `read`, so this class is all it takes:

```python
from arfsec.client import HttpRangeFile
from arfsec.package import Package
with HttpRangeFile("https://registry.example/avatars/alice.arf") as f, Package.open(f) as pkg:
    glb = pkg.read_entry("meshes/body_low.glb")      # two or three Range requests in all
```

Safety: every response must be `206` with a `Content-Range` that matches the request and
the size first seen; the entity tag (or Last-Modified) pinned by the first response is sent
as `If-Range` and compared on every response, so a package replaced mid-read is refused
instead of mixed; reads are capped; a server that ignores Range (answering 200 with the whole
body) is refused rather than streamed. Bodies are requested with `Accept-Encoding: identity`,
a `Content-Encoding` is refused (never decompressed), and a body is read in 1 MiB chunks and
refused at the first byte past the length its Content-Range promises (`ResponseTooLarge`).

None of this makes the bytes trustworthy: a server can answer consistently with other bytes.
Use the file through `arfsec.security.VerifiedPackage`, which checks every entry read against
the signed manifest.
"""

from __future__ import annotations

import io
import re
from types import TracebackType

import httpx

from arfsec.errors import FetchTimeout, LimitExceeded, ResponseTooLarge, TransportError, UsageError
from arfsec.limits import DEFAULT_LIMITS

__all__ = ["HttpRangeFile"]

_CONTENT_RANGE = re.compile(r"bytes (\d+)-(\d+)/(\d+)$")
#: One read is at most this much; `ZipReader` reads entries in chunks far below it.
MAX_READ = DEFAULT_LIMITS.max_http_read
#: Response bodies are read this much at a time (never whole, never past the promised length).
_BODY_CHUNK = 1 << 20


class HttpRangeFile(io.RawIOBase):
    def __init__(
        self,
        url: str,
        *,
        client: httpx.Client | None = None,
        timeout: float = 10.0,
        max_read: int = MAX_READ,
    ) -> None:
        if not url.startswith(("https://", "http://")):
            raise UsageError(f"{url!r} is not an http(s) URL")
        super().__init__()
        self.url = url
        self._own = client is None
        self._client = client or httpx.Client(timeout=timeout, follow_redirects=False)
        self._max_read = max_read
        self._pos = 0
        self._validator: str | None = None
        self.requests = 0
        self.bytes_fetched = 0
        self.size = self._probe()

    # -- io.RawIOBase -----------------------------------------------------------------------

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self.size}[whence]
        pos = base + offset
        if pos < 0:
            raise ValueError("negative seek position")
        self._pos = pos
        return pos

    def readinto(self, buffer: memoryview | bytearray) -> int:  # type: ignore[override]
        want = min(len(buffer), self.size - self._pos)
        if want <= 0:
            return 0
        if want > self._max_read:
            raise LimitExceeded("max_http_read", want, self._max_read, self.url)
        data = self._range(self._pos, self._pos + want - 1)
        buffer[: len(data)] = data
        self._pos += len(data)
        return len(data)

    def close(self) -> None:
        if self._own and not self.closed:
            self._client.close()
        super().close()

    def __enter__(self) -> HttpRangeFile:
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # -- HTTP ---------------------------------------------------------------------------------

    def _probe(self) -> int:
        """The total size, from a one-byte Range request (HEAD is not always allowed)."""
        data, total, validator = self._fetch(0, 0, None)
        del data
        self._validator = validator
        return total

    def _fetch(self, first: int, last: int, total: int | None) -> tuple[bytes, int, str | None]:
        """Bytes `first..last` (inclusive), the total size and the response's validator.

        The body is read in bounded chunks as it arrives, raw (never decompressed), and the
        read stops at the length the Content-Range promises: a body that runs past it is
        refused at the first extra byte, before it is buffered.
        """
        headers = {"Range": f"bytes={first}-{last}", "Accept-Encoding": "identity"}
        if self._validator is not None:
            headers["If-Range"] = self._validator
        try:
            with self._client.stream("GET", self.url, headers=headers) as resp:
                self.requests += 1
                size, expected = self._check(resp, first, last, total)
                validator = self._validator_of(resp)
                if total is not None:
                    self._check_validator(validator)
                body = self._read_body(resp, expected)
        except httpx.TimeoutException as e:
            raise FetchTimeout(f"{self.url}: timed out ({e})") from None
        except httpx.HTTPError as e:
            raise TransportError(f"{self.url}: {e}") from None
        self.bytes_fetched += len(body)
        return body, size, validator

    @staticmethod
    def _validator_of(resp: httpx.Response) -> str | None:
        etag: str | None = resp.headers.get("etag")
        if etag and not etag.startswith("W/"):
            return etag
        modified: str | None = resp.headers.get("last-modified")
        return modified or None

    def _check_validator(self, validator: str | None) -> None:
        """Every response must carry the validator pinned at open: a server that ignores
        If-Range, or a cache in between, could otherwise mix two versions of the package."""
        if self._validator is not None and validator != self._validator:
            raise TransportError(f"{self.url}: the package changed since it was opened (validator "
                                 f"{str(validator)[:80]!r}, pinned {self._validator[:80]!r})")

    def _check(self, resp: httpx.Response, first: int, last: int, total: int | None) -> tuple[int, int]:
        """(total size, body length) of a 206 that answers exactly bytes `first..last`."""
        if resp.status_code == 200:
            raise TransportError(f"{self.url}: the server ignored the Range request (200, not 206)"
                                 + (" or the package changed since it was opened" if total is not None else ""))
        if resp.status_code != 206:
            raise TransportError(f"{self.url}: HTTP {resp.status_code} for bytes {first}-{last}")
        encoding = resp.headers.get("content-encoding", "identity").strip().lower()
        if encoding != "identity":
            # A Range names bytes of the stored file: a compressed body is not those bytes, and
            # inflating it would be an unbounded decode of outside input.
            raise TransportError(f"{self.url}: Content-Encoding {encoding[:40]!r} on a Range response (asked for "
                                 "identity)")
        m = _CONTENT_RANGE.match(resp.headers.get("content-range", ""))
        if m is None:
            raise TransportError(f"{self.url}: 206 without a valid Content-Range")
        a, b, size = (int(x) for x in m.groups())
        if (a, b) != (first, min(last, size - 1)) or (total is not None and size != total):
            raise TransportError(f"{self.url}: Content-Range {a}-{b}/{size} does not answer bytes {first}-{last}"
                                 + (f" of {total}" if total is not None else ""))
        return size, b - a + 1

    def _read_body(self, resp: httpx.Response, expected: int) -> bytes:
        parts: list[bytes] = []
        got = 0
        for chunk in resp.iter_raw(min(expected + 1, _BODY_CHUNK)):
            got += len(chunk)
            if got > expected:
                raise ResponseTooLarge(f"{self.url}: the response body runs past the {expected} bytes its "
                                       "Content-Range promises", limit=expected)
            parts.append(chunk)
        if got != expected:
            raise TransportError(f"{self.url}: {got} bytes for a {expected}-byte range")
        return b"".join(parts)

    def _range(self, first: int, last: int) -> bytes:
        return self._fetch(first, last, self.size)[0]
