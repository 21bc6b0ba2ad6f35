"""Public keys named by URI: `did:key:`, `file:` and `https:`, with pinning.

- `did:key:z6Mk...` (Ed25519) and `did:key:z6LS...` (X25519) carry the key itself (multibase
  base58btc of the multicodec-prefixed raw key): nothing is fetched, nothing can change.
- `file:` reads a PEM or JWK public key (at most `Limits.max_key_size` bytes).
- `https:` fetches a PEM or JWK through a `Fetcher` (default: httpx with connect/read timeouts,
  an overall deadline against slow-drip servers, a byte cap, no redirects). Plain `http:` and
  every other scheme are refused: a key fetched without TLS is the attacker's choice.

The first key seen for a `file:` or `https:` URI is pinned in `$ARFSEC_HOME/pins.json` (trust
on first use, stated plainly). Afterwards a `file:` URI is re-read and compared on every use,
and an `https:` URI is answered from the pin (offline) unless `refresh=True` fetches and
compares. A different key at the same URI raises `KeyPinMismatch`: never a silent update. A
caller that knows the fingerprint from signed metadata passes `expected_keyid`, which closes
the first-use gap (SECURITY.md 10 B7: "the URI alone never chooses the key").

Example:

    resolver = KeyResolver()
    key = resolver.resolve("did:key:z6MkhaXgBZDvotDkL5257faiztiGiC2QtKLGpbnnEGta2doK").key
    print(key.type, key.keyid)
"""

from __future__ import annotations

import datetime as dt
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

from arfsec._internal import strictjson
from arfsec._internal.atomic import atomic_write
from arfsec.errors import (
    ArfError,
    FetchFailed,
    FetchTimeout,
    KeyFormatError,
    KeyPinMismatch,
    KeyResolutionError,
    KeystoreError,
    LimitExceeded,
    ResponseTooLarge,
    TransportError,
    UnsupportedKeyUri,
)
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.keys import PublicKey, b64url_decode, b64url_encode, load_public_key
from arfsec.security.keystore import arfsec_home

__all__ = [
    "Fetcher",
    "HttpxFetcher",
    "KeyResolver",
    "ResolvedKey",
    "did_key_from_public",
    "public_from_did_key",
]

_B58 = "123456789ABCDEFGHJKLMNPQRSTUVWXYZabcdefghijkmnopqrstuvwxyz"
_B58_INDEX = {c: i for i, c in enumerate(_B58)}
# Multicodec varint prefixes (github.com/multiformats/multicodec table.csv).
_MULTICODEC = {"ed25519": b"\xed\x01", "x25519": b"\xec\x01"}
_MAX_DID_LENGTH = DEFAULT_LIMITS.max_did_length
_PIN_TYPE = "arfsec/pins/v1"


# --- did:key -----------------------------------------------------------------------------


def _b58encode(data: bytes) -> str:
    n = int.from_bytes(data, "big")
    out = ""
    while n:
        n, r = divmod(n, 58)
        out = _B58[r] + out
    return "1" * (len(data) - len(data.lstrip(b"\0"))) + out


def _b58decode(text: str) -> bytes:
    n = 0
    for c in text:
        if c not in _B58_INDEX:
            raise ValueError(f"{c!r} is not a base58btc character")
        n = n * 58 + _B58_INDEX[c]
    body = n.to_bytes((n.bit_length() + 7) // 8, "big") if n else b""
    return b"\0" * (len(text) - len(text.lstrip("1"))) + body


def did_key_from_public(key: PublicKey) -> str:
    """`did:key:z...` for an Ed25519 or X25519 key (P-256 did:keys are not supported)."""
    prefix = _MULTICODEC.get(key.type)
    if prefix is None:
        raise KeyFormatError(f"did:key is supported for Ed25519 and X25519 keys, not {key.type}")
    return "did:key:z" + _b58encode(prefix + key.raw)


def public_from_did_key(uri: str) -> PublicKey:
    """Decode a `did:key:` URI. Raises `UnsupportedKeyUri` or `KeyFormatError`."""
    if len(uri) > _MAX_DID_LENGTH:
        raise KeyFormatError("did:key URI is too long for an Ed25519 or X25519 key")
    method_specific = uri[len("did:key:"):].split("#", 1)[0]
    if not method_specific.startswith("z"):
        raise UnsupportedKeyUri("did:key must use multibase base58btc ('z')", uri=uri)
    try:
        data = _b58decode(method_specific[1:])
    except ValueError as e:
        raise KeyFormatError(f"invalid did:key: {e}") from None
    for key_type, prefix in _MULTICODEC.items():
        if data.startswith(prefix):
            return PublicKey.from_raw(key_type, data[len(prefix):])
    raise UnsupportedKeyUri("did:key codec is not Ed25519 or X25519", uri=uri)


# --- fetching ----------------------------------------------------------------------------


class Fetcher(Protocol):
    """The network seam: one method, so tests and other transports plug in (STYLE.md 6.9)."""

    def fetch(self, url: str, *, max_bytes: int, timeout: float, deadline: float) -> bytes:
        """The body of a 200 response, at most `max_bytes`; raise `TransportError` otherwise."""
        ...


class HttpxFetcher:
    """https fetches with httpx: timeouts on, no redirects, a byte cap, an overall deadline.

    Args:
        verify: TLS verification as httpx takes it (True, a CA bundle path, an `ssl.SSLContext`).
        trust_env: honour proxy and SSL environment variables.
    """

    def __init__(self, *, verify: Any = True, trust_env: bool = True) -> None:
        self._verify = verify
        self._trust_env = trust_env

    def fetch(self, url: str, *, max_bytes: int, timeout: float, deadline: float) -> bytes:
        import httpx

        start = time.monotonic()
        try:
            with httpx.Client(timeout=httpx.Timeout(timeout), verify=self._verify, follow_redirects=False,
                              trust_env=self._trust_env) as client, client.stream("GET", url) as response:
                if response.status_code != 200:
                    raise FetchFailed(f"GET {url} answered {response.status_code}", status=response.status_code)
                declared = response.headers.get("content-length")
                if declared is not None and declared.isdigit() and int(declared) > max_bytes:
                    raise ResponseTooLarge(f"GET {url} declares {declared} bytes, over the {max_bytes}-byte cap",
                                           limit=max_bytes)
                parts: list[bytes] = []
                got = 0
                for chunk in response.iter_raw():
                    got += len(chunk)
                    if got > max_bytes:
                        raise ResponseTooLarge(f"GET {url} sent more than the {max_bytes}-byte cap", limit=max_bytes)
                    if time.monotonic() - start > deadline:
                        raise FetchTimeout(f"GET {url} took longer than the {deadline:g} s deadline")
                    parts.append(chunk)
                return b"".join(parts)
        except httpx.TimeoutException as e:
            raise FetchTimeout(f"GET {url} timed out ({type(e).__name__})") from e
        except httpx.HTTPError as e:
            raise FetchFailed(f"GET {url} failed: {type(e).__name__}: {e}") from e


# --- resolution with pins ----------------------------------------------------------------


@dataclass(frozen=True)
class ResolvedKey:
    key: PublicKey
    uri: str
    #: "did:key" (self-contained), "file", "https" (just read or fetched) or "pin" (from the pin store)
    source: Literal["did:key", "file", "https", "pin"]
    #: When this key was first pinned for the URI (None for did:key, which needs no pin).
    pinned_at: str | None


class KeyResolver:
    """Resolves key URIs and keeps the pins (see the module docstring).

    Args:
        home: arfsec home holding `pins.json`; default `arfsec_home()`.
        fetcher: the https seam; default `HttpxFetcher()`.
        limits: `max_key_size`, `key_fetch_timeout`, `key_fetch_deadline`.
    """

    def __init__(self, home: Path | None = None, *, fetcher: Fetcher | None = None,
                 limits: Limits = DEFAULT_LIMITS) -> None:
        self.home = Path(home) if home is not None else arfsec_home()
        self.pin_file = self.home / "pins.json"
        self._fetcher = fetcher
        self._limits = limits

    def resolve(self, uri: str, *, expected_keyid: str | None = None, refresh: bool = False) -> ResolvedKey:
        """The key a URI names.

        Raises:
            UnsupportedKeyUri: `http:` or any scheme other than `did:key:`, `file:`, `https:`.
            KeyPinMismatch: the key differs from the pinned one or from `expected_keyid`.
            TransportError: the https fetch failed (timeout, status, size cap).
            KeyFormatError, LimitExceeded: the bytes are not one supported public key.
        """
        scheme = uri.split(":", 1)[0].lower() if ":" in uri else ""
        if uri.startswith("did:key:"):
            resolved = ResolvedKey(public_from_did_key(uri), uri, "did:key", None)
        elif scheme == "file":
            key = self._read_file(uri)
            resolved = self._pin(uri, key, "file")
        elif scheme == "https":
            pins = self._load_pins()
            if uri in pins and not refresh:
                resolved = ResolvedKey(_pinned_key(uri, pins[uri]), uri, "pin", pins[uri].get("pinned"))
            else:
                resolved = self._pin(uri, self._fetch(uri), "https")
        elif scheme == "http":
            raise UnsupportedKeyUri("plain http: key URIs are refused (no TLS: anyone on the path picks the key)",
                                    uri=uri)
        else:
            raise UnsupportedKeyUri(f"unsupported key URI scheme {scheme or uri!r} (did:key:, file:, https:)",
                                    uri=uri)
        if expected_keyid is not None and resolved.key.keyid != expected_keyid:
            raise KeyPinMismatch(f"key at {uri} has key id {resolved.key.keyid}, expected {expected_keyid}",
                                 uri=uri, expected=expected_keyid, actual=resolved.key.keyid)
        return resolved

    # --- internals -----------------------------------------------------------------------

    def _read_file(self, uri: str) -> PublicKey:
        parts = urllib.parse.urlsplit(uri)
        if parts.netloc not in ("", "localhost") or parts.query or parts.fragment:
            raise UnsupportedKeyUri("file: key URIs must name a local path (no host, query or fragment)", uri=uri)
        path = Path(urllib.request.url2pathname(parts.path))
        cap = self._limits.max_key_size
        try:
            with open(path, "rb") as f:
                data = f.read(cap + 1)
        except OSError as e:
            raise KeyResolutionError(f"cannot read {path}: {e.strerror}", uri=uri) from None
        if len(data) > cap:
            raise LimitExceeded("max_key_size", len(data), cap, uri)
        return load_public_key(data, limits=self._limits)

    def _fetch(self, uri: str) -> PublicKey:
        fetcher = self._fetcher or HttpxFetcher()
        limits = self._limits
        try:
            data = fetcher.fetch(uri, max_bytes=limits.max_key_size, timeout=limits.key_fetch_timeout,
                                 deadline=limits.key_fetch_deadline)
        except TransportError:
            raise
        except ArfError:
            raise
        if len(data) > limits.max_key_size:  # a custom fetcher that ignored the cap
            raise ResponseTooLarge(f"{uri} returned more than {limits.max_key_size} bytes",
                                   limit=limits.max_key_size)
        return load_public_key(data, limits=limits)

    def _pin(self, uri: str, key: PublicKey, source: Literal["file", "https"]) -> ResolvedKey:
        pins = self._load_pins()
        pin = pins.get(uri)
        if pin is not None:
            pinned = _pinned_key(uri, pin)
            if pinned != key:
                raise KeyPinMismatch(
                    f"the key at {uri} changed: pinned {pinned.keyid} on {pin.get('pinned')}, now {key.keyid}",
                    uri=uri, expected=pinned.keyid, actual=key.keyid)
            return ResolvedKey(key, uri, source, pin.get("pinned"))
        now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        pins[uri] = {"keyid": key.keyid, "type": key.type, "public": b64url_encode(key.raw), "pinned": now}
        self._save_pins(pins)
        return ResolvedKey(key, uri, source, now)

    def _load_pins(self) -> dict[str, dict[str, Any]]:
        try:
            data = self.pin_file.read_bytes()
        except FileNotFoundError:
            return {}
        try:
            doc = strictjson.loads(data)
        except ArfError as e:
            raise KeystoreError(f"pin store {self.pin_file} is not valid JSON: {e}") from None
        if not isinstance(doc, dict) or doc.get("_type") != _PIN_TYPE or not isinstance(doc.get("pins"), dict):
            raise KeystoreError(f"{self.pin_file} is not an arfsec pin store")
        return dict(doc["pins"])

    def _save_pins(self, pins: dict[str, dict[str, Any]]) -> None:
        if not self.home.exists():
            self.home.mkdir(mode=0o700, parents=True, exist_ok=True)
        with atomic_write(self.pin_file, mode=0o600) as f:
            f.write(strictjson.dumps_canonical_form({"_type": _PIN_TYPE, "pins": dict(sorted(pins.items()))}))


def _pinned_key(uri: str, pin: dict[str, Any]) -> PublicKey:
    try:
        key = PublicKey.from_raw(str(pin["type"]), b64url_decode(pin["public"], what="pinned key"))
    except (KeyError, ValueError, ArfError) as e:
        raise KeystoreError(f"pin for {uri} is corrupt ({e})") from None
    if key.keyid != pin.get("keyid"):
        raise KeystoreError(f"pin for {uri} does not match its key id")
    return key
