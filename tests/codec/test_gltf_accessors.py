"""Accessor decoding: every componentType and type, strides, normalization, sparse, matrices."""

from __future__ import annotations

import base64

import numpy as np
import pytest

from arfsec.codec import load_gltf
from arfsec.errors import GltfError
from tests.codec.gltf_factory import add_accessor, add_view, glb, triangle


@pytest.mark.parametrize(
    ("ct", "dtype"),
    [(5120, "<i1"), (5121, "<u1"), (5122, "<i2"), (5123, "<u2"), (5125, "<u4"), (5126, "<f4")],
)
@pytest.mark.parametrize(("type_", "width"), [("SCALAR", 1), ("VEC2", 2), ("VEC3", 3),
                                              ("VEC4", 4)])
def test_every_component_and_vector_type(ct: int, dtype: str, type_: str, width: int) -> None:
    doc, bin_data = triangle()
    values = (np.arange(5 * width) % 100).astype(dtype).reshape(5, width)
    view, bin_data = add_view(doc, bin_data, values.tobytes())
    acc = add_accessor(doc, bufferView=view, componentType=ct, count=5, type=type_)
    out = load_gltf(glb(doc, bin_data)).accessor(acc)
    assert out.dtype == np.dtype(dtype)
    assert out.shape == ((5,) if type_ == "SCALAR" else (5, width))
    np.testing.assert_array_equal(out.reshape(5, width), values)
    assert out.flags.writeable and out.flags.c_contiguous


def test_interleaved_stride() -> None:
    """Two accessors sharing one strided view, like SimpleSkin's joints and weights."""
    doc, bin_data = triangle()
    record = np.dtype([("pos", "<f4", 3), ("uv", "<u2", 2)])  # 16-byte stride
    rows = np.zeros(4, dtype=record)
    rows["pos"] = np.arange(12).reshape(4, 3)
    rows["uv"] = [[0, 65535], [1, 2], [3, 4], [65535, 0]]
    view, bin_data = add_view(doc, bin_data, rows.tobytes(), byteStride=16)
    pos = add_accessor(doc, bufferView=view, componentType=5126, count=4, type="VEC3")
    uv = add_accessor(doc, bufferView=view, byteOffset=12, componentType=5123, count=4,
                      type="VEC2", normalized=True)
    asset = load_gltf(glb(doc, bin_data))
    np.testing.assert_array_equal(asset.accessor(pos), rows["pos"])
    uvs = asset.accessor(uv)
    assert uvs.dtype == np.float32
    np.testing.assert_allclose(uvs, rows["uv"] / 65535.0, rtol=1e-6)
    assert asset.accessor_info(uv).stride == 16


@pytest.mark.parametrize(
    ("ct", "raw", "expected"),
    [
        (5120, [-128, -127, 0, 127], [-1.0, -1.0, 0.0, 1.0]),
        (5121, [0, 51, 255, 255], [0.0, 0.2, 1.0, 1.0]),
        (5122, [-32768, -32767, 16384, 32767], [-1.0, -1.0, 16384 / 32767, 1.0]),
        (5123, [0, 65535, 13107, 1], [0.0, 1.0, 0.2, 1 / 65535]),
    ],
)
def test_normalized_integers_follow_the_spec_formulas(ct: int, raw: list[int],
                                                      expected: list[float]) -> None:
    dtype = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2"}[ct]
    doc, bin_data = triangle()
    view, bin_data = add_view(doc, bin_data, np.array(raw, dtype).tobytes())
    acc = add_accessor(doc, bufferView=view, componentType=ct, count=1, type="VEC4",
                       normalized=True)
    out = load_gltf(glb(doc, bin_data)).accessor(acc)
    assert out.dtype == np.float32 and out.shape == (1, 4)
    np.testing.assert_allclose(out[0], expected, rtol=1e-6)


def test_mat4_is_returned_in_column_major_storage() -> None:
    doc, bin_data = triangle()
    row_major = np.array([[1, 0, 0, 5], [0, 1, 0, 6], [0, 0, 1, 7], [0, 0, 0, 1]], "<f4")
    view, bin_data = add_view(doc, bin_data, row_major.T.tobytes())  # glTF writes columns
    acc = add_accessor(doc, bufferView=view, componentType=5126, count=1, type="MAT4")
    asset = load_gltf(glb(doc, bin_data))
    stored = asset.accessor(acc)
    assert stored.shape == (1, 4, 4)
    np.testing.assert_array_equal(stored[0, 3], [5, 6, 7, 1])  # column 3 = translation
    np.testing.assert_array_equal(stored[0].T, row_major)
    np.testing.assert_array_equal(asset.matrices(acc)[0], row_major)
    with pytest.raises(GltfError, match="not a matrix"):
        asset.matrices(0)


def test_small_matrix_columns_are_padded_to_four_bytes() -> None:
    # MAT2 of uint8: each 2-byte column starts on a 4-byte boundary (element = 8 bytes).
    # MAT3 of int16: each 6-byte column is padded to 8 (element = 24 bytes).
    doc, bin_data = triangle()
    mat2 = bytes([1, 2, 0xEE, 0xEE, 3, 4, 0xEE, 0xEE]) * 2
    v2, bin_data = add_view(doc, bin_data, mat2)
    a2 = add_accessor(doc, bufferView=v2, componentType=5121, count=2, type="MAT2")
    cols = np.array([[1, 2, 3, -1], [4, 5, 6, -1], [7, 8, 9, -1]], "<i2")  # -1 = padding
    v3, bin_data = add_view(doc, bin_data, cols.tobytes())
    a3 = add_accessor(doc, bufferView=v3, componentType=5122, count=1, type="MAT3")
    asset = load_gltf(glb(doc, bin_data))
    assert asset.accessor_info(a2).element_size == 8
    assert asset.accessor(a2).tolist() == [[[1, 2], [3, 4]]] * 2
    assert asset.accessor_info(a3).element_size == 24
    assert asset.accessor(a3).tolist() == [[[1, 2, 3], [4, 5, 6], [7, 8, 9]]]
    assert asset.matrices(a3)[0].tolist() == [[1, 4, 7], [2, 5, 8], [3, 6, 9]]


def test_accessor_without_buffer_view_is_zeros() -> None:
    doc, bin_data = triangle()
    acc = add_accessor(doc, componentType=5126, count=4, type="VEC3")
    out = load_gltf(glb(doc, bin_data)).accessor(acc)
    assert out.shape == (4, 3) and out.dtype == np.float32 and not out.any()


def test_sparse_accessor_over_a_base_view() -> None:
    doc, bin_data = triangle()
    base = np.arange(15, dtype="<f4").reshape(5, 3)
    bv, bin_data = add_view(doc, bin_data, base.tobytes())
    iv, bin_data = add_view(doc, bin_data, np.array([1, 4], "<u1").tobytes())
    vv, bin_data = add_view(doc, bin_data, np.array([[-1, -2, -3], [-4, -5, -6]],
                                                     "<f4").tobytes())
    acc = add_accessor(doc, bufferView=bv, componentType=5126, count=5, type="VEC3", sparse={
        "count": 2, "indices": {"bufferView": iv, "componentType": 5121},
        "values": {"bufferView": vv}})
    out = load_gltf(glb(doc, bin_data)).accessor(acc)
    expected = base.copy()
    expected[1] = [-1, -2, -3]
    expected[4] = [-4, -5, -6]
    np.testing.assert_array_equal(out, expected)


def test_sparse_accessor_over_zeros_with_offsets_and_normalization() -> None:
    """The usual shape of a sparse morph target: most vertices do not move."""
    doc, bin_data = triangle()
    iv, bin_data = add_view(doc, bin_data, b"\xff\xff" + np.array([0, 2], "<u2").tobytes())
    vv, bin_data = add_view(doc, bin_data, b"\0\0" + np.array([[127, 0], [-127, 64]],
                                                            "<i1").tobytes())
    acc = add_accessor(doc, componentType=5120, normalized=True, count=4, type="VEC2", sparse={
        "count": 2, "indices": {"bufferView": iv, "byteOffset": 2, "componentType": 5123},
        "values": {"bufferView": vv, "byteOffset": 2}})
    out = load_gltf(glb(doc, bin_data)).accessor(acc)
    assert out.dtype == np.float32
    expected = [[1.0, 0.0], [0.0, 0.0], [-1.0, 64 / 127], [0.0, 0.0]]
    np.testing.assert_allclose(out, expected, rtol=1e-6)


def test_morph_targets_and_joint_sets_in_a_primitive() -> None:
    doc, bin_data = triangle()
    prim = doc["meshes"][0]["primitives"][0]
    for k in range(2):
        jv, bin_data = add_view(doc, bin_data, np.full((3, 4), k, "<u1").tobytes())
        wv, bin_data = add_view(doc, bin_data, np.full((3, 4), 0.125, "<f4").tobytes())
        prim["attributes"][f"JOINTS_{k}"] = add_accessor(
            doc, bufferView=jv, componentType=5121, count=3, type="VEC4")
        prim["attributes"][f"WEIGHTS_{k}"] = add_accessor(
            doc, bufferView=wv, componentType=5126, count=3, type="VEC4")
    delta = add_accessor(doc, componentType=5126, count=3, type="VEC3")
    prim["targets"] = [{"POSITION": delta}, {"POSITION": delta, "NORMAL": delta}]
    doc["meshes"][0]["extras"] = {"targetNames": ["a", "b"]}
    asset = load_gltf(glb(doc, bin_data))
    (p,) = asset.mesh_primitives(0)
    assert [j.dtype for j in p.joints] == [np.uint16, np.uint16]
    assert p.joints[1].tolist() == [[1] * 4] * 3
    assert [w.sum() for w in p.weights] == [1.5, 1.5]
    assert [sorted(t) for t in p.targets] == [["POSITION"], ["NORMAL", "POSITION"]]
    assert asset.morph_target_names(0) == ["a", "b"]
    doc["meshes"][0]["extras"] = {"targetNames": ["only one"]}
    warnings: list[str] = []
    assert load_gltf(glb(doc, bin_data), warn=warnings.append).morph_target_names(0) is None
    assert warnings


def test_images_embedded_and_external() -> None:
    doc, bin_data = triangle()
    png = b"\x89PNG\r\n\x1a\nfake"
    view, bin_data = add_view(doc, bin_data, png)
    doc["images"] = [
        {"bufferView": view, "mimeType": "image/png", "name": "skin"},
        {"uri": "textures/face.jpg"},
        {"uri": "data:image/jpeg;base64," + base64.b64encode(b"jpeg!").decode()},
    ]
    doc["textures"] = [{"source": 0}]
    images = load_gltf(glb(doc, bin_data)).images()
    assert [(i.name, i.mime_type, i.uri, i.data) for i in images] == [
        ("skin", "image/png", None, png),
        (None, None, "textures/face.jpg", None),
        (None, "image/jpeg", None, b"jpeg!"),
    ]


def test_image_needs_exactly_one_source() -> None:
    doc, bin_data = triangle()
    doc["images"] = [{"mimeType": "image/png"}]
    with pytest.raises(GltfError, match=r"images\[0\]: must have exactly one of uri and"):
        load_gltf(glb(doc, bin_data))
