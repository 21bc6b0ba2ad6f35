"""Binary items to numpy arrays and back: ARF dense/sparse tensors and glTF 2.0 (GLB/.gltf).

Everything here takes bytes and plain parameters and returns arrays; it knows nothing of the
ARF document or the container, so it can be fuzzed and tested on its own. Every length, count
and offset read from input is checked against the bytes present and against `Limits` before
anything is allocated.

Example::

    from arfsec.codec import decode_tensor, load_gltf
    weights = decode_tensor(entry_bytes, where="data/Body_skin_weights.bin")
    prim = load_gltf(glb_bytes, where="meshes/Body.glb").mesh_primitives(0)[0]
"""

from arfsec.codec.glb_writer import (
    ImageData,
    MeshData,
    PrimitiveData,
    write_geometry_glb,
    write_glb,
)
from arfsec.codec.gltf import AccessorInfo, GltfAsset, GltfImage, Primitive, load_gltf
from arfsec.codec.tensor import (
    COMPONENT_DTYPES,
    SparseWeights,
    TensorHeader,
    decode_sparse_weights,
    decode_tensor,
    dense_to_sparse,
    encode_sparse_weights,
    encode_tensor,
    sparse_to_dense,
    tensor_header,
)

__all__ = [
    "COMPONENT_DTYPES",
    "AccessorInfo",
    "GltfAsset",
    "GltfImage",
    "ImageData",
    "MeshData",
    "Primitive",
    "PrimitiveData",
    "SparseWeights",
    "TensorHeader",
    "decode_sparse_weights",
    "decode_tensor",
    "dense_to_sparse",
    "encode_sparse_weights",
    "encode_tensor",
    "load_gltf",
    "sparse_to_dense",
    "tensor_header",
    "write_geometry_glb",
    "write_glb",
]
