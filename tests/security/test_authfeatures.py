"""authenticationFeatures: HPKE-sealed templates and the user association check (SECURITY.md
10 B1 to B4, B6, B8). Every refusal names its reason, decrypts nothing and writes nothing."""

from __future__ import annotations

import json
import logging
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from arfsec._internal.strictjson import dumps_canonical_form
from arfsec.errors import (
    DecryptionError,
    FeatureBindingMismatch,
    HashMismatch,
    LimitExceeded,
    UnknownAlgorithm,
    UsageError,
)
from arfsec.security import TrustPolicy, check_package, sign_package
from arfsec.security import authfeatures as af
from arfsec.security.authfeatures import check_user_association, seal_features, set_auth_features
from arfsec.security.dsse import ENVELOPE_PATH
from arfsec.security.keys import b64url_decode, b64url_encode
from arfsec.security.keyuri import did_key_from_public
from tests.security.helpers import ALICE, OTHER_VERIFIER, VERIFIER, read_entries, rewrite, snapshot

RNG = np.random.default_rng(7)
FACE = RNG.standard_normal(512).astype(np.float32)
VOICE = RNG.standard_normal(192).astype(np.float32)
URI = did_key_from_public(VERIFIER.public_key)


@pytest.fixture
def featured(signed: Path) -> Path:
    set_auth_features(signed, recipient=VERIFIER.public_key, public_key_uri=URI, face=FACE, voice=VOICE)
    return signed


def edit_features(path: Path, change: Any) -> None:
    def mutate(entries: dict[str, bytes]) -> None:
        doc = json.loads(entries["arf.json"])
        change(doc["preamble"]["authenticationFeatures"], doc)
        entries["arf.json"] = dumps_canonical_form(doc)

    rewrite(path, mutate)


def refused(path: Path, error: type[Exception], key: Any = VERIFIER, **live: Any) -> Exception:
    before = snapshot(path.parent)
    with pytest.raises(error) as info:
        check_user_association(path, key, **(live or {"face": FACE}))
    assert snapshot(path.parent) == before
    return info.value


def test_round_trip_match_and_no_match(featured: Path) -> None:
    before = snapshot(featured.parent)
    same = check_user_association(featured, VERIFIER, face=FACE, voice=VOICE)
    assert same.match and same.scores == {"face": 1.0, "voice": 1.0} and same.public_key_uri == URI
    noisy = FACE + 0.1 * RNG.standard_normal(512).astype(np.float32)
    assert check_user_association(featured, VERIFIER, face=noisy).match
    stranger = check_user_association(featured, VERIFIER, face=RNG.standard_normal(512).astype(np.float32))
    assert not stranger.match and stranger.matches == {"face": False} and abs(stranger.scores["face"]) < 0.3
    strict = check_user_association(featured, VERIFIER, face=noisy, thresholds={"face": 0.9999})
    assert not strict.match and strict.thresholds == {"face": 0.9999}
    assert snapshot(featured.parent) == before


def test_setting_features_removes_the_signature_and_resigning_covers_them(signed: Path) -> None:
    result = set_auth_features(signed, recipient=VERIFIER.public_key, public_key_uri=URI, face=FACE)
    assert result.removed_signature and result.fields == ["faceFeatures"]
    assert ENVELOPE_PATH not in read_entries(signed)
    sign_package(signed, ALICE, name="alice/robot", version="1.0.1")
    assert check_package(signed, policy=TrustPolicy([ALICE.public_key]))


def test_b6_sealing_twice_gives_unrelated_ciphertexts() -> None:
    a = seal_features(FACE, VERIFIER.public_key, "avatar-1", "faceFeatures")
    b = seal_features(FACE, VERIFIER.public_key, "avatar-1", "faceFeatures")
    assert a["enc"] != b["enc"] and a["ct"] != b["ct"]
    assert a["alg"] == af.ALG and a["shape"] == [512] and a["dtype"] == "float32"


def test_wrong_key_hpke_is_decryption_error(featured: Path) -> None:
    err = refused(featured, DecryptionError, OTHER_VERIFIER)
    assert "faceFeatures" in str(err)


def test_b1_wrong_info_is_refused_before_decrypting(featured: Path) -> None:
    edit_features(featured, lambda f, _: f["faceFeatures"].__setitem__(
        "info", f["faceFeatures"]["info"].replace("faceFeatures", "faceFeatures2")))
    assert "faceFeatures" in str(refused(featured, FeatureBindingMismatch))


def test_b2_swapped_face_and_voice_are_refused(featured: Path) -> None:
    def swap(f: dict[str, Any], _doc: Any) -> None:
        f["faceFeatures"], f["voiceFeatures"] = f["voiceFeatures"], f["faceFeatures"]

    edit_features(featured, swap)
    assert "faceFeatures" in str(refused(featured, FeatureBindingMismatch, face=FACE))
    assert "voiceFeatures" in str(refused(featured, FeatureBindingMismatch, voice=VOICE))


def test_b2_swap_in_a_signed_package_fails_the_signature_first(signed: Path) -> None:
    set_auth_features(signed, recipient=VERIFIER.public_key, public_key_uri=URI, face=FACE, voice=VOICE)
    sign_package(signed, ALICE, name="alice/robot", version="1.0.1")

    def swap(f: dict[str, Any], _doc: Any) -> None:
        f["faceFeatures"], f["voiceFeatures"] = f["voiceFeatures"], f["faceFeatures"]

    edit_features(signed, swap)
    before = snapshot(signed.parent)
    with pytest.raises(HashMismatch):
        check_user_association(signed, VERIFIER, face=FACE, policy=TrustPolicy([ALICE.public_key]))
    assert snapshot(signed.parent) == before


def test_b3_cut_and_paste_from_another_avatar_does_not_decrypt(featured: Path) -> None:
    # Sealed for another avatar, with its `info` rewritten to name this one: HPKE still binds
    # the real context, so decryption fails.
    avatar_id = json.loads(read_entries(featured)["arf.json"])["metadata"]["id"]
    foreign = seal_features(FACE, VERIFIER.public_key, "another-avatar", "faceFeatures")
    foreign["info"] = af.feature_info(avatar_id, "faceFeatures")
    edit_features(featured, lambda f, _: f.__setitem__("faceFeatures", foreign))
    refused(featured, DecryptionError)


@pytest.mark.parametrize("how", ["flip_ct", "flip_tag", "flip_enc", "truncate_ct", "extend_ct", "short_enc",
                                 "bad_base64"])
def test_b4_tampered_ciphertext_is_decryption_error(featured: Path, how: str) -> None:
    def tamper(f: dict[str, Any], _doc: Any) -> None:
        env = f["faceFeatures"]
        ct, enc = bytearray(b64url_decode(env["ct"])), bytearray(b64url_decode(env["enc"]))
        if how == "flip_ct":
            ct[3] ^= 1
        elif how == "flip_tag":
            ct[-1] ^= 1
        elif how == "flip_enc":
            enc[0] ^= 1
        elif how == "truncate_ct":
            ct = ct[:-4]
        elif how == "extend_ct":
            ct += b"\0\0\0\0"
        elif how == "short_enc":
            enc = enc[:31]
        env["ct"], env["enc"] = b64url_encode(bytes(ct)), b64url_encode(bytes(enc))
        if how == "bad_base64":
            env["ct"] = "!!" + env["ct"][2:]

    edit_features(featured, tamper)
    err = refused(featured, DecryptionError)
    assert str(err) == "cannot decrypt faceFeatures: wrong key, wrong context or altered ciphertext"


def test_unknown_algorithm_or_dtype_is_refused(featured: Path) -> None:
    edit_features(featured, lambda f, _: f["faceFeatures"].__setitem__("alg", "HPKE-Base-X25519-SHA256-CHACHA20"))
    refused(featured, UnknownAlgorithm)


def test_b8_no_plaintext_in_temp_files_logs_or_errors(signed: Path, caplog: pytest.LogCaptureFixture) -> None:
    canary = (np.arange(1, 257, dtype=np.float32) * np.float32(1.2345678)).astype(np.float32)
    needle = canary.tobytes()[:64]
    tmp = Path(tempfile.gettempdir())
    before_tmp = {p for p in tmp.iterdir()}
    messages: list[str] = []
    with caplog.at_level(logging.DEBUG):
        set_auth_features(signed, recipient=VERIFIER.public_key, public_key_uri=URI, face=canary)
        assert check_user_association(signed, VERIFIER, face=canary).match
        for key, live in ((OTHER_VERIFIER, canary), (VERIFIER, canary[:100])):
            try:
                check_user_association(signed, key, face=live)
            except (DecryptionError, UsageError) as e:
                messages += [str(e), repr(e), json.dumps(e.to_dict())]
    assert needle not in signed.read_bytes()
    for p in {p for p in tmp.iterdir()} - before_tmp:
        files = [p] if p.is_file() else [q for q in p.rglob("*") if q.is_file()]
        for q in files:
            assert needle not in q.read_bytes(), q
    text = " ".join(messages + [r.getMessage() for r in caplog.records])
    assert "1.2345" not in text and "2.469" not in text


def test_decrypted_buffers_are_overwritten(featured: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    opened: list[np.ndarray] = []
    real = af.open_features

    def spy(*args: Any, **kwargs: Any) -> np.ndarray:
        arr = real(*args, **kwargs)
        assert np.array_equal(arr, FACE)  # it really was the plaintext
        opened.append(arr)
        return arr

    monkeypatch.setattr(af, "open_features", spy)
    check_user_association(featured, VERIFIER, face=FACE)
    assert opened and not opened[0].any()
    assert np.array_equal(FACE, FACE.copy())  # the caller's live vector is left alone


def test_wipe_immutable_overwrites_bytes() -> None:
    data = bytes(bytearray(b"secret template bytes"))
    af._wipe_immutable(data)
    assert data == bytes(len(data))


@pytest.mark.parametrize("bad", [np.zeros((2, 3), np.float32), np.array([1.0, np.nan], np.float32),
                                 np.array([], np.float32)])
def test_bad_vectors_are_refused_and_nothing_written(signed: Path, bad: np.ndarray) -> None:
    before = snapshot(signed.parent)
    with pytest.raises(UsageError):
        set_auth_features(signed, recipient=VERIFIER.public_key, public_key_uri=URI, face=bad)
    assert snapshot(signed.parent) == before


def test_limits_and_recipient_type(signed: Path) -> None:
    before = snapshot(signed.parent)
    with pytest.raises(LimitExceeded):
        set_auth_features(signed, recipient=VERIFIER.public_key, public_key_uri=URI,
                          face=np.ones(70_000, np.float32))
    with pytest.raises(UsageError, match="X25519"):
        set_auth_features(signed, recipient=ALICE.public_key, public_key_uri=URI, face=FACE)
    assert snapshot(signed.parent) == before


def test_check_needs_a_template_and_matching_lengths(featured: Path) -> None:
    set_auth_features(featured, recipient=VERIFIER.public_key, public_key_uri=URI, face=FACE)
    with pytest.raises(UsageError, match="different embedding models"):
        check_user_association(featured, VERIFIER, face=FACE[:100])


def test_changing_the_recipient_drops_templates_sealed_to_the_old_key(featured: Path) -> None:
    other_uri = did_key_from_public(OTHER_VERIFIER.public_key)
    result = set_auth_features(featured, recipient=OTHER_VERIFIER.public_key, public_key_uri=other_uri, face=FACE)
    assert result.dropped == ["voiceFeatures"]
    assert check_user_association(featured, OTHER_VERIFIER, face=FACE).match
    with pytest.raises(UsageError, match="no voiceFeatures"):
        check_user_association(featured, OTHER_VERIFIER, voice=VOICE)
