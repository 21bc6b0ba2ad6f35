"""The one package-rewrite primitive: locked on the handle it reads, CRC-checked copies, the
file unchanged since it was read, atomic output, META-INF/arfsec/ dropped or kept explicitly."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from arfsec.container import PackageRewrite, ZipReader, write_package
from arfsec.container.inplace import write_lock
from arfsec.errors import CorruptEntry, PackageBusy, PackageChanged

ENTRIES = {"arf.json": b'{"a": 1}', "data/x.bin": b"x" * 5000, "META-INF/arfsec/signature.dsse.json": b"{}"}


@pytest.fixture
def pkg(tmp_path: Path) -> Path:
    path = tmp_path / "p.arf"
    write_package(path, ENTRIES, compress=dict.fromkeys(ENTRIES, False))
    return path


def _listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def test_drop_and_keep_are_explicit_and_reported(pkg: Path, tmp_path: Path) -> None:
    with PackageRewrite(pkg) as rw:
        kept = rw.write(tmp_path / "kept.arf", replace_entries={"arf.json": b'{"a": 2}'}, security="keep")
        dropped = rw.write(tmp_path / "dropped.arf", security="drop")
    assert kept.kept_security == ("META-INF/arfsec/signature.dsse.json",) and kept.dropped_security == ()
    assert dropped.dropped_security == ("META-INF/arfsec/signature.dsse.json",)
    with ZipReader(tmp_path / "kept.arf") as r:
        assert r.read("arf.json") == b'{"a": 2}' and r.read("data/x.bin") == ENTRIES["data/x.bin"]
    with ZipReader(tmp_path / "dropped.arf") as r:
        assert r.names() == ["arf.json", "data/x.bin"]


def test_another_writer_holds_the_lock(pkg: Path) -> None:
    before = _listing(pkg.parent)
    with write_lock(pkg), pytest.raises(PackageBusy), PackageRewrite(pkg) as rw:
        rw.write(security="keep")
    assert _listing(pkg.parent) == before


def test_a_file_changed_since_it_was_read_is_not_overwritten(pkg: Path) -> None:
    with PackageRewrite(pkg) as rw:
        with pkg.open("ab") as f:  # another program appends while we work
            f.write(b"more")
        changed = _listing(pkg.parent)
        with pytest.raises(PackageChanged):
            rw.write(replace_entries={"arf.json": b"{}"}, security="drop")
    assert _listing(pkg.parent) == changed  # theirs kept, no temporary file left


def test_a_file_replaced_since_it_was_read_is_not_overwritten(pkg: Path, tmp_path: Path) -> None:
    other = tmp_path / "other.arf"
    write_package(other, {"arf.json": b"{}"})
    with PackageRewrite(pkg) as rw:
        os.replace(other, pkg)
        changed = _listing(pkg.parent)
        with pytest.raises(PackageChanged):
            rw.write(security="keep")
    assert _listing(pkg.parent) == changed


def test_a_corrupt_entry_is_never_copied(pkg: Path, tmp_path: Path) -> None:
    data = bytearray(pkg.read_bytes())
    at = data.index(b"x" * 100) + 50
    data[at] ^= 1
    pkg.write_bytes(data)
    before = _listing(tmp_path)
    with PackageRewrite(pkg) as rw, pytest.raises(CorruptEntry) as e:
        rw.write(tmp_path / "out.arf", security="keep")
    assert e.value.entry == "data/x.bin"
    assert _listing(tmp_path) == before
