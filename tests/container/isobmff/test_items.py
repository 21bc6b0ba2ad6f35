"""The item layer on real bytes: our writer's files read back, item by item and by range."""

from __future__ import annotations

import struct

from arfsec.container.isobmff.boxes import BoxCounter, iter_children
from arfsec.container.isobmff.reader import IsobmffReader, is_isobmff
from arfsec.container.isobmff.writer import SizedChunks, build_isobmff, write_isobmff
from arfsec.limits import DEFAULT_LIMITS
from tests.conftest import CountingFile
from tests.container.isobmff import craft

ENTRIES = {
    "meshes/body.glb": bytes(range(256)) * 300,
    "arf.json": b'{"version": "1.0"}',
    "textures/skin.png": b"\x89PNG" + b"z" * 5000,
    "empty.bin": b"",
}


def _bytes(entries=ENTRIES) -> bytes:
    import io
    out = io.BytesIO()
    build_isobmff(out, entries)
    return out.getvalue()


def test_written_file_reads_back_every_item_in_canonical_order():
    data = _bytes()
    assert is_isobmff(data[:8]) and data[4:12] == b"ftyparf1"
    with IsobmffReader(data) as r:
        assert r.names() == ["arf.json", "empty.bin", "meshes/body.glb", "textures/skin.png"]
        for name, payload in ENTRIES.items():
            assert r.read(name) == payload
            assert r.info(name).size == len(payload) and r.info(name).is_stored
        assert r.item("arf.json").construction_method == 1  # the document lives in idat
        assert r.item("meshes/body.glb").construction_method == 0
        assert r.brands == ("arf1", "arf1", "isom")


def test_top_level_layout_is_ftyp_meta_mdat_and_meta_holds_the_heif_boxes():
    data = _bytes()
    read = lambda o, n: data[o:o + n]  # noqa: E731
    top = list(iter_children(read, 0, len(data), "", 0, BoxCounter(DEFAULT_LIMITS)))
    assert [b.type for b in top] == ["ftyp", "meta", "mdat"]
    meta = top[1]
    kids = [b.type for b in iter_children(read, meta.start + 4, meta.end, "meta", 1, BoxCounter(DEFAULT_LIMITS))]
    assert kids == ["hdlr", "pitm", "iloc", "iinf", "idat"]
    assert data[meta.start + 4 + 16:meta.start + 4 + 20] == b"arfd"


def test_output_is_deterministic_and_independent_of_mapping_order():
    assert _bytes() == _bytes(dict(reversed(list(ENTRIES.items()))))


def test_sized_chunks_and_paths_give_the_same_bytes(tmp_path):
    p = tmp_path / "body.glb"
    p.write_bytes(ENTRIES["meshes/body.glb"])
    glb = ENTRIES["meshes/body.glb"]
    streamed = dict(ENTRIES, **{"meshes/body.glb": SizedChunks(len(glb), lambda: [glb[:7], glb[7:]])})
    from_path = dict(ENTRIES, **{"meshes/body.glb": p})
    assert _bytes(streamed) == _bytes(from_path) == _bytes()
    write_isobmff(tmp_path / "a.mp4", from_path)
    assert (tmp_path / "a.mp4").read_bytes() == _bytes()


def test_partial_access_reads_only_meta_and_the_item_extents():
    data = _bytes()
    f = CountingFile(data)
    with IsobmffReader(f) as r:
        opened = f.bytes_read
        _, meta_size = r.meta_range
        assert opened <= 8 + 16 * 4 + meta_size + 32  # ftyp, top-level headers, meta
        before = f.bytes_read
        assert r.read_range("meshes/body.glb", 1000, 1010) == ENTRIES["meshes/body.glb"][1000:1010]
        assert f.bytes_read - before == 10
        before = f.bytes_read
        r.read("textures/skin.png")
        assert f.bytes_read - before == len(ENTRIES["textures/skin.png"])


def test_items_split_over_several_extents_read_and_range_correctly():
    body = b"0123456789" * 10
    spec = craft.Spec([craft.Item("arf.json", b"{}"), craft.Item("x.bin", body[50:] + body[:50],
                                                                 extents=[(52, 50), (2, 50)])])
    built = craft.build(spec)
    with IsobmffReader(built.data) as r:
        assert r.read("x.bin") == body
        assert r.read_range("x.bin", 45, 55) == body[45:55]
        assert len(r.item("x.bin").extents) == 2


def test_crafted_baseline_is_accepted():
    built = craft.build(craft.basic())
    with IsobmffReader(built.data) as r:
        assert r.read("meshes/a.glb") == b"A" * 64
        assert struct.unpack(">I", built.data[:4])[0] == 24


def test_kept_items_are_read_from_the_file_once():
    f = CountingFile(_bytes())
    with IsobmffReader(f) as r:
        r.keep_read(["meshes/body.glb"])
        before = f.bytes_read
        assert r.read("meshes/body.glb") == r.read("meshes/body.glb") == ENTRIES["meshes/body.glb"]
        assert f.bytes_read - before == len(ENTRIES["meshes/body.glb"])
        r.release_kept()
        r.read("meshes/body.glb")
        assert f.bytes_read - before == 2 * len(ENTRIES["meshes/body.glb"])
