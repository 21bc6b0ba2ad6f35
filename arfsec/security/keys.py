"""Public and private keys: Ed25519 (default) and ECDSA P-256 to sign, X25519 to receive HPKE.

Keys are named by their key id (ARF.md sections 5 and 6): the lower-case hex SHA-256 of the raw
public key bytes (32 bytes for Ed25519 and X25519, the 65-byte uncompressed point for P-256).
The algorithm is a property of the key we hold, never of the data being checked: a signature
is verified with the algorithm of the key it is checked against (SECURITY.md 10 A11).

P-256 signatures are the fixed-length IEEE P1363 form `r || s` (64 bytes, as JWS ES256), not
DER: one spelling per signature.

`cryptography` is imported when a key is used, not when one is read: a public key from raw
bytes, a JWK or the SubjectPublicKeyInfo PEM that `to_pem` writes is checked in Python (its
size; for P-256, that the point is on the curve, which with cofactor 1 is all OpenSSL checks),
so `arf keys list` and `arf trust list` do not pay ~35 ms for OpenSSL's bindings (issue 15).
Any other PEM goes through OpenSSL's parser.

Example:

    key = PrivateKey.generate("ed25519")
    sig = key.sign(b"message")
    assert key.public_key.verify(sig, b"message")
    print(key.public_key.keyid, key.public_key.to_pem().decode())
"""

from __future__ import annotations

import base64
import hashlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, cast, get_args

from arfsec._internal import strictjson
from arfsec.errors import KeyFormatError, LimitExceeded, UnknownAlgorithm
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = [
    "KEY_TYPES",
    "SIGNING_TYPES",
    "KeyType",
    "PrivateKey",
    "PublicKey",
    "b64url_decode",
    "b64url_encode",
    "keyid_of",
    "load_public_key",
]

KeyType = Literal["ed25519", "p256", "x25519"]
KEY_TYPES: tuple[KeyType, ...] = get_args(KeyType)
SIGNING_TYPES: tuple[KeyType, ...] = ("ed25519", "p256")

_P256_ORDER = 0xFFFFFFFF00000000FFFFFFFFFFFFFFFFBCE6FAADA7179E84F3B9CAC2FC632551
_P256_HALF_ORDER = _P256_ORDER // 2  # low-s bound (BIP 62, as libsecp256k1 and sigstore-go enforce)
# The curve's field prime and `b` (SEC 2 section 2.4.2; a = -3): an uncompressed point is valid
# when both coordinates are below the prime and y^2 = x^3 - 3x + b.
_P256_PRIME = 0xFFFFFFFF00000001000000000000000000000000FFFFFFFFFFFFFFFFFFFFFFFF
_P256_B = 0x5AC635D8AA3A93E7B3EBBD55769886BC651D06B0CC53B0F63BCE3C3E27D2604B
# DER SubjectPublicKeyInfo before the raw key bytes (RFC 8410 for the OKP keys, RFC 5480 for
# P-256 uncompressed): what OpenSSL writes for each type, so `to_pem` output reads back here.
_SPKI_PREFIX: dict[str, bytes] = {
    "ed25519": bytes.fromhex("302a300506032b6570032100"),
    "x25519": bytes.fromhex("302a300506032b656e032100"),
    "p256": bytes.fromhex("3059301306072a8648ce3d020106082a8648ce3d030107034200"),
}
_PEM_BEGIN, _PEM_END = b"-----BEGIN PUBLIC KEY-----", b"-----END PUBLIC KEY-----"
_RAW_PUBLIC_SIZE = {"ed25519": 32, "x25519": 32, "p256": 65}
# JWK (RFC 8037 for OKP, RFC 7518 for EC) members per key type, and the `alg` values we accept.
_JWK_CURVE = {"ed25519": ("OKP", "Ed25519"), "x25519": ("OKP", "X25519"), "p256": ("EC", "P-256")}
_JWK_ALG = {"ed25519": {"EdDSA", "Ed25519"}, "p256": {"ES256"}, "x25519": {"ECDH-ES", "HPKE-0"}}

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric import ec, ed25519, x25519

    _PublicObj = ed25519.Ed25519PublicKey | ec.EllipticCurvePublicKey | x25519.X25519PublicKey
    _PrivateObj = ed25519.Ed25519PrivateKey | ec.EllipticCurvePrivateKey | x25519.X25519PrivateKey


def keyid_of(raw_public: bytes) -> str:
    """ARF.md section 5: lower-case hex SHA-256 of the raw public key bytes."""
    return hashlib.sha256(raw_public).hexdigest()


def b64url_encode(data: bytes) -> str:
    """Base64url without padding (RFC 7515 section 2), as JWK and our envelopes use it."""
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode("ascii")


def b64url_decode(text: str, *, what: str = "value") -> bytes:
    """Strict base64url without padding: one spelling per byte string, or `ValueError`."""
    if not isinstance(text, str) or not text.isascii() or "=" in text:
        raise ValueError(f"{what} is not unpadded base64url")
    try:
        data = base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))
    except (ValueError, TypeError):
        raise ValueError(f"{what} is not unpadded base64url") from None
    if b64url_encode(data) != text:  # rejects stray characters and non-zero padding bits
        raise ValueError(f"{what} is not canonical base64url")
    return data


@dataclass(frozen=True, eq=False)
class PublicKey:
    """A public key of a supported type. Equality is by type and raw bytes."""

    type: KeyType
    raw: bytes
    _obj: _PublicObj | None = field(default=None, repr=False, compare=False)

    # --- construction --------------------------------------------------------------------

    @classmethod
    def from_raw(cls, key_type: str, raw: bytes) -> PublicKey:
        """Raises `KeyFormatError` for an unknown type or bytes that are not a valid point."""
        if key_type not in KEY_TYPES:
            raise KeyFormatError(f"unsupported key type {key_type!r} (expected one of {', '.join(KEY_TYPES)})")
        kt: KeyType = key_type
        if len(raw) != _RAW_PUBLIC_SIZE[kt]:
            raise KeyFormatError(f"{kt} public key must be {_RAW_PUBLIC_SIZE[kt]} bytes, not {len(raw)}")
        if kt == "p256" and not _p256_point_valid(raw):
            raise KeyFormatError(f"bytes are not a valid {kt} public key")
        return cls(kt, bytes(raw))

    @classmethod
    def from_crypto(cls, obj: object) -> PublicKey:
        """Wrap a `cryptography` public key object; other key kinds raise `KeyFormatError`."""
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import ec, ed25519, x25519

        if isinstance(obj, ed25519.Ed25519PublicKey):
            return cls("ed25519", obj.public_bytes_raw(), obj)
        if isinstance(obj, x25519.X25519PublicKey):
            return cls("x25519", obj.public_bytes_raw(), obj)
        if isinstance(obj, ec.EllipticCurvePublicKey):
            if not isinstance(obj.curve, ec.SECP256R1):
                raise KeyFormatError(f"EC curve {obj.curve.name} is not supported (only P-256)")
            raw = obj.public_bytes(serialization.Encoding.X962, serialization.PublicFormat.UncompressedPoint)
            return cls("p256", raw, obj)
        raise KeyFormatError(f"unsupported key kind {type(obj).__name__} (Ed25519, P-256 or X25519 only)")

    @classmethod
    def from_pem(cls, data: bytes) -> PublicKey:
        """A SubjectPublicKeyInfo PEM (`-----BEGIN PUBLIC KEY-----`)."""
        known = _known_spki_pem(data)
        if known is not None:
            return cls.from_raw(*known)
        from cryptography.hazmat.primitives import serialization

        try:
            obj = serialization.load_pem_public_key(data)
        except (ValueError, TypeError) as e:
            raise KeyFormatError(f"not a PEM public key: {e}") from None
        return cls.from_crypto(obj)

    @classmethod
    def from_jwk(cls, jwk: dict[str, Any]) -> PublicKey:
        """A public JWK: OKP Ed25519/X25519 (RFC 8037) or EC P-256 (RFC 7518).

        Private members (`d`) are refused, so a secret cannot be published by mistake; `alg`,
        when present, must belong to the key type (an envelope cannot pick `none` or HMAC).
        """
        if not isinstance(jwk, dict):
            raise KeyFormatError("a JWK must be a JSON object")
        if "d" in jwk:
            raise KeyFormatError("JWK holds a private key ('d'); only public keys are accepted here")
        kty, crv = jwk.get("kty"), jwk.get("crv")
        found = next((t for t, (k, c) in _JWK_CURVE.items() if (k, c) == (kty, crv)), None)
        if found is None:
            raise UnknownAlgorithm(f"JWK kty={kty!r} crv={crv!r} is not a supported key (Ed25519, P-256, X25519)")
        kt = cast(KeyType, found)
        alg = jwk.get("alg")
        if alg is not None and alg not in _JWK_ALG[kt]:
            raise UnknownAlgorithm(f"JWK alg {alg!r} does not belong to a {kt} key")
        try:
            if kt == "p256":
                x = b64url_decode(jwk.get("x", ""), what="JWK x")
                y = b64url_decode(jwk.get("y", ""), what="JWK y")
                if len(x) != 32 or len(y) != 32:
                    raise ValueError("P-256 coordinates must be 32 bytes")
                raw = b"\x04" + x + y
            else:
                raw = b64url_decode(jwk.get("x", ""), what="JWK x")
        except ValueError as e:
            raise KeyFormatError(f"invalid JWK: {e}") from None
        return cls.from_raw(kt, raw)

    # --- properties ----------------------------------------------------------------------

    @property
    def keyid(self) -> str:
        return keyid_of(self.raw)

    @property
    def can_sign(self) -> bool:
        return self.type in SIGNING_TYPES

    @property
    def crypto(self) -> _PublicObj:
        """The `cryptography` object (built on first use), for verification and HPKE."""
        if self._obj is None:
            from cryptography.hazmat.primitives.asymmetric import ec, ed25519, x25519

            obj: _PublicObj
            if self.type == "ed25519":
                obj = ed25519.Ed25519PublicKey.from_public_bytes(self.raw)
            elif self.type == "x25519":
                obj = x25519.X25519PublicKey.from_public_bytes(self.raw)
            else:
                obj = ec.EllipticCurvePublicKey.from_encoded_point(ec.SECP256R1(), self.raw)
            object.__setattr__(self, "_obj", obj)
            return obj
        return self._obj

    # --- use -----------------------------------------------------------------------------

    def verify(self, signature: bytes, message: bytes) -> bool:
        """True when `signature` is this key's signature over `message`.

        Raises `UnknownAlgorithm` for a key that cannot sign (X25519): asking is a mistake
        the caller must see, not a quiet `False`.
        """
        from cryptography.exceptions import InvalidSignature
        from cryptography.hazmat.primitives import hashes
        from cryptography.hazmat.primitives.asymmetric import ec, ed25519
        from cryptography.hazmat.primitives.asymmetric.utils import encode_dss_signature

        obj = self.crypto
        if isinstance(obj, ed25519.Ed25519PublicKey):
            try:
                obj.verify(signature, message)
            except InvalidSignature:
                return False
            return True
        if isinstance(obj, ec.EllipticCurvePublicKey):
            if len(signature) != 64:
                return False
            r, s = int.from_bytes(signature[:32], "big"), int.from_bytes(signature[32:], "big")
            # Low-s only: (r, n - s) verifies too, so accepting both would let anyone change
            # the signed file without the key (SECURITY.md: no byte changes unnoticed).
            if not (0 < r < _P256_ORDER and 0 < s <= _P256_HALF_ORDER):
                return False
            try:
                obj.verify(encode_dss_signature(r, s), message, ec.ECDSA(hashes.SHA256()))
            except InvalidSignature:
                return False
            return True
        raise UnknownAlgorithm(f"{self.type} keys cannot verify signatures", keyid=self.keyid)

    # --- export --------------------------------------------------------------------------

    def to_pem(self) -> bytes:
        """SubjectPublicKeyInfo PEM, as OpenSSL writes it (64-character base64 lines)."""
        return _spki_pem(self.type, self.raw)

    def to_jwk(self) -> dict[str, str]:
        kty, crv = _JWK_CURVE[self.type]
        jwk = {"kty": kty, "crv": crv, "kid": self.keyid}
        if self.type == "p256":
            jwk["x"] = b64url_encode(self.raw[1:33])
            jwk["y"] = b64url_encode(self.raw[33:65])
        else:
            jwk["x"] = b64url_encode(self.raw)
        return jwk

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PublicKey) and (self.type, self.raw) == (other.type, other.raw)

    def __hash__(self) -> int:
        return hash((self.type, self.raw))

    def __repr__(self) -> str:
        return f"PublicKey({self.type}, keyid={self.keyid[:16]}...)"


class PrivateKey:
    """A private key. Its bytes are never part of `repr`, logs or error messages."""

    __slots__ = ("_obj", "public_key", "type")

    def __init__(self, key_type: KeyType, obj: _PrivateObj) -> None:
        self.type = key_type
        self._obj = obj
        self.public_key = PublicKey.from_crypto(obj.public_key())

    @classmethod
    def generate(cls, key_type: str = "ed25519") -> PrivateKey:
        """A fresh random key from the operating system's CSPRNG (via OpenSSL)."""
        from cryptography.hazmat.primitives.asymmetric import ec, ed25519, x25519

        if key_type == "ed25519":
            return cls("ed25519", ed25519.Ed25519PrivateKey.generate())
        if key_type == "p256":
            return cls("p256", ec.generate_private_key(ec.SECP256R1()))
        if key_type == "x25519":
            return cls("x25519", x25519.X25519PrivateKey.generate())
        raise KeyFormatError(f"unsupported key type {key_type!r} (expected one of {', '.join(KEY_TYPES)})")

    @classmethod
    def from_raw(cls, key_type: str, raw: bytes) -> PrivateKey:
        """From the 32 raw private bytes (Ed25519 seed, X25519 scalar, P-256 big-endian scalar)."""
        if len(raw) != 32:
            raise KeyFormatError(f"raw private key must be 32 bytes, not {len(raw)}")
        from cryptography.hazmat.primitives.asymmetric import ec, ed25519, x25519

        try:
            if key_type == "ed25519":
                return cls("ed25519", ed25519.Ed25519PrivateKey.from_private_bytes(raw))
            if key_type == "x25519":
                return cls("x25519", x25519.X25519PrivateKey.from_private_bytes(raw))
            if key_type == "p256":
                scalar = int.from_bytes(raw, "big")
                if not 0 < scalar < _P256_ORDER:
                    raise ValueError("P-256 scalar out of range")
                return cls("p256", ec.derive_private_key(scalar, ec.SECP256R1()))
        except ValueError as e:
            raise KeyFormatError(f"invalid {key_type} private key: {e}") from None
        raise KeyFormatError(f"unsupported key type {key_type!r}")

    @classmethod
    def from_seed(cls, key_type: str, seed: bytes) -> PrivateKey:
        """A deterministic key derived from `seed`: for test keys only (`keys_test/`).

        Anyone who knows the seed has the key; never use this for a key that protects anything.
        """
        counter = 0
        while True:  # P-256 rejects the rare out-of-range scalar; retry with a counter
            raw = hashlib.sha256(b"arfsec test key\x00" + key_type.encode() + b"\x00" + seed
                                 + counter.to_bytes(4, "big")).digest()
            if key_type != "p256" or 0 < int.from_bytes(raw, "big") < _P256_ORDER:
                return cls.from_raw(key_type, raw)
            counter += 1

    @classmethod
    def from_pem(cls, data: bytes, password: bytes | None = None) -> PrivateKey:
        """A PKCS#8 PEM private key (test keys in `keys_test/` are unencrypted PEM)."""
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import ec, ed25519, x25519

        try:
            obj = serialization.load_pem_private_key(data, password=password)
        except (ValueError, TypeError):
            raise KeyFormatError("not a readable PEM private key (or wrong password)") from None
        if isinstance(obj, ed25519.Ed25519PrivateKey):
            return cls("ed25519", obj)
        if isinstance(obj, x25519.X25519PrivateKey):
            return cls("x25519", obj)
        if isinstance(obj, ec.EllipticCurvePrivateKey) and isinstance(obj.curve, ec.SECP256R1):
            return cls("p256", obj)
        raise KeyFormatError(f"unsupported private key kind {type(obj).__name__}")

    @property
    def keyid(self) -> str:
        return self.public_key.keyid

    @property
    def crypto(self) -> _PrivateObj:
        """The `cryptography` object, for the HPKE module in this package."""
        return self._obj

    def private_bytes_raw(self) -> bytes:
        """The 32 raw private bytes, for the keystore's encryption at rest. Handle with care."""
        from cryptography.hazmat.primitives.asymmetric import ec

        if isinstance(self._obj, ec.EllipticCurvePrivateKey):
            return self._obj.private_numbers().private_value.to_bytes(32, "big")
        return self._obj.private_bytes_raw()

    def to_pem_unencrypted(self) -> bytes:
        """Unencrypted PKCS#8 PEM: only for the deterministic test keys in `keys_test/`."""
        from cryptography.hazmat.primitives import serialization

        return self._obj.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                       serialization.NoEncryption())

    def sign(self, message: bytes) -> bytes:
        """Ed25519 (64 bytes) or ECDSA P-256 with SHA-256 as `r || s` (64 bytes)."""
        from cryptography.hazmat.primitives import hashes
        from cryptography.hazmat.primitives.asymmetric import ec, ed25519
        from cryptography.hazmat.primitives.asymmetric.utils import decode_dss_signature

        if isinstance(self._obj, ed25519.Ed25519PrivateKey):
            return self._obj.sign(message)
        if isinstance(self._obj, ec.EllipticCurvePrivateKey):
            r, s = decode_dss_signature(self._obj.sign(message, ec.ECDSA(hashes.SHA256())))
            if s > _P256_HALF_ORDER:  # the low-s twin: the one form verification accepts
                s = _P256_ORDER - s
            return r.to_bytes(32, "big") + s.to_bytes(32, "big")
        raise UnknownAlgorithm(f"{self.type} keys cannot sign (X25519 is for encryption)", keyid=self.keyid)

    def __repr__(self) -> str:
        return f"PrivateKey({self.type}, keyid={self.keyid[:16]}...)"


def load_public_key(data: bytes, *, limits: Limits = DEFAULT_LIMITS) -> PublicKey:
    """A public key from PEM or JWK bytes (what `arf keys export` writes, with or without `--jwk`).

    Raises `KeyFormatError` (or `LimitExceeded` over `Limits.max_key_size`); a JWK is parsed as
    strict I-JSON, so duplicate members cannot make two readers see two keys.
    """
    if len(data) > limits.max_key_size:
        raise LimitExceeded("max_key_size", len(data), limits.max_key_size)
    text = data.lstrip()
    if text.startswith(b"-----BEGIN"):
        if b"PRIVATE KEY" in text.split(b"\n", 1)[0]:
            raise KeyFormatError("this is a private key; give the public key (arf keys export NAME)")
        return PublicKey.from_pem(bytes(text))
    if text.startswith(b"{"):
        obj = strictjson.loads(text, limits=limits)
        return PublicKey.from_jwk(obj)
    raise KeyFormatError("not a PEM or JWK public key")


def _p256_point_valid(raw: bytes) -> bool:
    """An uncompressed P-256 point on the curve (SEC 1 section 2.3.4; the cofactor is 1)."""
    if raw[0] != 4:
        return False
    x, y = int.from_bytes(raw[1:33], "big"), int.from_bytes(raw[33:65], "big")
    if x >= _P256_PRIME or y >= _P256_PRIME:
        return False
    return (y * y - (x * x * x - 3 * x + _P256_B)) % _P256_PRIME == 0


def _spki_pem(kt: KeyType, raw: bytes) -> bytes:
    body = base64.b64encode(_SPKI_PREFIX[kt] + raw)
    lines = [body[i:i + 64] for i in range(0, len(body), 64)]
    return b"\n".join([_PEM_BEGIN, *lines, _PEM_END]) + b"\n"


def _known_spki_pem(data: bytes) -> tuple[KeyType, bytes] | None:
    """(type, raw) when `data` is exactly the PEM `to_pem` writes for some key, else None.

    Only that one spelling is read here (armour lines, the DER prefix of the type and the
    key's size, and then byte for byte what `to_pem` writes); anything else, valid or not, is
    left to OpenSSL's parser.
    """
    lines = data.strip().split(b"\n")
    if len(lines) < 3 or lines[0] != _PEM_BEGIN or lines[-1] != _PEM_END:
        return None
    try:
        der = base64.b64decode(b"".join(lines[1:-1]), validate=True)
    except ValueError:  # binascii.Error is one
        return None
    for kt in KEY_TYPES:
        prefix = _SPKI_PREFIX[kt]
        if der.startswith(prefix) and len(der) == len(prefix) + _RAW_PUBLIC_SIZE[kt]:
            raw = der[len(prefix):]
            return (kt, raw) if _spki_pem(kt, raw) == data.strip() + b"\n" else None
    return None
