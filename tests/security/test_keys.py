"""Keys: types, key ids (ARF.md section 5), signatures, PEM/JWK round trips, test keys."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest

from arfsec.errors import KeyFormatError, LimitExceeded, UnknownAlgorithm
from arfsec.limits import Limits
from arfsec.security.keys import PrivateKey, PublicKey, b64url_decode, keyid_of, load_public_key
from tests.conftest import ROOT


@pytest.mark.parametrize("key_type", ["ed25519", "p256"])
def test_sign_and_verify(key_type: str) -> None:
    key = PrivateKey.generate(key_type)
    sig = key.sign(b"message")
    assert len(sig) == 64  # Ed25519, and P-256 as fixed-length r || s
    assert key.public_key.verify(sig, b"message")
    assert not key.public_key.verify(sig, b"messagf")
    assert not key.public_key.verify(sig[:-1], b"message")
    assert not PrivateKey.generate(key_type).public_key.verify(sig, b"message")


def test_p256_rejects_out_of_range_signature_values() -> None:
    key = PrivateKey.generate("p256")
    assert not key.public_key.verify(bytes(64), b"m")
    assert not key.public_key.verify(b"\xff" * 64, b"m")


@pytest.mark.parametrize("key_type, size", [("ed25519", 32), ("x25519", 32), ("p256", 65)])
def test_keyid_is_sha256_of_raw_public_bytes(key_type: str, size: int) -> None:
    pub = PrivateKey.generate(key_type).public_key
    assert len(pub.raw) == size
    assert pub.keyid == hashlib.sha256(pub.raw).hexdigest() == keyid_of(pub.raw)
    if key_type == "p256":
        assert pub.raw[0] == 4  # uncompressed point


@pytest.mark.parametrize("key_type", ["ed25519", "x25519", "p256"])
def test_pem_and_jwk_round_trip(key_type: str) -> None:
    pub = PrivateKey.generate(key_type).public_key
    assert PublicKey.from_pem(pub.to_pem()) == pub
    assert PublicKey.from_jwk(pub.to_jwk()) == pub
    assert load_public_key(pub.to_pem()) == pub
    import json

    assert load_public_key(json.dumps(pub.to_jwk()).encode()) == pub
    assert pub.to_jwk()["kid"] == pub.keyid


@pytest.mark.parametrize("key_type", ["ed25519", "x25519", "p256"])
def test_public_keys_read_without_openssl_agree_with_it(key_type: str) -> None:
    """`to_pem` and the PEM, raw and JWK readers work without cryptography (issue 15): each must
    give what OpenSSL gives, and a spelling the Python reader does not know goes to OpenSSL."""
    from cryptography.hazmat.primitives import serialization

    pub = PrivateKey.generate(key_type).public_key
    openssl_pem = pub.crypto.public_bytes(serialization.Encoding.PEM,
                                          serialization.PublicFormat.SubjectPublicKeyInfo)
    assert pub.to_pem() == openssl_pem
    fresh = PublicKey.from_pem(openssl_pem)
    assert fresh == pub and fresh._obj is None  # read in Python: OpenSSL's object made on first use
    crlf = openssl_pem.replace(b"\n", b"\r\n")
    via_openssl = PublicKey.from_pem(crlf)
    assert via_openssl == pub and via_openssl._obj is not None
    lines = openssl_pem.split(b"\n")
    one_line = b"\n".join([lines[0], b"".join(lines[1:-2]), *lines[-2:]])  # the body unwrapped
    if one_line != openssl_pem:  # (an ed25519 or x25519 body is one line already)
        other = PublicKey.from_pem(one_line)
        assert other == pub and other._obj is not None  # not to_pem's spelling: OpenSSL read it
    with pytest.raises(KeyFormatError):
        PublicKey.from_pem(openssl_pem.replace(b"PUBLIC KEY-----\nM", b"PUBLIC KEY-----\nN"))


def test_p256_points_off_the_curve_are_refused_as_openssl_refuses_them() -> None:
    from cryptography.hazmat.primitives.asymmetric import ec

    raw = PrivateKey.generate("p256").public_key.raw
    prime = 2**256 - 2**224 + 2**192 + 2**96 - 1
    bad = [
        raw[:-1] + bytes([raw[-1] ^ 1]),  # y changed: off the curve
        b"\x02" + raw[1:],  # not the uncompressed form
        b"\x04" + prime.to_bytes(32, "big") + raw[33:],  # x not below the field prime
        b"\x04" + bytes(64),  # (0, 0): not on the curve
    ]
    for point in bad:
        with pytest.raises(KeyFormatError):
            PublicKey.from_raw("p256", point)
        with pytest.raises(ValueError):
            ec.EllipticCurvePublicKey.from_encoded_point(ec.SECP256R1(), point)


def test_x25519_cannot_sign_or_verify() -> None:
    key = PrivateKey.generate("x25519")
    with pytest.raises(UnknownAlgorithm):
        key.sign(b"m")
    with pytest.raises(UnknownAlgorithm):
        key.public_key.verify(bytes(64), b"m")


@pytest.mark.parametrize("jwk, error", [
    ({"kty": "OKP", "crv": "Ed25519", "x": "AAAA", "d": "AAAA"}, KeyFormatError),  # private member
    ({"kty": "oct", "k": "c2VjcmV0"}, UnknownAlgorithm),  # HMAC key
    ({"kty": "OKP", "crv": "Ed448", "x": "AAAA"}, UnknownAlgorithm),
    ({"kty": "RSA", "n": "AQAB", "e": "AQAB"}, UnknownAlgorithm),
    ({"kty": "OKP", "crv": "Ed25519", "x": "A" * 43, "alg": "none"}, UnknownAlgorithm),
    ({"kty": "OKP", "crv": "Ed25519", "x": "A" * 43, "alg": "ES256"}, UnknownAlgorithm),
    ({"kty": "OKP", "crv": "Ed25519", "x": "AAAA"}, KeyFormatError),  # wrong length
    ({"kty": "OKP", "crv": "Ed25519", "x": "A" * 42 + "B"}, KeyFormatError),  # non-canonical base64url
    ({"kty": "EC", "crv": "P-256", "x": "A" * 43, "y": "A" * 43}, KeyFormatError),  # not on the curve
])
def test_bad_jwks_are_refused(jwk: dict[str, str], error: type[Exception]) -> None:
    with pytest.raises(error):
        PublicKey.from_jwk(jwk)


def test_load_public_key_refuses_private_keys_junk_and_big_inputs() -> None:
    key = PrivateKey.generate("ed25519")
    with pytest.raises(KeyFormatError, match="private key"):
        load_public_key(key.to_pem_unencrypted())
    with pytest.raises(KeyFormatError):
        load_public_key(b"hello")
    with pytest.raises(LimitExceeded):
        load_public_key(b" " * 100, limits=Limits(max_key_size=10))
    from arfsec.errors import JsonError

    with pytest.raises(JsonError, match="duplicate"):
        load_public_key(b'{"kty":"OKP","kty":"OKP"}')


def test_b64url_is_strict() -> None:
    assert b64url_decode("AQI") == b"\x01\x02"
    for bad in ("AQI=", "AQJ", "A+I", "é"):
        with pytest.raises(ValueError):
            b64url_decode(bad)


def test_seeded_keys_are_deterministic_and_repr_hides_secrets() -> None:
    a, b = PrivateKey.from_seed("p256", b"s"), PrivateKey.from_seed("p256", b"s")
    assert a.public_key == b.public_key and PrivateKey.from_seed("p256", b"t").public_key != a.public_key
    raw = a.private_bytes_raw()
    assert raw.hex() not in repr(a) and a.keyid[:16] in repr(a)
    assert PrivateKey.from_raw("p256", raw).public_key == a.public_key
    with pytest.raises(KeyFormatError):
        PrivateKey.from_raw("p256", bytes(32))  # scalar 0


def test_keys_test_files_match_their_seeds() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "keys_test" / "generate.py"), "--check"], cwd=ROOT,
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "never" in (ROOT / "keys_test" / "README.md").read_text().lower()
