"""GLB writer: round trips through our reader, determinism, alignment and refusals."""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
import pytest

from arfsec.codec import (
    ImageData,
    MeshData,
    PrimitiveData,
    load_gltf,
    write_geometry_glb,
    write_glb,
)


def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """An n x n vertex grid and its triangles."""
    ys, xs = np.mgrid[0:n, 0:n]
    positions = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], axis=1).astype(np.float32)
    quad = (ys[:-1, :-1] * n + xs[:-1, :-1]).ravel()
    tris = np.stack([quad, quad + 1, quad + n, quad + 1, quad + n + 1, quad + n], axis=1)
    return positions, tris.reshape(-1, 3)


def chunks(glb: bytes) -> tuple[dict[str, Any], bytes, bytes]:
    magic, version, length = struct.unpack_from("<4sII", glb)
    assert (magic, version, length) == (b"glTF", 2, len(glb))
    jlen, jtype = struct.unpack_from("<II", glb, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    raw_json = glb[20:20 + jlen]
    blen, btype = struct.unpack_from("<II", glb, 20 + jlen)
    assert btype == 0x004E4942 and blen % 4 == 0
    assert 28 + jlen + blen == len(glb)
    return json.loads(raw_json), raw_json, glb[28 + jlen:]


def test_geometry_only_round_trip() -> None:
    positions, tris = grid(4)
    normals = np.tile([0, 0, 1], (16, 1)).astype(np.float32)
    uvs = positions[:, :2] / 3
    glb = write_geometry_glb(positions, tris, normals=normals, uvs=uvs, name="Body_Blink")
    doc, raw_json, _ = chunks(glb)
    assert doc["asset"] == {"version": "2.0", "generator": "arfsec"}
    assert "materials" not in doc and doc["meshes"][0]["name"] == "Body_Blink"
    assert raw_json.rstrip(b" ") == raw_json.rstrip()  # padded with spaces only
    pos_acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    assert pos_acc["min"] == [0, 0, 0] and pos_acc["max"] == [3, 3, 0]
    assert all(bv["byteOffset"] % 4 == 0 for bv in doc["bufferViews"])
    (prim,) = load_gltf(glb).mesh_primitives(0)
    np.testing.assert_array_equal(prim.positions, positions)
    np.testing.assert_array_equal(prim.normals, normals)
    np.testing.assert_array_equal(prim.uvs, uvs)
    assert prim.indices is not None
    np.testing.assert_array_equal(prim.indices, tris.ravel())
    assert doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]]["componentType"] == 5123


def test_output_is_deterministic() -> None:
    positions, tris = grid(3)
    assert write_geometry_glb(positions, tris) == write_geometry_glb(positions.copy(),
                                                                    tris.astype(np.int32))


def test_large_meshes_use_uint32_indices() -> None:
    positions = np.zeros((65536, 3), np.float32)
    tris = np.array([[0, 1, 65535]])
    glb = write_geometry_glb(positions, tris)
    doc, _, _ = chunks(glb)
    assert doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]]["componentType"] == 5125
    (prim,) = load_gltf(glb).mesh_primitives(0)
    assert prim.indices is not None and prim.indices.tolist() == [0, 1, 65535]
    assert write_geometry_glb(positions[:65535], [[0, 1, 65534]])  # still uint16


def test_skin_attributes_and_morph_targets_round_trip() -> None:
    positions, tris = grid(3)
    rng = np.random.default_rng(1)
    joints = rng.integers(0, 30, size=(9, 4))
    weights = rng.random((9, 4)).astype(np.float32)
    weights /= weights.sum(axis=1, keepdims=True)
    deltas = [rng.normal(size=(9, 3)).astype(np.float32) for _ in range(3)]
    normal_delta = rng.normal(size=(9, 3)).astype(np.float32)
    prim = PrimitiveData(positions=positions, indices=tris, joints=joints, weights=weights,
                         targets=[{"POSITION": deltas[0]},
                                  {"POSITION": deltas[1], "NORMAL": normal_delta},
                                  {"POSITION": deltas[2]}])
    mesh = MeshData(primitives=[prim], name="Face", target_names=["blink", "smile", "jaw"],
                    weights=[0, 0.5, 1])
    glb = write_glb([mesh], extras={"arfsec": {"note": "test"}})
    doc, _, _ = chunks(glb)
    assert doc["meshes"][0]["extras"]["targetNames"] == ["blink", "smile", "jaw"]
    assert doc["meshes"][0]["weights"] == [0.0, 0.5, 1.0]
    assert doc["extras"] == {"arfsec": {"note": "test"}}
    targets_json = doc["meshes"][0]["primitives"][0]["targets"]
    assert all("min" in doc["accessors"][t["POSITION"]] for t in targets_json)
    asset = load_gltf(glb)
    (p,) = asset.mesh_primitives(0)
    assert p.joints[0].dtype == np.uint16
    np.testing.assert_array_equal(p.joints[0], joints)
    np.testing.assert_array_equal(p.weights[0], weights)
    for target, delta in zip(p.targets, deltas, strict=True):
        np.testing.assert_array_equal(target["POSITION"], delta)
    np.testing.assert_array_equal(p.targets[1]["NORMAL"], normal_delta)
    assert asset.morph_target_names(0) == ["blink", "smile", "jaw"]


def test_several_primitives_meshes_materials_and_images() -> None:
    positions, tris = grid(2)
    prims = [PrimitiveData(positions=positions, indices=tris[:1], material=0),
             PrimitiveData(positions=positions + 1, indices=tris[1:], material=1)]
    materials: list[dict[str, Any]] = [
        {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}, {"name": "m"}]
    points = PrimitiveData(positions, mode=0)
    glb = write_glb([MeshData(prims, name="a"), MeshData([points])],
                    materials=materials,
                    images=[ImageData(b"\x89PNG....", "image/png", name="tex")])
    asset = load_gltf(glb)
    assert [p.material for p in asset.mesh_primitives(0)] == [0, 1]
    (p,) = asset.mesh_primitives(1)
    assert p.indices is None and p.mode == 0
    assert asset.json["scenes"] == [{"nodes": [0, 1]}]
    (img,) = asset.images()
    assert (img.name, img.mime_type, img.data) == ("tex", "image/png", b"\x89PNG....")
    assert asset.json["textures"] == [{"source": 0}]


@pytest.mark.parametrize(
    ("prim", "match"),
    [
        (PrimitiveData(positions=np.zeros((3, 2))), r"positions must have shape \[V, 3\]"),
        (PrimitiveData(positions=np.zeros((0, 3))), r"empty"),
        (PrimitiveData(positions=np.array([[0, 0, np.nan], [0, 0, 0], [1, 1, 1]])), r"NaN"),
        (PrimitiveData(positions=np.zeros((3, 3)), indices=[0, 1, 3]), r"indices must lie in"),
        (PrimitiveData(positions=np.zeros((3, 3)), indices=[0, 1]), r"not a multiple of 3"),
        (PrimitiveData(positions=np.zeros((3, 3)), indices=[0.0, 1.0, 2.0]), r"integers"),
        (PrimitiveData(positions=np.zeros((4, 3))), r"not a triangle list"),
        (PrimitiveData(positions=np.zeros((3, 3)), joints=np.zeros((3, 4), int)), r"together"),
        (PrimitiveData(positions=np.zeros((3, 3)), joints=np.full((3, 4), 70000),
                       weights=np.zeros((3, 4))), r"0..65535"),
        (PrimitiveData(positions=np.zeros((3, 3)), joints=np.zeros((3, 4), int),
                       weights=-np.ones((3, 4))), r"negative"),
        (PrimitiveData(positions=np.zeros((3, 3)), normals=np.zeros((2, 3))), r"\[3, 3\]"),
        (PrimitiveData(positions=np.zeros((3, 3)), targets=[{"COLOR_0": np.zeros((3, 3))}]),
         r"'COLOR_0' is not"),
        (PrimitiveData(positions=np.zeros((3, 3)), material=0), r"material 0 but 0 materials"),
        (PrimitiveData(positions=np.zeros((3, 3)), mode=9), r"mode 9"),
    ],
)
def test_writer_refuses_what_the_reader_would(prim: PrimitiveData, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        write_glb([MeshData([prim])])


def test_writer_refuses_inconsistent_targets_and_names() -> None:
    p0 = PrimitiveData(positions=np.zeros((3, 3)), targets=[{"POSITION": np.zeros((3, 3))}])
    p1 = PrimitiveData(positions=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="same number of targets"):
        write_glb([MeshData([p0, p1])])
    with pytest.raises(ValueError, match="target_names needs 1"):
        write_glb([MeshData([p0], target_names=["a", "b"])])
    with pytest.raises(ValueError, match="no primitives"):
        write_glb([MeshData([])])
    with pytest.raises(ValueError, match="Out of range float values"):
        write_glb([MeshData([p1])], extras={"x": float("nan")})
