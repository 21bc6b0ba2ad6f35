import json

import numpy as np
import pytest

from arfsec.animate.transforms import global_transforms
from arfsec.avatar import Avatar, top_k_influences
from arfsec.codec.glb_writer import write_geometry_glb
from arfsec.codec.tensor import encode_sparse_weights, encode_tensor
from arfsec.container import write_package
from arfsec.errors import DocumentInvalid, MalformedError, UsageError
from arfsec.model import parse_document
from arfsec.package import Package
from tests.conftest import CountingFile
from tests.model.factory import IDENTITY


def _rest_globals(skel):
    local = np.einsum("jab,jbc->jac", skel.pre, skel.rest_local)
    return global_transforms(local, skel.parents, skel.order)


def test_rest_pose_times_inverse_bind_is_identity(small_sample):
    avatar = Avatar.load(small_sample)
    skel = avatar.skeletons[0]
    g = _rest_globals(skel)
    np.testing.assert_allclose(np.einsum("jab,jbc->jac", g, skel.inverse_bind), np.broadcast_to(np.eye(4), g.shape),
                               atol=1e-6)
    assert all(skel.parents[j] < 0 or skel.order.index(skel.parents[j]) < skel.order.index(j) for j in range(65))


def test_loading_one_lod_reads_only_its_entries(small_sample):
    data = small_sample.read_bytes()
    counter = CountingFile(data)
    with Package.open(counter) as pkg:
        sizes = {e.name: e.size for e in pkg.reader.entries}
        expected = {i.uri for i in pkg.index.lod_data_items(pkg.index.select(lod="low_quality"))}
        before = counter.bytes_read
        low = Avatar.load(pkg, lod="low_quality")
    assert set(low.entries_read) == expected
    lod_bytes = sum(sizes[u] for u in expected)
    # Each entry costs its data plus a local header: well under 1.2x of what the LOD needs.
    assert counter.bytes_read - before < 1.2 * lod_bytes + 4096
    assert counter.bytes_read < len(data) / 5


def test_select_by_name_position_and_errors(small_sample):
    with Package.open(small_sample) as pkg:
        ix = pkg.index
        assert ix.select(lod=1).lod.name == "low_quality"
        assert ix.select(asset="body", lod="high_quality").lod_index == 0
        assert ix.select(asset=0).asset.name == "body"
        with pytest.raises(UsageError, match="LODs: high_quality, low_quality"):
            ix.select(lod="ultra")
        with pytest.raises(UsageError, match="no asset"):
            ix.select(asset="hat")


def test_blendshape_deltas_are_targets_minus_base(small_sample):
    avatar = Avatar.load(small_sample)
    body = avatar.meshes[0]
    assert body.blendshapes is not None
    jaw = body.blendshapes.names.index("jawOpen")
    moved = np.abs(body.blendshapes.deltas[jaw]).max(axis=1) > 0
    # jawOpen moves the chin down.
    assert body.blendshapes.deltas[jaw][moved][:, 1].mean() < 0


def test_top_k_influences_renormalise_and_sort():
    dense = np.array([[0.1, 0.5, 0.2, 0.15, 0.05], [0, 0, 0, 0, 1.0], [0, 0, 0, 0, 0]], dtype=np.float32)
    idx, w = top_k_influences(dense, 2)
    assert idx[0].tolist() == [1, 2]
    np.testing.assert_allclose(w[0], [0.5 / 0.7, 0.2 / 0.7], rtol=1e-6)
    assert idx[1, 0] == 4 and w[1, 0] == 1.0
    assert w[2].sum() == 0
    idx, w = top_k_influences(dense[:, :2], 4)  # fewer joints than k: padded with zero weights
    assert idx.shape == (3, 4) and w[0, 2:].sum() == 0


# --- producer variants (ARF-RESEARCH.md section 7.4, ARF.md section 9) -----------------------

TRI = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.float32)
FACES = np.array([0, 1, 2, 1, 3, 2], dtype=np.uint32)


def _write(tmp_path, doc, files):
    p = tmp_path / "p.arf"
    write_package(p, {"arf.json": json.dumps(doc).encode(), **files})
    return p


def _b2a_doc(rows):
    """blender2arf's shapes: defects 1-5 of ARF-RESEARCH.md section 7.4."""
    parent_t = [1.0, 0, 0, 0, 0, 1.0, 0, 1.0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]  # armature space: y = 1
    child_t = [1.0, 0, 0, 0, 0, 1.0, 0, 1.5, 0, 0, 1.0, 0, 0, 0, 0, 1.0]  # armature space: y = 1.5
    return {
        "preamble": {"signature": "ARF", "version": "1.0", "supportedAnimations": {"proprietaryAnimations": []}},
        "metadata": {"name": "Imed", "id": "u", "age": 25, "gender": "unspecified"},
        "structure": {"assets": [{"name": "body", "id": 0, "lods": [
            {"name": "high_quality", "skins": [0], "meshes": [0], "skeletons": [0], "blendshapeSets": [0]}]}]},
        "components": {
            "skeletons": [{"name": "Armature", "id": 0, "root": 0, "joints": [0, 1]}],
            "nodes": [
                {"name": "Hip", "id": 0, "transform": parent_t, "translation": [0, 1, 0], "rotation": [0, 1, 0, 0],
                 "children": [1]},
                {"name": "Spine", "id": 1, "parent": 0, "transform": child_t, "translation": [0, 0.5, 0],
                 "rotation": [1, 0, 0, 0]},
            ],
            "meshes": [{"name": "Body", "id": 0, "path": "meshes/Body", "data": [0]}],
            "skins": [{"id": 0, "name": "Body_skin", "mapping": [], "skeleton": 0, "mesh": 0, "weights": [1, 2]}],
            "blendshapeSets": [{"name": "Body_blendshapes", "id": 0, "shapes": [1, 2], "baseMesh": 0}],
        },
        "data": [
            {"id": 0, "name": "Body", "type": "model/gltf-binary", "uri": "meshes/Body.glb", "transform": IDENTITY},
            {"id": 1, "name": "Body_skin_joints", "type": "application/mpeg.arf.dense", "uri": "data/j.bin"},
            {"id": 2, "name": "Body_skin_weights", "type": "application/mpeg.arf.dense", "uri": "data/w.bin"},
            {"id": 4711, "name": "Smile", "type": "model/gltf-binary", "uri": "blendshapes/Body_Smile.glb"},
            {"id": 815, "name": "Blink", "type": "model/gltf-binary", "uri": "blendshapes/Body_Blink.glb"},
        ],
    }, rows


def _b2a_files(rows):
    joints = np.zeros((rows, 4), dtype=np.uint16)
    joints[:, 0] = [0, 0, 1, 1][:rows] + [1] * max(0, rows - 4)
    weights = np.zeros((rows, 4), dtype=np.float32)
    weights[:, 0] = 1.0
    smile = TRI + np.array([0, 0.1, 0], dtype=np.float32)
    return {
        "meshes/Body.glb": write_geometry_glb(TRI, FACES),
        "data/j.bin": encode_tensor(joints),
        "data/w.bin": encode_tensor(weights),
        "blendshapes/Body_Smile.glb": write_geometry_glb(smile, FACES),
        "blendshapes/Body_Blink.glb": write_geometry_glb(TRI, FACES),
    }


def test_blender2arf_package_loads_leniently_with_warnings(tmp_path):
    doc, rows = _b2a_doc(4)
    path = _write(tmp_path, doc, _b2a_files(rows))
    avatar = Avatar.load(path)
    messages = " | ".join(w.message for w in avatar.warnings)
    for fragment in ("two tensors", "derived from the rest pose", "both transform and TRS", "blender2arf"):
        assert fragment in messages
    body = avatar.meshes[0]
    assert body.blendshapes is not None and body.blendshapes.names == ["Smile", "Blink"]
    np.testing.assert_allclose(body.blendshapes.deltas[0][:, 1], 0.1, atol=1e-6)
    skel = avatar.skeletons[0]
    # Local transform rebuilt as inverse(parent.transform) . transform; the corrupted rotation is ignored.
    np.testing.assert_allclose(skel.rest_local[1][:3, 3], [0, 0.5, 0], atol=1e-9)
    np.testing.assert_allclose(skel.inverse_bind[1][:3, 3], [0, -1.5, 0], atol=1e-9)
    assert body.skin_joints is not None and body.skin_joints[:, 0].tolist() == [0, 0, 1, 1]
    with pytest.raises(DocumentInvalid):
        Package.open(path, mode="strict")


def test_blender2arf_split_vertices_are_not_skinned(tmp_path):
    doc, rows = _b2a_doc(3)  # Blender vertex count differs from the GLB's split vertices
    avatar = Avatar.load(_write(tmp_path, doc, _b2a_files(rows)))
    assert avatar.meshes[0].skin_weights is None
    assert any("not skinned" in w.message for w in avatar.warnings)


def _libarf_doc():
    return {
        "preamble": {"signature": "ARF", "version": "1.0", "supportedAnimations": {"bodyAnimations": ["arf-body-v1"]}},
        "metadata": {"name": "cm", "id": "x", "age": -1, "gender": "male"},
        "structure": {"assets": [{"id": 0, "name": "a", "lods": [{"name": "l0", "meshes": [0], "skins": [0],
                                                                 "skeletons": [0]}]}]},
        "components": {
            "nodes": [{"id": 0, "name": "root", "children": [1], "translation": [0, 90, 0]},
                      {"id": 1, "name": "top", "parent": 0, "translation": [0, 80, 0]}],
            "skeletons": [{"id": 0, "name": "s", "root": 0, "joints": [0, 1], "inverseBindMatrix": 3}],
            "meshes": [{"id": 0, "name": "m", "data": [0, 1]}],
            "skins": [{"id": 0, "name": "k", "skeleton": 0, "mesh": 0, "weights": 2}],
        },
        "data": [
            {"id": 0, "name": "pos", "type": "application/mpeg.arf.dense", "uri": "data/mesh_positions.bin"},
            {"id": 1, "name": "idx", "type": "application/mpeg.arf.dense", "uri": "data/mesh_indices.bin"},
            {"id": 2, "name": "w", "type": "application/mpeg.arf.sparse", "uri": "data/w.bin"},
            {"id": 3, "name": "ibm", "type": "application/mpeg.arf.dense", "uri": "data/ibm.bin"},
        ],
    }


def test_libarf_package_sparse_weights_tensor_mesh_and_centimetres(tmp_path):
    pos = np.array([[0, 0, 0], [10, 0, 0], [0, 170, 0]], dtype=np.float32)
    ibm = np.stack([np.eye(4), np.eye(4)]).astype(np.float32)
    ibm[0, 1, 3], ibm[1, 1, 3] = -90, -170
    files = {
        "data/mesh_positions.bin": encode_tensor(pos),
        "data/mesh_indices.bin": encode_tensor(np.array([[0, 1, 2]], dtype=np.uint32)),
        "data/w.bin": encode_sparse_weights(3, 2, np.array([5, 0, 2], dtype=np.uint32),
                                            np.array([1.0, 1.0, 1.0], dtype=np.float32)),
        "data/ibm.bin": encode_tensor(ibm.reshape(2, 16)),
        "animations/joints.bin": b"",
    }
    path = _write(tmp_path, _libarf_doc(), files)
    avatar = Avatar.load(path)
    body = avatar.meshes[0]
    assert body.skin_joints is not None and body.skin_joints[:, 0].tolist() == [0, 0, 1]
    assert any("centimetres" in w.message for w in avatar.warnings)
    assert any("libarf" in w.message for w in avatar.warnings)
    metres = Avatar.load(path, scale=0.01)
    np.testing.assert_allclose(metres.meshes[0].positions[2], [0, 1.7, 0], rtol=1e-6)
    np.testing.assert_allclose(metres.skeletons[0].inverse_bind[1][1, 3], -1.7, rtol=1e-6)
    np.testing.assert_allclose(metres.skeletons[0].rest_local[1][1, 3], 0.8, rtol=1e-6)


def test_column_major_option(tmp_path):
    doc = _libarf_doc()
    col = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 90, 0, 1.0]  # translation in the last row
    doc["components"]["nodes"][0] = {"id": 0, "name": "root", "children": [1], "transform": col}
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)
    files = {
        "data/mesh_positions.bin": encode_tensor(pos),
        "data/mesh_indices.bin": encode_tensor(np.array([[0, 1, 2]], dtype=np.uint32)),
        "data/w.bin": encode_sparse_weights(3, 2, np.array([0, 2, 4], dtype=np.uint32), np.ones(3, np.float32)),
        "data/ibm.bin": encode_tensor(np.tile(np.eye(4, dtype=np.float32).reshape(1, 16), (2, 1))),
    }
    path = _write(tmp_path, doc, files)
    assert any("column-major" in w.message for w in parse_document(json.dumps(doc)).warnings)
    avatar = Avatar.load(path, matrix_order="column")
    np.testing.assert_allclose(avatar.skeletons[0].rest_local[0][:3, 3], [0, 90, 0])


def test_bad_geometry_is_refused(tmp_path):
    doc = _libarf_doc()
    files = {
        "data/mesh_positions.bin": encode_tensor(np.zeros((3, 3), np.float32)),
        "data/mesh_indices.bin": encode_tensor(np.array([[0, 1, 7]], dtype=np.uint32)),
        "data/w.bin": encode_sparse_weights(3, 2, np.array([0], dtype=np.uint32), np.ones(1, np.float32)),
        "data/ibm.bin": encode_tensor(np.zeros((2, 16), np.float32)),
    }
    with pytest.raises(MalformedError, match="index 7 >= vertex count 3"):
        Avatar.load(_write(tmp_path, doc, files))
