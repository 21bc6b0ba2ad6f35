"""Protecting real packages: selectors, validity, loading with and without keys, atomicity,
random access, and the SECURITY.md 10 B cases about items and keys (B9, B12, B13)."""

from __future__ import annotations

import json
import os
import shutil
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO, cast

import numpy as np
import pytest

from arfsec.avatar import Avatar
from arfsec.container import ZipReader
from arfsec.errors import (
    CorruptEntry,
    DecryptionError,
    HashMismatch,
    ProtectedItemMalformed,
    UsageError,
)
from arfsec.package import Package
from arfsec.sample.build import SampleOptions, generate_sample
from arfsec.security import TrustPolicy, check_package, protected_entries, sign_package, verify_package
from arfsec.security import package_protect as pp
from arfsec.security import protect as scheme
from arfsec.security.contentkeys import KeyRing, NotLicensed
from arfsec.security.keys import PrivateKey, load_public_key
from arfsec.validate import validate_package
from tests.conftest import ROOT, CountingFile
from tests.security.helpers import ALICE, minimal_entries, read_entries, rewrite, snapshot, write_entries

KEYS = ROOT / "keys_test"
VERIFIER = PrivateKey.from_pem((KEYS / "verifier-x25519.key.pem").read_bytes())
OTHER = PrivateKey.from_pem((KEYS / "other-verifier-x25519.key.pem").read_bytes())
VERIFIER_PUB = load_public_key((KEYS / "verifier-x25519.pub.pem").read_bytes())
OTHER_PUB = load_public_key((KEYS / "other-verifier-x25519.jwk").read_bytes())
HIGH_ONLY = [1, 3, *range(5, 60)]  # the sample's high LOD less the skeleton's IBM (item 0), shared with low


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("protect") / "avatar.arf"
    generate_sample(path, SampleOptions(vertices=2000))
    return path


@pytest.fixture(scope="module")
def paid(sample: Path) -> Path:
    """The sample with its full-detail LOD protected for the verifier."""
    out = sample.parent / "paid.arf"
    pp.protect_package(sample, out, "lod:high_quality", recipients=[VERIFIER_PUB])
    return out


@pytest.fixture
def work(sample: Path, tmp_path: Path) -> Path:
    """A private copy of the sample in an otherwise empty directory."""
    p = tmp_path / "avatar.arf"
    shutil.copyfile(sample, p)
    return p


def ring_for(path: Path, key: PrivateKey = VERIFIER) -> KeyRing:
    with Package.open(path) as pkg:
        return KeyRing.from_document(pkg.document, key)


# --- selectors ---------------------------------------------------------------------------------


@pytest.mark.parametrize("selector, ids", [
    ("12", [12]),
    ("meshes/*.glb", [1, 2]),
    ("**.png", [58, 59]),
    ("blendshapes/body_eye[BW]*", [13, 14, 25, 26]),
    ("mesh:0", [1]),
    ("skin:0", [3]),
    ("skeleton:0", [0]),
    ("blendshapeSet:0", list(range(5, 57))),
    ("landmarkSet:0", [57]),
    ("textureSet:0", [58, 59]),  # not the mesh GLB its material lives in
    ("lod:high_quality", HIGH_ONLY),
    ("lod:low_quality", [2, 4]),
    ("mesh:0, textures/*,12", [1, 12, 58, 59]),
    (["mesh:0", "skin:0"], [1, 3]),
])
def test_selectors(sample: Path, selector: str | list[str], ids: list[int]) -> None:
    with Package.open(sample) as pkg:
        assert [d.id for d in pp.select_items(pkg.document, selector)] == ids


@pytest.mark.parametrize("selector, message", [
    ("999", "no data item"), ("mesh:9", "no mesh with id 9"), ("mesh:x", "component id"),
    ("lod:medium", "no LOD"), ("nothing/*", "matches no data uri"), (" , ", "empty selector"),
    ("meshes", "matches no data uri"), ("*.glb", "matches no data uri"),  # '*' stays inside one segment
])
def test_selector_errors(sample: Path, selector: str, message: str) -> None:
    with Package.open(sample) as pkg, pytest.raises(UsageError, match=message):
        pp.select_items(pkg.document, selector)


def test_lod_sharing_everything_is_refused(tmp_path: Path) -> None:
    entries = minimal_entries()
    doc = json.loads(entries["arf.json"])
    lods = doc["structure"]["assets"][0]["lods"]
    lods[1] = {**lods[0], "name": "copy"}
    entries["arf.json"] = json.dumps(doc).encode()
    path = write_entries(tmp_path / "same.arf", entries)
    with Package.open(path) as pkg, pytest.raises(UsageError, match="also used by another LOD"):
        pp.select_items(pkg.document, "lod:copy")


# --- the protected package stays valid ARF -------------------------------------------------------


def test_protected_package_is_valid_and_reports_what_is_protected(paid: Path, sample: Path) -> None:
    report = validate_package(paid, mode="strict")
    assert report.ok, report.errors
    assert report.items_protected == len(HIGH_ONLY) and report.lods_protected == 1 and report.lods_checked == 1
    assert report.items_checked == 60 - len(HIGH_ONLY)  # the clear ones are still fully checked
    rows = {r["id"]: r for r in report.protected}
    assert sorted(rows) == HIGH_ONLY and all(r["scheme"] == scheme.SCHEME and len(r["kid"]) == 32
                                             for r in rows.values())
    assert report.to_dict()["items_protected"] == len(HIGH_ONLY)
    with Package.open(paid) as pkg, Package.open(sample) as orig:
        configs = pkg.document.structure.protectionConfigurations or []
        assert len(configs) == len(HIGH_ONLY) and len({c.kid for c in configs}) == len(HIGH_ONLY)
        for c in configs:
            assert c.scheme == scheme.SCHEME and c.keyUri is None
            assert [w.recipient for w in c.wrappedKeys or []] == [VERIFIER_PUB.keyid]
        for item in pkg.document.data:
            info = pkg.reader.info(item.uri)
            size = orig.reader.info(item.uri).size
            if item.id in HIGH_ONLY:
                assert item.protection is not None and info.is_stored
                assert item.byteLength == info.size == scheme.protected_size(size)
                assert pkg.read_item(item)[:8] == scheme.MAGIC
            else:
                assert item.protection is None and pkg.read_item(item) == orig.read_item(item)
        assert not [n for n in pkg.reader.names() if n.startswith("META-INF/")]


def test_reader_without_keys_reads_the_public_parts(paid: Path, sample: Path) -> None:
    low = Avatar.load(paid, lod="low_quality")  # no keys needed
    ref = Avatar.load(sample, lod="low_quality")
    assert np.array_equal(low.meshes[0].positions, ref.meshes[0].positions)
    with pytest.raises(NotLicensed) as e:
        Avatar.load(paid, lod="high_quality")
    with Package.open(paid) as pkg:
        item = pkg.index.data_item(e.value.item or -1)
        assert item is not None and item.protection is not None
        config = pkg.index.protections.get(item.protection)
        assert config is not None and e.value.kid == config.kid
    assert e.value.kid in e.value.message and item.uri in e.value.message and e.value.exit_code == 5


def test_holder_of_the_keys_loads_the_protected_lod(paid: Path, sample: Path) -> None:
    ring = ring_for(paid)
    assert len(ring) == len(HIGH_ONLY)
    got = Avatar.load(paid, lod="high_quality", keys=ring)
    ref = Avatar.load(sample, lod="high_quality")
    g, r = got.meshes[0], ref.meshes[0]
    assert np.array_equal(g.positions, r.positions) and np.array_equal(g.faces, r.faces)
    assert np.array_equal(g.skin_weights, r.skin_weights)  # type: ignore[arg-type]
    assert g.blendshapes is not None and r.blendshapes is not None
    assert np.array_equal(g.blendshapes.deltas, r.blendshapes.deltas)
    assert [i for _, i in g.textures[0].images] == [i for _, i in r.textures[0].images]
    assert sorted(got.entries_read) == sorted(ref.entries_read)
    with pytest.raises(NotLicensed):  # a ring of another user's keys holds none of these kids
        Avatar.load(paid, lod="high_quality", keys=ring_for(paid, OTHER))


def test_inspect_summary_shows_what_is_protected_and_by_what(paid: Path) -> None:
    from arfsec.cli.package_cmds import _summary

    with Package.open(paid) as pkg:
        s = _summary(pkg)
    prot = s["protection"]
    assert len(prot) == len(HIGH_ONLY)
    assert all(p["recipient_keyids"] == [VERIFIER_PUB.keyid] and len(p["items"]) == 1 for p in prot)
    assert "wrappedKeys" not in json.dumps(prot)  # the blobs are not shown, only who holds them
    high, low = s["assets"][0]["lods"]
    assert high["protected_items"] == len(HIGH_ONLY) and low["protected_items"] == 0


# --- options -------------------------------------------------------------------------------------


def test_group_uses_one_key_with_a_fresh_nonce_prefix_per_item(work: Path, tmp_path: Path) -> None:
    out = tmp_path / "g.arf"
    result = pp.protect_package(work, out, "blendshapeSet:0", recipients=[VERIFIER_PUB, OTHER_PUB], group=True,
                                key_uri="https://registry.example/v1/licence")
    assert len(result.keys) == 1 and len({i.kid for i in result.items}) == 1 and len(result.items) == 52
    with Package.open(out) as pkg:
        (config,) = pkg.document.structure.protectionConfigurations or []
        assert config.keyUri == "https://registry.example/v1/licence"
        assert {w.recipient for w in config.wrappedKeys or []} == {VERIFIER_PUB.keyid, OTHER_PUB.keyid}
        prefixes = {pkg.read_item(d)[12:20] for d in pkg.document.data if d.protection is not None}
        assert len(prefixes) == 52  # B11 under one group key: no (key, nonce) pair repeats
    for who in (VERIFIER, OTHER):  # each recipient opens the same key on their own
        assert Avatar.load(out, keys=ring_for(out, who)).meshes[0].blendshapes is not None
    assert result.to_dict()["configurations"] == [{"id": 0, "kid": config.kid}]


def test_key_uri_only_returns_the_keys_to_the_caller(work: Path, tmp_path: Path) -> None:
    out = tmp_path / "online.arf"
    result = pp.protect_package(work, out, "mesh:0", key_uri="https://registry.example/licence")
    with Package.open(out) as pkg:
        (config,) = pkg.document.structure.protectionConfigurations or []
        assert config.wrappedKeys is None and config.keyUri == "https://registry.example/licence"
        assert len(KeyRing.from_document(pkg.document, VERIFIER)) == 0
        assert pp.open_protected_item(pkg, 1, result.keys)[:4] == b"glTF"
    secret = next(iter(result.keys)).secret()
    assert "keys" not in result.to_dict() and secret.hex() not in repr(result) + repr(result.keys)


@pytest.mark.parametrize("kwargs, message", [
    ({}, "nobody can ever decrypt"),
    ({"recipients": [ALICE.public_key]}, "X25519"),
    ({"key_uri": "http://registry.example/licence"}, "https://"),
    ({"key_uri": "https://user:pw@registry.example/"}, "no credentials"),
    ({"key_uri": "file:///etc/keys"}, "https://"),
    ({"recipients": [VERIFIER_PUB], "seg_size": 1000}, "segment size"),
])
def test_protect_refusals_write_nothing(work: Path, tmp_path: Path, kwargs: dict[str, object], message: str) -> None:
    before = snapshot(tmp_path)
    with pytest.raises(UsageError, match=message):
        pp.protect_package(work, tmp_path / "out.arf", "mesh:0", **kwargs)  # type: ignore[arg-type]
    assert snapshot(tmp_path) == before


def test_already_protected_and_shared_entries_are_refused(paid: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="already protected"):
        pp.protect_package(paid, tmp_path / "x.arf", "mesh:0", recipients=[VERIFIER_PUB])
    entries = minimal_entries()
    doc = json.loads(entries["arf.json"])
    doc["data"][1]["uri"] = doc["data"][0]["uri"]  # two items on one entry
    del entries["meshes/body_low.glb"]
    entries["arf.json"] = json.dumps(doc).encode()
    shared = write_entries(tmp_path / "shared.arf", entries)
    with pytest.raises(UsageError, match="shares its entry"):
        pp.protect_package(shared, tmp_path / "y.arf", "0", recipients=[VERIFIER_PUB])


def test_protecting_a_signed_package_removes_the_void_signature(work: Path) -> None:
    sign_package(work, ALICE, name="alice/robot", version="1.0.0")
    result = pp.protect_package(work, None, "mesh:0", recipients=[VERIFIER_PUB])  # in place
    assert result.removed_signature and result.path == work
    with ZipReader(work) as r:
        assert not [n for n in r.names() if n.startswith("META-INF/arfsec/")]


# --- B12: protect, then sign; a flipped ciphertext byte fails the hash check first ------------------


def test_b12_flipped_ciphertext_fails_the_manifest_hash_before_any_decryption(
        work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pp.protect_package(work, None, "mesh:0", recipients=[VERIFIER_PUB])
    sign_package(work, ALICE, name="alice/robot", version="1.0.0")  # signing covers the encrypted bytes
    policy = TrustPolicy([ALICE.public_key])
    verify_package(work, policy=policy)

    def flip(entries: dict[str, bytes]) -> None:
        body = bytearray(entries["meshes/body.glb"])
        body[scheme.HEADER_SIZE + 1000] ^= 0x01  # inside record 0's ciphertext
        entries["meshes/body.glb"] = bytes(body)

    rewrite(work, flip)
    attempts: list[str] = []
    # Every decrypt path (whole item, batches to a writer, random access) runs this one loop.
    monkeypatch.setattr(scheme._Records, "decrypt", _spy(attempts, "decrypt", scheme._Records.decrypt))
    result = check_package(work, policy=policy)
    assert not result.valid and isinstance(result.error, HashMismatch)
    assert result.error.entry == "meshes/body.glb" and "meshes/body.glb" in result.error.message
    with pytest.raises(HashMismatch):
        verify_package(work, policy=policy)
    assert attempts == []  # verification refused the package; nothing was decrypted
    # And if a careless consumer skipped verification, the AEAD still refuses (CENC would not).
    with Package.open(work) as pkg, pytest.raises(DecryptionError):
        pp.open_protected_item(pkg, 1, ring_for(work))


def _spy(log: list[str], name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def spied(*args: Any, **kwargs: Any) -> Any:
        log.append(name)
        return fn(*args, **kwargs)

    return spied


# --- B13: partial entitlement ---------------------------------------------------------------------


def test_b13_holder_of_kid_1_gets_component_1_only(work: Path, tmp_path: Path) -> None:
    step = tmp_path / "step.arf"
    out = tmp_path / "two-kids.arf"
    first = pp.protect_package(work, step, "mesh:0", recipients=[VERIFIER_PUB])  # KID-1
    second = pp.protect_package(step, out, "textureSet:0", recipients=[OTHER_PUB], group=True)  # KID-2
    kid1, kid2 = first.items[0].kid, second.items[0].kid
    ring = ring_for(out)  # the verifier is entitled to KID-1 only
    assert ring.kids() == [kid1]
    with Package.open(out) as pkg, Package.open(work) as orig:
        assert pp.open_protected_item(pkg, 1, ring) == orig.read_item(1)  # component 1 opens
        with pytest.raises(NotLicensed) as e:
            pp.open_protected_item(pkg, 58, ring)  # component 2 is not licensed, naming its kid
        assert e.value.kid == kid2 and e.value.item == 58 and kid2 in e.value.message
        assert pkg.read_item(3) == orig.read_item(3)  # clear components still load
    with pytest.raises(NotLicensed) as e2:  # the LOD needs both, so the load says which kid is missing
        Avatar.load(out, lod="high_quality", keys=ring)
    assert e2.value.kid == kid2
    assert Avatar.load(out, lod="low_quality", keys=ring).meshes  # the clear LOD loads
    part = pp.unprotect_package(out, tmp_path / "part.arf", ring, partial=True)
    assert part.items == [1] and part.kept == [58, 59]
    with Package.open(tmp_path / "part.arf") as pkg:
        assert [c.kid for c in pkg.document.structure.protectionConfigurations or []] == [kid2]
    assert validate_package(tmp_path / "part.arf", mode="strict").ok


# --- B9 and context binding at package level ---------------------------------------------------------


def test_b9_renamed_or_swapped_entries_do_not_decrypt(work: Path, tmp_path: Path) -> None:
    out = tmp_path / "g.arf"
    pp.protect_package(work, out, "meshes/*.glb", recipients=[VERIFIER_PUB], group=True)  # one kid for both
    ring = ring_for(out)

    def swap(entries: dict[str, bytes]) -> None:
        a, b = "meshes/body.glb", "meshes/body_low.glb"
        entries[a], entries[b] = entries[b], entries[a]

    swapped = rewrite(out, swap, tmp_path / "swapped.arf")
    with Package.open(swapped) as pkg:
        # byteLength no longer matches the entries: the structure check names it before any key is used
        for item in (1, 2):
            with pytest.raises((ProtectedItemMalformed, DecryptionError)):
                pp.open_protected_item(pkg, item, ring)

    def swap_and_fix(entries: dict[str, bytes]) -> None:
        swap(entries)
        doc = json.loads(entries["arf.json"])
        d1, d2 = doc["data"][1], doc["data"][2]
        d1["byteLength"], d2["byteLength"] = d2["byteLength"], d1["byteLength"]
        entries["arf.json"] = json.dumps(doc).encode()

    fixed = rewrite(out, swap_and_fix, tmp_path / "fixed.arf")
    with Package.open(fixed) as pkg:
        for item in (1, 2):  # well shaped, same key: only the uri in the AAD tells them apart
            with pytest.raises(DecryptionError):
                pp.open_protected_item(pkg, item, ring)


def test_another_avatar_id_does_not_decrypt(paid: Path, tmp_path: Path) -> None:
    ring = ring_for(paid)

    def other_avatar(entries: dict[str, bytes]) -> None:
        doc = json.loads(entries["arf.json"])
        doc["metadata"]["id"] = "00000000-0000-4000-8000-000000000000"
        entries["arf.json"] = json.dumps(doc).encode()

    moved = rewrite(paid, other_avatar, tmp_path / "moved.arf")
    with Package.open(moved) as pkg:
        with pytest.raises(DecryptionError):  # records are bound to the avatar id
            pp.open_protected_item(pkg, 1, ring)
        with pytest.raises(DecryptionError):  # and so are the wrapped keys (HPKE info)
            KeyRing.from_document(pkg.document, VERIFIER)


def test_truncated_protected_entry_is_refused_before_decrypting(paid: Path, tmp_path: Path) -> None:
    def cut(entries: dict[str, bytes]) -> None:
        entries["meshes/body.glb"] = entries["meshes/body.glb"][:-16]

    bad = rewrite(paid, cut, tmp_path / "cut.arf")
    report = validate_package(bad)
    assert any(p.code == "protected_item_malformed" or "byteLength" in p.path for p in report.errors)

    def cut_and_fix(entries: dict[str, bytes]) -> None:
        cut(entries)
        doc = json.loads(entries["arf.json"])
        doc["data"][1]["byteLength"] -= 16
        entries["arf.json"] = json.dumps(doc).encode()

    bad2 = rewrite(paid, cut_and_fix, tmp_path / "cut2.arf")
    report2 = validate_package(bad2)
    assert [p.code for p in report2.errors] == ["protected_item_malformed"]
    assert "meshes/body.glb" in report2.errors[0].path
    with Package.open(bad2) as pkg, pytest.raises(ProtectedItemMalformed, match="truncated"):
        pp.open_protected_item(pkg, 1, ring_for(paid))


def test_reading_items_with_the_wrong_expectations(paid: Path) -> None:
    ring = ring_for(paid)
    with Package.open(paid) as pkg:
        with pytest.raises(UsageError, match="not protected"):
            pp.open_protected_item(pkg, 0, ring)
        pkg.document.structure.protectionConfigurations[0].scheme = "cenc"  # type: ignore[index]
        with pytest.raises(ProtectedItemMalformed, match="scheme"):
            pp.open_protected_item(pkg, HIGH_ONLY[0], ring)


# --- unprotect -----------------------------------------------------------------------------------------


def test_unprotect_restores_the_original_bytes(paid: Path, sample: Path, tmp_path: Path) -> None:
    out = tmp_path / "clear.arf"
    result = pp.unprotect_package(paid, out, ring_for(paid))
    assert result.items == HIGH_ONLY and result.kept == []
    assert out.read_bytes() == sample.read_bytes()  # protect then unprotect is the identity


def test_unprotect_without_the_keys_writes_nothing(paid: Path, tmp_path: Path) -> None:
    before = snapshot(tmp_path)
    with pytest.raises(NotLicensed):
        pp.unprotect_package(paid, tmp_path / "clear.arf", ring_for(paid, OTHER))
    with pytest.raises(NotLicensed, match="no key is held for any"):
        pp.unprotect_package(paid, tmp_path / "clear.arf", KeyRing(), partial=True)
    assert snapshot(tmp_path) == before


def test_unprotect_tampered_last_record_writes_nothing(paid: Path, tmp_path: Path) -> None:
    def flip_last(entries: dict[str, bytes]) -> None:
        name = "textures/skin_blush.png"
        body = bytearray(entries[name])
        body[-1] ^= 1
        entries[name] = bytes(body)

    bad = rewrite(paid, flip_last, tmp_path / "bad.arf")
    before = snapshot(tmp_path)
    with pytest.raises(DecryptionError):
        pp.unprotect_package(bad, tmp_path / "clear.arf", ring_for(paid))
    assert snapshot(tmp_path) == before


def test_unprotect_clear_package_is_a_usage_error(sample: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no protected items"):
        pp.unprotect_package(sample, tmp_path / "x.arf", KeyRing())


# --- nothing half-written ------------------------------------------------------------------------------


def test_failure_mid_write_leaves_the_original_and_no_temporary_file(
        work: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"n": 0}
    real = scheme.encrypt_stream

    def failing(*args: object, **kwargs: object) -> int:
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(protected_entries, "encrypt_stream", failing)
    before = snapshot(tmp_path)
    for out in (tmp_path / "new.arf", None):  # to a new file, and in place
        calls["n"] = 0
        with pytest.raises(OSError, match="disk full"):
            pp.protect_package(work, out, "lod:high_quality", recipients=[VERIFIER_PUB])
        assert snapshot(tmp_path) == before


def test_corrupt_source_entry_is_not_laundered(work: Path, tmp_path: Path) -> None:
    data = bytearray(work.read_bytes())
    with ZipReader(work) as r:
        at = r.data_offset("data/skeleton_ibm.bin") + 10  # a clear entry, copied as stored
        at2 = r.data_offset("meshes/body.glb") + 10  # an entry to encrypt
    for offset in (at, at2):
        bad = tmp_path / f"bad{offset}.arf"
        copy = bytearray(data)
        copy[offset] ^= 0xFF
        bad.write_bytes(bytes(copy))
        before = snapshot(tmp_path)
        with pytest.raises(CorruptEntry):
            pp.protect_package(bad, tmp_path / "out.arf", "mesh:0", recipients=[VERIFIER_PUB])
        assert snapshot(tmp_path) == before


# --- random access and bounded memory --------------------------------------------------------------------


def _big_package(tmp_path: Path, size: int) -> tuple[Path, bytes]:
    entries = minimal_entries()
    payload = os.urandom(size)
    entries["data/weights.bin"] = payload
    path = write_entries(tmp_path / "big.arf", entries)
    return path, payload


def test_random_access_reads_only_the_covering_records(tmp_path: Path) -> None:
    src, payload = _big_package(tmp_path, 8 << 20)
    out = tmp_path / "big-p.arf"
    result = pp.protect_package(src, out, "2", recipients=[VERIFIER_PUB])
    counting = CountingFile(out.read_bytes())
    with Package.open(cast(BinaryIO, counting)) as pkg:
        reader = pp.ProtectedItemReader.open(pkg, 2, result.keys)
        seg = reader.header.seg_size
        start = (8 << 20) // 2 - (1 << 19) + 1234  # 1 MiB from the middle, not record-aligned
        end = start + (1 << 20)
        counting.bytes_read = 0
        assert reader.read(start, end) == payload[start:end]
        covering = (end - 1) // seg - start // seg + 1
        assert reader.records_decrypted == covering == 17
        assert counting.bytes_read == scheme.HEADER_SIZE + covering * (seg + scheme.TAG_SIZE)
        assert counting.bytes_read < 1.1 * (1 << 20)  # nothing else of the 8 MiB item was read
        whole = bytearray(reader.length)
        assert reader.read_all(whole) == payload  # and whole-item decryption into a buffer


def test_protect_and_unprotect_stream_in_bounded_memory(tmp_path: Path) -> None:
    """A 48 MiB item goes through in a few MiB (measured: ~3.5 MiB protect, ~5 MiB unprotect)."""
    src, payload = _big_package(tmp_path, 48 << 20)
    del payload
    tracemalloc.start()
    try:
        result = pp.protect_package(src, tmp_path / "p.arf", "2", recipients=[VERIFIER_PUB])
        _, peak_protect = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        pp.unprotect_package(tmp_path / "p.arf", tmp_path / "u.arf", result.keys)
        _, peak_unprotect = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak_protect < 8 << 20 and peak_unprotect < 8 << 20, (peak_protect, peak_unprotect)
    assert read_entries(tmp_path / "u.arf") == read_entries(src)


def test_output_in_a_missing_directory_is_a_usage_error(work: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="does not exist"):
        pp.protect_package(work, tmp_path / "no" / "x.arf", "mesh:0", recipients=[VERIFIER_PUB])
    with pytest.raises(UsageError, match="is a directory"):
        pp.protect_package(work, tmp_path, "mesh:0", recipients=[VERIFIER_PUB])
