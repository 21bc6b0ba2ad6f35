"""One test per attack of SECURITY.md section 10 A on signed packages.

Each test creates the attacked state, then asserts the specific error (type, and the entry or
key it names), that the report is neither valid nor trusted, and that nothing was written:
every file in the package's directory is byte-identical before and after, no temporary file
appears (python-tuf's "local state did not move" pattern).
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import pytest

from arfsec.container import ZipReader
from arfsec.errors import (
    ArfError,
    AvatarMismatch,
    ContainerError,
    ContainerNotCanonical,
    CorruptEntry,
    DuplicateSignature,
    HashMismatch,
    ManifestInvalid,
    ManifestNotCanonical,
    MissingEntry,
    NameCollision,
    NotSigned,
    SignatureInvalid,
    SizeMismatch,
    StrayBytes,
    UnexpectedEntry,
    UnknownAlgorithm,
    UnknownPayloadType,
    UntrustedSigner,
)
from arfsec.security import TrustPolicy, check_package, sign_package, verify_package
from arfsec.security.dsse import ENVELOPE_PATH
from tests.container.craft import Member, build
from tests.security.helpers import (
    ALICE,
    BOB,
    MALLORY,
    VERIFIER,
    envelope_obj,
    payload_of,
    read_entries,
    resign_payload,
    rewrite,
    signed_copy,
    snapshot,
    write_entries,
)

TRUST_ALICE = TrustPolicy([ALICE.public_key])


def assert_refused(path: Path, error: type[ArfError], *, policy: TrustPolicy = TRUST_ALICE,
                   entry: str | None = None, exit_code: int | None = None, exact: bool = True,
                   complete: bool = True) -> ArfError:
    """The package is refused with exactly `error` (or a subclass, `exact=False`); the directory
    is unchanged."""
    before = snapshot(path.parent)
    result = check_package(path, policy=policy, complete=complete)
    assert not result.valid and not result.trusted and not result
    assert result.error is not None
    if exact:
        assert type(result.error) is error, (result.error, result.reasons)
    else:
        assert isinstance(result.error, error), (result.error, result.reasons)
    assert result.reasons[0].code == result.error.code
    if entry is not None:
        assert getattr(result.error, "entry", None) == entry, result.error
        assert entry in result.error.message
    if exit_code is not None:
        assert result.exit_code == exit_code
    with pytest.raises(error):
        verify_package(path, policy=policy)
    assert snapshot(path.parent) == before
    return result.error


def test_untampered_package_is_valid_and_trusted(signed: Path) -> None:
    before = snapshot(signed.parent)
    result = check_package(signed, policy=TRUST_ALICE)
    assert result and result.valid and result.trusted and result.exit_code == 0
    assert result.reasons == []
    assert result.entries_checked == len(ZipReader(signed)) - 1
    manifest = verify_package(signed, policy=TRUST_ALICE)
    assert manifest.name == "alice/robot" and manifest.version == "1.0.0"
    assert snapshot(signed.parent) == before


# --- A1: flip one byte inside any component ------------------------------------------------


@pytest.mark.parametrize("entry", ["arf.json", "meshes/body.glb", "data/body_weights.bin", "textures/skin_base.png"])
def test_a1_flipped_byte_in_an_entry_is_hash_mismatch(signed: Path, entry: str) -> None:
    # An attacker who rewrites a consistent zip (new CRC) around the altered bytes.
    def flip(entries: dict[str, bytes]) -> None:
        data = bytearray(entries[entry])
        data[len(data) // 2] ^= 0x01
        entries[entry] = bytes(data)

    rewrite(signed, flip)
    assert_refused(signed, HashMismatch, entry=entry, exit_code=4)


def test_a1_flipped_byte_in_place_is_caught_by_the_container(signed: Path) -> None:
    with ZipReader(signed) as r:
        at = r.data_offset("meshes/body.glb") + 100
    data = bytearray(signed.read_bytes())
    data[at] ^= 0x80
    signed.write_bytes(bytes(data))
    assert_refused(signed, CorruptEntry, entry="meshes/body.glb", exit_code=1)


# --- A2: flip a byte of the signature or of the signed manifest ------------------------------


def test_a2_flipped_signature_byte_is_signature_invalid(signed: Path) -> None:
    def flip_sig(entries: dict[str, bytes]) -> None:
        env = envelope_obj(entries)
        sig = bytearray(base64.b64decode(env["signatures"][0]["sig"]))
        sig[10] ^= 0x01
        env["signatures"][0]["sig"] = base64.b64encode(bytes(sig)).decode()
        entries[ENVELOPE_PATH] = json.dumps(env).encode()

    rewrite(signed, flip_sig)
    err = assert_refused(signed, SignatureInvalid)
    assert err.context["keyid"] == ALICE.keyid


def test_a2_flipped_manifest_byte_is_signature_invalid(signed: Path) -> None:
    def flip_payload(entries: dict[str, bytes]) -> None:
        env = envelope_obj(entries)
        payload = payload_of(entries).replace(b'"1.0.0"', b'"1.0.1"')
        env["payload"] = base64.b64encode(payload).decode()
        entries[ENVELOPE_PATH] = json.dumps(env).encode()

    rewrite(signed, flip_payload)
    assert_refused(signed, SignatureInvalid)


def test_a2_flipped_byte_in_the_stored_envelope_is_refused(signed: Path) -> None:
    with ZipReader(signed) as r:
        at = r.data_offset(ENVELOPE_PATH) + 5
    data = bytearray(signed.read_bytes())
    data[at] ^= 0x01
    signed.write_bytes(bytes(data))
    assert_refused(signed, CorruptEntry, entry=ENVELOPE_PATH)


# --- A3, A4, rename: the entry set ---------------------------------------------------------


def test_a3_removed_entry_is_missing_entry(signed: Path) -> None:
    rewrite(signed, lambda e: e.pop("data/skeleton_ibm.bin"))
    assert_refused(signed, MissingEntry, entry="data/skeleton_ibm.bin")
    # Asked to (arf verify without --complete), it is a partial package: valid, never complete.
    result = check_package(signed, policy=TRUST_ALICE, complete=False)
    assert result.valid and result.partial and not result.complete
    assert result.missing == ["data/skeleton_ibm.bin"]
    assert result.to_dict()["partial"] is True


def test_a3_removed_document_is_missing_entry_even_for_a_partial_package(signed: Path) -> None:
    rewrite(signed, lambda e: e.pop("arf.json"))
    assert_refused(signed, MissingEntry, entry="arf.json", complete=False)


@pytest.mark.parametrize("name", ["extra/payload.bin", "META-INF/arfsec/second.dsse.json", "META-INF/evil.txt"])
def test_a4_added_entry_is_unexpected_entry(signed: Path, name: str) -> None:
    rewrite(signed, lambda e: e.__setitem__(name, b"not in the manifest"))
    assert_refused(signed, UnexpectedEntry, entry=name)


def test_renamed_entry_is_missing_entry_naming_both(signed: Path) -> None:
    rewrite(signed, lambda e: e.__setitem__("meshes/head.glb", e.pop("meshes/body.glb")))
    err = assert_refused(signed, MissingEntry, entry="meshes/body.glb")
    assert err.context["unexpected"] == ["meshes/head.glb"]


def test_a5_duplicate_entry_is_refused_before_verification(signed: Path) -> None:
    entries = read_entries(signed)
    members = [Member(n, d) for n, d in entries.items()]
    members.append(Member("meshes/body.glb", b"the copy an installer using zipfile would read"))
    signed.write_bytes(build(members))
    assert_refused(signed, NameCollision, entry="meshes/body.glb", exit_code=1)


# --- a signature taken from another package -------------------------------------------------


def test_swapped_in_signature_from_another_package(signed: Path, tmp_path: Path) -> None:
    # Mallory's own avatar, identical but for its id, validly signed by alice long ago.
    other = tmp_path / "other.arf"

    def other_id(entries: dict[str, bytes]) -> None:
        avatar_id = json.loads(entries["arf.json"])["metadata"]["id"].encode()
        entries["arf.json"] = entries["arf.json"].replace(avatar_id, avatar_id[::-1])  # same size
        entries.pop(ENVELOPE_PATH)

    rewrite(signed, other_id, out=other)
    sign_package(other, ALICE, name="alice/other", version="1.0.0")
    theirs = read_entries(other)[ENVELOPE_PATH]
    rewrite(signed, lambda e: e.__setitem__(ENVELOPE_PATH, theirs))
    assert_refused(signed, HashMismatch, entry="arf.json")


def test_manifest_for_another_avatar_is_avatar_mismatch(signed: Path) -> None:
    # The entries all match, but the (validly signed) manifest names another avatar.
    def retarget(entries: dict[str, bytes]) -> None:
        obj = json.loads(payload_of(entries))
        obj["avatarId"] = "00000000-0000-4000-8000-000000000000"
        import rfc8785

        entries[ENVELOPE_PATH] = resign_payload(rfc8785.dumps(obj))

    rewrite(signed, retarget)
    assert_refused(signed, AvatarMismatch)


def test_manifest_with_wrong_size_is_size_mismatch(signed: Path) -> None:
    import rfc8785

    def resize(entries: dict[str, bytes]) -> None:
        obj = json.loads(payload_of(entries))
        obj["entries"][0]["size"] += 1
        entries[ENVELOPE_PATH] = resign_payload(rfc8785.dumps(obj))

    rewrite(signed, resize)
    first = json.loads(payload_of(read_entries(signed)))["entries"][0]["path"]
    assert_refused(signed, SizeMismatch, entry=first)


# --- A8, A9, A10: one spelling per manifest -------------------------------------------------


def test_a10_reordered_manifest_keys_are_not_canonical(signed: Path) -> None:
    def reorder(entries: dict[str, bytes]) -> None:
        obj = json.loads(payload_of(entries))
        reordered = dict(reversed(list(obj.items())))
        entries[ENVELOPE_PATH] = resign_payload(json.dumps(reordered, separators=(",", ":")).encode())

    rewrite(signed, reorder)
    assert_refused(signed, ManifestNotCanonical)


def test_a10_whitespace_in_manifest_is_not_canonical(signed: Path) -> None:
    def spaced(entries: dict[str, bytes]) -> None:
        payload = payload_of(entries)
        entries[ENVELOPE_PATH] = resign_payload(json.dumps(json.loads(payload), sort_keys=True, indent=1).encode())

    rewrite(signed, spaced)
    assert_refused(signed, ManifestNotCanonical)


@pytest.mark.parametrize("trick", [
    b'{"_type":"arfsec/manifest/v1","_type":"arfsec/manifest/v1"}',  # A8 duplicate member
    b'{"_type":"arfsec/manifest/v1","created":NaN}',  # A9 NaN
    b'{"_type":"arfsec/manifest/v1","created":12345678901234567890}',  # A9 beyond 2**53
])
def test_a8_a9_non_i_json_manifest_is_not_canonical(signed: Path, trick: bytes) -> None:
    rewrite(signed, lambda e: e.__setitem__(ENVELOPE_PATH, resign_payload(trick)))
    assert_refused(signed, ManifestNotCanonical)


def test_unknown_manifest_type_is_manifest_invalid(signed: Path) -> None:
    import rfc8785

    def retype(entries: dict[str, bytes]) -> None:
        obj = json.loads(payload_of(entries))
        obj["_type"] = "arfsec/manifest/v0"
        entries[ENVELOPE_PATH] = resign_payload(rfc8785.dumps(obj))

    rewrite(signed, retype)
    err = assert_refused(signed, ManifestInvalid)
    assert err.context["field"] == "_type"


def test_unknown_payload_type_is_refused(signed: Path) -> None:
    def retype(entries: dict[str, bytes]) -> None:
        entries[ENVELOPE_PATH] = resign_payload(payload_of(entries), payload_type="application/json")

    rewrite(signed, retype)
    assert_refused(signed, UnknownPayloadType)


# --- A11, A12: algorithms and duplicate signatures ------------------------------------------


@pytest.mark.parametrize("hint", [
    {"kty": "OKP", "crv": "Ed25519", "x": "AAAA", "alg": "none"},
    {"kty": "oct", "k": "c2VjcmV0", "alg": "HS256"},
])
def test_a11_envelope_cannot_choose_the_algorithm(signed: Path, hint: dict[str, str]) -> None:
    def relabel(entries: dict[str, bytes]) -> None:
        env = envelope_obj(entries)
        env["signatures"][0]["extension"]["ext"] = hint
        entries[ENVELOPE_PATH] = json.dumps(env).encode()

    rewrite(signed, relabel)
    assert_refused(signed, UnknownAlgorithm, policy=TrustPolicy())


def test_a11_a_key_of_another_type_cannot_verify(signed: Path) -> None:
    # The verifier trusts an X25519 key; an envelope claiming that key id must not pass.
    def claim(entries: dict[str, bytes]) -> None:
        env = envelope_obj(entries)
        env["signatures"] = [{"keyid": VERIFIER.keyid, "sig": env["signatures"][0]["sig"]}]
        entries[ENVELOPE_PATH] = json.dumps(env).encode()

    rewrite(signed, claim)
    err = assert_refused(signed, UnknownAlgorithm, policy=TrustPolicy([VERIFIER.public_key]))
    assert err.context["keyid"] == VERIFIER.keyid


def test_a12_one_key_listed_twice_never_reaches_a_threshold(signed: Path) -> None:
    def duplicate(entries: dict[str, bytes]) -> None:
        env = envelope_obj(entries)
        env["signatures"].append(dict(env["signatures"][0]))
        entries[ENVELOPE_PATH] = json.dumps(env).encode()

    rewrite(signed, duplicate)
    policy = TrustPolicy([ALICE.public_key, BOB.public_key, MALLORY.public_key], threshold=2)
    err = assert_refused(signed, DuplicateSignature, policy=policy)
    assert err.context["keyid"] == ALICE.keyid


# --- A6: valid, but not by a trusted key ----------------------------------------------------


def test_a6_signature_by_an_untrusted_key_is_valid_but_not_trusted(small_sample: Path, tmp_path: Path) -> None:
    pkg = signed_copy(small_sample, tmp_path / "mallory.arf", MALLORY)
    before = snapshot(tmp_path)
    result = check_package(pkg, policy=TRUST_ALICE)
    assert result.valid and not result.trusted and result.exit_code == 3
    assert result.signatures[0].keyid == MALLORY.keyid and result.signatures[0].reason
    assert result.reasons[0].code == "untrusted_signer"
    with pytest.raises(UntrustedSigner):
        verify_package(pkg, policy=TRUST_ALICE)
    assert snapshot(tmp_path) == before


def test_threshold_counts_distinct_trusted_keys(signed: Path) -> None:
    two = TrustPolicy([ALICE.public_key, BOB.public_key], threshold=2)
    assert check_package(signed, policy=two).exit_code == 3
    sign_package(signed, BOB)
    assert check_package(signed, policy=two).exit_code == 0
    with pytest.raises(ValueError, match="threshold"):
        TrustPolicy([ALICE.public_key], threshold=2)
    with pytest.raises(ValueError, match="at least 1"):
        TrustPolicy([ALICE.public_key], threshold=0)


# --- A16 and container facts: truncate, append, prepend, header bytes -----------------------


@pytest.mark.parametrize("keep", [0.5, 0.999, -1])
def test_truncated_package_is_refused(signed: Path, keep: float) -> None:
    data = signed.read_bytes()
    cut = len(data) - 1 if keep == -1 else int(len(data) * keep)
    signed.write_bytes(data[:cut])
    assert_refused(signed, ContainerError, exit_code=1, exact=False)


def test_a16_appended_junk_is_stray_bytes(signed: Path) -> None:
    signed.write_bytes(signed.read_bytes() + b"junk")
    assert_refused(signed, StrayBytes, exit_code=1)


def test_a16_prepended_bytes_are_refused(signed: Path) -> None:
    signed.write_bytes(b"#!/bin/sh\necho polyglot\n" + signed.read_bytes())
    with pytest.raises(ContainerError):
        verify_package(signed, policy=TRUST_ALICE)
    assert check_package(signed, policy=TRUST_ALICE).exit_code == 1


def test_header_byte_outside_the_signed_contents_is_not_canonical(signed: Path) -> None:
    # The DOS time of the mesh's local header is not covered by any hash; it is pinned by the
    # canonical-layout rule instead.
    with ZipReader(signed) as r:
        at = r.info("meshes/body.glb").offset + 10
    data = bytearray(signed.read_bytes())
    data[at] ^= 0x01
    signed.write_bytes(bytes(data))
    assert_refused(signed, ContainerNotCanonical, entry="meshes/body.glb")


def test_recompressed_entry_is_refused(signed: Path) -> None:
    # DEFLATE bits that decode to nothing (final-byte padding, another encoding of the same
    # bytes) are not covered by any content hash: a signed package stores everything.
    entries = read_entries(signed)
    members = [Member(n, d, method=8 if n == "arf.json" else 0) for n, d in entries.items()]
    signed.write_bytes(build(members))
    result = check_package(signed, policy=TRUST_ALICE)
    assert isinstance(result.error, ContainerNotCanonical)


def test_deflate_padding_bits_are_why_signed_packages_store_everything(small_sample: Path,
                                                                         tmp_path: Path) -> None:
    # Some bit of a DEFLATE stream's last byte (padding after the end-of-block code, or the
    # end of the stream) changes nothing once inflated; a content hash cannot see it.
    import zlib

    def free_bit(data: bytes) -> bytes | None:
        co = zlib.compressobj(6, zlib.DEFLATED, -15)
        stream = co.compress(data) + co.flush()
        for bit in range(7, -1, -1):
            mutated = bytearray(stream)
            mutated[-1] ^= 1 << bit
            try:
                if zlib.decompress(bytes(mutated), -15) == data:
                    return bytes(mutated)
            except zlib.error:
                pass
        return None

    doc = read_entries(small_sample)["arf.json"]
    twins = [t for t in (free_bit(doc + b" " * k) for k in range(16)) if t is not None]
    assert twins  # a different stream, the same document: invisible to a content hash
    pkg = signed_copy(small_sample, tmp_path / "a.arf")
    with ZipReader(pkg) as r:
        assert {e.method for e in r.entries} == {0}


def test_unsigned_package_is_not_signed(small_sample: Path, tmp_path: Path) -> None:
    pkg = tmp_path / "plain.arf"
    pkg.write_bytes(small_sample.read_bytes())
    assert_refused(pkg, NotSigned, exit_code=4)


def test_signing_a_hostile_package_writes_nothing(signed: Path) -> None:
    signed.write_bytes(signed.read_bytes() + b"junk")
    before = snapshot(signed.parent)
    with pytest.raises(StrayBytes):
        sign_package(signed, ALICE, name="alice/robot", version="1.0.0", replace=True)
    assert snapshot(signed.parent) == before


def test_countersigning_a_tampered_package_writes_nothing(signed: Path) -> None:
    rewrite(signed, lambda e: e.__setitem__("data/face_landmarks.bin", b"\0" * 88))
    before = snapshot(signed.parent)
    with pytest.raises(HashMismatch):
        sign_package(signed, BOB)
    assert snapshot(signed.parent) == before


def test_write_entries_helper_makes_canonical_packages(tmp_path: Path) -> None:
    # The attacker rewrites above pass step 1, so each test reaches the step it targets.
    from arfsec.container.writer import check_canonical_layout
    from tests.security.helpers import minimal_entries

    pkg = write_entries(tmp_path / "p.arf", minimal_entries())
    with ZipReader(pkg) as r:
        r.verify_layout()
        check_canonical_layout(r)
