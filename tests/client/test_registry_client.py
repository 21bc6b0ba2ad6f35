"""The registry API client over real sockets: resumable upload through dropped connections and
416s, OCI error bodies, 429 with Retry-After, bounded reads, and credentials that never leave
the registry's origin (SECURITY.md 10 D7, D8, D9).

The server here is a small threaded HTTP server speaking the contract's upload API, with
switches to misbehave (drop the connection mid-upload, lose a chunk, rate-limit, redirect).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

from arfsec.client.registry import RegistryClient
from arfsec.errors import RegistryError, ResponseTooLarge, TransportError, UsageError
from arfsec.limits import DEFAULT_LIMITS

TOKEN = "s3cr3t-token-value"
CHUNK = 64 * 1024


class FakeRegistry:
    def __init__(self) -> None:
        self.requests: list[tuple[str, str, dict[str, str]]] = []
        self.stored = bytearray()
        self.size = 0
        self.patches = 0
        self.drop_after_store: set[int] = set()   # PATCH numbers: store, then drop the connection
        self.drop_before_store: set[int] = set()  # PATCH numbers: drop without storing
        self.lose_on: set[int] = set()            # PATCH numbers: forget everything stored so far
        self.too_many = 0
        self.retry_after = "0"
        self.routes: dict[str, tuple[int, dict[str, str], bytes]] = {}
        self.blob = b""           # served at /blob with Range; the first `drops` answers stop halfway
        self.drops = 0
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        reg = self

        class H(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: Any) -> None:
                pass

            def reply(self, status: int, obj: Any = None, headers: dict[str, str] | None = None,
                      raw: bytes | None = None) -> None:
                body = raw if raw is not None else (json.dumps(obj).encode() if obj is not None else b"")
                self.send_response(status)
                for k, v in (headers or {}).items():
                    self.send_header(k, v)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def oci(self, status: int, code: str, message: str, detail: Any = None,
                    headers: dict[str, str] | None = None) -> None:
                self.reply(status, {"errors": [{"code": code, "message": message, "detail": detail or {}}]}, headers)

            def body(self) -> bytes:
                n = int(self.headers.get("content-length") or 0)
                return self.rfile.read(n)

            def handle_any(self) -> None:
                reg.requests.append((self.command, self.path, {k.lower(): v for k, v in self.headers.items()}))
                path = self.path.split("?", 1)[0]
                if reg.too_many and path == "/api/v1/search":
                    reg.too_many -= 1
                    self.oci(429, "TOOMANYREQUESTS", "slow down", headers={"Retry-After": reg.retry_after})
                    return
                if path == "/api/v1/packages/alice/avatar/1.0.0/download" and reg.blob:
                    self.blob()
                    return
                if path in reg.routes:
                    status, headers, raw = reg.routes[path]
                    self.body()
                    self.reply(status, headers=headers, raw=raw)
                    return
                if path == "/api/v1/registry":
                    self.reply(200, {"name": "fake", "limits": {"chunkBytes": CHUNK}})
                elif path == "/api/v1/uploads" and self.command == "POST":
                    req = json.loads(self.body())
                    reg.size = req["size"]
                    reg.stored = bytearray()
                    self.reply(202, {"uploadId": "u1", "location": "/api/v1/uploads/u1", "offset": 0})
                elif path == "/api/v1/uploads/u1" and self.command == "PATCH":
                    self.patch()
                elif path == "/api/v1/uploads/u1" and self.command == "GET":
                    self.reply(200, {"offset": len(reg.stored), "size": reg.size})
                elif path == "/api/v1/uploads/u1" and self.command == "PUT":
                    digest = self.path.split("digest=sha256%3A", 1)[-1].split("digest=sha256:", 1)[-1]
                    actual = hashlib.sha256(reg.stored).hexdigest()
                    if digest != actual or len(reg.stored) != reg.size:
                        self.oci(400, "DIGEST_INVALID", "digest mismatch", {"expected": digest, "actual": actual})
                    else:
                        self.reply(201, {"name": "alice/avatar", "version": "1.0.0", "sha256": actual,
                                         "size": reg.size})
                else:
                    self.body()
                    self.oci(404, "NAME_UNKNOWN", "repository name not known to registry", {"path": path})

            def blob(self) -> None:
                data = reg.blob
                m = re.fullmatch(r"bytes=(\d+)-", self.headers.get("range", ""))
                first = int(m.group(1)) if m else 0
                self.send_response(206 if m else 200)
                if m:
                    self.send_header("Content-Range", f"bytes {first}-{len(data) - 1}/{len(data)}")
                self.send_header("Content-Length", str(len(data) - first))
                self.end_headers()
                if reg.drops:
                    reg.drops -= 1
                    self.wfile.write(data[first:first + (len(data) - first) // 2])
                    self.wfile.flush()
                    self.close_connection = True
                    self.connection.shutdown(2)
                    return
                self.wfile.write(data[first:])

            def patch(self) -> None:
                reg.patches += 1
                n = reg.patches
                data = self.body()
                m = re.fullmatch(r"bytes (\d+)-(\d+)/(\d+)", self.headers.get("content-range", ""))
                assert m is not None
                start = int(m.group(1))
                if n in reg.lose_on:
                    reg.stored = bytearray()
                if n in reg.drop_before_store:
                    self.close_connection = True
                    self.connection.shutdown(2)
                    return
                if start != len(reg.stored):
                    off = len(reg.stored)
                    self.oci(416, "BLOB_UPLOAD_INVALID", "out of order", {"offset": off},
                             {"Range": f"bytes=0-{off - 1}"})
                    return
                reg.stored += data
                if n in reg.drop_after_store:
                    self.close_connection = True
                    self.connection.shutdown(2)
                    return
                self.reply(202, {"offset": len(reg.stored)})

            do_GET = do_POST = do_PATCH = do_PUT = do_DELETE = handle_any  # noqa: N815

        return H


@pytest.fixture
def reg():
    r = FakeRegistry()
    yield r
    r.close()


@pytest.fixture
def package(tmp_path: Path) -> Path:
    p = tmp_path / "pkg.arf"
    p.write_bytes(os.urandom(CHUNK * 3 + 1234))
    return p


def test_publish_streams_chunks_and_finalizes_with_the_digest(reg: FakeRegistry, package: Path) -> None:
    seen: list[tuple[int, int]] = []
    with RegistryClient(reg.url, token=TOKEN) as api:
        answer = api.publish(package, name="alice/avatar", version="1.0.0", progress=lambda d, t: seen.append((d, t)))
    assert bytes(reg.stored) == package.read_bytes()
    assert answer["sha256"] == hashlib.sha256(package.read_bytes()).hexdigest()
    assert reg.patches == 4 and seen[-1] == (package.stat().st_size,) * 2
    ranges = [h["content-range"] for m, _, h in reg.requests if m == "PATCH"]
    assert ranges[0] == f"bytes 0-{CHUNK - 1}/{package.stat().st_size}"


def test_publish_resumes_after_dropped_connections_from_the_status_get(reg: FakeRegistry, package: Path) -> None:
    reg.drop_after_store = {2}   # the server kept chunk 2, the answer was lost
    reg.drop_before_store = {3}  # the server never got chunk 3
    with RegistryClient(reg.url, token=TOKEN) as api:
        answer = api.publish(package, name="alice/avatar", version="1.0.0")
    assert bytes(reg.stored) == package.read_bytes()
    assert answer["sha256"] == hashlib.sha256(package.read_bytes()).hexdigest()
    assert [m for m, p, _ in reg.requests if p == "/api/v1/uploads/u1"].count("GET") == 2


def test_publish_follows_a_416_back_to_the_server_offset(reg: FakeRegistry, package: Path) -> None:
    reg.lose_on = {3}  # the server lost chunks 1 and 2: 416, offset 0, the client starts over
    with RegistryClient(reg.url, token=TOKEN) as api:
        answer = api.publish(package, name="alice/avatar", version="1.0.0")
    assert bytes(reg.stored) == package.read_bytes()
    assert answer["sha256"] == hashlib.sha256(package.read_bytes()).hexdigest()


def test_publish_gives_up_after_the_resume_budget(reg: FakeRegistry, package: Path) -> None:
    reg.drop_before_store = set(range(1, 100))
    limits = DEFAULT_LIMITS.with_(registry_upload_resumes=2)
    with RegistryClient(reg.url, token=TOKEN, limits=limits) as api, pytest.raises(TransportError):
        api.publish(package, name="alice/avatar", version="1.0.0")
    assert reg.patches == 3


def test_oci_error_body_becomes_a_typed_error(reg: FakeRegistry) -> None:
    with RegistryClient(reg.url) as api, pytest.raises(RegistryError) as info:
        api.package("alice/nothing")
    e = info.value
    assert (e.oci_code, e.status) == ("NAME_UNKNOWN", 404)
    assert "repository name not known" in e.message
    assert e.detail == {"path": "/api/v1/packages/alice/nothing"}
    assert e.to_dict()["oci_code"] == "NAME_UNKNOWN"


def test_a_non_oci_error_body_still_names_the_status(reg: FakeRegistry) -> None:
    reg.routes["/api/v1/search"] = (502, {"Content-Type": "text/html"}, b"<html>bad gateway</html>")
    with RegistryClient(reg.url) as api, pytest.raises(RegistryError) as info:
        api.search("x")
    assert info.value.status == 502 and info.value.oci_code == "HTTP_502"


def test_429_retry_after_is_waited_out_a_bounded_number_of_times(reg: FakeRegistry) -> None:
    waits: list[float] = []
    reg.routes["/api/v1/search"] = (200, {}, b'{"results": []}')
    reg.too_many, reg.retry_after = 2, "1"
    with RegistryClient(reg.url, sleep=waits.append) as api:
        assert api.search("x") == {"results": []}
    assert waits == [1.0, 1.0]
    reg.too_many = 10
    with RegistryClient(reg.url, sleep=waits.append) as api, pytest.raises(RegistryError) as info:
        api.search("x")
    assert info.value.oci_code == "TOOMANYREQUESTS"
    assert len(waits) == 2 + DEFAULT_LIMITS.registry_retries


def test_429_asking_for_too_long_a_wait_is_reported_not_obeyed(reg: FakeRegistry) -> None:
    waits: list[float] = []
    reg.too_many, reg.retry_after = 1, "3600"
    with RegistryClient(reg.url, sleep=waits.append) as api, pytest.raises(RegistryError) as info:
        api.search("x")
    assert waits == [] and "3600" in info.value.message


def test_json_answers_are_read_up_to_the_cap(reg: FakeRegistry) -> None:
    reg.routes["/api/v1/search"] = (200, {}, b'{"results": "' + b"x" * (2 << 20) + b'"}')
    limits = DEFAULT_LIMITS.with_(max_registry_json=1 << 20)
    with RegistryClient(reg.url, limits=limits) as api, pytest.raises(ResponseTooLarge) as info:
        api.search("x")
    assert info.value.limit == 1 << 20


def test_a_download_resumes_with_range_after_dropped_connections(reg: FakeRegistry, tmp_path: Path) -> None:
    reg.blob, reg.drops = os.urandom(300_000), 2
    out = tmp_path / "blob"
    with RegistryClient(reg.url) as api, out.open("wb") as f:
        api.download("alice/avatar", "1.0.0", f, max_bytes=len(reg.blob))
    assert out.read_bytes() == reg.blob
    ranges = [h.get("range") for m, p, h in reg.requests if p.endswith("/download")]
    assert ranges[0] is None and ranges[1].startswith("bytes=") and len(ranges) == 3


# --- D7: the token stays with the registry -------------------------------------------------------


def test_d7_token_is_not_sent_to_the_presigned_storage_host(reg: FakeRegistry, tmp_path: Path) -> None:
    storage = FakeRegistry()
    try:
        blob = os.urandom(5000)
        storage.routes["/bucket/blob"] = (200, {}, blob)
        # 127.0.0.1 vs localhost: another origin (another host name, another port)
        presigned = f"http://localhost:{storage.httpd.server_address[1]}/bucket/blob?X-Amz-Signature=abc"
        reg.routes["/api/v1/packages/alice/avatar/1.0.0/download"] = (307, {"Location": presigned}, b"")
        out = tmp_path / "blob"
        with RegistryClient(reg.url, token=TOKEN) as api, out.open("wb") as f:
            api.download("alice/avatar", "1.0.0", f, max_bytes=len(blob))
        assert out.read_bytes() == blob
        assert reg.requests[-1][2]["authorization"] == f"Bearer {TOKEN}"
        (_method, path, headers), = storage.requests
        assert path.startswith("/bucket/blob?") and "authorization" not in headers
        assert all(TOKEN not in v for v in headers.values())
    finally:
        storage.close()


def test_d7_a_same_origin_redirect_keeps_the_token(reg: FakeRegistry, tmp_path: Path) -> None:
    reg.routes["/api/v1/packages/alice/avatar/1.0.0/download"] = (307, {"Location": "/blobs/x"}, b"")
    reg.routes["/blobs/x"] = (200, {}, b"abc")
    with RegistryClient(reg.url, token=TOKEN) as api, (tmp_path / "o").open("wb") as f:
        api.download("alice/avatar", "1.0.0", f, max_bytes=3)
    assert reg.requests[-1][1] == "/blobs/x" and reg.requests[-1][2]["authorization"] == f"Bearer {TOKEN}"


def test_d7_an_upload_location_on_another_origin_is_refused(reg: FakeRegistry, package: Path) -> None:
    other = FakeRegistry()
    try:
        reg.routes["/api/v1/uploads"] = (202, {}, json.dumps(
            {"uploadId": "u1", "location": f"{other.url}/api/v1/uploads/u1", "offset": 0}).encode())
        with RegistryClient(reg.url, token=TOKEN) as api, pytest.raises(TransportError, match="another origin"):
            api.publish(package, name="alice/avatar", version="1.0.0")
        assert other.requests == []
    finally:
        other.close()


def test_redirect_loops_stop(reg: FakeRegistry, tmp_path: Path) -> None:
    reg.routes["/api/v1/packages/alice/avatar/1.0.0/download"] = (
        302, {"Location": "/api/v1/packages/alice/avatar/1.0.0/download"}, b"")
    with RegistryClient(reg.url, token=TOKEN) as api, (tmp_path / "o").open("wb") as f, \
            pytest.raises(TransportError, match="redirects"):
        api.download("alice/avatar", "1.0.0", f, max_bytes=3)


@pytest.mark.parametrize("name", ["../etc", "alice/../bob", "Alice/x", "alice", "alice/x/y", "alice/x%2F"])
def test_names_are_checked_before_a_url_is_built(reg: FakeRegistry, name: str) -> None:
    with RegistryClient(reg.url) as api, pytest.raises(UsageError):
        api.package(name)
    assert reg.requests == []


@pytest.mark.parametrize("url", ["ftp://x", "http://user:pw@127.0.0.1:1", "http://127.0.0.1:1/?q=1", "127.0.0.1"])
def test_registry_urls_with_credentials_or_other_schemes_are_refused(url: str) -> None:
    with pytest.raises(UsageError):
        RegistryClient(url)
