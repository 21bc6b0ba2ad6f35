"""Hostile and malformed glTF: each test corrupts one field of a valid triangle.

Every refusal must be a GltfError or LimitExceeded naming where the problem is, raised at load
time for structure, never a MemoryError or an IndexError from deep inside numpy.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
import pytest

from arfsec.codec import load_gltf
from arfsec.errors import GltfError, LimitExceeded
from arfsec.limits import DEFAULT_LIMITS
from tests.codec.gltf_factory import add_accessor, add_view, embedded, glb, triangle


def test_valid_triangle_loads_both_ways() -> None:
    doc, bin_data = triangle()
    for data in (glb(doc, bin_data), embedded(doc, bin_data)):
        (prim,) = load_gltf(data).mesh_primitives(0)
        assert prim.positions.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
        assert prim.indices is not None and prim.indices.tolist() == [0, 1, 2]
        assert prim.normals is None and prim.uvs is None and prim.material is None


def assert_refused(data: bytes, match: str,
           error: type[Exception] | tuple[type[Exception], ...] = GltfError, **kw: Any) -> None:
    with pytest.raises(error, match=match):
        load_gltf(data, **kw)


# --- GLB container ----------------------------------------------------------------------------


def test_wrong_magic() -> None:
    doc, bin_data = triangle()
    assert_refused(glb(doc, bin_data, magic=b"glTX"), r"neither GLB \(magic b'glTX', expected b'glTF'\)")


def test_wrong_version() -> None:
    doc, bin_data = triangle()
    assert_refused(glb(doc, bin_data, version=1), r"GLB: version 1 at byte offset 4")


def test_header_length_differs_from_the_data() -> None:
    doc, bin_data = triangle()
    data = glb(doc, bin_data)
    assert_refused(data + b"\0" * 4, rf"header declares {len(data)} bytes at byte offset 8 but the data "
                             rf"has {len(data) + 4}")
    assert_refused(data[:-4], r"header declares")


def test_chunk_length_past_the_end() -> None:
    doc, bin_data = triangle()
    data = bytearray(glb(doc, bin_data))
    json_len = struct.unpack_from("<I", data, 12)[0]
    bin_header = 12 + 8 + json_len
    struct.pack_into("<I", data, bin_header, 10_000)
    assert_refused(bytes(data), rf"chunk 1 at byte offset {bin_header} declares 10000 bytes but only "
                        r"\d+ remain")
    struct.pack_into("<I", data, 12, 2**32 - 4)
    assert_refused(bytes(data), r"chunk 0 at byte offset 12 declares 4294967292 bytes")


def test_truncated_glb_and_chunk_headers() -> None:
    assert_refused(b"glTF\x02\x00\x00\x00", r"header truncated: 8 bytes where 12")
    doc, _ = triangle()
    data = glb(doc, None) + b"\0\0\0\0"
    data = data[:8] + struct.pack("<I", len(data)) + data[12:]
    assert_refused(data, r"chunk 1 header at byte offset \d+ is truncated")


def test_unpadded_chunk_and_wrong_first_chunk() -> None:
    js = b'{"asset":{"version":"2.0"}}'  # 27 bytes
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    assert_refused(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body, r"not a multiple of 4")
    js += b" "
    body = struct.pack("<II", len(js), 0x004E4942) + js
    assert_refused(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body, r"first chunk .* not JSON")


def test_unknown_chunks_are_skipped() -> None:
    doc, bin_data = triangle()
    data = glb(doc, bin_data) + struct.pack("<II", 4, 0x12345678) + b"abcd"
    data = data[:8] + struct.pack("<I", len(data)) + data[12:]
    assert load_gltf(data).mesh_primitives(0)[0].vertex_count == 3


def test_glb_size_limit() -> None:
    doc, bin_data = triangle()
    assert_refused(glb(doc, bin_data), "max_glb_size", LimitExceeded,
           limits=DEFAULT_LIMITS.with_(max_glb_size=64))


# --- strict JSON ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("raw", "match"),
    [
        (b'{"asset":{"version":"2.0"},"asset":{"version":"2.0"}}', r"duplicate key 'asset'"),
        (b'{"asset":{"version":"2.0"},"x":NaN}', r"NaN is not a JSON value"),
        (b'{"asset":{"version":"2.0"},"x":-Infinity}', r"-Infinity is not a JSON value"),
        (b'{"asset":{"version":"2.0"},"x":1e999}', r"beyond the binary64 range"),
        (b'{"asset":{"version":"2.0"},}', r"invalid glTF JSON: .* line 1 column"),
        (b'{"asset":{"version":"2.0"},"x":"\xff"}', r"not UTF-8 \(byte offset"),
        (b'{"asset":{"version":"1.0"}}', r"asset.version: is '1.0'; only glTF 2.x"),
        (b'{"asset":{}}', r"asset.version: is required"),
        (b"[1]", r"\$: the glTF JSON root must be an object"),
    ],
)
def test_strict_json(raw: bytes, match: str) -> None:
    assert_refused(glb({}, None, raw_json=raw), match)
    if raw.startswith(b"{"):
        assert_refused(raw, match)


def test_text_that_is_not_a_json_object() -> None:
    assert_refused(b"[1]", r"neither GLB \(magic b'\[1\]', expected b'glTF'\) nor glTF JSON text")
    assert_refused(b"", r"neither GLB")


def test_deep_nesting_is_refused() -> None:
    deep = b'{"asset":{"version":"2.0"},"extras":' + b"[" * 100 + b"]" * 100 + b"}"
    assert_refused(deep, "max_json_depth", LimitExceeded)
    very_deep = b'{"asset":{"version":"2.0"},"extras":' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    assert_refused(very_deep, "nested too deeply|max_json_depth", (GltfError, LimitExceeded))


def test_bom_is_tolerated() -> None:
    doc, bin_data = triangle()
    assert load_gltf(b"\xef\xbb\xbf" + embedded(doc, bin_data)).accessor_count == 2


# --- buffers ----------------------------------------------------------------------------------


def test_glb_buffer_shorter_than_declared() -> None:
    doc, bin_data = triangle()
    doc["buffers"][0]["byteLength"] = 100
    assert_refused(glb(doc, bin_data), r"buffers\[0\]: GLB BIN chunk holds 44 bytes, shorter than the "
                               r"declared byteLength 100")


def test_data_uri_shorter_than_declared() -> None:
    doc, bin_data = triangle()
    doc["buffers"][0]["byteLength"] = 48
    assert_refused(embedded(doc, bin_data), r"data: URI holds 44 bytes, shorter than .* 48")


def test_data_uri_longer_than_declared_is_a_warning() -> None:
    doc, bin_data = triangle()
    doc["buffers"][0]["byteLength"] = 42
    warnings: list[str] = []
    asset = load_gltf(embedded(doc, bin_data), warn=warnings.append)
    assert len(asset.buffers[0]) == 42
    assert warnings and "2 more than byteLength 42" in warnings[0]


@pytest.mark.parametrize("payload", ["AAA", "AA AA", "AA\nAA", "AA==AA==", "A!AA", "ñAAA"])
def test_data_uri_must_be_strict_base64(payload: str) -> None:
    doc, _ = triangle()
    doc["buffers"][0]["uri"] = f"data:application/octet-stream;base64,{payload}"
    assert_refused(json.dumps(doc).encode(), r"buffers\[0\].uri: data: URI is not valid base64")


def test_data_uri_must_be_base64_at_all() -> None:
    doc, _ = triangle()
    doc["buffers"][0]["uri"] = "data:application/octet-stream,AAAA"
    assert_refused(json.dumps(doc).encode(), r"data: URI is not base64")


def test_external_buffer_needs_a_resolver() -> None:
    doc, bin_data = triangle()
    doc["buffers"][0]["uri"] = "triangle.bin"
    data = json.dumps(doc).encode()
    assert_refused(data, r"buffers\[0\].uri: refers to external 'triangle.bin' and no resolver")
    asked: list[str] = []

    def resolve(uri: str) -> bytes:
        asked.append(uri)
        return bin_data

    assert load_gltf(data, resolve_uri=resolve).mesh_primitives(0)[0].vertex_count == 3
    assert asked == ["triangle.bin"]


def test_buffer_without_uri_outside_glb() -> None:
    doc, _ = triangle()
    assert_refused(json.dumps(doc).encode(), r"buffers\[0\]: has no uri and there is no GLB BIN chunk")


def test_absurd_buffer_length_is_a_limit() -> None:
    doc, bin_data = triangle()
    doc["buffers"][0]["byteLength"] = 2**40
    assert_refused(glb(doc, bin_data), "max_glb_size", LimitExceeded)


# --- buffer views and accessors ---------------------------------------------------------------


def test_buffer_view_past_the_buffer() -> None:
    doc, bin_data = triangle()
    doc["bufferViews"][1]["byteLength"] = 60
    assert_refused(glb(doc, bin_data), r"bufferViews\[1\]: bytes 36..96 lie past the end of buffers\[0\]")


def test_accessor_past_the_buffer_view_end() -> None:
    doc, bin_data = triangle()
    doc["accessors"][0]["count"] = 4
    assert_refused(glb(doc, bin_data), r"accessors\[0\]: count 4 x stride 12 from byteOffset 0 needs 48 "
                               r"bytes, past the end of bufferViews\[0\] \(36 bytes\)")
    doc, bin_data = triangle()
    doc["accessors"][0]["byteOffset"] = 4
    assert_refused(glb(doc, bin_data), r"needs 40 bytes, past the end")


def test_byte_stride_smaller_than_the_element() -> None:
    doc, bin_data = triangle()
    doc["bufferViews"][0]["byteStride"] = 8
    doc["accessors"][0]["count"] = 2
    assert_refused(glb(doc, bin_data), r"accessors\[0\]: bufferViews\[0\].byteStride 8 is smaller than "
                               r"the VEC3 element size 12")


@pytest.mark.parametrize("stride", [2, 14, 256])
def test_byte_stride_out_of_spec(stride: int) -> None:
    doc, bin_data = triangle()
    doc["bufferViews"][0]["byteStride"] = stride
    assert_refused(glb(doc, bin_data), r"bufferViews\[0\].byteStride")


def test_absurd_count_is_a_limit_not_a_memory_error() -> None:
    doc, bin_data = triangle()
    doc["accessors"][0]["count"] = 2**40
    with pytest.raises(LimitExceeded) as info:
        load_gltf(glb(doc, bin_data))
    assert info.value.limit == "max_gltf_accessor_count"
    assert "accessors[0].count" in str(info.value)


def test_zero_filled_accessor_cannot_amplify() -> None:
    # No bufferView: the zeros are backed by no input, so the decoded size is the bound.
    doc, bin_data = triangle()
    add_accessor(doc, componentType=5126, count=2**25, type="MAT4")
    assert_refused(glb(doc, bin_data), "max_gltf_accessor_bytes", LimitExceeded)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("componentType", 5124, r"accessors\[0\].componentType: 5124 is not"),
        ("type", "VEC5", r"accessors\[0\].type: 'VEC5'"),
        ("count", 0, r"accessors\[0\].count: must be >= 1"),
        ("count", 3.0, r"accessors\[0\].count: must be an integer"),
        ("count", True, r"must be an integer"),
        ("bufferView", 7, r"accessors\[0\].bufferView: index 7 is outside bufferViews"),
        ("byteOffset", -4, r"byteOffset: must be >= 0"),
        ("byteOffset", 2, r"not a multiple of the component size 4"),
        ("normalized", True, r"normalized: is not allowed for componentType 5126"),
        ("normalized", 1, r"normalized: must be a boolean"),
    ],
)
def test_accessor_fields(field: str, value: Any, match: str) -> None:
    doc, bin_data = triangle()
    doc["accessors"][0][field] = value
    assert_refused(glb(doc, bin_data), match)


def test_collection_count_limit() -> None:
    doc, bin_data = triangle()
    assert_refused(glb(doc, bin_data), "max_collection_items", LimitExceeded,
           limits=DEFAULT_LIMITS.with_(max_collection_items=1))


# --- meshes -----------------------------------------------------------------------------------


def test_index_beyond_the_vertex_count() -> None:
    doc, bin_data = triangle()
    bad = bin_data[:36] + np.array([0, 1, 3], "<u2").tobytes() + b"\0\0"
    asset = load_gltf(glb(doc, bad))
    with pytest.raises(GltfError, match=r"meshes\[0\].primitives\[0\].indices: index 3 at "
                                        r"position 2 is not below the vertex count 3"):
        asset.mesh_primitives(0)


def test_attribute_counts_must_agree() -> None:
    doc, bin_data = triangle()
    uv, bin_data = add_view(doc, bin_data, np.zeros((2, 2), "<f4").tobytes())
    doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = add_accessor(
        doc, bufferView=uv, componentType=5126, count=2, type="VEC2")
    with pytest.raises(GltfError, match=r"TEXCOORD_0: has 2 elements where POSITION has 3"):
        load_gltf(glb(doc, bin_data)).mesh_primitives(0)


def test_joint_and_weight_sets_must_pair() -> None:
    doc, bin_data = triangle()
    jv, bin_data = add_view(doc, bin_data, np.zeros((3, 4), "<u2").tobytes())
    doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"] = add_accessor(
        doc, bufferView=jv, componentType=5123, count=3, type="VEC4")
    with pytest.raises(GltfError, match=r"1 JOINTS sets but 0 WEIGHTS sets"):
        load_gltf(glb(doc, bin_data)).mesh_primitives(0)


def test_position_must_be_vec3_and_present() -> None:
    doc, bin_data = triangle()
    doc["meshes"][0]["primitives"][0]["attributes"] = {"POSITION": 1}
    with pytest.raises(GltfError, match=r"accessor 1 is SCALAR, expected VEC3"):
        load_gltf(glb(doc, bin_data)).mesh_primitives(0)
    doc["meshes"][0]["primitives"][0]["attributes"] = {"NORMAL": 0}
    with pytest.raises(GltfError, match=r"has no POSITION"):
        load_gltf(glb(doc, bin_data)).mesh_primitives(0)


def test_mesh_references_are_checked_at_load() -> None:
    doc, bin_data = triangle()
    doc["meshes"][0]["primitives"][0]["indices"] = 9
    assert_refused(glb(doc, bin_data), r"meshes\[0\].primitives\[0\].indices: index 9 is outside")
    doc, bin_data = triangle()
    doc["meshes"][0]["primitives"][0]["material"] = 0
    assert_refused(glb(doc, bin_data), r"material: index 0 but there are no materials")
    doc, bin_data = triangle()
    doc["meshes"][0]["primitives"] = []
    assert_refused(glb(doc, bin_data), r"primitives: must not be empty")


def test_required_compression_extensions_are_refused() -> None:
    doc, bin_data = triangle()
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    assert_refused(glb(doc, bin_data), r"extensionsRequired: needs KHR_draco_mesh_compression")


def test_other_required_extensions_are_reported() -> None:
    doc, bin_data = triangle()
    doc["extensionsRequired"] = ["KHR_materials_unlit"]
    warnings: list[str] = []
    load_gltf(glb(doc, bin_data), warn=warnings.append)
    assert warnings and "KHR_materials_unlit" in warnings[0]


# --- nodes and skins --------------------------------------------------------------------------


def test_cyclic_nodes() -> None:
    doc, bin_data = triangle()
    doc["nodes"] = [{"mesh": 0}, {"children": [2]}, {"children": [1]}]
    assert_refused(glb(doc, bin_data), r"nodes\[1\]: is part of a cycle in the node graph")


def test_self_parent_and_second_parent() -> None:
    doc, bin_data = triangle()
    doc["nodes"] = [{"children": [0]}]
    doc["scenes"] = [{"nodes": []}]
    assert_refused(glb(doc, bin_data), r"nodes\[0\].children\[0\]: node 0 has a second parent \(itself\)")
    doc["nodes"] = [{"children": [2]}, {"children": [2]}, {}]
    assert_refused(glb(doc, bin_data), r"nodes\[1\].children\[0\]: node 2 has a second parent \(also "
                               r"nodes\[0\]\)")


def test_node_count_limit() -> None:
    doc, bin_data = triangle()
    doc["nodes"] = [{} for _ in range(11)]
    assert_refused(glb(doc, bin_data), "max_gltf_nodes", LimitExceeded,
           limits=DEFAULT_LIMITS.with_(max_gltf_nodes=10))


def test_scene_roots_and_node_fields() -> None:
    doc, bin_data = triangle()
    doc["nodes"] = [{"children": [1]}, {"mesh": 0}]
    doc["scenes"] = [{"nodes": [1]}]
    assert_refused(glb(doc, bin_data), r"scenes\[0\].nodes\[0\]: node 1 is not a root")
    doc, bin_data = triangle()
    doc["nodes"][0]["matrix"] = [1, 0, 0]
    assert_refused(glb(doc, bin_data), r"nodes\[0\].matrix: must be 16 numbers")
    doc["nodes"][0] = {"mesh": 3}
    assert_refused(glb(doc, bin_data), r"nodes\[0\].mesh: index 3 is outside meshes")


def test_skin_checks() -> None:
    doc, bin_data = triangle()
    doc["nodes"] = [{"mesh": 0, "skin": 0}, {}]
    doc["scenes"] = [{"nodes": [0, 1]}]
    doc["skins"] = [{"joints": [1, 1]}]
    assert_refused(glb(doc, bin_data), r"skins\[0\].joints: repeats a node")
    doc["skins"] = [{"joints": [1], "inverseBindMatrices": 0}]
    assert_refused(glb(doc, bin_data), r"inverseBindMatrices: accessor 0 must be float MAT4")
    doc["skins"] = [{"joints": []}]
    assert_refused(glb(doc, bin_data), r"skins\[0\].joints: must not be empty")


# --- sparse accessors -------------------------------------------------------------------------


def test_sparse_indices_out_of_range_or_unordered() -> None:
    doc, bin_data = triangle()
    iv, bin_data = add_view(doc, bin_data, np.array([2, 1], "<u2").tobytes())
    vv, bin_data = add_view(doc, bin_data, np.ones((2, 3), "<f4").tobytes())
    acc = add_accessor(doc, componentType=5126, count=3, type="VEC3", sparse={
        "count": 2, "indices": {"bufferView": iv, "componentType": 5123},
        "values": {"bufferView": vv}})
    asset = load_gltf(glb(doc, bin_data))
    with pytest.raises(GltfError, match=r"accessors\[2\].sparse: indices must strictly increase"):
        asset.accessor(acc)
    doc["accessors"][acc]["count"] = 2
    doc["accessors"][acc]["sparse"]["count"] = 1
    doc["bufferViews"][iv]["byteOffset"] += 0
    bad = bytearray(bin_data)
    struct.pack_into("<H", bad, doc["bufferViews"][iv]["byteOffset"], 5)
    with pytest.raises(GltfError, match=r"sparse: index 5 is outside the accessor's count 2"):
        load_gltf(glb(doc, bytes(bad))).accessor(acc)


def test_sparse_structure_is_checked_at_load() -> None:
    doc, bin_data = triangle()
    iv, bin_data = add_view(doc, bin_data, np.array([0], "<u2").tobytes())
    add_accessor(doc, componentType=5126, count=3, type="VEC3", sparse={
        "count": 4, "indices": {"bufferView": iv, "componentType": 5123},
        "values": {"bufferView": 0}})
    assert_refused(glb(doc, bin_data), r"sparse.count: 4 exceeds the accessor's count 3")
    doc["accessors"][-1]["sparse"]["count"] = 2
    assert_refused(glb(doc, bin_data), r"sparse.indices: 2 elements of 2 bytes .* past the end")
    doc["accessors"][-1]["sparse"]["count"] = 1
    doc["accessors"][-1]["sparse"]["indices"]["componentType"] = 5126
    assert_refused(glb(doc, bin_data), r"sparse.indices.componentType: 5126 is not")
