"""ARF binary tensors: the dense format (`application/mpeg.arf.dense`) and libarf's sparse one.

Both come from outside, so every number in a header is checked before it is used to size
anything: the element count is computed with Python integers (no overflow) and compared with
`Limits.max_tensor_elements` before a byte is allocated, and the data length must match the
header exactly. A decoded tensor is a read-only view of the input (`np.frombuffer`), so decoding
costs no copy; call `.copy()` for a writable array.

Dense layout (ARF-RESEARCH.md section 2.7; blender2arf and libarf agree)::

    int32 ndims, int32 dims[ndims], int32 componentType, then row-major data, little-endian

Sparse layout (libarf, ARF.md section 9)::

    int32 2, int32 n_verts, int32 n_joints, int32 count, int32 5125, int32 5126,
    uint32 flat[count] (flat = vertex * n_joints + joint), float32 weights[count]

Example::

    >>> import numpy as np
    >>> buf = encode_tensor(np.arange(6, dtype=np.uint16).reshape(2, 3))
    >>> decode_tensor(buf).tolist()
    [[0, 1, 2], [3, 4, 5]]
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from arfsec.errors import LimitExceeded, TensorError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = [
    "COMPONENT_DTYPES",
    "SPARSE_HEADER_SIZE",
    "SparseWeights",
    "TensorHeader",
    "decode_sparse_weights",
    "decode_tensor",
    "dense_to_sparse",
    "encode_sparse_weights",
    "encode_tensor",
    "sparse_to_dense",
    "tensor_header",
]

#: glTF componentType -> little-endian numpy dtype. Shared with the glTF accessor reader.
COMPONENT_DTYPES: dict[int, np.dtype[Any]] = {
    5120: np.dtype("i1"),
    5121: np.dtype("u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
_CODE_OF_DTYPE: dict[np.dtype[Any], int] = {dt: code for code, dt in COMPONENT_DTYPES.items()}
_COMPONENT_NAMES = {5120: "int8", 5121: "uint8", 5122: "int16", 5123: "uint16",
                    5125: "uint32", 5126: "float32"}

_INT32_MAX = 2**31 - 1
SPARSE_HEADER_SIZE = 24
_SPARSE_HEADER = struct.Struct("<6i")


def _at(where: str | None) -> str:
    return f"{where}: " if where else ""


def _as_bytes_view(buf: bytes | bytearray | memoryview) -> memoryview:
    """A flat byte view, so offsets below are byte offsets whatever the caller passed."""
    mv = memoryview(buf)
    if mv.ndim != 1 or mv.itemsize != 1 or mv.format not in ("B", "b", "c"):
        mv = mv.cast("B")
    return mv


@dataclass(frozen=True, slots=True)
class TensorHeader:
    """The checked header of a dense tensor.

    `nbytes` is what the header declares (`prod(dims) * itemsize`), not what the buffer holds,
    so a caller can decide whether to read an entry before decompressing all of it.
    """

    dims: tuple[int, ...]
    component_type: int
    data_offset: int
    nbytes: int

    @property
    def dtype(self) -> np.dtype[Any]:
        return COMPONENT_DTYPES[self.component_type]

    @property
    def element_count(self) -> int:
        return math.prod(self.dims)


def tensor_header(
    buf: bytes | bytearray | memoryview,
    *,
    limits: Limits = DEFAULT_LIMITS,
    where: str | None = None,
) -> TensorHeader:
    """Read and check only the header; the data may be absent (a prefix is enough).

    Raises:
        TensorError: truncated header, zero or negative dimension, unknown componentType.
        LimitExceeded: too many dimensions or elements (checked before any allocation).
    """
    mv = _as_bytes_view(buf)
    at = _at(where)
    size = len(mv)
    if size < 4:
        raise TensorError(
            f"{at}tensor header truncated at byte offset 0: {size} bytes where at least 4 "
            "are needed for ndims",
            offset=0,
        )
    (ndims,) = struct.unpack_from("<i", mv, 0)
    if ndims < 0:
        raise TensorError(f"{at}tensor ndims is negative ({ndims}) at byte offset 0", offset=0)
    if ndims > limits.max_tensor_dims:
        raise LimitExceeded("max_tensor_dims", ndims, limits.max_tensor_dims, where)
    data_offset = 4 * (ndims + 2)
    if size < data_offset:
        raise TensorError(
            f"{at}tensor header truncated: {size} bytes where {data_offset} are needed for "
            f"ndims={ndims} (dims at byte offset 4, componentType at {data_offset - 4})",
            offset=size,
        )
    dims = struct.unpack_from(f"<{ndims}i", mv, 4)
    for axis, d in enumerate(dims):
        if d <= 0:
            # A zero dimension makes an empty array that later code indexes or reduces (max of
            # nothing) with untyped errors; no ARF tensor is empty, so it is refused here.
            what = "negative" if d < 0 else "zero"
            raise TensorError(
                f"{at}tensor dims[{axis}] is {what} ({d}) at byte offset {4 + 4 * axis}; every "
                "dimension must be at least 1",
                offset=4 + 4 * axis,
            )
    (component_type,) = struct.unpack_from("<i", mv, data_offset - 4)
    dtype = COMPONENT_DTYPES.get(component_type)
    if dtype is None:
        raise TensorError(
            f"{at}tensor componentType {component_type} at byte offset {data_offset - 4} is not "
            "one of 5120, 5121, 5122, 5123, 5125, 5126",
            offset=data_offset - 4,
        )
    # Python integers: a product of eight int32 dims cannot overflow here.
    elements = math.prod(dims)
    if elements > limits.max_tensor_elements:
        raise LimitExceeded("max_tensor_elements", elements, limits.max_tensor_elements, where)
    return TensorHeader(tuple(dims), component_type, data_offset, elements * dtype.itemsize)


def decode_tensor(
    buf: bytes | bytearray | memoryview,
    *,
    limits: Limits = DEFAULT_LIMITS,
    lenient: bool = False,
    where: str | None = None,
    warn: Callable[[str], None] | None = None,
) -> npt.NDArray[Any]:
    """Decode a dense tensor into an array of shape `dims` (a read-only view of `buf`).

    blender2arf writes float16 data under componentType 5126. The byte count gives it away
    (exactly half of what float32 needs); `lenient=True` decodes it as float16, returns
    float32 and reports through `warn`, strict mode refuses it.

    Raises:
        TensorError: header problems, data length different from the header's, trailing bytes.
        LimitExceeded: see `tensor_header`.
    """
    mv = _as_bytes_view(buf)
    header = tensor_header(mv, limits=limits, where=where)
    at = _at(where)
    have = len(mv) - header.data_offset
    elements = header.element_count
    if have == header.nbytes:
        arr = np.frombuffer(mv, dtype=header.dtype, count=elements, offset=header.data_offset)
        return arr.reshape(header.dims)
    mismatch = (
        f"{have} data bytes where {header.nbytes} are declared "
        f"(dims {list(header.dims)}, componentType {header.component_type}, data at byte "
        f"offset {header.data_offset})"
    )
    if header.component_type == 5126 and elements > 0 and have == elements * 2:
        if not lenient:
            raise TensorError(
                f"{at}tensor has {mismatch}; it looks like float16 data mislabelled as float32 "
                "(a blender2arf defect): read it leniently to accept it",
                offset=header.data_offset,
            )
        if warn is not None:
            warn(f"{at}tensor labelled float32 (5126) holds float16 data ({mismatch}); "
                 "decoded as float16")
        half = np.frombuffer(mv, dtype="<f2", count=elements, offset=header.data_offset)
        return half.astype(np.float32).reshape(header.dims)
    if have > header.nbytes:
        raise TensorError(
            f"{at}tensor has {mismatch}: {have - header.nbytes} trailing bytes at byte offset "
            f"{header.data_offset + header.nbytes}",
            offset=header.data_offset + header.nbytes,
        )
    raise TensorError(f"{at}tensor truncated: {mismatch}", offset=len(mv))


def _check_encodable(arr: npt.NDArray[Any]) -> int:
    code = _CODE_OF_DTYPE.get(arr.dtype.newbyteorder("<"))
    if code is None:
        raise TypeError(
            f"dtype {arr.dtype} has no tensor componentType; cast explicitly to one of "
            "int8, uint8, int16, uint16, uint32, float32"
        )
    return code


def encode_tensor(arr: npt.NDArray[Any], *, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """Encode an array as a dense tensor (little-endian, row-major).

    Only the six glTF component types are accepted: float64 or int64 input is refused rather
    than cast, so precision is never lost behind the caller's back. Big-endian input is
    byte-swapped (same values), and non-contiguous input is written in C order.

    Raises:
        TypeError: not an ndarray, or a dtype without a componentType.
        ValueError: more dimensions than `max_tensor_dims`, a zero dimension or one above int32.
    """
    if not isinstance(arr, np.ndarray):
        raise TypeError(f"encode_tensor needs a numpy array, not {type(arr).__name__}")
    code = _check_encodable(arr)
    if arr.ndim > limits.max_tensor_dims:
        raise ValueError(f"{arr.ndim} dimensions exceed max_tensor_dims={limits.max_tensor_dims}")
    if any(d > _INT32_MAX for d in arr.shape):
        raise ValueError(f"dimension in shape {arr.shape} does not fit int32")
    if any(d == 0 for d in arr.shape):
        raise ValueError(f"shape {arr.shape} has a zero dimension, which decode_tensor refuses")
    header = struct.pack(f"<i{arr.ndim}ii", arr.ndim, *arr.shape, code)
    data = np.ascontiguousarray(arr, dtype=COMPONENT_DTYPES[code])
    return header + data.tobytes()


class SparseWeights(NamedTuple):
    """libarf skin weights: `weights[k]` belongs to vertex `flat[k] // n_joints`, joint
    `flat[k] % n_joints`. A tuple, so `sparse_to_dense(*decode_sparse_weights(buf))` works."""

    n_verts: int
    n_joints: int
    flat_indices: npt.NDArray[np.uint32]
    weights: npt.NDArray[np.float32]


def decode_sparse_weights(
    buf: bytes | bytearray | memoryview,
    *,
    limits: Limits = DEFAULT_LIMITS,
    where: str | None = None,
) -> SparseWeights:
    """Decode libarf's sparse skin-weight tensor (read-only views of `buf`).

    Every flat index is checked against `n_verts * n_joints` here, so `sparse_to_dense` can
    scatter without further checks. Values are not judged (negative or NaN weights are the
    skinning layer's business, as they are for dense tensors).

    Raises:
        TensorError: wrong header constants, zero or negative sizes, length mismatch, index out of
            range.
        LimitExceeded: `count` or `n_verts * n_joints` above `max_tensor_elements`.
    """
    mv = _as_bytes_view(buf)
    at = _at(where)
    if len(mv) < SPARSE_HEADER_SIZE:
        raise TensorError(
            f"{at}sparse tensor header truncated: {len(mv)} bytes where {SPARSE_HEADER_SIZE} "
            "are needed",
            offset=len(mv),
        )
    ndims, n_verts, n_joints, count, index_type, value_type = _SPARSE_HEADER.unpack_from(mv, 0)
    if ndims != 2:
        raise TensorError(
            f"{at}sparse tensor declares {ndims} dimensions at byte offset 0; libarf writes 2",
            offset=0,
        )
    for name, value, offset in (("n_verts", n_verts, 4), ("n_joints", n_joints, 8),
                                ("count", count, 12)):
        if value < 0 or (value == 0 and name != "count"):
            what = "negative" if value < 0 else "zero"
            raise TensorError(
                f"{at}sparse tensor {name} is {what} ({value}) at byte offset {offset}",
                offset=offset,
            )
    if (index_type, value_type) != (5125, 5126):
        raise TensorError(
            f"{at}sparse tensor component types ({index_type}, {value_type}) at byte offset 16 "
            "are not (5125 uint32, 5126 float32)",
            offset=16,
        )
    cells = n_verts * n_joints
    if count > limits.max_tensor_elements:
        raise LimitExceeded("max_tensor_elements", count, limits.max_tensor_elements, where)
    if cells > limits.max_tensor_elements:
        raise LimitExceeded("max_tensor_elements", cells, limits.max_tensor_elements, where)
    if count > cells:
        raise TensorError(
            f"{at}sparse tensor count {count} exceeds n_verts*n_joints = {n_verts}*{n_joints} "
            f"= {cells}: entries must repeat",
            offset=12,
        )
    expected = SPARSE_HEADER_SIZE + 8 * count
    if len(mv) != expected:
        raise TensorError(
            f"{at}sparse tensor has {len(mv) - SPARSE_HEADER_SIZE} data bytes where "
            f"{8 * count} are declared (count {count})",
            offset=min(len(mv), expected),
        )
    flat = np.frombuffer(mv, dtype="<u4", count=count, offset=SPARSE_HEADER_SIZE)
    weights = np.frombuffer(mv, dtype="<f4", count=count, offset=SPARSE_HEADER_SIZE + 4 * count)
    if count:
        bad = np.flatnonzero(flat >= cells)
        if bad.size:
            k = int(bad[0])
            raise TensorError(
                f"{at}sparse tensor flat index {int(flat[k])} (entry {k}, byte offset "
                f"{SPARSE_HEADER_SIZE + 4 * k}) is outside n_verts*n_joints = {cells}",
                offset=SPARSE_HEADER_SIZE + 4 * k,
            )
    return SparseWeights(n_verts, n_joints, flat, weights)


def sparse_to_dense(
    n_verts: int,
    n_joints: int,
    flat_indices: npt.NDArray[Any],
    weights: npt.NDArray[Any],
    *,
    limits: Limits = DEFAULT_LIMITS,
) -> npt.NDArray[np.float32]:
    """Scatter sparse weights into the canonical dense `[n_verts, n_joints]` float32 form.

    A repeated flat index is refused: summing or keeping the last would both be guesses.

    Raises:
        TensorError: mismatched lengths, index out of range, repeated index.
        LimitExceeded: the dense form would exceed `max_tensor_elements`.
    """
    flat = np.asarray(flat_indices)
    w = np.asarray(weights)
    if n_verts < 0 or n_joints < 0:
        raise TensorError(f"sparse tensor sizes are negative ({n_verts}, {n_joints})")
    cells = n_verts * n_joints
    if cells > limits.max_tensor_elements:
        raise LimitExceeded("max_tensor_elements", cells, limits.max_tensor_elements)
    if flat.ndim != 1 or w.shape != flat.shape:
        raise TensorError(
            f"sparse tensor has {flat.shape} indices and {w.shape} weights; both must be 1-D "
            "and equal"
        )
    if flat.size and not np.issubdtype(flat.dtype, np.integer):
        raise TypeError(f"flat indices must be integers, not {flat.dtype}")
    if flat.size and (int(flat.min()) < 0 or int(flat.max()) >= cells):
        raise TensorError(f"sparse tensor flat index outside 0..{cells - 1}")
    dense = np.zeros(cells, dtype=np.float32)
    if flat.size:
        if np.unique(flat).size != flat.size:
            raise TensorError("sparse tensor repeats a (vertex, joint) entry")
        dense[flat.astype(np.intp, copy=False)] = w
    return dense.reshape(n_verts, n_joints)


def dense_to_sparse(dense: npt.NDArray[np.float32]) -> SparseWeights:
    """The non-zero entries of a `[V, J]` float32 weight matrix, vertex-major (the order
    libarf writes). float32 only, for the same reason `encode_tensor` refuses float64."""
    arr = np.asarray(dense)
    if arr.ndim != 2:
        raise ValueError(f"dense weights must be [V, J], not shape {arr.shape}")
    if arr.dtype != np.float32:
        raise TypeError(f"dense weights must be float32, not {arr.dtype}; cast explicitly")
    if arr.size > 2**32:
        raise ValueError(f"{arr.size} cells do not fit uint32 flat indices")
    flat = np.flatnonzero(arr).astype(np.uint32)
    values = np.ascontiguousarray(arr).reshape(-1)[flat]
    return SparseWeights(int(arr.shape[0]), int(arr.shape[1]), flat, values)


def encode_sparse_weights(
    n_verts: int,
    n_joints: int,
    flat_indices: npt.NDArray[Any],
    weights: npt.NDArray[Any],
) -> bytes:
    """Encode libarf's sparse tensor; indices are checked so we never write what we refuse.

    Raises:
        TypeError: weights are not float32.
        ValueError: sizes outside int32, mismatched lengths, index out of range or repeated.
    """
    flat = np.asarray(flat_indices)
    w = np.asarray(weights)
    if not (0 <= n_verts <= _INT32_MAX and 0 <= n_joints <= _INT32_MAX):
        raise ValueError(f"sizes ({n_verts}, {n_joints}) must be int32 and non-negative")
    if flat.ndim != 1 or w.shape != flat.shape or flat.size > _INT32_MAX:
        raise ValueError(f"indices {flat.shape} and weights {w.shape} must be equal 1-D arrays")
    cells = n_verts * n_joints
    if flat.size:
        if not np.issubdtype(flat.dtype, np.integer):
            raise ValueError(f"flat indices must be integers, not {flat.dtype}")
        if int(flat.min()) < 0 or int(flat.max()) >= cells:
            raise ValueError(f"flat index outside 0..{cells - 1}")
        if np.unique(flat).size != flat.size:
            raise ValueError("flat indices repeat a (vertex, joint) entry")
    if w.dtype != np.float32:
        raise TypeError(f"weights must be float32, not {w.dtype}; cast explicitly")
    if cells > 2**32:
        raise ValueError(f"n_verts*n_joints = {cells} does not fit uint32 flat indices")
    header = _SPARSE_HEADER.pack(2, n_verts, n_joints, flat.size, 5125, 5126)
    return (header + np.ascontiguousarray(flat, dtype="<u4").tobytes()
            + np.ascontiguousarray(w, dtype="<f4").tobytes())
