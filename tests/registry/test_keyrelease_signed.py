"""`arf protect --registry` takes the key-release key from the registry's TUF-signed index only
(decision A7; arfsec.client.keyrelease.registry_recipient), on both engine pairs:

- a party in the middle (a real HTTP proxy in front of the real server) that answers
  `GET /api/v1/registry` with its own key is not believed: the package is wrapped to the
  signed key;
- the same party rewriting the key inside the signed bin metadata is refused by TUF
  (exit 4, `repository_refused`), the package unchanged and no output written;
- a rotated key (`keys/keyrelease.pem` replaced, server restarted) is published as a new
  target version and taken by the next protect.
"""

from __future__ import annotations

import base64
import json
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import httpx

from arfsec.security import PrivateKey
from registry._fs import write_durable
from tests.registry import helpers
from tests.registry.helpers import arf as _arf
from tests.registry.helpers import json_ok as _ok


@contextmanager
def _proxy(upstream: str, rewrite: Callable[[str, bytes], bytes]) -> Iterator[str]:
    """A real loopback HTTP proxy to `upstream` that passes each GET answer through `rewrite`."""
    client = httpx.Client(base_url=upstream, timeout=60)

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            headers = {k: v for k, v in self.headers.items() if k.lower() in ("authorization", "range", "accept")}
            r = client.get(self.path, headers=headers)
            body = rewrite(self.path, r.content)
            self.send_response(r.status_code)
            for k, v in r.headers.items():
                if k.lower() not in ("content-length", "transfer-encoding", "connection", "content-encoding"):
                    self.send_header(k, v)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}"
    finally:
        httpd.shutdown()
        httpd.server_close()
        client.close()


def _signed_key(server) -> dict:
    with server.client(None) as c:
        return c.get("/api/v1/registry").json()["keyRelease"]


def _login(home: Path, url: str, server) -> None:
    _ok(_arf(home, "login", url, "--token-stdin", "--root", str(server.root_path), "--json", stdin=server.token))


def test_a_substituted_api_answer_is_not_believed(server, sample_package, tmp_path):
    real = _signed_key(server)
    attacker = PrivateKey.generate("x25519").public_key
    countersign = PrivateKey.generate("ed25519")  # and a countersignature that checks against the answer

    def rewrite(path: str, body: bytes) -> bytes:
        if path.startswith("/api/v1/registry"):
            info = json.loads(body)
            info["keyRelease"].update(keyid=attacker.keyid, publicKeyPem=attacker.to_pem().decode(),
                                      signature=base64.b64encode(countersign.sign(attacker.to_pem())).decode())
            info["countersignKey"] = {"keyid": countersign.public_key.keyid,
                                      "publicKeyPem": countersign.public_key.to_pem().decode()}
            return json.dumps(info).encode()
        return body

    with _proxy(server.url, rewrite) as url:
        with httpx.Client(base_url=url) as c:  # the proxy does substitute the answer
            assert c.get("/api/v1/registry").json()["keyRelease"]["keyid"] == attacker.keyid
        home = tmp_path / "alice"
        _login(home, url, server)
        pkg = tmp_path / "avatar.arf"
        pkg.write_bytes(sample_package.read_bytes())
        out = _ok(_arf(home, "protect", str(pkg), "--items", "lod:high_quality", "--registry", "--json"))
    assert out["recipients"] == [real["keyid"]] and attacker.keyid not in json.dumps(out)
    assert out["keyUri"] == url + real["endpoint"]


def test_a_key_rewritten_in_the_signed_metadata_is_refused(server, sample_package, tmp_path):
    real_pem = json.dumps(_signed_key(server)["publicKeyPem"])[1:-1].encode()
    attacker_pem = json.dumps(PrivateKey.generate("x25519").public_key.to_pem().decode())[1:-1].encode()
    seen: list[str] = []
    active = threading.Event()  # honest during login, in the middle afterwards

    def rewrite(path: str, body: bytes) -> bytes:
        if active.is_set() and path.startswith("/tuf/metadata/") and real_pem in body:
            seen.append(path)
            return body.replace(real_pem, attacker_pem)
        return body

    with _proxy(server.url, rewrite) as url:
        home = tmp_path / "alice"
        pkg = tmp_path / "avatar.arf"
        pkg.write_bytes(sample_package.read_bytes())
        before = pkg.read_bytes()
        _login(home, url, server)
        active.set()
        got = _arf(home, "protect", str(pkg), "--items", "lod:high_quality", "--registry", "-o",
                   str(tmp_path / "out.arf"), "--json")
    assert seen, "the proxy never saw the key in the metadata"
    assert got.returncode == 4, (got.stdout, got.stderr)
    assert json.loads(got.stdout)["error"] == "repository_refused"
    assert pkg.read_bytes() == before and not (tmp_path / "out.arf").exists()


def test_a_rotated_key_is_published_and_taken(fresh, sample_package, tmp_path):
    srv = fresh().start()
    old = _signed_key(srv)
    srv.stop()
    new = PrivateKey.generate("x25519")
    write_durable(srv.data_dir / "keys" / "keyrelease.pem", new.to_pem_unencrypted(), mode=0o600)
    srv.start()
    assert _signed_key(srv)["keyid"] == new.keyid != old["keyid"]
    home = tmp_path / "alice"
    _login(home, srv.url, srv)
    pkg = tmp_path / "avatar.arf"
    pkg.write_bytes(sample_package.read_bytes())
    out = _ok(_arf(home, "protect", str(pkg), "--items", "lod:high_quality", "--registry", "--json"))
    assert out["recipients"] == [new.keyid]
    srv.stop()
    srv.start()  # an unchanged key writes no new metadata at start
    before = helpers.state(srv)
    srv.stop()
    srv.start()
    assert helpers.state(srv) == before
