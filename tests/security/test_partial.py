"""`extract_partial` and partial packages: valid, trusted, never complete (issue 10 item 1)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec import Avatar, extract_partial, open_verified
from arfsec.cli import app
from arfsec.errors import EntryNotFound, HashMismatch, MissingEntry, UsageError
from arfsec.security import TrustPolicy, check_package, verify_package
from arfsec.security.dsse import ENVELOPE_PATH
from arfsec.security.verify_core import VerificationCore
from tests.security.helpers import ALICE, read_entries, snapshot, write_entries

TRUST_ALICE = TrustPolicy([ALICE.public_key])
LOW = ["arf.json", "data/body_low_weights.bin", "data/skeleton_ibm.bin", "meshes/body_low.glb", ENVELOPE_PATH]


def test_one_lod_partial_package_verifies_as_partial_and_loads(signed: Path, tmp_path: Path) -> None:
    out = tmp_path / "low.arf"
    result = extract_partial(signed, out, policy=TRUST_ALICE, lod="low_quality")
    assert list(result.entries) == LOW
    entries = read_entries(out)
    original = read_entries(signed)
    assert all(entries[n] == original[n] for n in LOW)  # same bytes, same envelope
    assert result.envelope_sha256 == hashlib.sha256(original[ENVELOPE_PATH]).hexdigest()
    report = check_package(out, policy=TRUST_ALICE, complete=False)
    assert check_package(out, policy=TRUST_ALICE).error.__class__ is MissingEntry  # strict by default
    assert report.valid and report.trusted and report.partial and not report.complete
    signed_names = {n for n in original if n != ENVELOPE_PATH}
    assert set(report.missing) == signed_names - set(LOW) == set(result.missing)
    assert report.envelope_sha256 == result.envelope_sha256
    with pytest.raises(MissingEntry):
        verify_package(out, policy=TRUST_ALICE)  # the gate wants a complete package by default
    with open_verified(out, policy=TRUST_ALICE) as vp:
        assert vp.partial and vp.envelope_sha256 == result.envelope_sha256
        avatar = Avatar.load(vp, lod="low_quality")
        assert avatar.meshes[0].vertex_count > 0
        with pytest.raises(EntryNotFound):
            vp.read_entry("meshes/body.glb")


def test_cli_verify_reports_partial_and_complete_refuses_it(signed: Path, tmp_path: Path) -> None:
    out = tmp_path / "low.arf"
    extract_partial(signed, out, policy=TRUST_ALICE, lod="low_quality")
    pem = tmp_path / "alice.pem"
    pem.write_bytes(ALICE.public_key.to_pem())
    runner = CliRunner()
    res = runner.invoke(app, ["verify", str(out), "--trust-file", str(pem), "--json"])
    assert res.exit_code == 0, res.output
    body = json.loads(res.stdout)
    assert body["partial"] is True and body["complete"] is False and "meshes/body.glb" in body["missing"]
    text = runner.invoke(app, ["verify", str(out), "--trust-file", str(pem)])
    assert text.exit_code == 0 and "PARTIAL" in text.output
    strict = runner.invoke(app, ["verify", str(out), "--trust-file", str(pem), "--complete", "--json"])
    assert strict.exit_code == 4 and json.loads(strict.stdout)["reasons"][0]["code"] == "missing_entry"
    whole = runner.invoke(app, ["verify", str(signed), "--trust-file", str(pem), "--complete", "--json"])
    assert whole.exit_code == 0 and json.loads(whole.stdout)["complete"] is True


def test_a_partial_of_a_partial_and_by_names(signed: Path, tmp_path: Path) -> None:
    low = tmp_path / "low.arf"
    extract_partial(signed, low, policy=TRUST_ALICE, lod="low_quality")
    skel = tmp_path / "skel.arf"
    result = extract_partial(low, skel, policy=TRUST_ALICE, names=["data/skeleton_ibm.bin"])
    assert list(result.entries) == ["arf.json", "data/skeleton_ibm.bin", ENVELOPE_PATH]
    assert check_package(skel, policy=TRUST_ALICE, complete=False).partial
    before = snapshot(tmp_path)
    with pytest.raises(EntryNotFound):  # the source no longer holds it
        extract_partial(low, tmp_path / "x.arf", policy=TRUST_ALICE, names=["meshes/body.glb"])
    with pytest.raises(UsageError):  # not a signed entry at all
        extract_partial(low, tmp_path / "x.arf", policy=TRUST_ALICE, names=["data/evil.bin"])
    assert snapshot(tmp_path) == before


def test_a_tampered_entry_is_never_written(signed: Path, tmp_path: Path) -> None:
    entries = read_entries(signed)
    body = bytearray(entries["meshes/body_low.glb"])
    body[-1] ^= 1
    entries["meshes/body_low.glb"] = bytes(body)
    write_entries(signed, entries)  # the CRC in the central directory is the forged bytes' own
    before = snapshot(tmp_path)
    with pytest.raises(HashMismatch) as e:
        extract_partial(signed, tmp_path / "low.arf", policy=TRUST_ALICE, lod="low_quality")
    assert e.value.entry == "meshes/body_low.glb"
    assert snapshot(tmp_path) == before


def test_the_core_needs_the_envelope_first_and_knows_only_listed_names(signed: Path) -> None:
    from arfsec.errors import UnexpectedEntry

    core = VerificationCore(TRUST_ALICE)
    with pytest.raises(AssertionError):
        core.check_entry_set(["arf.json"], {}, complete=False)  # the envelope must come first
    core.load_envelope(read_entries(signed)[ENVELOPE_PATH])
    core.check_entry_set(LOW, {}, complete=False)
    with pytest.raises(UnexpectedEntry):
        core.expected("data/not-signed.bin")
