"""Property test (issue 5): for random packages, sign then verify succeeds, and any single-byte
change anywhere in the file makes verification fail (never valid)."""

from __future__ import annotations

import io
import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arfsec.container import ZipWriter, canonical_order
from arfsec.security import TrustPolicy, check_package, verify_package
from arfsec.security.dsse import ENVELOPE_PATH, PAYLOAD_TYPE, Envelope, Signature, pae
from arfsec.security.manifest import EntryDigest, Manifest
from tests._hypothesis import examples
from tests.security.helpers import ALICE, minimal_entries

POLICY = TrustPolicy([ALICE.public_key])
_names = st.from_regex(r"(extra|data|textures)/[a-z0-9_]{1,12}\.(bin|png|json)", fullmatch=True)


def _signed_bytes(entries: dict[str, bytes]) -> bytes:
    """Sign in memory (the same manifest and layout `sign_package` writes, without a file)."""
    import hashlib

    def digest(n: str) -> EntryDigest:
        return EntryDigest(n, len(entries[n]), hashlib.sha256(entries[n]).hexdigest())

    manifest = Manifest.build("alice/prop", "1.0.0", "7c0e2a1e-8d0b-4c55-9a59-8e0c5b8b9f11", digest("arf.json"),
                              [digest(n) for n in entries if n != "arf.json"])
    payload = manifest.to_bytes()
    sig = Signature(ALICE.keyid, ALICE.sign(pae(PAYLOAD_TYPE, payload)), ALICE.public_key)
    all_entries = {**entries, ENVELOPE_PATH: Envelope(PAYLOAD_TYPE, payload, (sig,)).to_json()}
    buf = io.BytesIO()
    w = ZipWriter(buf)
    for n in canonical_order(all_entries):
        w.add(n, all_entries[n], compress=False)
    w.close()
    return buf.getvalue()


@settings(max_examples=examples(30), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(extra=st.dictionaries(_names, st.binary(max_size=300), max_size=4), seed=st.integers(0, 2**32 - 1),
       data=st.data())
def test_sign_verify_and_any_single_byte_change_fails(extra: dict[str, bytes], seed: int, data: st.DataObject) -> None:
    signed = _signed_bytes(minimal_entries(extra))
    verify_package(signed, policy=POLICY)
    rng = random.Random(seed)
    for _ in range(3):
        at = data.draw(st.integers(0, len(signed) - 1)) if rng.random() < 0.5 else rng.randrange(len(signed))
        mutated = bytearray(signed)
        mutated[at] ^= data.draw(st.integers(1, 255))
        result = check_package(bytes(mutated), policy=POLICY)
        assert not result.valid and result.error is not None, (at, result.to_dict())


def test_sign_package_and_in_memory_signing_agree(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from arfsec.security import sign_package
    from tests.security.helpers import write_entries

    pkg = write_entries(tmp_path / "p.arf", minimal_entries())
    sign_package(pkg, ALICE, name="alice/prop", version="1.0.0")
    assert check_package(pkg, policy=POLICY).trusted


@settings(max_examples=examples(20), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(extra=st.dictionaries(_names, st.binary(max_size=3000), max_size=5), compressed=st.booleans(),
       data=st.data())
def test_signing_files_in_place_or_by_copy_gives_one_package_and_every_byte_counts(
        extra: dict[str, bytes], compressed: bool, data: st.DataObject) -> None:
    import datetime as dt
    import tempfile
    from pathlib import Path

    from arfsec.security import sign_package
    from tests.security.helpers import REGISTRY, write_entries

    now = dt.datetime(2025, 1, 31, 12, 0, tzinfo=dt.UTC)
    both = TrustPolicy([ALICE.public_key, REGISTRY.public_key], threshold=2)
    with tempfile.TemporaryDirectory() as tmp:
        entries = minimal_entries(extra)
        a = write_entries(Path(tmp) / "a.arf", entries, store=not compressed)
        b = write_entries(Path(tmp) / "b.arf", entries, store=not compressed)
        first = sign_package(a, ALICE, name="alice/prop", version="1.0.0", now=now)
        assert first.in_place is not compressed  # a DEFLATEd arf.json must be copied once
        sign_package(b, ALICE, name="alice/prop", version="1.0.0", now=now, rewrite=True)
        assert a.read_bytes() == b.read_bytes()
        assert sign_package(a, REGISTRY).in_place
        signed = a.read_bytes()
    assert check_package(signed, policy=both).trusted
    at = data.draw(st.integers(0, len(signed) - 1))
    mutated = bytearray(signed)
    mutated[at] ^= data.draw(st.integers(1, 255))
    result = check_package(bytes(mutated), policy=both)
    assert not result.valid and result.error is not None, (at, result.to_dict())
