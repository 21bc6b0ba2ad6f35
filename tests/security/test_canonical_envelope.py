"""Malleable signed files (issue 10 item 7): each attack gives another file with the same
signatures; each must be refused with its reason, and nothing may move."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import pytest

from arfsec.errors import ArfError, EnvelopeMalformed, EnvelopeNotCanonical, SignatureInvalid
from arfsec.security import TrustPolicy, check_package, verify_package
from arfsec.security.dsse import ENVELOPE_PATH, parse_envelope
from tests.security.helpers import ALICE, BOB, envelope_obj, rewrite, signed_copy, snapshot

P256_ORDER = 0xFFFFFFFF00000000FFFFFFFFFFFFFFFFBCE6FAADA7179E84F3B9CAC2FC632551


def refused(path: Path, error: type[ArfError], policy: TrustPolicy) -> ArfError:
    before = snapshot(path.parent)
    result = check_package(path, policy=policy)
    assert not result.valid and not result.trusted
    assert type(result.error) is error, result.error
    assert result.reasons[0].code == error.code and result.reasons[0].message
    with pytest.raises(error):
        verify_package(path, policy=policy)
    assert snapshot(path.parent) == before
    return result.error


@pytest.fixture
def bob_signed(small_sample: Path, tmp_path: Path) -> Path:
    d = tmp_path / "pkg"
    d.mkdir()
    return signed_copy(small_sample, d / "avatar.arf", BOB)


def test_the_high_s_twin_of_a_p256_signature_is_refused(bob_signed: Path) -> None:
    policy = TrustPolicy([BOB.public_key])
    assert check_package(bob_signed, policy=policy).trusted

    def twin(entries: dict[str, bytes]) -> None:
        obj = envelope_obj(entries)
        sig = base64.b64decode(obj["signatures"][0]["sig"])
        r, s = sig[:32], int.from_bytes(sig[32:], "big")
        assert s <= P256_ORDER // 2  # signing made it low-s
        obj["signatures"][0]["sig"] = base64.b64encode(r + (P256_ORDER - s).to_bytes(32, "big")).decode()
        entries[ENVELOPE_PATH] = json.dumps(obj, separators=(",", ":")).encode()

    rewrite(bob_signed, twin)
    err = refused(bob_signed, SignatureInvalid, policy)
    assert "low-s" in err.message
    # and the hint alone (nobody trusted) cannot make it "valid" either
    assert check_package(bob_signed).error.__class__ is SignatureInvalid


def test_p256_signatures_are_always_low_s() -> None:
    for i in range(200):
        sig = BOB.sign(b"message %d" % i)
        assert int.from_bytes(sig[32:], "big") <= P256_ORDER // 2
        assert BOB.public_key.verify(sig, b"message %d" % i)


def test_one_character_of_the_key_hint_changed_is_refused(signed: Path) -> None:
    def edit(entries: dict[str, bytes]) -> None:
        obj = envelope_obj(entries)
        hint = obj["signatures"][0]["extension"]["ext"]
        kid = hint["kid"]
        hint["kid"] = kid[:-1] + ("0" if kid[-1] != "0" else "1")
        entries[ENVELOPE_PATH] = json.dumps(obj, separators=(",", ":")).encode()

    rewrite(signed, edit)
    err = refused(signed, EnvelopeMalformed, TrustPolicy([ALICE.public_key]))
    assert "kid" in err.message and "extension" in err.message


def test_an_extra_member_in_the_key_hint_is_refused(signed: Path) -> None:
    def edit(entries: dict[str, bytes]) -> None:
        obj = envelope_obj(entries)
        obj["signatures"][0]["extension"]["ext"]["use"] = "sig"
        entries[ENVELOPE_PATH] = json.dumps(obj, separators=(",", ":")).encode()

    rewrite(signed, edit)
    refused(signed, EnvelopeMalformed, TrustPolicy([ALICE.public_key]))


@pytest.mark.parametrize("spelling", ["indent", "spaces", "trailing-newline", "member-order", "unknown-extension"])
def test_an_envelope_spelt_otherwise_is_refused(signed: Path, spelling: str) -> None:
    def edit(entries: dict[str, bytes]) -> None:
        obj = envelope_obj(entries)
        if spelling == "indent":
            raw = json.dumps(obj, indent=2).encode()
        elif spelling == "spaces":
            raw = json.dumps(obj).encode()
        elif spelling == "trailing-newline":
            raw = json.dumps(obj, separators=(",", ":")).encode() + b"\n"
        elif spelling == "member-order":
            raw = json.dumps(dict(reversed(list(obj.items()))), separators=(",", ":")).encode()
        else:
            obj["signatures"][0]["extension"] = {"kind": "application/x-other", "ext": {}}
            raw = json.dumps(obj, separators=(",", ":")).encode()
        assert parse_envelope(raw).payload == parse_envelope(entries[ENVELOPE_PATH]).payload
        entries[ENVELOPE_PATH] = raw

    rewrite(signed, edit)
    err = refused(signed, EnvelopeNotCanonical, TrustPolicy([ALICE.public_key]))
    assert "canonical serialisation" in err.message and "offset" in err.context
