"""`import_file` on the real Khronos and VRM assets: strict validity, structure, rest pose, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from arfsec.animator import Animator
from arfsec.avatar import Avatar
from arfsec.codec.gltf import load_gltf
from arfsec.codec.tensor import decode_tensor
from arfsec.container import ZipReader
from arfsec.exchange import ImportOptions, import_file, import_gltf
from arfsec.package import Package
from arfsec.validate import validate_package
from tests.exchange.conftest import GLTF_MODELS, SKINNED, VRM_MODELS, Converter, model_path
from tests.exchange.reference import Reference


@pytest.mark.parametrize("name", GLTF_MODELS)
def test_gltf_models_import_and_validate_strictly(gltf_dir: Path, converter: Converter, name: str) -> None:
    conv = converter.get(model_path(gltf_dir, name))
    report = validate_package(conv.package, mode="strict")
    assert report.ok, report.errors
    assert report.warnings == [], report.warnings  # --age given: nothing to report
    assert report.lods_checked == 1
    assert report.streams_checked == len(conv.result.tracks) == 1


@pytest.mark.parametrize("name", VRM_MODELS)
def test_vrm_models_import_and_validate_strictly(vrm_dir: Path, converter: Converter, name: str) -> None:
    conv = converter.get(vrm_dir / f"{name}.vrm")
    report = validate_package(conv.package, mode="strict")
    assert report.ok and report.warnings == [], (report.errors, report.warnings)
    assert conv.result.source_format == "VRM 1.0"


def test_unknown_age_is_the_only_strict_warning(gltf_dir: Path, converter: Converter) -> None:
    conv = converter.get(model_path(gltf_dir, "SimpleSkin"), ImportOptions())
    report = validate_package(conv.package, mode="strict")
    assert report.ok
    assert [w.code for w in report.warnings] == ["age_unknown"]
    assert conv.result.document.metadata.age == -1


@pytest.mark.parametrize("name", [*GLTF_MODELS, "vrm"])
def test_import_is_deterministic(gltf_dir: Path, vrm_dir: Path, tmp_path: Path, name: str) -> None:
    src = vrm_dir / f"{VRM_MODELS[0]}.vrm" if name == "vrm" else model_path(gltf_dir, name)
    a, b = tmp_path / "a.arf", tmp_path / "b.arf"
    ra = import_file(src, a)
    import_file(src, b)
    assert a.read_bytes() == b.read_bytes()
    # The id is a function of the input bytes alone.
    again = import_gltf(src.read_bytes(), filename="other-name.gltf")
    assert again.document.metadata.id == ra.document.metadata.id


def test_nodes_keep_the_gltf_tree_and_matrices_become_row_major(gltf_dir: Path, converter: Converter) -> None:
    src = model_path(gltf_dir, "RiggedSimple")
    conv = converter.get(src)
    gl = json.loads(src.read_bytes())
    nodes = conv.result.document.components.nodes
    assert nodes is not None and [n.id for n in nodes] == list(range(len(gl["nodes"])))
    for n, g in zip(nodes, gl["nodes"], strict=True):
        assert n.name == g["name"]
        assert (n.children or []) == g.get("children", [])
        if "matrix" in g:
            assert n.transform is not None
            np.testing.assert_array_equal(np.reshape(n.transform, (4, 4)), np.reshape(g["matrix"], (4, 4)).T)
        else:
            assert n.translation == g.get("translation") and n.rotation == g.get("rotation")
    assert nodes[4].parent == 3 and nodes[3].parent == 1 and nodes[0].parent is None


@pytest.mark.parametrize("name", SKINNED)
def test_skin_tensors(gltf_dir: Path, converter: Converter, name: str) -> None:
    src = model_path(gltf_dir, name)
    conv = converter.get(src)
    asset = load_gltf(src.read_bytes())
    skin = asset.json["skins"][0]
    doc = conv.result.document
    (skel,) = doc.components.skeletons or []
    assert skel.joints == skin["joints"]  # joint order = glTF skin order
    with Package.open(conv.package) as pkg:
        ibm = decode_tensor(pkg.read_item(skel.inverseBindMatrix))  # type: ignore[arg-type]
        (sk,) = doc.components.skins or []
        weights = decode_tensor(pkg.read_item(sk.weights))  # type: ignore[arg-type]
    expected = asset.accessor(skin["inverseBindMatrices"]).transpose(0, 2, 1).reshape(-1, 16)
    expected[:, 12:] = (0, 0, 0, 1)
    assert ibm.dtype == np.float32 and ibm.shape == (len(skin["joints"]), 16)
    np.testing.assert_array_equal(ibm, expected)
    (prim,) = asset.mesh_primitives(0)
    assert weights.dtype == np.float32 and weights.shape == (prim.vertex_count, len(skin["joints"]))
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    v = int(np.argmax(prim.weights[0].max(axis=1) < 1))  # a vertex with several influences
    for j, w in zip(prim.joints[0][v], prim.weights[0][v], strict=True):
        if w:
            assert abs(weights[v, j] - w / prim.weights[0][v].sum()) < 1e-6


@pytest.mark.parametrize("name", GLTF_MODELS)
def test_rest_pose_equals_the_gltf_rest_pose(gltf_dir: Path, converter: Converter, name: str) -> None:
    src = model_path(gltf_dir, name)
    conv = converter.get(src)
    ref = Reference(src.read_bytes())
    (node,) = ref.mesh_nodes()
    # ARF has no default morph weights: compare with the glTF pose at weight 0.
    expected = ref.positions(node, weights=[0.0, 0.0] if name == "SimpleMorph" else None)
    frame = Animator(Avatar.load(conv.package)).frame()
    np.testing.assert_allclose(frame.positions, expected, atol=1e-5)


@pytest.mark.parametrize("name", VRM_MODELS)
def test_vrm_meshes_on_bones_are_rigidly_skinned_in_place(vrm_dir: Path, converter: Converter, name: str) -> None:
    """These VRM meshes hang under humanoid bones without a skin: each becomes skinned to its
    bone with weight 1 (so it would follow the bone), baked where glTF shows it."""
    src = vrm_dir / f"{name}.vrm"
    conv = converter.get(src)
    ref = Reference(src.read_bytes())
    avatar = Avatar.load(conv.package)
    nodes = ref.mesh_nodes()
    assert len(avatar.meshes) == len(nodes)
    for mesh, node in zip(avatar.meshes, nodes, strict=True):
        assert mesh.skin_weights is not None and mesh.skeleton is not None
        np.testing.assert_allclose(mesh.skin_weights[:, 0], 1.0)
        np.testing.assert_allclose(mesh.positions, ref.positions(node), atol=1e-6)
        rest = Animator(avatar, mesh=mesh.name).frame().positions
        np.testing.assert_allclose(rest, ref.positions(node), atol=1e-5)
        assert mesh.uvs is not None and mesh.normals is not None
        np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-6)


def test_vrm_materials_and_images_travel_with_the_mesh(vrm_dir: Path, converter: Converter) -> None:
    conv = converter.get(vrm_dir / "VRMC_materials_mtoon_UV_Animation_Test.vrm")
    with ZipReader(conv.package) as z:
        glb = z.read("meshes/ScrollX.glb")
    gl = load_gltf(glb)
    (mat,) = gl.json["materials"]
    assert mat["name"] == "ScrollX" and "VRMC_materials_mtoon" in mat["extensions"]
    assert mat["pbrMetallicRoughness"]["baseColorTexture"] == {"index": 0}
    assert mat["extensions"]["VRMC_materials_mtoon"]["shadeMultiplyTexture"] == {"index": 0}
    assert set(gl.json["extensionsUsed"]) == {"KHR_materials_unlit", "VRMC_materials_mtoon"}
    (img,) = gl.images()
    assert img.mime_type == "image/png" and img.data is not None and img.data.startswith(b"\x89PNG")
    assert gl.json["samplers"] == [{"magFilter": 9729, "minFilter": 9985, "wrapS": 10497, "wrapT": 10497}]


def test_humanoid_bones_get_mapping_paths(vrm_dir: Path, converter: Converter) -> None:
    conv = converter.get(vrm_dir / "VRMC_materials_mtoon_UV_Animation_Test.vrm")
    nodes = {n.id: n for n in conv.result.document.components.nodes or []}
    assert nodes[52].name == "hips" and nodes[52].mapping == "/full_body/lower_body/pelvis"
    assert nodes[0].mapping == "/full_body/upper_body/head/eye_left"
    assert sum(1 for n in nodes.values() if n.mapping) == 53


def test_simplemorph_shapes_are_absolute_positions(gltf_dir: Path, converter: Converter) -> None:
    src = model_path(gltf_dir, "SimpleMorph")
    conv = converter.get(src)
    (prim,) = load_gltf(src.read_bytes()).mesh_primitives(0)
    avatar = Avatar.load(conv.package)
    (mesh,) = avatar.meshes
    assert mesh.blendshapes is not None and mesh.blendshapes.names == ["target_0", "target_1"]
    with Package.open(conv.package) as pkg:
        (bset,) = pkg.document.components.blendshapeSets or []
        assert bset.unknown_members()["defaultWeights"] == [0.5, 0.5]
        for k, shape in enumerate(bset.shapes):
            (sp,) = load_gltf(pkg.read_item(shape)).mesh_primitives(0)  # type: ignore[arg-type]
            np.testing.assert_allclose(sp.positions, prim.positions + prim.targets[k]["POSITION"], atol=0)
            assert sp.indices is not None and prim.indices is not None
            np.testing.assert_array_equal(sp.indices, prim.indices)
    np.testing.assert_allclose(mesh.blendshapes.deltas[1], prim.targets[1]["POSITION"], atol=1e-6)
