import json

import pytest

from arfsec.container import ZipReader, write_package
from arfsec.errors import DocumentInvalid, EntryNotFound, UsageError
from arfsec.model import parse_document
from arfsec.package import Package, build_package, pack_directory
from tests.model.factory import document


def _files(doc):
    return {d["uri"]: f"bytes of {d['uri']}".encode() for d in doc["data"]}


def test_document_package_document_round_trip_is_lossless(tmp_path):
    d = document()
    d["x-vendor"] = {"keep": [1, {"a": None}]}
    d["components"]["nodes"][0]["x-extra"] = True
    parsed = parse_document(json.dumps(d))
    out = tmp_path / "p.arf"
    build_package(out, parsed.document, _files(d))
    with Package.open(out) as pkg:
        assert pkg.document.to_json_obj() == d
        assert json.loads(pkg.document_bytes) == d


def test_build_refuses_missing_or_undeclared_items(tmp_path):
    doc = parse_document(json.dumps(document())).document
    files = _files(document())
    files.pop("textures/skin.png")
    with pytest.raises(UsageError, match=r"textures/skin\.png"):
        build_package(tmp_path / "x.arf", doc, files)
    files = {**_files(document()), "extra.bin": b""}
    with pytest.raises(UsageError, match=r"extra\.bin"):
        build_package(tmp_path / "x.arf", doc, files)
    assert not (tmp_path / "x.arf").exists()


def test_pack_is_deterministic_and_keeps_document_bytes(tmp_path):
    src = tmp_path / "src"
    d = document()
    text = json.dumps(d, indent=3) + "\n"
    (src / "meshes").mkdir(parents=True)
    (src / "arf.json").write_text(text)
    for uri, data in _files(d).items():
        (src / uri).parent.mkdir(parents=True, exist_ok=True)
        (src / uri).write_bytes(data)
    a, b = tmp_path / "a.arf", tmp_path / "b.arf"
    pack_directory(src, a)
    pack_directory(src, b)
    assert a.read_bytes() == b.read_bytes()
    with ZipReader(a) as r:
        assert r.read("arf.json") == text.encode()
        assert r.names()[0] == "arf.json"
        assert r.names()[1:] == sorted(r.names()[1:])


def test_pack_refuses_a_document_that_would_not_open(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "arf.json").write_text(json.dumps(document()))  # no data files
    with pytest.raises(DocumentInvalid, match="not an entry of the container"):
        pack_directory(src, tmp_path / "out.arf")
    assert not (tmp_path / "out.arf").exists()
    with pytest.raises(UsageError, match=r"arf\.json"):
        pack_directory(tmp_path / "nothing", tmp_path / "out.arf")


def test_pack_refuses_symlinks(tmp_path):
    src = tmp_path / "src"
    d = document()
    for uri, data in _files(d).items():
        (src / uri).parent.mkdir(parents=True, exist_ok=True)
        (src / uri).write_bytes(data)
    (src / "arf.json").write_text(json.dumps(d))
    (src / "textures" / "skin.png").unlink()
    (src / "textures" / "skin.png").symlink_to("/etc/passwd")
    with pytest.raises(UsageError, match="not a regular file"):
        pack_directory(src, tmp_path / "out.arf")


def test_open_requires_arf_json_and_valid_uris(tmp_path):
    p = tmp_path / "p.arf"
    write_package(p, {"other.txt": b"x"})
    with pytest.raises(EntryNotFound, match=r"arf\.json"):
        Package.open(p)
    d = document()
    files = _files(d)
    files.pop("data/ibm.bin")
    write_package(p, {"arf.json": json.dumps(d).encode(), **files})
    with pytest.raises(DocumentInvalid, match=r"data/ibm\.bin"):
        Package.open(p)


def test_read_item_with_offset_and_length(tmp_path):
    d = document()
    d["data"].append({"id": 8, "type": "application/octet-stream", "uri": "blob.bin", "offset": 4, "byteLength": 3})
    files = {**_files(d), "blob.bin": b"0123456789"}
    p = tmp_path / "p.arf"
    write_package(p, {"arf.json": json.dumps(d).encode(), **files})
    with Package.open(p) as pkg:
        assert pkg.read_item(8) == b"456"
        assert pkg.unreferenced_entries() == []
