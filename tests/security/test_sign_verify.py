"""Signing and verification beyond the attacks: countersignatures, thresholds, partial access,
bounded memory, atomic rewrites, foreign layouts."""

from __future__ import annotations

import datetime as dt
import io
import json
import random
import tracemalloc
import zipfile
from pathlib import Path
from typing import BinaryIO, cast

import pytest

from arfsec.container import ZipReader, canonical_order
from arfsec.container.writer import check_canonical_layout
from arfsec.errors import HashMismatch, NotSigned, UntrustedSigner, UsageError
from arfsec.security import TrustPolicy, check_package, sign_package, verify_entry, verify_package
from arfsec.security._hashing import FileIdentity
from arfsec.security.dsse import ENVELOPE_PATH, KEY_HINT_KIND, PAYLOAD_TYPE
from tests.conftest import CountingFile
from tests.security.helpers import (
    ALICE,
    BOB,
    REGISTRY,
    VERIFIER,
    minimal_entries,
    read_entries,
    rewrite,
    snapshot,
    write_entries,
)

NOW = dt.datetime(2025, 1, 31, 12, 0, tzinfo=dt.UTC)
TRUST_ALICE = TrustPolicy([ALICE.public_key])


def _package(tmp_path: Path, n_blobs: int = 0, blob_size: int = 0, seed: int = 1) -> Path:
    rng = random.Random(seed)
    extra = {f"data/blob{i:02d}.bin": rng.randbytes(blob_size) for i in range(n_blobs)}
    return write_entries(tmp_path / "p.arf", minimal_entries(extra))


def test_envelope_layout_and_canonical_container(signed: Path) -> None:
    with ZipReader(signed) as r:
        names = r.names()
        assert names == canonical_order(names) and names[0] == "arf.json" and names[-1] == ENVELOPE_PATH
        r.verify_layout()
        check_canonical_layout(r)
        assert all(e.method == 0 for e in r.entries)  # signed packages store everything
        env = json.loads(r.read(ENVELOPE_PATH))
    assert env["payloadType"] == PAYLOAD_TYPE and set(env) == {"payload", "payloadType", "signatures"}
    (sig,) = env["signatures"]
    assert sig["keyid"] == ALICE.keyid and sig["extension"]["kind"] == KEY_HINT_KIND


def test_signing_is_deterministic_and_manifest_is_rfc8785(tmp_path: Path) -> None:
    pkg = _package(tmp_path)
    a, b = tmp_path / "a.arf", tmp_path / "b.arf"
    sign_package(pkg, ALICE, name="alice/x", version="2.0.0-rc.1", output=a, now=NOW)
    sign_package(pkg, ALICE, name="alice/x", version="2.0.0-rc.1", output=b, now=NOW)
    assert a.read_bytes() == b.read_bytes()  # Ed25519 is deterministic; the layout too
    m = verify_package(a, policy=TRUST_ALICE)
    assert m.created == "2025-01-31T12:00:00Z" and m.version == "2.0.0-rc.1"
    assert [e.path for e in m.entries] == sorted((e.path for e in m.entries), key=str.encode)
    assert "arf.json" not in [e.path for e in m.entries] and m.document.path == "arf.json"


def test_countersignature_keeps_the_first_and_covers_the_same_payload(signed: Path) -> None:
    payload_before = json.loads(read_entries(signed)[ENVELOPE_PATH])["payload"]
    result = sign_package(signed, REGISTRY)
    assert result.countersigned and result.signatures == 2
    env = json.loads(read_entries(signed)[ENVELOPE_PATH])
    assert env["payload"] == payload_before
    assert [s["keyid"] for s in env["signatures"]] == [ALICE.keyid, REGISTRY.keyid]
    both = TrustPolicy([ALICE.public_key, REGISTRY.public_key], threshold=2)
    assert check_package(signed, policy=both).trusted
    only_registry = check_package(signed, policy=TrustPolicy([REGISTRY.public_key]))
    assert only_registry.trusted and [s.trusted for s in only_registry.signatures] == [False, True]
    sign_package(signed, BOB)  # P-256 countersignature
    assert check_package(signed, policy=TrustPolicy([BOB.public_key])).trusted


def test_countersign_refusals(signed: Path) -> None:
    before = snapshot(signed.parent)
    with pytest.raises(UsageError, match="already signed"):
        sign_package(signed, ALICE)
    with pytest.raises(UsageError, match="same manifest"):
        sign_package(signed, REGISTRY, name="alice/robot", version="9.9.9")
    with pytest.raises(UsageError, match="cannot sign"):
        sign_package(signed, VERIFIER)
    assert snapshot(signed.parent) == before
    res = sign_package(signed, BOB, name="alice/robot", version="1.0.1", replace=True)
    assert res.signatures == 1 and not res.countersigned
    assert check_package(signed, policy=TrustPolicy([BOB.public_key])).manifest.version == "1.0.1"  # type: ignore[union-attr]


@pytest.mark.parametrize("name, version", [(None, "1.0.0"), ("alice/robot", None), ("robot", "1.0.0"),
                                           ("alice/robot", "1.0"), ("../x/y", "1.0.0")])
def test_first_signature_needs_a_valid_name_and_version(tmp_path: Path, name: str | None,
                                                        version: str | None) -> None:
    pkg = _package(tmp_path)
    before = snapshot(tmp_path)
    with pytest.raises(UsageError):
        sign_package(pkg, ALICE, name=name, version=version)
    assert snapshot(tmp_path) == before


def test_output_leaves_the_source_alone(tmp_path: Path) -> None:
    pkg = _package(tmp_path)
    original = pkg.read_bytes()
    out = tmp_path / "signed.arf"
    sign_package(pkg, ALICE, name="alice/x", version="1.0.0", output=out)
    assert pkg.read_bytes() == original
    with pytest.raises(NotSigned):
        verify_package(pkg, policy=TRUST_ALICE)
    verify_package(out, policy=TRUST_ALICE)


def test_source_changing_during_the_rewrite_writes_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pkg = _package(tmp_path)
    before = snapshot(tmp_path)
    real = FileIdentity.of
    calls = {"n": 0}

    def changing(f: BinaryIO) -> FileIdentity:
        calls["n"] += 1
        ident = real(f)
        return ident if calls["n"] == 1 else type(ident)(ident.device, ident.inode, ident.size, ident.mtime_ns + 1)

    monkeypatch.setattr(FileIdentity, "of", staticmethod(changing))
    with pytest.raises(UsageError, match="changed while"):
        sign_package(pkg, ALICE, name="alice/x", version="1.0.0", workers=1)
    assert snapshot(tmp_path) == before


def test_foreign_layout_is_signed_into_the_canonical_one(tmp_path: Path) -> None:
    # zipfile writes data descriptors off, DEFLATEs binaries and stamps real times; signing
    # copies the stored bytes as they are under canonical headers.
    entries = minimal_entries({"data/extra.bin": b"x" * 5000})
    foreign = tmp_path / "foreign.arf"
    with zipfile.ZipFile(foreign, "w", zipfile.ZIP_DEFLATED) as z:
        for n, d in entries.items():
            z.writestr(n, d)
    with ZipReader(foreign) as r:
        assert r.info("data/extra.bin").method == 8
    sign_package(foreign, ALICE, name="alice/x", version="1.0.0")
    verify_package(foreign, policy=TRUST_ALICE)
    assert read_entries(foreign).keys() - {ENVELOPE_PATH} == entries.keys()
    assert all(read_entries(foreign)[n] == d for n, d in entries.items())


def test_parallel_and_serial_verification_agree(tmp_path: Path) -> None:
    pkg = _package(tmp_path, n_blobs=6, blob_size=300_000)
    sign_package(pkg, ALICE, name="alice/x", version="1.0.0", workers=2)
    r1 = check_package(pkg, policy=TRUST_ALICE, workers=1)
    r2 = check_package(pkg, policy=TRUST_ALICE, workers=2)
    assert r1.to_dict() == r2.to_dict() and r1.trusted
    assert check_package(pkg.read_bytes(), policy=TRUST_ALICE).trusted  # bytes source, one thread

    def flip(e: dict[str, bytes]) -> None:
        e["data/blob04.bin"] = b"\0" + e["data/blob04.bin"][1:]

    rewrite(pkg, flip)
    for w in (1, 2):
        res = check_package(pkg, policy=TRUST_ALICE, workers=w)
        assert isinstance(res.error, HashMismatch) and res.error.entry == "data/blob04.bin"


# --- partial verification ------------------------------------------------------------------


def test_partial_verification_reads_only_the_envelope_and_that_entry(tmp_path: Path) -> None:
    pkg = _package(tmp_path, n_blobs=8, blob_size=256 * 1024)
    sign_package(pkg, ALICE, name="alice/x", version="1.0.0")
    data = pkg.read_bytes()
    f = CountingFile(data)
    name = "data/blob05.bin"
    got = verify_entry(cast(BinaryIO, f), name, policy=TRUST_ALICE)
    assert got.data == read_entries(pkg)[name] and got.manifest.name == "alice/x"
    with ZipReader(io.BytesIO(data)) as r:
        _, cd_size = r.central_directory
        envelope = r.info(ENVELOPE_PATH).compressed_size
        target = r.info(name).compressed_size
    budget = target + envelope + cd_size + 1024
    assert f.bytes_read <= budget, (f.bytes_read, budget)
    assert f.bytes_read < len(data) / 4


def test_partial_verification_ignores_other_entries_but_not_its_own(tmp_path: Path) -> None:
    pkg = _package(tmp_path, n_blobs=3, blob_size=10_000)
    sign_package(pkg, ALICE, name="alice/x", version="1.0.0")

    def flip(e: dict[str, bytes]) -> None:
        e["data/blob01.bin"] = b"\1" + e["data/blob01.bin"][1:]

    rewrite(pkg, flip)
    assert verify_entry(pkg, "data/blob02.bin", policy=TRUST_ALICE).data  # untouched entry verifies
    with pytest.raises(HashMismatch):
        verify_entry(pkg, "data/blob01.bin", policy=TRUST_ALICE)
    with pytest.raises(HashMismatch):
        verify_package(pkg, policy=TRUST_ALICE)  # the full check still sees it
    with pytest.raises(UntrustedSigner):
        verify_entry(pkg, "data/blob02.bin", policy=TrustPolicy([BOB.public_key]))
    assert verify_entry(pkg, "arf.json", policy=TRUST_ALICE).data.startswith(b"{")


# --- bounded memory ------------------------------------------------------------------------


def test_sign_and_verify_memory_does_not_grow_with_package_size(tmp_path: Path) -> None:
    pkg = _package(tmp_path, n_blobs=4, blob_size=8 << 20)  # 32 MiB of entries
    tracemalloc.start()
    try:
        sign_package(pkg, ALICE, name="alice/x", version="1.0.0")
        _, peak_sign = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        assert check_package(pkg, policy=TRUST_ALICE).trusted
        _, peak_verify = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak_sign < 8 << 20 and peak_verify < 8 << 20, (peak_sign, peak_verify)
