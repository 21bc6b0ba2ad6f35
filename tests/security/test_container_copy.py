"""The container methods signing relies on: `ZipReader.iter_data/iter_raw/raw_range`,
`ZipWriter.add_raw` and `check_canonical_layout` (added for issue 5)."""

from __future__ import annotations

import io
import zipfile

import pytest

from arfsec.container import ZipReader, ZipWriter, canonical_order
from arfsec.container import writer as writer_module
from arfsec.container.writer import check_canonical_layout
from arfsec.errors import ContainerNotCanonical, UsageError

ENTRIES = {"arf.json": b'{"a": 1}' * 50, "data/": b"", "data/x.bin": bytes(range(256)) * 40, "z.json": b"[]" * 900}


def _write(entries: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    w = ZipWriter(buf)
    for n in canonical_order(entries):
        w.add(n, entries[n])
    w.close()
    return buf.getvalue()


def test_add_raw_copy_is_byte_identical_to_the_original() -> None:
    original = _write(ENTRIES)
    r = ZipReader(original)
    buf = io.BytesIO()
    w = ZipWriter(buf)
    for n in r.names():
        w.add_raw(r.info(n), r.iter_raw(n))
    w.close()
    assert buf.getvalue() == original
    assert b"".join(r.iter_data("data/x.bin")) == ENTRIES["data/x.bin"]
    assert b"".join(r.iter_raw("arf.json")) != ENTRIES["arf.json"]  # stored DEFLATE bytes
    assert r.raw_range(0, 4) == b"PK\x03\x04"


def test_add_raw_refuses_short_sources_and_breaks_the_writer() -> None:
    r = ZipReader(_write(ENTRIES))
    w = ZipWriter(io.BytesIO())
    w.add_raw(r.info("arf.json"), r.iter_raw("arf.json"))
    with pytest.raises(UsageError, match="changed"):
        w.add_raw(r.info("data/x.bin"), iter([b"short"]))
    with pytest.raises(ValueError):
        w.close()


def test_add_raw_keeps_canonical_order() -> None:
    r = ZipReader(_write(ENTRIES))
    w = ZipWriter(io.BytesIO())
    w.add_raw(r.info("z.json"), r.iter_raw("z.json"))
    with pytest.raises(ValueError, match="canonical order"):
        w.add_raw(r.info("data/x.bin"), r.iter_raw("data/x.bin"))


def test_canonical_layout_accepts_writer_output_including_zip64(monkeypatch: pytest.MonkeyPatch) -> None:
    check_canonical_layout(ZipReader(_write(ENTRIES)))
    monkeypatch.setattr(writer_module, "_ZIP64_LIMIT", 1000)
    monkeypatch.setattr(writer_module, "_ZIP64_COUNT_LIMIT", 3)
    data = _write(ENTRIES)
    r = ZipReader(data)
    assert r.is_zip64
    r.verify_layout()
    check_canonical_layout(r)


def test_canonical_layout_refuses_foreign_archives() -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for n, d in ENTRIES.items():
            if not n.endswith("/"):
                z.writestr(n, d)
    r = ZipReader(buf.getvalue())
    r.verify_layout()
    with pytest.raises(ContainerNotCanonical):
        check_canonical_layout(r)


def test_canonical_layout_refuses_reordered_entries() -> None:
    buf = io.BytesIO()
    w = ZipWriter(buf, canonical=False)
    for n in ("z.json", "arf.json"):
        w.add(n, ENTRIES[n])
    w.close()
    with pytest.raises(ContainerNotCanonical, match="order"):
        check_canonical_layout(ZipReader(buf.getvalue()))
