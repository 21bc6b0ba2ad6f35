"""`arf login|keys register|publish|search|info|pull|yank|logout` end to end against a real
`arf registry serve` (uvicorn in its own process, tests/registry/conftest.py), through the CLI.

What they prove: the CLI contract's spellings and `--json` shapes; the token sealed at rest;
no trust on first use (a wrong root hash stores nothing); a whole pull byte-identical to what
was published and verified; a partial pull of one LOD; yank semantics; and a tampering mirror
refused with nothing written and the trusted TUF state unchanged.
"""

from __future__ import annotations

import hashlib
import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import httpx
import pytest
from click.testing import CliRunner

from arfsec.cli import app
from tests.client.registry_sim import snapshot_dir
from tests.registry import conftest as registry_fixtures
from tests.registry.conftest import ENGINES, Engine, Server, make_server, new_engine

# The registry tests' fixtures: the sample, and stopping PostgreSQL/SeaweedFS helpers at the end.
sample_package = registry_fixtures.sample_package
_cleanup_services = registry_fixtures._cleanup_services

pytestmark = pytest.mark.slow
runner = CliRunner()
PASS = "cli test passphrase"


@pytest.fixture
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    h = tmp_path / "home"
    monkeypatch.setenv("ARFSEC_HOME", str(h))
    monkeypatch.setenv("ARFSEC_PASSPHRASE", PASS)
    monkeypatch.delenv("ARFSEC_REGISTRY", raising=False)
    return h


@pytest.fixture
def registry(tmp_path: Path) -> Iterator[Server]:
    """A fresh `arf registry serve` on SQLite and files (its own process, a free port)."""
    with new_engine("sqlite-files") as eng:
        srv = make_server(eng, tmp_path / "data").start()
        try:
            yield srv
        finally:
            srv.stop()


@pytest.fixture(params=ENGINES)
def engine_server(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[Engine, Server]]:
    """A fresh server on each engine pair (PostgreSQL/S3 skips, or fails with CI=true, when absent)."""
    with new_engine(request.param) as eng:
        srv = make_server(eng, tmp_path / "data").start()
        try:
            yield eng, srv
        finally:
            srv.stop()


def arf(*args: str, stdin: str | None = None) -> Any:
    return runner.invoke(app, list(args), input=stdin, catch_exceptions=False)


def ok_json(*args: str, stdin: str | None = None) -> dict[str, Any]:
    res = arf(*args, "--json", stdin=stdin)
    assert res.exit_code == 0, res.output
    body = json.loads(res.stdout)
    assert body["ok"] is True
    return body


@pytest.fixture
def signed(tmp_path: Path, home: Path, sample_package: Path) -> Path:
    """alice's key in the keystore, and the sample signed by it as alice/avatar@1.0.0."""
    ok_json("keys", "generate", "alice")
    pkg = tmp_path / "avatar.arf"
    pkg.write_bytes(sample_package.read_bytes())
    res = arf("sign", str(pkg), "--key", "alice", "--name", "alice/avatar", "--version", "1.0.0")
    assert res.exit_code == 0, res.output
    return pkg


def login(srv: Server, url: str | None = None) -> dict[str, Any]:
    return ok_json("login", url or srv.url, "--token-stdin", "--root", str(srv.root_path), stdin=srv.token + "\n")


def test_publish_search_info_pull_yank_end_to_end(registry: Server, signed: Path, home: Path, tmp_path: Path) -> None:
    who = login(registry)
    assert who["user"] == "admin" and who["registry"].startswith(registry.url)
    # the token is nowhere in clear under ARFSEC_HOME
    for p in home.rglob("*"):
        if p.is_file():
            assert registry.token.encode() not in p.read_bytes(), p
    reg = ok_json("keys", "register", "alice")
    assert len(reg["keyid"]) == 64

    pub = ok_json("publish", str(signed))
    assert (pub["name"], pub["version"]) == ("alice/avatar", "1.0.0")
    assert pub["uploadSha256"] == hashlib.sha256(signed.read_bytes()).hexdigest()
    assert [s["role"] for s in pub["signers"]] == ["publisher", "registry"]

    found = ok_json("search", "avatar")["results"]
    assert [r["name"] for r in found] == ["alice/avatar"]
    info = ok_json("info", "alice/avatar")
    assert [v["version"] for v in info["versions"]] == ["1.0.0"]
    assert {f"{lod['asset']}/{lod['lod']}" for lod in info["versions"][0]["lods"]} >= {"body/low_quality"}
    text = arf("info", "alice/avatar")
    assert "LOD body/low_quality" in text.stdout and "signer publisher" in text.stdout

    whole = ok_json("pull", "alice/avatar@1.0.0", "-o", str(tmp_path / "whole.arf"))
    got = (tmp_path / "whole.arf").read_bytes()
    assert whole["sha256"] == pub["sha256"] == hashlib.sha256(got).hexdigest() and not whole["partial"]
    assert len(whole["signers"]) == 2
    alice_pem = tmp_path / "alice.pem"
    alice_pem.write_text(arf("keys", "export", "alice").stdout)
    assert arf("verify", str(tmp_path / "whole.arf"), "--trust", str(alice_pem)).exit_code == 0

    part = ok_json("pull", "alice/avatar", "--lod", "low_quality", "-o", str(tmp_path / "low.arf"))
    assert part["partial"] is True and "arf.json" in part["entries"]
    lod = next(x for x in info["versions"][0]["lods"] if x["lod"] == "low_quality")
    assert set(part["entries"]) == {"arf.json", *lod["entries"]}
    assert part["bytesTransferred"] < len(got) / 2
    partial = arf("verify", str(tmp_path / "low.arf"), "--trust", str(alice_pem))
    assert partial.exit_code == 0 and "PARTIAL" in partial.stdout
    assert arf("verify", str(tmp_path / "low.arf"), "--trust", str(alice_pem), "--complete").exit_code != 0

    yanked = ok_json("yank", "alice/avatar@1.0.0", "--reason", "rig is broken")
    assert yanked["yanked"] is True and yanked["yankReason"] == "rig is broken"
    res = arf("pull", "alice/avatar", "--json", "-o", str(tmp_path / "again.arf"))
    assert res.exit_code == 2 and "yanked" in json.loads(res.stdout)["message"]
    ok_json("pull", "alice/avatar@1.0.0", "-o", str(tmp_path / "exact.arf"))  # an exact pin still resolves

    ok_json("logout")
    res = arf("pull", "alice/avatar@1.0.0", "--json")
    assert res.exit_code == 2 and json.loads(res.stdout)["error"] == "not_logged_in"
    assert not (home / "registries" / Path(who["registry"].split("//")[1].rstrip("/").replace(":", "_"))).exists()


def test_login_without_a_root_or_with_a_wrong_hash_stores_nothing(registry: Server, home: Path) -> None:
    res = arf("login", registry.url, "--token-stdin", "--json", stdin=registry.token)
    assert res.exit_code == 2 and "no trust on first use" in json.loads(res.stdout)["message"]
    res = arf("login", registry.url, "--token-stdin", "--root-sha256", "0" * 64, "--json", stdin=registry.token)
    body = json.loads(res.stdout)
    assert res.exit_code == 4 and body["reason"] == "RootHashMismatch"
    assert not (home / "registries").exists() or not any((home / "registries").iterdir())


def test_login_with_the_root_hash_works(registry: Server, home: Path) -> None:
    digest = hashlib.sha256(httpx.get(f"{registry.url}/tuf/metadata/1.root.json").content).hexdigest()
    body = ok_json("login", registry.url, "--token-stdin", "--root-sha256", digest, stdin=registry.token)
    assert body["rootSha256"] == digest


def test_a_bad_token_is_refused_and_nothing_is_stored(registry: Server, home: Path) -> None:
    res = arf("login", registry.url, "--token-stdin", "--root", str(registry.root_path), "--json",
              stdin="arfreg_not-a-token")
    body = json.loads(res.stdout)
    assert res.exit_code == 6 and body["error"] == "bad_token" and body["ociCode"] == "UNAUTHORIZED"
    assert not (home / "registries").exists() or not any((home / "registries").iterdir())


def test_a_package_in_the_isobmff_form_is_published_as_its_signed_zip_form(registry: Server, signed: Path,
                                                                           home: Path, tmp_path: Path) -> None:
    """The registry stores the zip form; `arf publish PKG.mp4` uploads it (the same signed
    bytes, decision I13), and what is pulled back is that zip, verified with alice's key."""
    mp4 = tmp_path / "avatar.mp4"
    assert arf("convert", str(signed), "-o", str(mp4)).exit_code == 0
    login(registry)
    ok_json("keys", "register", "alice")
    pub = ok_json("publish", str(mp4))
    assert pub["uploadSha256"] == hashlib.sha256(signed.read_bytes()).hexdigest()
    ok_json("pull", "alice/avatar@1.0.0", "-o", str(tmp_path / "back.arf"))
    back = tmp_path / "back.arf"
    assert arf("convert", str(back), "-o", str(tmp_path / "back.mp4")).exit_code == 0
    alice_pem = tmp_path / "alice.pem"
    alice_pem.write_text(arf("keys", "export", "alice").stdout)
    assert arf("verify", str(tmp_path / "back.mp4"), "--trust", str(alice_pem)).exit_code == 0


def test_a_wrong_passphrase_cannot_unseal_the_token(registry: Server, signed: Path, home: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    login(registry)
    monkeypatch.setenv("ARFSEC_PASSPHRASE", "not the passphrase")
    res = arf("publish", str(signed), "--json")
    assert res.exit_code == 6 and json.loads(res.stdout)["error"] == "bad_passphrase"


def test_publishing_an_unregistered_signer_is_denied(registry: Server, signed: Path, home: Path) -> None:
    login(registry)  # alice's key is not registered
    res = arf("publish", str(signed), "--json")
    body = json.loads(res.stdout)
    assert res.exit_code == 1 and body["ociCode"] == "DENIED" and body["status"] == 403


class _TamperingMirror:
    """Forwards GETs to the registry, flipping one byte in the middle of package downloads."""

    def __init__(self, upstream: str) -> None:
        class H(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: Any) -> None:
                pass

            def do_GET(self) -> None:
                r = httpx.get(upstream + self.path, headers={"Authorization": self.headers.get("authorization", "")}
                              if self.headers.get("authorization") else {})
                body = bytearray(r.content)
                if self.path.endswith("/download"):
                    body[len(body) // 2] ^= 1
                self.send_response(r.status_code)
                for k in ("content-type", "etag", "content-range"):
                    if k in r.headers:
                        self.send_header(k, r.headers[k])
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(bytes(body))

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def test_a_tampered_download_is_refused_and_nothing_moves(registry: Server, signed: Path, home: Path,
                                                          tmp_path: Path) -> None:
    login(registry)
    ok_json("keys", "register", "alice")
    ok_json("publish", str(signed))
    mirror = _TamperingMirror(registry.url)
    try:
        login(registry, mirror.url)
        tuf = next(p for p in (home / "registries").iterdir() if p.name.endswith(mirror.url.rsplit(":", 1)[1])) / "tuf"
        res = arf("pull", "alice/avatar@1.0.0", "--registry", mirror.url, "-o", str(tmp_path / "bad.arf"), "--json")
        body = json.loads(res.stdout)
        assert res.exit_code == 4 and body["error"] == "repository_refused"
        assert body["reason"] == "LengthOrHashMismatchError"
        assert not (tmp_path / "bad.arf").exists()
        assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".bad.arf")] == []
        before = snapshot_dir(tuf)
        res = arf("pull", "alice/avatar@1.0.0", "--registry", mirror.url, "-o", str(tmp_path / "bad.arf"), "--json")
        assert res.exit_code == 4 and snapshot_dir(tuf) == before
    finally:
        mirror.close()


def test_pull_through_each_engine(engine_server: tuple[Engine, Server], sample_package: Path, home: Path,
                                  tmp_path: Path) -> None:
    """Both engine pairs; on PostgreSQL/S3 the download is a 307 to a presigned SeaweedFS URL,
    fetched without the token (S3 itself refuses a request carrying two authentications)."""
    engine, server = engine_server
    ok_json("keys", "generate", "alice")
    pkg = tmp_path / "a.arf"
    pkg.write_bytes(sample_package.read_bytes())
    assert arf("sign", str(pkg), "--key", "alice", "--name", "alice/avatar", "--version", "2.0.0").exit_code == 0
    login(server)
    ok_json("keys", "register", "alice")
    pub = ok_json("publish", str(pkg))
    if engine.name == "postgresql-s3":
        r = httpx.get(f"{server.url}/api/v1/packages/alice/avatar/2.0.0/download")
        assert r.status_code == 307 and not r.headers["location"].startswith(server.url)
    got = ok_json("pull", "alice/avatar@2.0.0", "-o", str(tmp_path / "got.arf"))
    assert got["sha256"] == pub["sha256"] == hashlib.sha256((tmp_path / "got.arf").read_bytes()).hexdigest()
