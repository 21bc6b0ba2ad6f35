"""Verified means used (issue 10 item 1): each attack on the gap between verification and use.

Every test builds the attack, asserts the typed error, and that nothing moved (no file
written, the package byte for byte as it was).
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from arfsec import Avatar, extract_partial
from arfsec.animator import Animator
from arfsec.client import HttpRangeFile
from arfsec.container import safe_extract
from arfsec.errors import HashMismatch, UntrustedSigner, UsageError
from arfsec.package import Package
from arfsec.security import TrustPolicy, VerifiedPackage, check_package
from arfsec.security.dsse import ENVELOPE_PATH
from tests.conftest import CountingFile
from tests.security.helpers import ALICE, MALLORY, snapshot
from tests.security.hostile import Site, entry_span, evil_twin, serve

TRUST_ALICE = TrustPolicy([ALICE.public_key])
BODY = "meshes/body_low.glb"


# --- a hostile Range server: verified, then other bytes with a forged CRC --------------------


def test_range_server_answering_the_second_read_differently_is_refused(signed: Path, tmp_path: Path) -> None:
    site = Site(good=signed.read_bytes(), evil=evil_twin(signed, tmp_path / "evil.arf", BODY).read_bytes(),
                span=entry_span(signed, BODY))
    out = tmp_path / "out"
    out.mkdir()
    with serve(site) as url:
        # The attack works on a plain handle: verification passes, the load gets the other mesh.
        with HttpRangeFile(url) as f:
            assert check_package(f, policy=TRUST_ALICE).trusted
            with Package.open(f) as pkg:
                forged = Avatar.load(pkg, lod="low_quality")
        site.touched = 0
        honest = Avatar.load(signed, lod="low_quality")
        assert not np.array_equal(forged.meshes[0].positions, honest.meshes[0].positions) or \
            not np.array_equal(forged.meshes[0].faces, honest.meshes[0].faces)
        # Through the verified handle, the second read is checked and refused.
        site.touched = 0
        with HttpRangeFile(url) as f, VerifiedPackage.open(f, policy=TRUST_ALICE, complete=True) as vp:
            with pytest.raises(HashMismatch) as e:
                Avatar.load(vp, lod="low_quality")
            assert e.value.entry == BODY
            with pytest.raises(HashMismatch):
                extract_partial(vp, out / "low.arf", policy=TRUST_ALICE, lod="low_quality")
    assert list(out.iterdir()) == []


def test_partial_verification_over_range_reads_each_lod_entry_once(signed: Path) -> None:
    site = Site(good=signed.read_bytes(), evil=signed.read_bytes(), span=(0, -1))
    with serve(site) as url, HttpRangeFile(url) as f, VerifiedPackage.open(f, policy=TRUST_ALICE) as vp:
        opened = f.bytes_fetched
        avatar = Avatar.load(vp, lod="low_quality")
        lod_bytes = sum(vp.reader.info(n).size for n in avatar.entries_read)
        assert avatar.verified and avatar.trusted_signers == (ALICE.keyid,)
        assert set(vp.verifying_reader.entry_reads.values()) == {1}
        # one pass: the entries' bytes and their local headers, nothing twice
        assert f.bytes_fetched - opened < lod_bytes + 200 * len(avatar.entries_read)
        assert f.bytes_fetched < len(site.good) / 5


# --- the file swapped between verification and load ------------------------------------------


def test_a_file_renamed_over_the_path_after_verification_is_never_read(signed: Path, tmp_path: Path) -> None:
    evil = evil_twin(signed, tmp_path / "evil.arf", BODY)
    honest = Avatar.load(signed, lod="low_quality")
    with VerifiedPackage.open(signed, policy=TRUST_ALICE) as vp:
        os.replace(evil, signed)  # the name now points at the forgery
        avatar = Avatar.load(vp, lod="low_quality")  # the descriptor still reads what was verified
    assert np.array_equal(avatar.meshes[0].positions, honest.meshes[0].positions)


def test_a_file_rewritten_in_place_after_verification_is_refused(signed: Path, tmp_path: Path) -> None:
    evil = evil_twin(signed, tmp_path / "evil.arf", BODY).read_bytes()
    out = tmp_path / "unpacked"
    with VerifiedPackage.open(signed, policy=TRUST_ALICE, complete=True) as vp:
        with open(signed, "r+b") as f:  # same inode, other bytes, CRC forged to match
            f.write(evil)
        before = snapshot(tmp_path)
        with pytest.raises(HashMismatch) as e:
            Animator(vp, lod="low_quality")
        assert e.value.entry == BODY
        with pytest.raises(HashMismatch):
            safe_extract(vp.reader, out)
    assert snapshot(tmp_path) == before and not out.exists()


def test_a_path_is_opened_once_even_with_several_hashing_threads(signed: Path) -> None:
    # An audit hook cannot be removed: it watches only while `_WATCH` names a path.
    _install_open_hook()
    _WATCH[:] = [os.fspath(signed)]
    try:
        with VerifiedPackage.open(signed, policy=TRUST_ALICE, complete=True, workers=4) as vp:
            Avatar.load(vp, lod="low_quality")
        assert len(_OPENED) == 1
        _OPENED.clear()
        assert check_package(signed, policy=TRUST_ALICE, workers=4).trusted
        assert len(_OPENED) == 1
    finally:
        _WATCH.clear()
        _OPENED.clear()


_WATCH: list[str] = []
_OPENED: list[str] = []
_HOOKED: list[bool] = []


def _install_open_hook() -> None:
    if _HOOKED:
        return

    def hook(event: str, args: tuple[object, ...]) -> None:
        if event == "open" and _WATCH and args and isinstance(args[0], str | os.PathLike) \
                and os.fspath(args[0]) in _WATCH:
            _OPENED.append(os.fspath(args[0]))

    sys.addaudithook(hook)
    _HOOKED.append(True)


# --- trust is the gate, and a counting file proves one pass -------------------------------------


def test_an_untrusted_package_gives_no_handle(signed: Path, tmp_path: Path) -> None:
    mallory = tmp_path / "mallory.arf"
    shutil.copyfile(signed, mallory)
    from arfsec.security import sign_package

    sign_package(mallory, MALLORY, replace=True, name="alice/robot", version="1.0.0")
    with pytest.raises(UntrustedSigner):
        VerifiedPackage.open(mallory, policy=TRUST_ALICE)
    with pytest.raises(UsageError):
        VerifiedPackage.open(signed)  # no policy: not the trusted path
    report = VerifiedPackage.open(mallory, policy=TRUST_ALICE, require_trusted=False)
    with report:
        assert not report.trusted and report.signers == [MALLORY.keyid]


def test_loading_one_lod_reads_each_of_its_entries_once(signed: Path) -> None:
    data = signed.read_bytes()
    counter = CountingFile(data)
    with VerifiedPackage.open(counter, policy=TRUST_ALICE) as vp:
        opened = counter.bytes_read
        avatar = Avatar.load(vp, lod="low_quality")
        lod_bytes = sum(vp.reader.info(n).size for n in avatar.entries_read)
        assert vp.verifying_reader.entry_reads == dict.fromkeys(avatar.entries_read, 1)
    # each entry's bytes once, plus its local header (30 bytes + name), and nothing else
    assert lod_bytes <= counter.bytes_read - opened <= lod_bytes + 100 * len(avatar.entries_read)
    assert ENVELOPE_PATH not in avatar.entries_read


@pytest.fixture
def protected(signed: Path, tmp_path: Path) -> Iterator[tuple[Path, object]]:
    from arfsec.security import protect_package, sign_package
    from arfsec.security.contentkeys import KeyRing
    from tests.security.helpers import VERIFIER

    out = tmp_path / "paid.arf"
    protect_package(signed, out, "lod:low_quality", recipients=[VERIFIER.public_key])
    sign_package(out, ALICE, name="alice/robot", version="1.0.0")
    with Package.open(out) as pkg:
        ring = KeyRing.from_document(pkg.document, VERIFIER)
    yield out, ring


def test_protected_items_decrypt_only_verified_bytes(protected: tuple[Path, object], tmp_path: Path) -> None:
    path, ring = protected
    with VerifiedPackage.open(path, policy=TRUST_ALICE) as vp:
        clear = Avatar.load(vp, lod="low_quality", keys=ring)  # type: ignore[arg-type]
        assert clear.verified and clear.meshes[0].vertex_count > 0
    evil = evil_twin(path, tmp_path / "evil-paid.arf", BODY).read_bytes()
    with VerifiedPackage.open(path, policy=TRUST_ALICE) as vp:
        path.write_bytes(evil)  # same inode: the next read sees the forgery
        with pytest.raises(HashMismatch):
            Avatar.load(vp, lod="low_quality", keys=ring)  # type: ignore[arg-type]


def test_auth_features_check_with_trust_opens_the_package_once(signed: Path) -> None:
    from arfsec.security import check_user_association, set_auth_features, sign_package
    from tests.security.helpers import VERIFIER

    face = np.linspace(-1, 1, 128).astype(np.float32)
    set_auth_features(signed, recipient=VERIFIER.public_key, public_key_uri="did:key:test", face=face)
    sign_package(signed, ALICE, name="alice/robot", version="1.0.1")
    _install_open_hook()
    _WATCH[:] = [os.fspath(signed)]
    try:
        result = check_user_association(signed, VERIFIER, face=face, policy=TRUST_ALICE)
        assert result.match and len(_OPENED) == 1  # verified and read from one descriptor
    finally:
        _WATCH.clear()
        _OPENED.clear()
    with VerifiedPackage.open(signed, policy=TRUST_ALICE) as vp:
        assert check_user_association(vp, VERIFIER, face=face).match  # the handle itself
    with pytest.raises(UntrustedSigner):
        check_user_association(signed, VERIFIER, face=face, policy=TrustPolicy([MALLORY.public_key]))
