"""Countersigning with the entries' digests computed as the package arrived
(`arfsec.container.received`, `sign_package(received=...)`): the registry's finalise without a
second pass. The digests are used only for an entry whose data is exactly the range hashed, and
a digest that is wrong for the stored bytes makes verification fail, never pass."""

from __future__ import annotations

import hashlib
import os
import zlib
from dataclasses import replace
from pathlib import Path

import pytest

from arfsec.container import ZipReader
from arfsec.container.received import RangeDigest, ReceivedScanner
from arfsec.errors import CorruptEntry, HashMismatch
from arfsec.security import TrustPolicy, sign_package, verify_package
from arfsec.security.dsse import ENVELOPE_PATH
from tests.security.helpers import ALICE, REGISTRY, minimal_entries, write_entries

BOTH = TrustPolicy([ALICE.public_key, REGISTRY.public_key], threshold=2)
BLOB = "data/blob.bin"


def _signed(tmp_path: Path, *, store: bool = True) -> Path:
    pkg = write_entries(tmp_path / "p.arf", minimal_entries({BLOB: os.urandom(300_000)}), store=store)
    sign_package(pkg, ALICE, name="alice/x", version="1.0.0")
    return pkg


def _scan(data: bytes, piece: int = 7919) -> ReceivedScanner:
    scanner = ReceivedScanner()
    for i in range(0, len(data), piece):  # odd chunk sizes: headers split across chunks
        scanner.feed(data[i:i + piece])
    return scanner


def test_the_scanner_hashes_every_stored_entry_exactly(tmp_path: Path) -> None:
    pkg = _signed(tmp_path)
    digests = _scan(pkg.read_bytes()).digests()
    with ZipReader(pkg) as r:
        assert len(digests) == len(r.names())
        for name in r.names():
            d = digests[r.data_offset(name)]
            data = r.read(name)
            assert (d.size, d.sha256, d.crc32) == (len(data), hashlib.sha256(data).digest(), zlib.crc32(data))


def test_a_rolled_back_chunk_leaves_the_scan_as_before(tmp_path: Path) -> None:
    data = _signed(tmp_path).read_bytes()
    scanner = ReceivedScanner()
    scanner.feed(data[:1000])
    snap = scanner.snapshot()
    scanner.feed(b"\x00" * 5000)  # a chunk that failed half-way
    scanner.restore(snap)
    scanner.feed(data[1000:])
    assert scanner.digests() == _scan(data).digests()


def test_countersigning_with_received_digests_reads_no_entry_again(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    pkg = _signed(tmp_path)
    received = _scan(pkg.read_bytes()).digests()
    from arfsec.security import _hashing

    def no_read(*_a: object) -> None:
        raise AssertionError("an entry was read again")

    monkeypatch.setattr(_hashing, "_digest_one", no_read)
    assert sign_package(pkg, REGISTRY, received=received).in_place
    monkeypatch.undo()
    verify_package(pkg, policy=BOTH)


def test_a_received_digest_that_is_not_the_stored_bytes_is_refused(tmp_path: Path) -> None:
    """The digest of a range is what the signature check uses: a wrong one fails it."""
    pkg = _signed(tmp_path)
    before = pkg.read_bytes()
    received = dict(_scan(before).digests())
    with ZipReader(pkg) as r:
        at = r.data_offset(BLOB)
    received[at] = replace(received[at], sha256=hashlib.sha256(b"other bytes").digest())
    with pytest.raises(HashMismatch) as e:
        sign_package(pkg, REGISTRY, received=received)
    assert e.value.context.get("entry") == BLOB
    assert pkg.read_bytes() == before  # nothing countersigned


def test_a_received_crc_that_is_not_the_central_directorys_is_corrupt(tmp_path: Path) -> None:
    pkg = _signed(tmp_path)
    before = pkg.read_bytes()
    received = dict(_scan(before).digests())
    with ZipReader(pkg) as r:
        at = r.data_offset(BLOB)
    received[at] = replace(received[at], crc32=received[at].crc32 ^ 1)
    with pytest.raises(CorruptEntry) as e:
        sign_package(pkg, REGISTRY, received=received)
    assert e.value.context.get("entry") == BLOB
    assert pkg.read_bytes() == before


def test_a_digest_of_another_range_is_not_used(tmp_path: Path) -> None:
    """Shifted by one byte or one byte short: not the entry's data, so the entry is read."""
    pkg = _signed(tmp_path)
    with ZipReader(pkg) as r:
        at, size = r.data_offset(BLOB), r.info(BLOB).size
    forged = hashlib.sha256(b"forged").digest()
    received = {at + 1: RangeDigest(at + 1, size, forged, 0), at: RangeDigest(at, size - 1, forged, 0)}
    assert sign_package(pkg, REGISTRY, received=received).in_place
    verify_package(pkg, policy=BOTH)


def test_a_compressed_package_is_scanned_past_and_still_verified(tmp_path: Path) -> None:
    """DEFLATE entries are skipped by the scanner (their digests are of other bytes), so they are
    read at verification, and the package countersigns (by copy) as before."""
    pkg = write_entries(tmp_path / "p.arf", minimal_entries({BLOB: b"x" * 300_000}), store=False)
    sign_package(pkg, ALICE, name="alice/x", version="1.0.0", rewrite=True, output=tmp_path / "s.arf")
    signed = tmp_path / "s.arf"
    data = pkg.read_bytes()
    with ZipReader(pkg) as r:
        stored = {r.data_offset(n) for n in r.names() if r.info(n).is_stored}
    assert set(_scan(data).digests()) == stored
    received = _scan(signed.read_bytes()).digests()
    assert sign_package(signed, REGISTRY, received=received).countersigned
    verify_package(signed, policy=BOTH)


def test_the_scan_stops_at_a_data_descriptor() -> None:
    import io
    import zipfile

    class Unseekable(io.RawIOBase):  # zipfile then writes sizes in data descriptors (bit 3)
        def __init__(self) -> None:
            self.out = bytearray()

        def writable(self) -> bool:
            return True

        def write(self, b: object) -> int:
            view = memoryview(b)  # type: ignore[arg-type]
            self.out += view
            return len(view)

    sink = Unseekable()
    with zipfile.ZipFile(sink, "w", zipfile.ZIP_STORED) as z:
        z.writestr("a", b"aa")
        z.writestr("b", b"bbbb")
    data = bytes(sink.out)
    assert data[6] & 0x08  # the first entry already has its sizes in a descriptor
    assert _scan(data).digests() == {}  # nothing followed, so nothing is claimed


def test_the_envelope_is_never_taken_from_the_scan(tmp_path: Path) -> None:
    """The envelope is read and parsed from the file, whatever digest its range has."""
    pkg = _signed(tmp_path)
    received = dict(_scan(pkg.read_bytes()).digests())
    with ZipReader(pkg) as r:
        at = r.data_offset(ENVELOPE_PATH)
    received[at] = replace(received[at], sha256=b"\0" * 32)
    assert sign_package(pkg, REGISTRY, received=received).in_place
    verify_package(pkg, policy=BOTH)
