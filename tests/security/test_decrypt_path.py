"""The one decrypt path (issue 15 item 2): every consumer decrypts records into a caller-owned
or reused buffer, wipes it in place, and `protect`/`unprotect` write each entry once, straight
into the new container (no temporary file first)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from arfsec.container import rewrite as rewrite_module
from arfsec.errors import DecryptionError
from arfsec.package import Package
from arfsec.security import protect as scheme
from arfsec.security.contentkeys import KeyRing
from arfsec.security.keys import load_public_key
from arfsec.security.package_protect import protect_package
from arfsec.security.package_unprotect import unprotect_package
from arfsec.security.protected_read import ProtectedItemReader, open_protected_item
from tests.conftest import ROOT
from tests.security.helpers import minimal_entries, read_entries, rewrite, snapshot, write_entries

VERIFIER_PUB = load_public_key((ROOT / "keys_test" / "verifier-x25519.pub.pem").read_bytes())
SIZE = 3 << 20  # several batches of records
ITEM = 2  # data/weights.bin in the model factory's document


@pytest.fixture
def clear(tmp_path: Path) -> tuple[Path, bytes]:
    entries = minimal_entries()
    payload = os.urandom(SIZE)
    entries["data/weights.bin"] = payload
    return write_entries(tmp_path / "clear.arf", entries), payload


@pytest.fixture
def paid(clear: tuple[Path, bytes], tmp_path: Path) -> tuple[Path, KeyRing, bytes]:
    src, payload = clear
    result = protect_package(src, tmp_path / "paid.arf", str(ITEM), recipients=[VERIFIER_PUB], seg_size=4096)
    return result.path, result.keys, payload


class _Counting:
    """The atomic output, counting every byte written to it (seeks and the CRC patch included)."""

    def __init__(self, f: Any) -> None:
        self._f = f
        self.written = 0

    def write(self, b: Any) -> int:
        self.written += len(memoryview(b).cast("B"))
        return int(self._f.write(b))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> list[_Counting]:
    outputs: list[_Counting] = []
    real = rewrite_module.atomic_write

    @contextlib.contextmanager
    def counting(path: Any, **kw: Any) -> Iterator[Any]:
        with real(path, **kw) as f:
            outputs.append(_Counting(f))
            yield outputs[-1]

    monkeypatch.setattr(rewrite_module, "atomic_write", counting)
    return outputs


@pytest.fixture
def no_temporary_files(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_a: object, **_k: object) -> None:
        raise AssertionError("an entry went through a temporary file")

    for name in ("TemporaryFile", "SpooledTemporaryFile", "NamedTemporaryFile"):
        monkeypatch.setattr(tempfile, name, refuse)


@pytest.mark.usefixtures("no_temporary_files")
def test_protect_and_unprotect_write_each_entry_once(clear: tuple[Path, bytes], tmp_path: Path,
                                                     counted: list[_Counting]) -> None:
    src, payload = clear
    result = protect_package(src, tmp_path / "p.arf", str(ITEM), recipients=[VERIFIER_PUB], seg_size=4096)
    unprotect_package(result.path, tmp_path / "u.arf", result.keys)
    protected, clear_out = counted
    # every byte of the output once, plus the 4-byte CRC-32 patched into the one streamed header
    assert protected.written == result.path.stat().st_size + 4
    assert clear_out.written == (tmp_path / "u.arf").stat().st_size + 4
    assert read_entries(tmp_path / "u.arf") == read_entries(src)
    assert read_entries(tmp_path / "u.arf")["data/weights.bin"] == payload


def test_open_protected_item_decrypts_into_one_buffer_the_caller_owns(paid: tuple[Path, KeyRing, bytes]) -> None:
    path, ring, payload = paid
    with Package.open(path) as pkg:
        fresh = open_protected_item(pkg, ITEM, ring)
        assert isinstance(fresh, bytearray) and fresh == payload
        assert ring.open_item(pkg, pkg.index.data_item(ITEM)) == payload  # the loader's hook, same path
        reused = bytearray(SIZE + 100)
        view = open_protected_item(pkg, ITEM, ring, out=reused)
        assert isinstance(view, memoryview) and view.obj is reused and len(view) == SIZE
        assert reused[:SIZE] == payload


def test_a_failed_decryption_wipes_the_callers_buffer(paid: tuple[Path, KeyRing, bytes], tmp_path: Path) -> None:
    path, ring, _ = paid

    def flip_late(entries: dict[str, bytes]) -> None:
        body = bytearray(entries["data/weights.bin"])
        body[-5000] ^= 1  # a late record: earlier batches were already decrypted into the buffer
        entries["data/weights.bin"] = bytes(body)

    bad = rewrite(path, flip_late, tmp_path / "bad.arf")
    buf = bytearray(b"\xaa" * (SIZE + 10))
    with Package.open(bad) as pkg, pytest.raises(DecryptionError):
        open_protected_item(pkg, ITEM, ring, out=buf)
    assert buf[:SIZE] == bytes(SIZE) and buf[SIZE:] == b"\xaa" * 10  # wiped in place, nothing beyond touched
    before = snapshot(tmp_path)
    with pytest.raises(DecryptionError):
        unprotect_package(bad, tmp_path / "clear.arf", ring)
    assert snapshot(tmp_path) == before


def test_batches_reuse_one_buffer_wiped_at_the_end(paid: tuple[Path, KeyRing, bytes]) -> None:
    path, ring, payload = paid
    seen: list[memoryview] = []
    copies: list[bytes] = []

    def write(view: memoryview) -> None:
        seen.append(view)
        copies.append(bytes(view))

    with Package.open(path) as pkg:
        reader = ProtectedItemReader.open(pkg, ITEM, ring)
        assert reader.write_to(write) == SIZE
    assert b"".join(copies) == payload and len(seen) > 2
    assert len({id(v.obj) for v in seen}) == 1  # one buffer, reused for every batch
    assert all(not any(v) for v in seen)  # and wiped in place once the item was written


def test_the_record_loop_is_the_only_one(paid: tuple[Path, KeyRing, bytes], tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    path, ring, _ = paid
    calls: list[tuple[int, int]] = []
    real = scheme._Records.decrypt

    def spy(self: Any, first: int, last: int, dest: memoryview) -> None:
        calls.append((first, last))
        real(self, first, last, dest)

    monkeypatch.setattr(scheme._Records, "decrypt", spy)
    records = -(-SIZE // 4096)
    with Package.open(path) as pkg:
        for use in (lambda: open_protected_item(pkg, ITEM, ring),
                    lambda: ProtectedItemReader.open(pkg, ITEM, ring).read(5000, 9000)):
            calls.clear()
            use()
            assert calls and calls[-1][1] <= records
    calls.clear()
    unprotect_package(path, tmp_path / "u.arf", ring)
    assert sum(b - a for a, b in calls) == records
