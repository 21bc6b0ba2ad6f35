import json

import numpy as np

from arfsec.codec.glb_writer import write_geometry_glb
from arfsec.codec.tensor import encode_tensor
from arfsec.container import ZipReader, write_package
from arfsec.validate import validate_package


def _entries(path):
    with ZipReader(path) as r:
        return {n: r.read(n) for n in r.names()}


def test_every_broken_item_is_listed(small_sample, tmp_path):
    entries = _entries(small_sample)
    entries["data/skeleton_ibm.bin"] = entries["data/skeleton_ibm.bin"][:-4]  # truncated tensor
    entries["textures/skin_blush.png"] = b"not a png"
    bad = tmp_path / "bad.arf"
    write_package(bad, entries)
    report = validate_package(bad)
    assert not report.ok
    text = " | ".join(str(e) for e in report.errors)
    assert "data/skeleton_ibm.bin" in text and "data bytes where" in text
    assert "textures/skin_blush.png" in text and "not a PNG" in text


def test_consistency_between_items_is_checked(small_sample, tmp_path):
    entries = _entries(small_sample)
    doc = json.loads(entries["arf.json"])
    # A blendshape target with a different vertex count than its base mesh.
    entries["blendshapes/body_jawOpen.glb"] = write_geometry_glb(np.zeros((3, 3), np.float32),
                                                                 np.array([0, 1, 2], np.uint32))
    # Weights with the wrong number of joint columns for the low LOD.
    entries["data/body_low_weights.bin"] = encode_tensor(np.ones((10, 3), np.float32))
    bad = tmp_path / "bad.arf"
    write_package(bad, entries)
    report = validate_package(bad)
    text = " | ".join(str(e) for e in report.errors)
    assert "topology must match" in text
    assert "weight tensor shape [10, 3]" in text
    assert len(doc["structure"]["assets"][0]["lods"]) == 2


def test_byte_length_mismatch(small_sample, tmp_path):
    entries = _entries(small_sample)
    doc = json.loads(entries["arf.json"])
    doc["data"][0]["byteLength"] = 12
    entries["arf.json"] = json.dumps(doc).encode()
    bad = tmp_path / "bad.arf"
    write_package(bad, entries)
    report = validate_package(bad)
    assert any(e.path == "$.data[0].byteLength" for e in report.errors)


def test_hostile_container_is_one_fatal_problem(tmp_path):
    p = tmp_path / "junk.arf"
    p.write_bytes(b"PK\x03\x04" + b"\x00" * 100)
    report = validate_package(p)
    assert not report.ok and report.errors[0].path == "container"


def test_unreferenced_entries_are_reported(small_sample, tmp_path):
    entries = _entries(small_sample)
    entries["animations/joints.bin"] = b""
    p = tmp_path / "extra.arf"
    write_package(p, entries)
    report = validate_package(p, mode="strict")
    assert report.ok
    assert any(w.path == "animations/joints.bin" for w in report.warnings)
