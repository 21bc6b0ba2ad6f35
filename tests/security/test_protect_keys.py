"""Content keys and kids, HPKE key wrapping to X25519 recipients, key rings and grant files."""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path

import pytest
from cryptography.hazmat.primitives import hpke

from arfsec.errors import BadPassphrase, DecryptionError, KeystoreError, UsageError
from arfsec.security import contentkeys as ck
from arfsec.security.keys import PrivateKey, PublicKey, b64url_decode, b64url_encode, load_public_key
from tests.conftest import ROOT
from tests.security.helpers import ALICE

KEYS = ROOT / "keys_test"
VERIFIER = PrivateKey.from_pem((KEYS / "verifier-x25519.key.pem").read_bytes())
OTHER = PrivateKey.from_pem((KEYS / "other-verifier-x25519.key.pem").read_bytes())
VERIFIER_PUB = load_public_key((KEYS / "verifier-x25519.pub.pem").read_bytes())
OTHER_PUB = load_public_key((KEYS / "other-verifier-x25519.jwk").read_bytes())
AVATAR = "7b0c8a52-5d0f-4c55-9d47-0d1f6c1b2a10"
FAST = 2**4  # scrypt cost for tests only


def test_test_key_files_are_the_expected_x25519_keys() -> None:
    assert VERIFIER.public_key == VERIFIER_PUB and OTHER.public_key == OTHER_PUB
    assert VERIFIER_PUB.type == "x25519" and VERIFIER_PUB.keyid != OTHER_PUB.keyid


# --- content keys ----------------------------------------------------------------------------


def test_content_key_and_kid_shape() -> None:
    keys = [ck.ContentKey.generate() for _ in range(50)]
    assert all(re.fullmatch(r"[0-9a-f]{32}", k.kid) for k in keys)
    assert len({k.kid for k in keys}) == 50 and len({k.secret() for k in keys}) == 50
    assert all(len(k.secret()) == 32 and len(k.kid_bytes) == 16 for k in keys)


def test_content_key_never_shows_its_bytes() -> None:
    key = ck.ContentKey.generate()
    secret = key.secret()
    for text in (repr(key), str(key), repr(ck.KeyRing([key]))):
        assert secret.hex() not in text and b64url_encode(secret) not in text
    assert key.kid in repr(key)


@pytest.mark.parametrize("kid", ["ABCDEF0123456789ABCDEF0123456789", "00" * 15, "00" * 17, "zz" * 16, 7])
def test_bad_kids_are_refused(kid: object) -> None:
    with pytest.raises(ValueError, match="lower-case hex"):
        ck.ContentKey(kid, bytes(32))  # type: ignore[arg-type]


def test_wiped_key_cannot_be_used() -> None:
    key = ck.ContentKey.generate()
    key.wipe()
    with pytest.raises(ValueError, match="wiped"):
        key.secret()


# --- HPKE wrapping (ARF.md section 5) -----------------------------------------------------------


def test_wrap_follows_arf_md_and_opens_with_the_plain_hpke_suite() -> None:
    key = ck.ContentKey.generate()
    w = ck.wrap_key(key, VERIFIER_PUB, AVATAR)
    assert set(w) == {"recipient", "enc", "ct"} and w["recipient"] == VERIFIER_PUB.keyid
    enc, ct = b64url_decode(w["enc"]), b64url_decode(w["ct"])
    assert len(enc) == 32 and len(ct) == 48
    info = b"arfsec/cek/v1\x00" + AVATAR.encode() + b"\x00" + key.kid.encode()
    assert ck.cek_info(AVATAR, key.kid) == info
    suite = hpke.Suite(hpke.KEM.X25519, hpke.KDF.HKDF_SHA256, hpke.AEAD.AES_256_GCM)
    assert suite.decrypt(enc + ct, VERIFIER.crypto, info=info) == key.secret()  # type: ignore[arg-type]
    assert ck.unwrap_key(w, VERIFIER, AVATAR, key.kid).same_as(key)


def test_wrapping_twice_gives_unrelated_blobs() -> None:
    key = ck.ContentKey.generate()
    a, b = ck.wrap_key(key, VERIFIER_PUB, AVATAR), ck.wrap_key(key, VERIFIER_PUB, AVATAR)
    assert a["enc"] != b["enc"] and a["ct"] != b["ct"]


def _flip(text: str, at: int = 0) -> str:
    raw = bytearray(b64url_decode(text))
    raw[at] ^= 1
    return b64url_encode(bytes(raw))


@pytest.mark.parametrize("case", ["other_recipient", "other_avatar", "other_kid", "flip_enc", "flip_ct",
                                  "truncate_ct", "extend_ct", "bad_base64", "missing"])
def test_unwrap_failures_are_one_decryption_error(case: str) -> None:
    key = ck.ContentKey.generate()
    w = ck.wrap_key(key, VERIFIER_PUB, AVATAR)
    private, avatar, kid = VERIFIER, AVATAR, key.kid
    if case == "other_recipient":
        private = OTHER
    elif case == "other_avatar":
        avatar = "another-avatar"
    elif case == "other_kid":  # a wrap cut from another configuration
        kid = ck.ContentKey.generate().kid
    elif case == "flip_enc":
        w["enc"] = _flip(w["enc"])
    elif case == "flip_ct":
        w["ct"] = _flip(w["ct"], 40)
    elif case == "truncate_ct":
        w["ct"] = b64url_encode(b64url_decode(w["ct"])[:-1])
    elif case == "extend_ct":
        w["ct"] = b64url_encode(b64url_decode(w["ct"]) + b"\x00")
    elif case == "bad_base64":
        w["ct"] = w["ct"] + "="
    elif case == "missing":
        del w["enc"]
    with pytest.raises(DecryptionError) as e:
        ck.unwrap_key(w, private, avatar, kid)
    assert "cannot unwrap" in e.value.message and key.secret().hex() not in e.value.message


def test_only_x25519_keys_wrap_and_unwrap() -> None:
    key = ck.ContentKey.generate()
    with pytest.raises(UsageError, match="X25519"):
        ck.wrap_key(key, ALICE.public_key, AVATAR)
    with pytest.raises(UsageError, match="X25519"):
        ck.unwrap_key(ck.wrap_key(key, VERIFIER_PUB, AVATAR), ALICE, AVATAR, key.kid)


# --- key rings ---------------------------------------------------------------------------------


def test_key_ring_lookup_and_conflicts() -> None:
    a, b = ck.ContentKey.generate(), ck.ContentKey.generate()
    ring = ck.KeyRing([a])
    ring.add(ck.ContentKey(a.kid, a.secret()))  # the same key again is fine
    assert len(ring) == 1 and a.kid in ring and b.kid not in ring and 42 not in ring
    with pytest.raises(UsageError, match="two different keys"):
        ring.add(ck.ContentKey(a.kid, os.urandom(32)))
    ring.update(ck.KeyRing([b]))
    assert ring.kids() == sorted([a.kid, b.kid])
    assert ring.get(b.kid) is b and ring.get("0" * 32) is None
    with pytest.raises(ck.NotLicensed) as e:
        ring.require("0" * 32, item=7, uri="meshes/x.glb")
    assert e.value.kid == "0" * 32 and e.value.item == 7 and "meshes/x.glb" in e.value.message
    assert e.value.exit_code == 5 and e.value.to_dict()["kid"] == "0" * 32
    ring.wipe()
    assert len(ring) == 0 and not any(a._key)


# --- grant files -----------------------------------------------------------------------------


def _ring(n: int = 3) -> ck.KeyRing:
    return ck.KeyRing(ck.ContentKey.generate() for _ in range(n))


def test_grant_round_trip_and_file_shape(tmp_path: Path) -> None:
    ring = _ring()
    path = tmp_path / "me.grant"
    info = ck.write_grant(path, ring, passphrase=b"pw", avatar_id=AVATAR, scrypt_n=FAST)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert info.kids == ring.kids() and info.avatar_id == AVATAR
    record = json.loads(path.read_bytes())
    assert record["_type"] == "arfsec/grant/v1" and record["kids"] == ring.kids()
    assert record["kdf"]["alg"] == "scrypt" and record["aead"] == "AES-256-GCM"
    text = path.read_text()
    for k in ring:  # no key appears in the file, in any spelling
        assert k.secret().hex() not in text and b64url_encode(k.secret()) not in text
    back = ck.read_grant(path, b"pw")
    assert back.kids() == ring.kids()
    assert all(back.get(k.kid).same_as(k) for k in ring)  # type: ignore[union-attr]
    assert ck.grant_info(path).to_dict()["kids"] == ring.kids()
    assert [p.name for p in tmp_path.iterdir()] == ["me.grant"]  # no temporary file left


def test_grant_refusals(tmp_path: Path) -> None:
    path = tmp_path / "g.grant"
    with pytest.raises(KeystoreError, match="empty passphrase"):
        ck.write_grant(path, _ring(), passphrase=b"", scrypt_n=FAST)
    with pytest.raises(KeystoreError, match="no keys"):
        ck.write_grant(path, ck.KeyRing(), passphrase=b"pw", scrypt_n=FAST)
    ck.write_grant(path, _ring(), passphrase=b"pw", scrypt_n=FAST)
    before = path.read_bytes()
    with pytest.raises(UsageError, match="exists"):
        ck.write_grant(path, _ring(), passphrase=b"pw", scrypt_n=FAST)
    assert path.read_bytes() == before
    with pytest.raises(BadPassphrase):
        ck.read_grant(path, b"wrong")
    path.chmod(0o640)
    with pytest.raises(KeystoreError, match="readable by other users"):
        ck.read_grant(path, b"pw")
    with pytest.raises(UsageError, match="does not exist"):
        ck.read_grant(tmp_path / "none.grant", b"pw")


@pytest.mark.parametrize("edit", ["drop_kid", "swap_kid", "avatar", "created", "ct", "nonce", "type", "kdf_n"])
def test_tampered_grants_are_refused(tmp_path: Path, edit: str) -> None:
    path = tmp_path / "g.grant"
    ck.write_grant(path, _ring(3), passphrase=b"pw", avatar_id=AVATAR, scrypt_n=FAST)
    record = json.loads(path.read_bytes())
    if edit == "drop_kid":
        record["kids"] = record["kids"][:2]
    elif edit == "swap_kid":
        record["kids"] = sorted([*record["kids"][:2], "f" * 32])
    elif edit == "avatar":
        record["avatarId"] = "another"
    elif edit == "created":
        record["created"] = "2000-01-01T00:00:00Z"
    elif edit == "ct":
        record["ct"] = _flip(record["ct"], 3)
    elif edit == "nonce":
        record["nonce"] = _flip(record["nonce"])
    elif edit == "type":
        record["_type"] = "arfsec/key/v1"
    elif edit == "kdf_n":
        record["kdf"]["n"] = 2**30
    path.write_text(json.dumps(record))
    path.chmod(0o600)
    with pytest.raises(KeystoreError):  # BadPassphrase is a KeystoreError: one answer, no oracle
        ck.read_grant(path, b"pw")


# --- the offline key flow over a real document -------------------------------------------------


def test_key_ring_from_document_unwraps_only_this_recipients_keys(tmp_path: Path) -> None:
    from arfsec.package import Package
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.security.package_protect import protect_package

    src = tmp_path / "a.arf"
    generate_sample(src, SampleOptions(vertices=2000))
    protect_package(src, tmp_path / "p1.arf", "mesh:0", recipients=[VERIFIER_PUB])
    protect_package(tmp_path / "p1.arf", tmp_path / "p.arf", "textureSet:0", recipients=[OTHER_PUB], group=True)
    with Package.open(tmp_path / "p.arf") as pkg:
        doc = pkg.document
    configs = doc.structure.protectionConfigurations or []
    assert len(configs) == 2
    mine = ck.KeyRing.from_document(doc, VERIFIER)
    theirs = ck.KeyRing.from_document(doc, OTHER)
    assert mine.kids() == [configs[0].kid] and theirs.kids() == [configs[1].kid]
    assert len(ck.KeyRing.from_document(doc, PrivateKey.generate("x25519"))) == 0
    with pytest.raises(ck.NotLicensed, match="wraps no key"):
        ck.unwrap_configuration(configs[1], VERIFIER, str(doc.metadata.id))
    # A wrapped key that names me but was altered is reported, not skipped.
    wk = configs[0].wrappedKeys
    assert wk is not None
    wk[0].ct = _flip(wk[0].ct, 2)
    with pytest.raises(DecryptionError):
        ck.KeyRing.from_document(doc, VERIFIER)


def test_find_wrapped_compares_every_entry() -> None:
    from arfsec.model import ProtectionConfiguration, WrappedKey

    key = ck.ContentKey.generate()
    ws = [ck.wrap_key(key, p, AVATAR) for p in (OTHER_PUB, VERIFIER_PUB)]
    config = ProtectionConfiguration(id=0, scheme="arfsec-aes256gcm-stream-v1", kid=key.kid,
                                     wrappedKeys=[WrappedKey(**w) for w in ws])
    found = ck.find_wrapped(config, VERIFIER_PUB.keyid)
    assert found is not None and found.recipient == VERIFIER_PUB.keyid
    assert ck.find_wrapped(config, PublicKey.from_raw("x25519", bytes(range(1, 33))).keyid) is None
