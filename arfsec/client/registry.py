"""An httpx client for the registry API (docs/registry.md; the seam is /work/registry-contract.md).

The API is untrusted for content: what a pull installs is decided by TUF metadata and package
signatures (`arfsec.client.pull`). This module only has to be a careful HTTP client:

1. **Credentials stay home.** `Authorization: Bearer` is attached per request, and only when
   the request's origin (scheme, host, port) is the registry's own. Redirects are followed by
   hand (GET only, at most `Limits.registry_max_redirects`); a redirect to another host (a
   presigned storage URL, OCI's 307) is fetched without the header, and an https registry
   that redirects to plain http is refused (SECURITY.md 10 D7).
2. **Bounded reads.** JSON answers are read up to `Limits.max_registry_json` and parsed
   strictly; a download stops at the length the caller allows (the TUF target length).
3. **Typed errors.** An OCI error body (`{"errors": [{"code", "message", "detail"}]}`)
   becomes `RegistryError` with the code, message, detail and HTTP status; a body that is
   not that shape still gives a `RegistryError` naming the status. Transport failures are
   `FetchTimeout` / `TransportError`.
4. **429.** `TOOMANYREQUESTS` with `Retry-After` is waited out at most
   `Limits.registry_retries` times, and never for longer than `registry_retry_after_max` per
   wait (a longer demand is reported, not obeyed).
5. **Resumable upload.** `publish` streams the file in chunks (`PATCH` with `Content-Range`,
   one chunk in memory), hashing as it goes; after a dropped connection or a 416 it asks the
   upload's status (`GET`) and continues from the server's offset, at most
   `Limits.registry_upload_resumes` times, then finalizes with the digest (`PUT ?digest=`).

Example:

    with RegistryClient("http://127.0.0.1:8080", token=token) as api:
        version = api.publish("avatar.arf", name="alice/robot", version="1.0.0")
        print(api.search("robot")["results"])
"""

from __future__ import annotations

import email.utils
import hashlib
import re
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, cast
from urllib.parse import quote, urljoin, urlsplit

import httpx

from arfsec._internal import strictjson
from arfsec.errors import (
    ArfError,
    BadToken,
    FetchTimeout,
    PolicyDenied,
    RegistryError,
    ResponseTooLarge,
    TransportError,
    UsageError,
)
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["Progress", "RegistryClient", "parse_package_ref", "validate_name", "validate_version"]

#: Called with (bytes done, bytes total) as an upload or download goes.
Progress = Callable[[int, int], None]

_PART = re.compile(r"[a-z0-9][a-z0-9._-]{0,63}")
_VERSION = re.compile(r"[0-9A-Za-z][0-9A-Za-z.+_-]{0,63}")
_RANGE_DONE = re.compile(r"bytes=0-(\d+)$")
_REDIRECTS = (301, 302, 303, 307, 308)


def validate_name(name: str) -> tuple[str, str]:
    """`OWNER/NAME` as the registry spells it, split; `UsageError` naming the part otherwise.

    Checked before a URL is built, so a name can never add path segments (`..`, `/`, `%2F`).
    """
    owner, sep, short = name.partition("/")
    for part, what in ((owner, "owner"), (short, "name")):
        if not sep or not _PART.fullmatch(part) or ".." in part:
            raise UsageError(f"package name {name!r}: the {what} must match [a-z0-9][a-z0-9._-]{{0,63}} without "
                             "'..' (names are OWNER/NAME, lower case)", field=what)
    return owner, short


def _part(value: str, what: str) -> str:
    if not _PART.fullmatch(value) or ".." in value:
        raise UsageError(f"{what} {value[:80]!r} must match [a-z0-9][a-z0-9._-]{{0,63}}", field=what)
    return value


def validate_version(version: str) -> str:
    if not _VERSION.fullmatch(version):
        raise UsageError(f"version {version!r} must match [0-9A-Za-z][0-9A-Za-z.+_-]{{0,63}}", field="version")
    return version


def parse_package_ref(ref: str) -> tuple[str, str | None]:
    """`OWNER/NAME[@VERSION]` -> (name, version or None), both validated."""
    name, at, version = ref.partition("@")
    validate_name(name)
    if at:
        return name, validate_version(version)
    return name, None


def _origin(url: str) -> tuple[str, str, int]:
    parts = urlsplit(url)
    port = parts.port or {"http": 80, "https": 443}.get(parts.scheme, 0)
    return parts.scheme, (parts.hostname or "").lower(), port


class RegistryClient:
    """One registry, one optional token. Not thread-safe (one httpx client); use one per thread."""

    def __init__(self, url: str, *, token: str | None = None, limits: Limits = DEFAULT_LIMITS,
                 transport: httpx.BaseTransport | None = None, sleep: Callable[[float], None] = time.sleep) -> None:
        if not url.startswith(("http://", "https://")):
            raise UsageError(f"registry URL {url!r} must start with http:// or https://", field="url")
        parts = urlsplit(url)
        if not parts.hostname or parts.query or parts.fragment or parts.username or parts.password:
            raise UsageError(f"registry URL {url!r} must be scheme://host[:port][/path] with no credentials "
                             "or query", field="url")
        self.url = url.rstrip("/") + "/"
        self.origin = _origin(self.url)
        self._token = token
        self._limits = limits
        self._sleep = sleep
        self._client = httpx.Client(timeout=httpx.Timeout(limits.registry_timeout), follow_redirects=False,
                                    transport=transport, trust_env=False,
                                    headers={"User-Agent": "arfsec", "Accept-Encoding": "identity"})

    def close(self) -> None:
        self._client.close()

    def __enter__(self) -> RegistryClient:
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # --- the API -----------------------------------------------------------------------------

    def registry_info(self) -> dict[str, Any]:
        return self._json("GET", "api/v1/registry")

    def whoami(self) -> dict[str, Any]:
        return self._json("GET", "api/v1/whoami")

    def register_key(self, name: str, public_key_pem: str) -> dict[str, Any]:
        return self._json("POST", "api/v1/keys", json={"name": name, "publicKeyPem": public_key_pem}, expect=(201,))

    def keys(self, user: str) -> dict[str, Any]:
        return self._json("GET", "api/v1/keys", params={"user": _part(user, "user")})

    def key(self, keyid: str) -> dict[str, Any]:
        if not re.fullmatch(r"[0-9a-f]{64}", keyid):
            raise UsageError(f"key id {keyid[:80]!r} is not 64 lower-case hex digits", field="keyid")
        return self._json("GET", f"api/v1/keys/{keyid}")

    def search(self, query: str) -> dict[str, Any]:
        return self._json("GET", "api/v1/search", params={"q": query})

    def package(self, name: str) -> dict[str, Any]:
        return self._json("GET", self._package_path(name))

    def version(self, name: str, version: str) -> dict[str, Any]:
        return self._json("GET", self._package_path(name, version))

    def yank(self, name: str, version: str, reason: str) -> dict[str, Any]:
        return self._json("POST", self._package_path(name, version) + "/yank", json={"reason": reason})

    # --- accounts, tokens, access, licences (docs/registry.md, "Access control") ---------------

    def create_user(self, name: str, *, verified_age: int | None = None, admin: bool = False) -> dict[str, Any]:
        body: dict[str, Any] = {"name": name, "admin": admin}
        if verified_age is not None:
            body["verifiedAge"] = verified_age
        return self._json("POST", "api/v1/users", json=body, expect=(201,))

    def signup(self, name: str) -> dict[str, Any]:
        return self._json("POST", "api/v1/signup", json={"name": name}, expect=(201,))

    def users(self) -> dict[str, Any]:
        return self._json("GET", "api/v1/users")

    def set_verified_age(self, user: str, age: int | None) -> dict[str, Any]:
        return self._json("PATCH", f"api/v1/users/{_part(user, 'user')}", json={"verifiedAge": age})

    def create_token(self, scopes: list[str], *, name: str | None = None, days: int | None = None) -> dict[str, Any]:
        body: dict[str, Any] = {"scopes": scopes}
        if name is not None:
            body["name"] = name
        if days is not None:
            body["expiresInDays"] = days
        return self._json("POST", "api/v1/tokens", json=body, expect=(201,))

    def tokens(self) -> dict[str, Any]:
        return self._json("GET", "api/v1/tokens")

    def revoke_token(self, token_id: int) -> dict[str, Any]:
        return self._json("DELETE", f"api/v1/tokens/{int(token_id)}")

    def revoke_key(self, keyid: str) -> dict[str, Any]:
        if not re.fullmatch(r"[0-9a-f]{64}", keyid):
            raise UsageError(f"key id {keyid[:80]!r} is not 64 lower-case hex digits", field="keyid")
        return self._json("POST", f"api/v1/keys/{keyid}/revoke")

    def access(self, name: str) -> dict[str, Any]:
        return self._json("GET", self._access_path(name))

    def set_visibility(self, name: str, visibility: str) -> dict[str, Any]:
        return self._json("PUT", self._access_path(name) + "/visibility", json={"visibility": visibility})

    def set_member(self, name: str, user: str, role: str, *, add: bool) -> dict[str, Any]:
        base = self._access_path(name) + "/members"
        if add:
            return self._json("POST", base, json={"user": user, "role": role})
        return self._json("DELETE", f"{base}/{_part(role, 'role')}/{_part(user, 'user')}")

    def request_access(self, name: str, message: str | None) -> dict[str, Any]:
        return self._json("POST", self._access_path(name) + "/requests", json={"message": message},
                          expect=(201,))

    def decide_access(self, name: str, user: str, *, approve: bool) -> dict[str, Any]:
        verb = "approve" if approve else "reject"
        return self._json("POST", self._access_path(name) + f"/requests/{_part(user, 'user')}/{verb}")

    def take_licence(self, name: str, version: str, days: int) -> dict[str, Any]:
        return self._json("POST", self._package_path(name, version) + "/licences", json={"days": days},
                          expect=(201,))

    def licences(self) -> dict[str, Any]:
        return self._json("GET", "api/v1/licences")

    def revoke_licence(self, licence_id: str) -> dict[str, Any]:
        if not re.fullmatch(r"lic_[0-9a-f]{24}", licence_id):
            raise UsageError(f"licence id {licence_id[:80]!r} is not lic_ and 24 hex digits", field="id")
        return self._json("POST", f"api/v1/licences/{licence_id}/revoke")

    def release_keys(self, name: str, version: str, kids: list[str], recipient: str) -> dict[str, Any]:
        """Content keys re-wrapped to `recipient` (a registered X25519 key id); registry.keyrelease."""
        validate_name(name)
        validate_version(version)
        return self._json("POST", "api/v1/key-release", json={"name": name, "version": version, "kids": kids,
                                                              "recipient": recipient})

    def audit(self, package: str | None = None) -> dict[str, Any]:
        return self._json("GET", "api/v1/audit", params={"package": package} if package else None)

    def publish(self, path: str | Path, *, name: str, version: str, progress: Progress | None = None,
                visibility: str | None = None) -> dict[str, Any]:
        """Upload `path` as `name@version` (resumable) and return the published version object."""
        validate_name(name)
        validate_version(version)
        src = Path(path)
        try:
            f = src.open("rb")
        except OSError as e:
            raise UsageError(f"cannot read {src}: {e.strerror}") from None
        with f:
            size = _file_size(f)
            chunk = self._chunk_size()
            start = self._json("POST", "api/v1/uploads", json={"name": name, "version": version, "size": size},
                               expect=(202,))
            location = self._same_origin(str(start.get("location", "")), "upload location")
            digest = _RunningHash(f)
            offset = 0
            resumes = 0
            while offset < size:
                f.seek(offset)
                data = f.read(min(chunk, size - offset))
                digest.feed(offset, data)
                try:
                    answer = self._json("PATCH", location, content=data, expect=(202,),
                                        headers={"Content-Range": f"bytes {offset}-{offset + len(data) - 1}/{size}",
                                                 "Content-Type": "application/octet-stream"})
                    offset = _offset_of(answer, "offset", size)
                except TransportError as e:
                    if not (_is_drop(e) or (isinstance(e, RegistryError) and e.status == 416)):
                        raise
                    resumes += 1
                    if resumes > self._limits.registry_upload_resumes:
                        raise
                    offset = self._resume_offset(location, e, size)
                if progress is not None:
                    progress(offset, size)
            hexdigest = digest.hexdigest(size)
            params = {"digest": f"sha256:{hexdigest}"}
            if visibility is not None:
                params["visibility"] = visibility
            return self._json("PUT", location, params=params, expect=(201,))

    def download(self, name: str, version: str, dest: BinaryIO, *, max_bytes: int, offset: int = 0,
                 progress: Progress | None = None) -> int:
        """Write the package's bytes from `offset` on to `dest`; return the bytes written.

        Stops with `ResponseTooLarge` past `max_bytes` in all (the caller passes the TUF
        target's length). A dropped connection resumes with `Range` from what was written.
        """
        path = self._package_path(name, version) + "/download"
        written = 0
        resumes = 0
        while True:
            start = offset + written
            headers = {"Range": f"bytes={start}-"} if start else {}
            try:
                with self._stream("GET", path, headers=headers) as resp:
                    if start and resp.status_code != 206:
                        raise TransportError(f"{path}: the server ignored the Range request ({resp.status_code})")
                    if start and not resp.headers.get("content-range", "").startswith(f"bytes {start}-"):
                        raise TransportError(f"{path}: a resumed download answered another range "
                                             f"({resp.headers.get('content-range', 'none')[:80]})")
                    if not start and resp.status_code != 200:
                        raise TransportError(f"{path}: HTTP {resp.status_code}")
                    for block in _blocks(resp):
                        if start + len(block) > max_bytes:
                            raise ResponseTooLarge(f"{path}: more than the {max_bytes} bytes the signed index lists",
                                                   limit=max_bytes)
                        dest.write(block)
                        start += len(block)
                        written += len(block)
                        if progress is not None:
                            progress(start, max_bytes)
                return written
            except TransportError as e:
                if not _is_drop(e):
                    raise
                resumes += 1
                if resumes > self._limits.registry_upload_resumes:
                    raise

    # --- HTTP core ---------------------------------------------------------------------------

    def _package_path(self, name: str, version: str | None = None) -> str:
        owner, short = validate_name(name)
        path = f"api/v1/packages/{owner}/{short}"
        return path if version is None else f"{path}/{quote(validate_version(version), safe='')}"

    def _access_path(self, name: str) -> str:
        owner, short = validate_name(name)
        return f"api/v1/access/{owner}/{short}"

    def _chunk_size(self) -> int:
        try:
            proposed = int(self.registry_info().get("limits", {}).get("chunkBytes", 0))
        except (TypeError, ValueError, AttributeError):
            proposed = 0
        if proposed <= 0:
            proposed = 8 * 1024 * 1024
        return min(proposed, self._limits.registry_chunk_max)

    def _same_origin(self, url: str, what: str) -> str:
        full = urljoin(self.url, url)
        if _origin(full) != self.origin:
            raise TransportError(f"the registry gave an {what} on another origin ({full[:200]}); refused")
        return full

    def _resume_offset(self, location: str, error: ArfError, size: int) -> int:
        if isinstance(error, RegistryError) and isinstance(error.detail, Mapping) and "offset" in error.detail:
            return _offset_of(error.detail, "offset", size)
        status = self._json("GET", location)
        return _offset_of(status, "offset", size)

    @property
    def has_token(self) -> bool:
        return self._token is not None

    def credential_headers(self, url: str) -> dict[str, str]:
        """The Authorization header for `url` when it is on the registry's own origin, else none."""
        return self._headers(url, None)

    def _headers(self, url: str, extra: Mapping[str, str] | None) -> dict[str, str]:
        headers = dict(extra or {})
        if self._token is not None and _origin(url) == self.origin:
            headers["Authorization"] = f"Bearer {self._token}"
        return headers

    @contextmanager
    def _stream(self, method: str, path: str, *, json: Any = None, content: bytes | None = None,
                params: Mapping[str, str] | None = None, headers: Mapping[str, str] | None = None,
                ) -> Iterator[httpx.Response]:
        """One request, with 429 waits and hand-followed redirects; yields a 2xx response.

        Error statuses become `RegistryError` before the caller sees them.
        """
        url = urljoin(self.url, path)
        retries = 0
        redirects = 0
        while True:
            request = self._client.build_request(method, url, json=json, content=content, params=params,
                                                 headers=self._headers(url, headers))
            try:
                resp = self._client.send(request, stream=True)
            except httpx.TimeoutException as e:
                raise FetchTimeout(f"{method} {_safe(url)}: timed out ({type(e).__name__})") from None
            except httpx.HTTPError as e:
                raise TransportError(f"{method} {_safe(url)}: {type(e).__name__}: {e}", dropped=True) from None
            try:
                if resp.status_code in _REDIRECTS and method in ("GET", "HEAD"):
                    redirects += 1
                    url = self._redirect_target(url, resp, redirects)
                    params = None  # the Location carries its own query
                    continue
                if resp.status_code == 429 and retries < self._limits.registry_retries:
                    wait = _retry_after(resp.headers.get("retry-after"))
                    if wait is not None and wait <= self._limits.registry_retry_after_max:
                        retries += 1
                        self._sleep(wait)
                        continue
                if resp.status_code >= 400:
                    raise self._error(method, url, resp)
                yield resp
                return
            finally:
                resp.close()

    def _redirect_target(self, url: str, resp: httpx.Response, count: int) -> str:
        if count > self._limits.registry_max_redirects:
            raise TransportError(f"{_safe(url)}: more than {self._limits.registry_max_redirects} redirects")
        location = resp.headers.get("location")
        if not location:
            raise TransportError(f"{_safe(url)}: redirect {resp.status_code} without a Location")
        target: str = urljoin(url, str(location))
        scheme = urlsplit(target).scheme
        if scheme not in ("http", "https") or (urlsplit(url).scheme == "https" and scheme != "https"):
            raise TransportError(f"{_safe(url)}: redirect to {scheme}: refused (https must stay https)")
        return target

    def _json(self, method: str, path: str, *, json: Any = None, content: bytes | None = None,
              params: Mapping[str, str] | None = None, headers: Mapping[str, str] | None = None,
              expect: tuple[int, ...] = (200,)) -> dict[str, Any]:
        with self._stream(method, path, json=json, content=content, params=params, headers=headers) as resp:
            if resp.status_code not in expect:
                raise TransportError(f"{method} {_safe(str(resp.url))}: HTTP {resp.status_code}, expected "
                                     f"{' or '.join(map(str, expect))}")
            raw = _read_capped(resp, self._limits.max_registry_json)
        if not raw:
            return {}
        try:
            value = strictjson.loads(raw)
        except ArfError as e:
            raise TransportError(f"{method} {_safe(str(resp.url))}: the answer is not valid JSON ({e})") from None
        if not isinstance(value, dict):
            raise TransportError(f"{method} {_safe(str(resp.url))}: the answer is not a JSON object")
        return cast(dict[str, Any], value)

    def _error(self, method: str, url: str, resp: httpx.Response) -> ArfError:
        status = resp.status_code
        try:
            raw = _read_capped(resp, 64 * 1024)
            body = strictjson.loads(raw) if raw else None
        except (ArfError, httpx.HTTPError):
            body = None
        first: Mapping[str, Any] = {}
        if isinstance(body, dict) and isinstance(body.get("errors"), list) and body["errors"] \
                and isinstance(body["errors"][0], dict):
            first = body["errors"][0]
        code = str(first.get("code", "")) or _code_for(status)
        message = str(first.get("message", "")) or resp.reason_phrase or "error"
        detail = first.get("detail")
        retry = resp.headers.get("retry-after")
        if status == 429 and retry is not None:
            message += f" (Retry-After {retry[:32]})"
        if status == 403 and isinstance(detail, dict) and isinstance(detail.get("rule"), str):
            # a refusal by the server's policy engine: the same error (exit 5) as `arf policy check`
            return PolicyDenied(str(detail.get("action", "request"))[:40], detail["rule"][:80],
                                str(detail.get("reason", message))[:300])
        kind = BadToken if status == 401 else RegistryError  # a refused token is a credentials failure (6)
        return kind(f"{method} {_safe(url)}: {status} {code}: {message[:500]}", oci_code=code[:64],
                    status=status, detail=detail)


class _RunningHash:
    """sha256 of the bytes sent so far, restarted from the file when a resume goes backwards."""

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        self._h = hashlib.sha256()
        self._upto = 0

    def feed(self, offset: int, data: bytes) -> None:
        if offset != self._upto:  # the server kept less than we sent: hash the prefix again
            self._h = hashlib.sha256()
            self._f.seek(0)
            left = offset
            while left:
                block = self._f.read(min(left, 1 << 20))
                if not block:
                    raise TransportError("the file shrank during the upload")
                self._h.update(block)
                left -= len(block)
            self._f.seek(offset + len(data))
        self._h.update(data)
        self._upto = offset + len(data)

    def hexdigest(self, size: int) -> str:
        if self._upto != size:
            raise TransportError(f"upload ended at {self._upto} of {size} bytes")
        return self._h.hexdigest()


def _file_size(f: BinaryIO) -> int:
    f.seek(0, 2)
    size = f.tell()
    f.seek(0)
    if size == 0:
        raise UsageError("an empty file is not a package")
    return size


def _offset_of(obj: Mapping[str, Any], key: str, size: int) -> int:
    value = obj.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= size:
        raise TransportError(f"the registry answered an upload offset {value!r} outside 0..{size}")
    return value


def _read_capped(resp: httpx.Response, cap: int) -> bytes:
    declared = resp.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > cap:
        raise ResponseTooLarge(f"{_safe(str(resp.url))}: answer of {declared} bytes is over {cap}", limit=cap)
    out = bytearray()
    try:
        for block in resp.iter_raw():
            out += block
            if len(out) > cap:
                raise ResponseTooLarge(f"{_safe(str(resp.url))}: answer over {cap} bytes", limit=cap)
    except httpx.TimeoutException as e:
        raise FetchTimeout(f"{_safe(str(resp.url))}: timed out reading the answer ({type(e).__name__})") from None
    except httpx.HTTPError as e:
        raise TransportError(f"{_safe(str(resp.url))}: {type(e).__name__}: {e}", dropped=True) from None
    return bytes(out)


def _blocks(resp: httpx.Response) -> Iterator[bytes]:
    try:
        yield from resp.iter_raw()
    except httpx.TimeoutException as e:
        raise FetchTimeout(f"{_safe(str(resp.url))}: timed out ({type(e).__name__})") from None
    except httpx.HTTPError as e:
        raise TransportError(f"{_safe(str(resp.url))}: {type(e).__name__}: {e}", dropped=True) from None


def _retry_after(value: str | None) -> float | None:
    if value is None:
        return None
    value = value.strip()
    if value.isdigit():
        return float(value)
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time())


def _code_for(status: int) -> str:
    return {400: "BAD_REQUEST", 401: "UNAUTHORIZED", 403: "DENIED", 404: "NAME_UNKNOWN", 409: "VERSION_EXISTS",
            416: "BLOB_UPLOAD_INVALID", 429: "TOOMANYREQUESTS"}.get(status, f"HTTP_{status}")


def _is_drop(e: ArfError) -> bool:
    """A connection that broke or stalled (worth resuming), not an answer we refuse."""
    return isinstance(e, FetchTimeout) or e.context.get("dropped") is True


def _safe(url: str) -> str:
    """A URL for messages: no query string (a presigned URL's signature is a credential)."""
    return url.split("?", 1)[0][:200]
