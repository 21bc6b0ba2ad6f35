"""Dense and sparse ARF tensors: shared vectors, every refusal, and round trips."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from arfsec.codec import (
    SparseWeights,
    decode_sparse_weights,
    decode_tensor,
    dense_to_sparse,
    encode_sparse_weights,
    encode_tensor,
    sparse_to_dense,
    tensor_header,
)
from arfsec.errors import LimitExceeded, TensorError
from arfsec.limits import DEFAULT_LIMITS
from tests._hypothesis import examples


def header(dims: list[int], component_type: int, ndims: int | None = None) -> bytes:
    n = len(dims) if ndims is None else ndims
    return struct.pack(f"<i{len(dims)}ii", n, *dims, component_type)


def tensor_vectors(vectors_dir: Path) -> list[dict[str, Any]]:
    entries = json.loads((vectors_dir / "vectors.json").read_text())
    return [e for e in entries if "tensor" in e["file"]]


# --- shared vectors -------------------------------------------------------------------------


def test_every_tensor_vector_decodes_to_its_listed_values(vectors_dir: Path) -> None:
    good = [e for e in tensor_vectors(vectors_dir) if isinstance(e["decoded"], dict)]
    assert len(good) >= 3
    for entry in good:
        buf = (vectors_dir / entry["file"]).read_bytes()
        want = entry["decoded"]
        head = tensor_header(buf)
        assert list(head.dims) == want["dims"], entry["file"]
        assert head.component_type == want["componentType"], entry["file"]
        arr = decode_tensor(buf, where=entry["file"])
        assert list(arr.shape) == want["dims"]
        assert arr.ravel().tolist() == want["values"], entry["file"]


def test_size_mismatch_vector_is_refused_with_the_listed_message(vectors_dir: Path) -> None:
    bad = [e for e in tensor_vectors(vectors_dir) if isinstance(e["decoded"], str)]
    assert bad
    for entry in bad:
        note = entry["decoded"].removeprefix("error: ")
        with pytest.raises(TensorError, match=note):
            decode_tensor((vectors_dir / entry["file"]).read_bytes())


def test_size_mismatch_vector_reads_as_float16_only_when_lenient(vectors_dir: Path) -> None:
    # 24 bytes for a [3, 4] float32 tensor is exactly float16's size: the blender2arf defect.
    buf = (vectors_dir / "bad_tensor_size_mismatch.bin").read_bytes()
    with pytest.raises(TensorError, match="float16"):
        decode_tensor(buf)
    warnings: list[str] = []
    arr = decode_tensor(buf, lenient=True, warn=warnings.append)
    assert arr.shape == (3, 4) and arr.dtype == np.float32
    assert len(warnings) == 1 and "float16" in warnings[0]


# --- decoding ---------------------------------------------------------------------------------


def test_header_example_from_the_research_notes() -> None:
    head = tensor_header(bytes.fromhex("02000000d204000004000000" "06140000"))
    assert head.dims == (1234, 4)
    assert head.component_type == 5126
    assert head.data_offset == 16
    assert head.nbytes == 1234 * 4 * 4


def test_decode_is_a_zero_copy_view() -> None:
    buf = encode_tensor(np.arange(12, dtype=np.float32).reshape(3, 4))
    arr = decode_tensor(buf)
    assert np.shares_memory(arr, np.frombuffer(buf, dtype=np.uint8))
    assert not arr.flags.writeable


def test_decode_accepts_memoryview_and_bytearray() -> None:
    buf = encode_tensor(np.array([1, -2, 3], dtype=np.int16))
    for form in (memoryview(buf), bytearray(buf), memoryview(bytearray(buf))):
        assert decode_tensor(form).tolist() == [1, -2, 3]


def test_lenient_float16_values_are_converted() -> None:
    values = np.array([[0.5, -1.25], [3.0, 65504.0]], dtype=np.float16)
    buf = header([2, 2], 5126) + values.astype("<f2").tobytes()
    warnings: list[str] = []
    arr = decode_tensor(buf, lenient=True, warn=warnings.append, where="data/w.bin")
    assert arr.dtype == np.float32
    np.testing.assert_array_equal(arr, values.astype(np.float32))
    assert warnings and warnings[0].startswith("data/w.bin: ")
    # Without a warn callback, lenient decoding still works.
    np.testing.assert_array_equal(decode_tensor(buf, lenient=True), values.astype(np.float32))


def test_scalar_tensor() -> None:
    scalar = decode_tensor(struct.pack("<ii", 0, 5126) + struct.pack("<f", 2.5))
    assert scalar.shape == () and float(scalar) == 2.5


@pytest.mark.parametrize(("dims", "axis", "value"), [([0, 4], 0, 0), ([4, 0], 1, 0), ([3, 2, -7], 2, -7),
                                                      ([0], 0, 0)])
def test_zero_or_negative_dimension_is_refused_at_its_offset(dims: list[int], axis: int, value: int) -> None:
    # Issue 10: an empty tensor passed the parser and later code failed on it untyped (max of nothing).
    what = "zero" if value == 0 else "negative"
    with pytest.raises(TensorError, match=rf"dims\[{axis}\] is {what} \({value}\) at byte offset {4 + 4 * axis}"):
        decode_tensor(header(dims, 5126))
    with pytest.raises(TensorError):
        tensor_header(header(dims, 5126))


def test_empty_arrays_are_not_encoded() -> None:
    with pytest.raises(ValueError, match="zero dimension"):
        encode_tensor(np.zeros((0, 3), dtype=np.float32))


@pytest.mark.parametrize(("n_verts", "n_joints", "name"), [(0, 4, "n_verts"), (4, 0, "n_joints")])
def test_sparse_tensor_with_a_zero_size_is_refused(n_verts: int, n_joints: int, name: str) -> None:
    buf = struct.pack("<6i", 2, n_verts, n_joints, 0, 5125, 5126)
    with pytest.raises(TensorError, match=f"{name} is zero"):
        decode_sparse_weights(buf)


@pytest.mark.parametrize(
    ("buf", "match"),
    [
        (b"", r"header truncated at byte offset 0: 0 bytes"),
        (b"\x02\x00", r"header truncated at byte offset 0: 2 bytes"),
        (struct.pack("<i", -1), r"ndims is negative \(-1\) at byte offset 0"),
        (struct.pack("<iii", 2, 3, 4), r"header truncated: 12 bytes where 16 are needed"),
        (header([3, -4], 5126), r"dims\[1\] is negative \(-4\) at byte offset 8"),
        (header([3], 5124), r"componentType 5124 at byte offset 8 is not one of"),
        (header([3], 5127), r"componentType 5127"),
        (header([2], 5126) + b"\0" * 12, r"12 data bytes where 8 are declared .*4 trailing "
                                         r"bytes at byte offset 20"),
        (header([4], 5125) + b"\0" * 12, r"truncated: 12 data bytes where 16 are declared"),
        (header([3, 4], 5126) + b"\0" * 47, r"47 data bytes where 48 are declared"),
    ],
)
def test_malformed_tensors_are_refused(buf: bytes, match: str) -> None:
    with pytest.raises(TensorError, match=match):
        decode_tensor(buf)


def test_error_messages_carry_the_entry_name_and_offset() -> None:
    with pytest.raises(TensorError, match=r"^data/x.bin: ") as info:
        decode_tensor(header([2], 5126), where="data/x.bin")
    assert info.value.context["offset"] == 12


def test_too_many_dims_is_a_limit() -> None:
    with pytest.raises(LimitExceeded) as info:
        decode_tensor(header([1] * 9, 5126))
    assert info.value.limit == "max_tensor_dims"
    assert info.value.value == 9


def test_absurd_element_count_is_refused_before_allocation() -> None:
    # 8 dims of int32 max: about 2**248 elements, far beyond any int64.
    buf = header([2**31 - 1] * 8, 5126)
    with pytest.raises(LimitExceeded) as info:
        decode_tensor(buf)
    assert info.value.limit == "max_tensor_elements"
    assert info.value.value == (2**31 - 1) ** 8
    # Also from the header alone, and with a tighter configured limit.
    with pytest.raises(LimitExceeded):
        tensor_header(header([1000, 1000], 5121), limits=DEFAULT_LIMITS.with_(
            max_tensor_elements=999_999))


def test_header_reads_a_prefix_only() -> None:
    head = tensor_header(header([100, 3], 5123))  # no data at all
    assert head.nbytes == 600 and head.dtype == np.dtype("<u2") and head.element_count == 300


# --- encoding ---------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", ["float64", "int64", "float16", "bool", "complex64", "uint64"])
def test_encode_refuses_types_without_a_component_type(dtype: str) -> None:
    with pytest.raises(TypeError, match="cast explicitly"):
        encode_tensor(np.zeros(3, dtype=dtype))


def test_encode_refuses_non_arrays_and_too_many_dims() -> None:
    with pytest.raises(TypeError):
        encode_tensor([1.0, 2.0])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_tensor_dims"):
        encode_tensor(np.zeros([1] * 9, dtype=np.float32))


def test_encode_big_endian_and_non_contiguous_input() -> None:
    big = np.arange(6, dtype=">f4").reshape(2, 3)
    assert encode_tensor(big) == encode_tensor(big.astype("<f4"))
    strided = np.arange(24, dtype=np.uint32).reshape(4, 6)[::2, ::3]
    assert decode_tensor(encode_tensor(strided)).tolist() == strided.tolist()
    fortran = np.asfortranarray(np.arange(6, dtype=np.int8).reshape(2, 3))
    assert decode_tensor(encode_tensor(fortran)).tolist() == [[0, 1, 2], [3, 4, 5]]


def test_encode_writes_the_documented_layout() -> None:
    buf = encode_tensor(np.array([[1, 2]], dtype=np.uint8))
    assert buf == struct.pack("<iiii", 2, 1, 2, 5121) + b"\x01\x02"


_DTYPES = st.sampled_from(["<i1", "<u1", "<i2", "<u2", "<u4", "<f4"])


@settings(max_examples=examples(60), deadline=None)
@given(hnp.arrays(dtype=_DTYPES, shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=1,
                                                        max_side=5)))
def test_tensor_round_trip(arr: np.ndarray) -> None:
    buf = encode_tensor(arr)
    head = tensor_header(buf)
    assert head.dims == arr.shape
    assert len(buf) == head.data_offset + head.nbytes
    out = decode_tensor(buf)
    assert out.dtype == arr.dtype and out.shape == arr.shape
    np.testing.assert_array_equal(out, arr)


# --- libarf sparse weights --------------------------------------------------------------------


def sparse_bytes(n_verts: int, n_joints: int, flat: list[int], weights: list[float],
                 *, types: tuple[int, int] = (5125, 5126), ndims: int = 2,
                 count: int | None = None) -> bytes:
    head = struct.pack("<6i", ndims, n_verts, n_joints, len(flat) if count is None else count,
                       *types)
    return head + np.array(flat, "<u4").tobytes() + np.array(weights, "<f4").tobytes()


def test_sparse_decode_and_densify() -> None:
    # Not vertex-major on purpose: libarf does not promise an order.
    buf = sparse_bytes(3, 2, [5, 0, 1, 2], [1.0, 0.25, 0.75, 1.0])
    sw = decode_sparse_weights(buf)
    assert (sw.n_verts, sw.n_joints) == (3, 2)
    assert sw.flat_indices.tolist() == [5, 0, 1, 2]
    dense = sparse_to_dense(*sw)
    assert dense.dtype == np.float32
    assert dense.tolist() == [[0.25, 0.75], [1.0, 0.0], [0.0, 1.0]]


def test_sparse_round_trip_through_dense() -> None:
    rng = np.random.default_rng(7)
    dense = rng.random((50, 6), dtype=np.float32)
    dense[dense < 0.6] = 0
    buf = encode_sparse_weights(*dense_to_sparse(dense))
    np.testing.assert_array_equal(sparse_to_dense(*decode_sparse_weights(buf)), dense)
    assert isinstance(decode_sparse_weights(buf), SparseWeights)


def test_empty_sparse_tensor() -> None:
    sw = decode_sparse_weights(sparse_bytes(4, 3, [], []))
    assert sparse_to_dense(*sw).shape == (4, 3) and not sparse_to_dense(*sw).any()


@pytest.mark.parametrize(
    ("buf", "match"),
    [
        (b"\x02\x00\x00\x00" * 3, r"header truncated: 12 bytes where 24"),
        (sparse_bytes(2, 2, [0], [1.0], ndims=3), r"declares 3 dimensions"),
        (sparse_bytes(-1, 2, [], []), r"n_verts is negative \(-1\) at byte offset 4"),
        (sparse_bytes(2, 2, [0], [1.0], types=(5123, 5126)), r"component types \(5123, 5126\)"),
        (sparse_bytes(2, 2, [0, 4], [1.0, 1.0]), r"flat index 4 \(entry 1, byte offset 28\) is "
                                                 r"outside n_verts\*n_joints = 4"),
        (sparse_bytes(2, 2, [0], [1.0], count=2), r"8 data bytes where 16 are declared"),
        (sparse_bytes(2, 2, [0, 1], [1.0, 1.0], count=1), r"16 data bytes where 8"),
        (sparse_bytes(1, 2, [0, 1, 0], [1.0, 1.0, 1.0]), r"count 3 exceeds n_verts\*n_joints"),
    ],
)
def test_malformed_sparse_tensors_are_refused(buf: bytes, match: str) -> None:
    with pytest.raises(TensorError, match=match):
        decode_sparse_weights(buf)


def test_sparse_duplicates_are_refused_when_densified() -> None:
    sw = decode_sparse_weights(sparse_bytes(2, 2, [1, 1], [0.5, 0.5]))
    with pytest.raises(TensorError, match="repeats"):
        sparse_to_dense(*sw)


def test_sparse_absurd_sizes_are_limits() -> None:
    with pytest.raises(LimitExceeded, match="max_tensor_elements"):
        decode_sparse_weights(sparse_bytes(2**31 - 1, 2**31 - 1, [], []))
    with pytest.raises(LimitExceeded):
        sparse_to_dense(2**20, 2**20, np.zeros(0, np.uint32), np.zeros(0, np.float32))


def test_sparse_encoder_refuses_what_the_decoder_would() -> None:
    with pytest.raises(ValueError, match="outside"):
        encode_sparse_weights(2, 2, np.array([4]), np.array([1.0], np.float32))
    with pytest.raises(ValueError, match="repeat"):
        encode_sparse_weights(2, 2, np.array([1, 1]), np.array([1.0, 1.0], np.float32))
    with pytest.raises(TypeError, match="float32"):
        encode_sparse_weights(2, 2, np.array([1]), np.array([1.0]))
    with pytest.raises(TypeError, match="float32"):
        dense_to_sparse(np.ones((2, 2)))  # type: ignore[arg-type]
