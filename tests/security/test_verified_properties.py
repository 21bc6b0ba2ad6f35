"""Property test (issue 10): for random packages and a random single entry replaced after
verification, by a file rewrite, a rename over the path, or a Range server that switches,
every read through the verified handle returns the signed bytes or raises `HashMismatch`.

The replacement keeps the entry's length and CRC-32 (forged), so the file differs only inside
that entry's data: the strongest form of the attack, invisible to the container checks.
"""

from __future__ import annotations

import os
import tempfile
import zlib
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arfsec.client import HttpRangeFile
from arfsec.container import ZipReader, ZipWriter, canonical_order
from arfsec.errors import HashMismatch
from arfsec.security import TrustPolicy, VerifiedPackage, verified
from tests._hypothesis import examples
from tests.security.helpers import ALICE, minimal_entries
from tests.security.hostile import Site, forge_crc, serve
from tests.security.test_properties import _signed_bytes

POLICY = TrustPolicy([ALICE.public_key])
verified_in_memory = verified.IN_MEMORY
_names = st.from_regex(r"(extra|data|textures)/[a-z0-9_]{1,12}\.bin", fullmatch=True)


def _with_entry(package: bytes, name: str, data: bytes) -> bytes:
    """`package` with `name`'s bytes replaced (same length), written the same canonical way."""
    with ZipReader(package) as r:
        entries = {n: r.read(n) for n in r.names()}
    entries[name] = data
    out = __import__("io").BytesIO()
    w = ZipWriter(out)
    for n in canonical_order(entries):
        w.add(n, entries[n], compress=False)
    w.close()
    return out.getvalue()


@pytest.fixture(scope="module")
def site() -> Iterator[tuple[Site, str]]:
    s = Site()
    with serve(s) as url:
        yield s, url


def _read_all_ways(vp: VerifiedPackage, name: str, signed: bytes, replaced: str, rng_slice: tuple[int, int]) -> None:
    """Every read method on `name`: the signed bytes, or HashMismatch for the replaced entry."""
    reader = vp.reader
    a, b = rng_slice
    b = min(b, len(signed))
    a = min(a, b)
    attempts = [
        lambda: reader.read(name),
        lambda: b"".join(reader.iter_data(name)),
        lambda: reader.open(name).read(),
        lambda: reader.read_range(name, a, b),
    ]
    expect = [signed, signed, signed, signed[a:b]]
    for attempt, want in zip(attempts, expect, strict=True):
        try:
            got = attempt()
        except HashMismatch as e:
            assert e.entry == name == replaced
            continue
        assert got == want, name


@settings(max_examples=examples(25), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(extra=st.dictionaries(_names, st.binary(min_size=8, max_size=400), max_size=4),
       how=st.sampled_from(["rewrite", "rename", "server"]), complete=st.booleans(), spool=st.booleans(),
       data=st.data())
@pytest.mark.slow
def test_every_verified_read_is_the_signed_bytes_or_hash_mismatch(
        site: tuple[Site, str], monkeypatch: pytest.MonkeyPatch, extra: dict[str, bytes], how: str, complete: bool,
        spool: bool, data: st.DataObject) -> None:
    # spool: entries over 16 bytes go through the anonymous temporary file, as entries over
    # IN_MEMORY (64 MiB) do
    monkeypatch.setattr(verified, "IN_MEMORY", 16 if spool else verified_in_memory)
    entries = minimal_entries(extra)
    signed = _signed_bytes(entries)
    with ZipReader(signed) as r:
        names = r.names()
        held = {n: r.read(n) for n in names}
    victim = data.draw(st.sampled_from(sorted(n for n in names if len(held[n]) >= 8)))
    original = held[victim]
    noise = data.draw(st.binary(min_size=len(original), max_size=len(original)))
    forged = forge_crc(noise, zlib.crc32(original), list(range(32)))
    evil = _with_entry(signed, victim, forged)
    assert len(evil) == len(signed)
    slice_ = (data.draw(st.integers(0, 64)), data.draw(st.integers(0, 512)))
    order = data.draw(st.permutations(names))

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.arf"
        path.write_bytes(signed)
        if how == "server":
            s, url = site
            s.good, s.evil, s.span, s.switch_after, s.touched = signed, evil, (0, len(signed) - 1), 10**9, 0
            source: object = HttpRangeFile(url)
        else:
            source = path
        try:
            with VerifiedPackage.open(source, policy=POLICY, complete=complete) as vp:  # type: ignore[arg-type]
                # verified: now the attacker replaces one entry
                if how == "rewrite":
                    with open(path, "r+b") as f:
                        f.write(evil)
                elif how == "rename":
                    (Path(tmp) / "evil.arf").write_bytes(evil)
                    os.replace(Path(tmp) / "evil.arf", path)
                else:
                    site[0].switch_after = -1
                for name in order:
                    _read_all_ways(vp, name, held[name], victim, slice_)
        finally:
            if isinstance(source, HttpRangeFile):
                source.close()
