"""Signing and verifying the ISOBMFF form (format decisions I13, I14): the signature covers the
zip form a verifier rebuilds from the items, and the file must be exactly the ISOBMFF form
arfsec writes from that zip form, so no byte of it (item, box, sample table, padding) can
change unnoticed. Every attack asserts the refusal and that the file did not move."""

from __future__ import annotations

import datetime as dt
import shutil
import struct
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec import convert_package
from arfsec.cli import app
from arfsec.container import ZipReader
from arfsec.container.isobmff.detect import open_container
from arfsec.errors import ContainerError, ContainerNotCanonical, HashMismatch, MalformedError, VerificationError
from arfsec.security import TrustPolicy, check_package, open_verified, sign_package, verify_package
from tests.security.helpers import ALICE, BOB

NOW = dt.datetime(2026, 12, 1, tzinfo=dt.UTC)
POLICY = TrustPolicy([ALICE.public_key])


@pytest.fixture
def signed_mp4(animated_sample: Path, tmp_path: Path) -> Path:
    mp4 = tmp_path / "avatar.mp4"
    convert_package(animated_sample, mp4)
    sign_package(mp4, ALICE, name="alice/robot", version="1.0.0", now=NOW)
    return mp4


def test_signing_the_isobmff_form_equals_converting_the_signed_zip(animated_sample: Path, signed_mp4: Path,
                                                                   tmp_path: Path) -> None:
    zipped = tmp_path / "signed.arf"
    shutil.copyfile(animated_sample, zipped)
    sign_package(zipped, ALICE, name="alice/robot", version="1.0.0", now=NOW)
    converted = tmp_path / "converted.mp4"
    convert_package(zipped, converted)
    assert converted.read_bytes() == signed_mp4.read_bytes()
    # and back: the signed zip form byte for byte (I13: STORED throughout when signed)
    back = tmp_path / "back.arf"
    convert_package(signed_mp4, back)
    assert back.read_bytes() == zipped.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["avatar.mp4", "back.arf", "converted.mp4", "signed.arf"]


def test_a_signed_isobmff_package_verifies_and_is_used_through_its_zip_form(signed_mp4: Path) -> None:
    manifest = verify_package(signed_mp4, policy=POLICY)
    assert (manifest.name, manifest.version) == ("alice/robot", "1.0.0")
    with open_container(signed_mp4) as items, open_verified(signed_mp4, policy=POLICY, complete=True) as pkg:
        assert pkg.trusted and not pkg.partial
        for e in items.entries:
            assert pkg.reader.read(e.name) == items.read(e.name)


def test_countersigning_the_isobmff_form_keeps_the_first_signature(signed_mp4: Path) -> None:
    result = sign_package(signed_mp4, BOB)
    assert result.countersigned and result.signatures == 2 and result.path == signed_mp4
    report = check_package(signed_mp4, policy=TrustPolicy([ALICE.public_key, BOB.public_key], threshold=2))
    assert report.valid and report.trusted
    assert [p.name for p in signed_mp4.parent.iterdir()] == ["avatar.mp4"]  # no temporary file left


def _box(data: bytes, fourcc: bytes) -> tuple[int, int]:
    """(offset, size) of the last box of type `fourcc` (a search, enough for these files)."""
    at = data.rfind(fourcc) - 4
    return at, struct.unpack(">I", data[at:at + 4])[0]


def _item_byte(data: bytes) -> int:
    return data.find(b"glTF") + 200  # inside the first GLB item, past its header


def _sample_delta(data: bytes) -> int:
    at, size = _box(data, b"stts")
    return at + size - 1  # the last entry's sample delta: a value, not a size


ATTACKS = {
    "item byte": (lambda d: _flip(d, _item_byte(d)), HashMismatch),
    "sample table value": (lambda d: _flip(d, _sample_delta(d)), ContainerNotCanonical),
    "free box appended": (lambda d: d + b"\x00\x00\x00\x08free", ContainerNotCanonical),
    "byte appended": (lambda d: d + b"\x00", ContainerError),
    "brand changed": (lambda d: d[:16] + b"mp42" + d[20:], ContainerNotCanonical),
}


def _flip(data: bytes, at: int) -> bytes:
    out = bytearray(data)
    out[at] ^= 0x01
    return bytes(out)


@pytest.mark.parametrize("attack", sorted(ATTACKS))
def test_each_changed_byte_of_a_signed_isobmff_file_is_refused(signed_mp4: Path, attack: str) -> None:
    change, error = ATTACKS[attack]
    data = change(signed_mp4.read_bytes())
    signed_mp4.write_bytes(data)
    with pytest.raises(error):
        verify_package(signed_mp4, policy=POLICY)
    # at open, or at the first read of the changed item
    with pytest.raises((MalformedError, VerificationError)), open_verified(signed_mp4, policy=POLICY) as pkg:
        for name in pkg.reader.names():
            pkg.reader.read(name)
    assert signed_mp4.read_bytes() == data  # nothing moved
    assert [p.name for p in signed_mp4.parent.iterdir()] == ["avatar.mp4"]


def test_the_cli_signs_verifies_and_animates_the_isobmff_form(signed_mp4: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    key = tmp_path / "alice.pem"
    key.write_bytes(ALICE.public_key.to_pem())
    runner = CliRunner()
    r = runner.invoke(app, ["verify", str(signed_mp4), "--trust-file", str(key)])
    assert r.exit_code == 0, r.output
    out = tmp_path / "wave.npz"
    r = runner.invoke(app, ["animate", str(signed_mp4), "body", "--sequence", "wave", "--trust-file", str(key),
                            "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 0
    signed_mp4.write_bytes(_flip(signed_mp4.read_bytes(), _sample_delta(signed_mp4.read_bytes())))
    r = runner.invoke(app, ["verify", str(signed_mp4), "--trust-file", str(key), "--json"])
    assert r.exit_code == 4, r.output
    assert '"container_not_canonical"' in r.output


def test_an_unsigned_isobmff_package_is_reported_unsigned(animated_sample: Path, tmp_path: Path) -> None:
    mp4 = tmp_path / "plain.mp4"
    convert_package(animated_sample, mp4)
    report = check_package(mp4, policy=POLICY)
    assert not report.valid and report.error is not None and report.error.code == "not_signed"
    with ZipReader(animated_sample) as r:
        assert "META-INF/arfsec/signature.dsse.json" not in r
