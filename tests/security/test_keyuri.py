"""Key URIs: did:key, file: and https: against a real TLS server on 127.0.0.1 (no mocks), with
the byte cap, timeouts, the slow-drip deadline and pin change detection."""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import ssl
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from arfsec.errors import (
    FetchFailed,
    FetchTimeout,
    KeyFormatError,
    KeyPinMismatch,
    ResponseTooLarge,
    UnsupportedKeyUri,
)
from arfsec.limits import Limits
from arfsec.security.keys import PrivateKey, PublicKey
from arfsec.security.keyuri import HttpxFetcher, KeyResolver, did_key_from_public, public_from_did_key
from tests.security.helpers import ALICE, BOB, MALLORY, VERIFIER

FAST = Limits(key_fetch_timeout=0.4, key_fetch_deadline=1.0)


# --- did:key -------------------------------------------------------------------------------


def test_did_key_known_vector() -> None:
    # The Ed25519 example of the did:key method specification (w3c-ccg/did-method-key).
    uri = "did:key:z6MkhaXgBZDvotDkL5257faiztiGiC2QtKLGpbnnEGta2doK"
    key = public_from_did_key(uri)
    assert key.type == "ed25519"
    assert did_key_from_public(key) == uri


@pytest.mark.parametrize("key", [ALICE.public_key, VERIFIER.public_key, PrivateKey.generate("ed25519").public_key])
def test_did_key_round_trip(key: PublicKey, tmp_path: Path) -> None:
    uri = did_key_from_public(key)
    assert uri.startswith("did:key:z6Mk" if key.type == "ed25519" else "did:key:z6LS")
    resolved = KeyResolver(tmp_path).resolve(uri)
    assert resolved.key == key and resolved.source == "did:key" and resolved.pinned_at is None
    assert not (tmp_path / "pins.json").exists()  # self-contained: nothing to pin


@pytest.mark.parametrize("uri, error", [
    ("did:key:m6Mkabc", UnsupportedKeyUri),  # not base58btc
    ("did:key:z0OIl", KeyFormatError),  # not base58 characters
    ("did:key:z" + "2" * 200, KeyFormatError),  # too long
    ("did:key:zQ3shokFTS3brHcDQrn82RUDfCZESWL1ZdCEJwekUDPQiYBme", UnsupportedKeyUri),  # secp256k1 codec
])
def test_bad_did_keys(uri: str, error: type[Exception], tmp_path: Path) -> None:
    with pytest.raises(error):
        KeyResolver(tmp_path).resolve(uri)


def test_p256_has_no_did_key() -> None:
    with pytest.raises(KeyFormatError):
        did_key_from_public(BOB.public_key)


# --- file: and pinning -----------------------------------------------------------------------


def test_file_uri_pins_and_detects_a_changed_key(tmp_path: Path) -> None:
    key_file = tmp_path / "alice.pem"
    key_file.write_bytes(ALICE.public_key.to_pem())
    resolver = KeyResolver(tmp_path / "home")
    uri = key_file.as_uri()
    first = resolver.resolve(uri)
    assert first.key == ALICE.public_key and first.source == "file" and first.pinned_at
    assert resolver.resolve(uri).pinned_at == first.pinned_at
    pins = (tmp_path / "home" / "pins.json").read_bytes()
    key_file.write_text(json.dumps(MALLORY.public_key.to_jwk()))  # JWK works too; but another key
    with pytest.raises(KeyPinMismatch, match="changed"):
        resolver.resolve(uri)
    assert (tmp_path / "home" / "pins.json").read_bytes() == pins  # the pin did not move
    assert (tmp_path / "home" / "pins.json").stat().st_mode & 0o777 == 0o600


def test_expected_keyid_closes_the_first_use_gap(tmp_path: Path) -> None:
    key_file = tmp_path / "k.pem"
    key_file.write_bytes(MALLORY.public_key.to_pem())
    with pytest.raises(KeyPinMismatch):
        KeyResolver(tmp_path).resolve(key_file.as_uri(), expected_keyid=ALICE.keyid)


def test_file_uri_size_cap_and_schemes(tmp_path: Path) -> None:
    big = tmp_path / "big.pem"
    big.write_bytes(b"x" * 100)
    from arfsec.errors import LimitExceeded

    with pytest.raises(LimitExceeded):
        KeyResolver(tmp_path, limits=Limits(max_key_size=50)).resolve(big.as_uri())
    for uri in ("http://127.0.0.1/key.pem", "ftp://x/key", "ldap://x", "data:,abc", "file://evil.example/k.pem"):
        with pytest.raises(UnsupportedKeyUri):
            KeyResolver(tmp_path).resolve(uri)


# --- https: a real TLS server ----------------------------------------------------------------


class _State:
    key_pem: bytes = ALICE.public_key.to_pem()


Server = tuple[str, ssl.SSLContext, type[_State]]


def _handler(state: type[_State]) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *_args: object) -> None:
            pass

        def _send(self, body: bytes, status: int = 200, length: int | None = None) -> None:
            self.send_response(status)
            self.send_header("Content-Length", str(len(body) if length is None else length))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:
            try:
                if self.path == "/key.pem":
                    self._send(state.key_pem)
                elif self.path == "/key.jwk":
                    self._send(json.dumps(BOB.public_key.to_jwk()).encode())
                elif self.path == "/big":
                    self._send(b"-----BEGIN PUBLIC KEY-----\n" + b"A" * 100_000)
                elif self.path == "/big-undeclared":
                    self.send_response(200)
                    self.end_headers()  # no Content-Length: HTTP/1.0 body until close
                    for _ in range(20):
                        self.wfile.write(b"A" * 8192)
                elif self.path == "/slow":
                    time.sleep(1.5)
                    self._send(state.key_pem)
                elif self.path == "/drip":
                    self.send_response(200)
                    self.send_header("Content-Length", "1000")
                    self.end_headers()
                    for _ in range(20):
                        self.wfile.write(b"A")
                        self.wfile.flush()
                        time.sleep(0.2)
                elif self.path == "/redirect":
                    self.send_response(302)
                    self.send_header("Location", "/key.pem")
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                else:
                    self._send(b"not found", 404)
            except (BrokenPipeError, ConnectionResetError, ssl.SSLError):
                pass

    return Handler


def _certificate(tmp: Path) -> tuple[Path, Path]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")])
    now = dt.datetime.now(dt.UTC)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(hours=1))
            .add_extension(x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                           critical=False)
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .sign(key, hashes.SHA256()))
    cert_path, key_path = tmp / "cert.pem", tmp / "key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    return cert_path, key_path


@pytest.fixture(scope="module")
def https_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, ssl.SSLContext, type[_State]]]:
    cert, key = _certificate(tmp_path_factory.mktemp("tls"))
    state = type("State", (_State,), {})
    server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(state))
    server.daemon_threads = True
    server_ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    server_ctx.load_cert_chain(cert, key)
    server.socket = server_ctx.wrap_socket(server.socket, server_side=True)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    client_ctx = ssl.create_default_context(cafile=str(cert))
    try:
        yield f"https://127.0.0.1:{server.server_address[1]}", client_ctx, state
    finally:
        server.shutdown()
        server.server_close()


def _resolver(home: Path, ctx: ssl.SSLContext, limits: Limits = FAST) -> KeyResolver:
    return KeyResolver(home, fetcher=HttpxFetcher(verify=ctx, trust_env=False), limits=limits)


def test_https_pem_and_jwk_then_pinned_offline(https_server: Server, tmp_path: Path) -> None:
    base, ctx, _state = https_server
    resolver = _resolver(tmp_path, ctx)
    got = resolver.resolve(f"{base}/key.pem")
    assert got.key == ALICE.public_key and got.source == "https"
    assert resolver.resolve(f"{base}/key.jwk").key == BOB.public_key
    # Later resolutions come from the pin, without the network.
    offline = KeyResolver(tmp_path, fetcher=_NoNetwork(), limits=FAST)
    again = offline.resolve(f"{base}/key.pem")
    assert again.source == "pin" and again.key == ALICE.public_key


class _NoNetwork:
    def fetch(self, url: str, **_kw: object) -> bytes:
        raise AssertionError(f"unexpected fetch of {url}")


def test_https_changed_key_is_pin_mismatch(https_server: Server, tmp_path: Path) -> None:
    base, ctx, state = https_server
    resolver = _resolver(tmp_path, ctx)
    resolver.resolve(f"{base}/key.pem")
    state.key_pem = MALLORY.public_key.to_pem()
    try:
        assert resolver.resolve(f"{base}/key.pem").key == ALICE.public_key  # pinned, not refetched
        with pytest.raises(KeyPinMismatch, match="changed"):
            resolver.resolve(f"{base}/key.pem", refresh=True)
    finally:
        state.key_pem = ALICE.public_key.to_pem()


def test_https_size_cap(https_server: Server, tmp_path: Path) -> None:
    base, ctx, _ = https_server
    resolver = _resolver(tmp_path, ctx)
    with pytest.raises(ResponseTooLarge, match="declares"):
        resolver.resolve(f"{base}/big")
    with pytest.raises(ResponseTooLarge, match="more than"):
        resolver.resolve(f"{base}/big-undeclared")
    assert not (tmp_path / "pins.json").exists()


def test_https_timeout_and_slow_drip_deadline(https_server: Server, tmp_path: Path) -> None:
    base, ctx, _ = https_server
    resolver = _resolver(tmp_path, ctx)
    t0 = time.monotonic()
    with pytest.raises(FetchTimeout):
        resolver.resolve(f"{base}/slow")
    assert time.monotonic() - t0 < 1.4
    t0 = time.monotonic()
    with pytest.raises(FetchTimeout):
        resolver.resolve(f"{base}/drip")  # every read is within the timeout; the deadline stops it
    assert time.monotonic() - t0 < 2.0


def test_https_status_redirect_and_untrusted_certificate(https_server: Server, tmp_path: Path) -> None:
    base, ctx, _ = https_server
    resolver = _resolver(tmp_path, ctx)
    with pytest.raises(FetchFailed) as e:
        resolver.resolve(f"{base}/missing")
    assert e.value.status == 404
    with pytest.raises(FetchFailed) as e:
        resolver.resolve(f"{base}/redirect")  # redirects are not followed
    assert e.value.status == 302
    default = KeyResolver(tmp_path, fetcher=HttpxFetcher(trust_env=False), limits=FAST)
    with pytest.raises(FetchFailed):  # a self-signed certificate is not trusted by default
        default.resolve(f"{base}/key.pem")
