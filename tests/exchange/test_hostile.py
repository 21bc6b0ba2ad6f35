"""Hostile glTF/VRM input is refused with a typed error (GltfError or LimitExceeded), never a crash
or an unbounded allocation."""

from __future__ import annotations

import base64
import contextlib
import copy
import json
import random
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from arfsec.errors import ArfError, GltfError, LimitExceeded
from arfsec.exchange import ImportOptions, import_file, import_gltf
from arfsec.limits import Limits
from tests.codec.gltf_factory import glb
from tests.exchange.test_animation import q_axis, two_bone_model
from tests.exchange.test_vrm import VRM1_EXPRESSIONS, morph_vrm


def split(data: bytes) -> tuple[dict[str, Any], bytes]:
    n = int.from_bytes(data[12:16], "little")
    return json.loads(data[20:20 + n]), data[28 + n:]


def base() -> tuple[dict[str, Any], bytes]:
    return split(two_bone_model("LINEAR", [0.0, 1.0], [q_axis(0.0), q_axis(1.0)]))


def refuse(doc: dict[str, Any], bin_data: bytes, error: type[ArfError] = GltfError, match: str = "",
           limits: Limits | None = None, rate: float | None = None) -> ArfError:
    opts = ImportOptions(age=1, rate=rate, limits=limits or Limits())
    with pytest.raises(error, match=match) as exc:
        import_gltf(glb(doc, bin_data), options=opts)
    return exc.value


def test_the_base_model_imports() -> None:
    doc, b = base()
    assert len(import_gltf(glb(doc, b)).tracks) == 1


def test_accessor_past_its_buffer_view() -> None:
    doc, b = base()
    doc["accessors"][0]["count"] = 7  # POSITION: 6 vertices in its view
    refuse(doc, b, match="past the end of bufferViews")


def test_buffer_shorter_than_declared() -> None:
    doc, b = base()
    doc["buffers"][0]["byteLength"] = len(b) + 64
    refuse(doc, b, match="shorter than the declared byteLength")
    doc, b = base()
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(b[:-8]).decode()
    refuse(doc, b"", match="shorter than the declared byteLength")


def test_cyclic_and_shared_nodes() -> None:
    doc, b = base()
    doc["nodes"][2]["children"] = [1]  # 1 -> 2 -> 1
    refuse(doc, b, match="second parent|cycle")
    doc, b = base()
    doc["nodes"][0]["children"] = [0]
    refuse(doc, b, match="itself")


def test_absurd_counts_are_refused_before_allocation() -> None:
    doc, b = base()
    doc["accessors"][0]["count"] = 1 << 40
    del doc["accessors"][0]["bufferView"]  # zero-filled: no bytes back it
    refuse(doc, b, LimitExceeded, "max_gltf_accessor_count")
    doc, b = base()
    doc["nodes"] += [{} for _ in range(50)]
    refuse(doc, b, LimitExceeded, "max_gltf_nodes", limits=Limits(max_gltf_nodes=16))
    doc, b = base()
    refuse(doc, b, LimitExceeded, "max_tensor_elements", limits=Limits(max_tensor_elements=10))  # [6, 2] weights


def test_animation_frame_counts_are_bounded() -> None:
    doc, b = base()
    refuse(doc, b, LimitExceeded, "max_aau_units", limits=Limits(max_aau_units=1))
    # A fixed rate over a huge time span would ask for billions of frames.
    doc, b = base()
    times = np.array([0.0, 1e5], dtype="<f4").tobytes()
    b = b[:doc["bufferViews"][5]["byteOffset"]] + times + b[doc["bufferViews"][5]["byteOffset"] + 8:]
    doc["accessors"][5]["max"] = [1e5]
    refuse(doc, b, LimitExceeded, "max_aau_units", rate=1000.0)
    # A time that does not fit a 32-bit tick.
    doc, b = base()
    times = np.array([0.0, 3e38], dtype="<f4").tobytes()
    b = b[:doc["bufferViews"][5]["byteOffset"]] + times + b[doc["bufferViews"][5]["byteOffset"] + 8:]
    refuse(doc, b, GltfError, "32-bit tick")


def _patch(doc: dict[str, Any], b: bytes, view: int, data: bytes) -> bytes:
    start = doc["bufferViews"][view]["byteOffset"]
    return b[:start] + data + b[start + len(data):]


def test_joint_index_beyond_the_skin() -> None:
    doc, b = base()
    joints = np.array([[0, 1, 0, 0]] * 5 + [[2, 0, 0, 0]], dtype="<u2")  # the skin has 2 joints
    e = refuse(doc, _patch(doc, b, 2, joints.tobytes()), match="vertex 5 names joint 2")
    assert e.context.get("path", "").endswith("JOINTS_0")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -0.5])
def test_weights_nan_infinite_or_negative(bad: float) -> None:
    doc, b = base()
    w = np.array([[1, 0, 0, 0]] * 6, dtype="<f4")
    w[3, 1] = bad
    refuse(doc, _patch(doc, b, 3, w.tobytes()), match="WEIGHTS_0 of vertex 3")


def test_inverse_bind_matrices_must_be_finite_and_affine() -> None:
    doc, b = base()
    ibm = np.stack([np.eye(4), np.eye(4)]).astype("<f4")
    ibm[1, 0, 0] = np.nan
    refuse(doc, _patch(doc, b, 4, ibm.tobytes()), match="NaN")
    ibm = np.stack([np.eye(4), np.eye(4)]).astype("<f4")
    ibm[1, 0, 3] = 2.0  # column-major: the fourth row of the first column
    refuse(doc, _patch(doc, b, 4, ibm.tobytes()), match="not affine")


def test_animation_samplers() -> None:
    doc, b = base()
    refuse(doc, _patch(doc, b, 5, np.array([1.0, 0.5], dtype="<f4").tobytes()), match="strictly increasing")
    doc, b = base()
    refuse(doc, _patch(doc, b, 5, np.array([0.0, np.nan], dtype="<f4").tobytes()), match="NaN")
    doc, b = base()
    refuse(doc, _patch(doc, b, 6, np.zeros(8, dtype="<f4").tobytes()), match="zero quaternion")
    doc, b = base()
    doc["animations"][0]["samplers"][0]["interpolation"] = "CUBICSPLINE"  # needs 3 values per key
    refuse(doc, b, match="need 6")
    doc, b = base()
    doc["animations"][0]["samplers"][0]["interpolation"] = "BOUNCY"
    refuse(doc, b, match="BOUNCY")
    doc, b = base()
    doc["animations"][0]["channels"][0]["target"]["path"] = "translation"  # VEC4 data for a VEC3 path
    refuse(doc, b, match="VEC3")


def test_nodes_and_skinned_primitives() -> None:
    doc, b = base()
    doc["nodes"][2]["rotation"] = [0, 0, 0, 0]
    refuse(doc, b, match="zero quaternion")
    doc, b = base()
    doc["nodes"][1]["matrix"] = [1, 0, 0, 5, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    del doc["nodes"][1]["translation"]
    refuse(doc, b, match="not an affine")
    doc, b = base()
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    del attrs["JOINTS_0"], attrs["WEIGHTS_0"]
    refuse(doc, b, match="no JOINTS_0")


def test_nothing_to_import() -> None:
    doc, b = base()
    doc["meshes"][0]["primitives"][0]["mode"] = 0  # points
    refuse(doc, b, match="no triangle mesh")


def test_external_uris_stay_inside_the_directory(tmp_path: Path) -> None:
    doc, b = base()
    (tmp_path / "secret.bin").write_bytes(b)
    inner = tmp_path / "model"
    inner.mkdir()
    doc["buffers"][0]["uri"] = "../secret.bin"
    (inner / "m.gltf").write_text(json.dumps(doc))
    with pytest.raises(GltfError, match="not a file inside"):
        import_file(inner / "m.gltf")
    doc["buffers"][0]["uri"] = "file:///etc/passwd"
    (inner / "m.gltf").write_text(json.dumps(doc))
    with pytest.raises(GltfError, match="not a relative path"):
        import_file(inner / "m.gltf")
    (inner / "buf%20x.bin").write_bytes(b)  # percent-encoded relative names resolve
    (inner / "buf x.bin").write_bytes(b)
    doc["buffers"][0]["uri"] = "buf%20x.bin"
    (inner / "m.gltf").write_text(json.dumps(doc))
    assert import_file(inner / "m.gltf").counts["vertices"] == 6


def test_random_byte_corruption_only_raises_typed_errors() -> None:
    data = two_bone_model("CUBICSPLINE", [0.0, 0.5, 1.0], [v for _ in range(3) for v in ([0, 0, 0, 0], q_axis(0.4),
                                                                                        [0, 0, 0, 0])])
    rng = random.Random(1234)
    outcomes = {"ok": 0, "refused": 0}
    for _ in range(300):
        buf = bytearray(data)
        for _ in range(rng.randint(1, 6)):
            buf[rng.randrange(len(buf))] = rng.randrange(256)
        try:
            import_gltf(bytes(buf))
            outcomes["ok"] += 1
        except ArfError:
            outcomes["refused"] += 1
    assert outcomes["refused"] > 0 and outcomes["ok"] > 0


def _paths(obj: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*path, i))


def test_hostile_vrm_json_never_crashes() -> None:
    """Every member of the VRM extension replaced by values of every wrong type: the import
    either works (dropping what it cannot read, with a warning) or raises a typed error."""
    hostile: list[Any] = [None, [], {}, -1, 10**20, 1e308, "x", True, [{"node": -5}], {"a": {"b": []}}]
    for path in list(_paths(VRM1_EXPRESSIONS))[1:]:
        for value in hostile:
            ext = copy.deepcopy(VRM1_EXPRESSIONS)
            cur: Any = ext
            for p in path[:-1]:
                cur = cur[p]
            cur[path[-1]] = value
            with contextlib.suppress(ArfError):
                import_gltf(morph_vrm("VRMC_vrm", ext))


def test_non_finite_vertex_data_and_singular_transforms() -> None:
    doc, b = base()
    pos = np.array([[np.nan, 0, 0]] + [[0.2, 0, 0]] * 5, dtype="<f4")
    refuse(doc, _patch(doc, b, 0, pos.tobytes()), match="POSITION: element 0 is NaN")
    doc, b = base()
    del doc["nodes"][0]["skin"], doc["skins"], doc["animations"]
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    del attrs["JOINTS_0"], attrs["WEIGHTS_0"]
    doc["nodes"][0]["scale"] = [3e38, 3e38, 3e38]  # finite in JSON, infinite as float32 vertices
    refuse(doc, b, match="NaN or infinite")
    doc["nodes"][0]["scale"] = [0.0, 0.0, 0.0]  # legal: hides the node; must not crash
    assert import_gltf(glb(doc, b)).counts["vertices"] == 6


def test_json_key_with_an_invalid_escape_is_a_gltf_error() -> None:
    """Found by the corruption test: strictjson let json's own ValueError through for a key."""
    with pytest.raises(GltfError, match="invalid glTF JSON"):
        import_gltf(b'{"asset": {"version": "2.0"}, "a\\q": 1}')
