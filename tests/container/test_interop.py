"""We must read what ordinary tools write (stdlib zipfile), and they must read what we write."""

from __future__ import annotations

import io
import zipfile

import pytest

from arfsec.container import ZipReader, ZipWriter
from arfsec.errors import StrayBytes


class Unseekable(io.RawIOBase):
    """A pipe-like sink: zipfile then writes data descriptors (flag bit 3)."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def write(self, b) -> int:  # type: ignore[no-untyped-def,override]
        self.buf += b
        return len(b)


CONTENT = {
    "arf.json": b'{"preamble": {"signature": "ARF"}}' * 40,
    "meshes/body.glb": bytes(range(256)) * 64,
    "textures/\u00e9t\u00e9.png": b"\x89PNG" + b"\0" * 3000,
    "empty.bin": b"",
}


def _check(data: bytes, expected: dict[str, bytes]) -> ZipReader:
    zr = ZipReader(data)
    zr.verify()
    for name, content in expected.items():
        assert zr.read(name) == content
        with zr.open(name) as stream:
            assert stream.read() == content
    return zr


@pytest.mark.parametrize("compression", [zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED])
def test_reads_zipfile_writestr_archive(compression):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as zf:
        for name, content in CONTENT.items():
            zf.writestr(name, content)
        zf.mkdir("folder")
    zr = _check(buf.getvalue(), CONTENT)
    assert zr.info("folder/").is_dir


def test_reads_zipfile_write_of_real_files(tmp_path):
    for name, content in CONTENT.items():
        p = tmp_path / "src" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content)
    out = tmp_path / "out.zip"
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in CONTENT:
            zf.write(tmp_path / "src" / name, name)  # records real unix modes
    _check(out.read_bytes(), CONTENT)


def test_reads_zipfile_archive_with_data_descriptors():
    sink = Unseekable()
    with zipfile.ZipFile(sink, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, content in CONTENT.items():
            zf.writestr(name, content)
        with zf.open("streamed.bin", "w") as w:
            w.write(b"streamed " * 1000)
    data = bytes(sink.buf)
    zr = _check(data, {**CONTENT, "streamed.bin": b"streamed " * 1000})
    assert all(e.has_data_descriptor for e in zr.entries)


def test_reads_zipfile_force_zip64_entries():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("big.bin", "w", force_zip64=True) as w:
            w.write(b"pretend this is over 4 GiB " * 100)
        zf.writestr("small.txt", b"small")
    _check(buf.getvalue(), {"big.bin": b"pretend this is over 4 GiB " * 100, "small.txt": b"small"})


def test_reads_zipfile_force_zip64_with_data_descriptor():
    sink = Unseekable()
    with zipfile.ZipFile(sink, "w", zipfile.ZIP_DEFLATED) as zf, zf.open("big.bin", "w", force_zip64=True) as w:
        w.write(b"zip64 descriptor " * 100)
    _check(bytes(sink.buf), {"big.bin": b"zip64 descriptor " * 100})


def test_reads_zipfile_archive_with_foreign_extra_fields():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        info = zipfile.ZipInfo("stamped.txt", date_time=(2024, 5, 1, 12, 0, 0))
        # Info-ZIP extended timestamp (0x5455) and unix uid/gid (0x7875) records
        info.extra = b"UT\x05\x00\x01\x00\x00\x00\x00" + b"ux\x0b\x00\x01\x04\xe8\x03\x00\x00\x04\xe8\x03\x00\x00"
        zf.writestr(info, b"with extras")
    _check(buf.getvalue(), {"stamped.txt": b"with extras"})


def test_zipfile_archive_with_a_comment_is_refused():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("a", b"1")
        zf.comment = b"a comment hides data after the end record"
    with pytest.raises(StrayBytes, match="comment"):
        ZipReader(buf.getvalue())


def test_zipfile_reads_what_we_write():
    buf = io.BytesIO()
    w = ZipWriter(buf)
    for name in sorted(CONTENT, key=lambda n: (n != "arf.json", n.encode())):
        w.add(name, CONTENT[name])
    w.add("z/", b"")
    w.close()
    zf = zipfile.ZipFile(io.BytesIO(buf.getvalue()))
    assert zf.testzip() is None
    for name, content in CONTENT.items():
        assert zf.read(name) == content
    assert zf.getinfo("z/").is_dir()
