"""The four Khronos sample models load with exactly the counts SOURCES.md lists."""

from __future__ import annotations

import base64
import copy
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from arfsec.codec import GltfAsset, load_gltf
from tests.codec.gltf_factory import glb


@dataclass(frozen=True)
class Expected:
    name: str
    vertices: int
    joints: int | None  # skin joint count
    targets: int
    indices: int | None = None


MODELS = [
    Expected("RiggedSimple", 160, 2, 0, 564),
    Expected("RiggedFigure", 370, 19, 0, 768),
    Expected("SimpleSkin", 10, 2, 0, 24),
    Expected("SimpleMorph", 3, None, 2, 3),
]


def load_model(gltf_dir: Path, name: str) -> GltfAsset:
    warnings: list[str] = []
    asset = load_gltf((gltf_dir / name / f"{name}.gltf").read_bytes(), where=name,
                      warn=warnings.append)
    assert warnings == []
    return asset


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_model_counts(gltf_dir: Path, model: Expected) -> None:
    asset = load_model(gltf_dir, model.name)
    (prim,) = asset.mesh_primitives(0)
    assert prim.positions.shape == (model.vertices, 3)
    assert prim.positions.dtype == np.float32
    assert prim.vertex_count == model.vertices
    assert len(prim.targets) == model.targets
    assert prim.indices is not None and prim.indices.dtype == np.uint32
    assert prim.indices.size == model.indices
    assert int(prim.indices.max()) < model.vertices
    assert prim.mode == 4
    skins = asset.json.get("skins", [])
    if model.joints is None:
        assert skins == [] and prim.joints == [] and prim.weights == []
        return
    (skin,) = skins
    assert len(skin["joints"]) == model.joints
    (joints,) = prim.joints
    (weights,) = prim.weights
    assert joints.shape == (model.vertices, 4) and joints.dtype == np.uint16
    assert int(joints.max()) < model.joints
    assert weights.dtype == np.float32
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=2e-3)


@pytest.mark.parametrize("name", ["RiggedSimple", "RiggedFigure", "SimpleSkin"])
def test_inverse_bind_matrices_are_affine_when_read_row_major(gltf_dir: Path, name: str) -> None:
    asset = load_model(gltf_dir, name)
    skin = asset.json["skins"][0]
    stored = asset.accessor(skin["inverseBindMatrices"])  # glTF column-major storage
    assert stored.shape == (len(skin["joints"]), 4, 4)
    row_major = stored.transpose(0, 2, 1)
    np.testing.assert_array_equal(row_major[:, 3, :], np.tile([0, 0, 0, 1], (len(stored), 1)))
    np.testing.assert_array_equal(asset.matrices(skin["inverseBindMatrices"]), row_major)
    # The column-major 16 floats as written in the file: translation at 12..14.
    flat = stored.reshape(len(stored), 16)
    np.testing.assert_array_equal(flat[:, [3, 7, 11, 15]], np.tile([0, 0, 0, 1], (len(flat), 1)))


def test_simple_morph_targets_are_displacements(gltf_dir: Path) -> None:
    asset = load_model(gltf_dir, "SimpleMorph")
    (prim,) = asset.mesh_primitives(0)
    assert [sorted(t) for t in prim.targets] == [["POSITION"], ["POSITION"]]
    # Both targets move only the apex (0.5, 0.5, 0): to (-0.5, 1.5) and to (1.5, 1.5).
    np.testing.assert_array_equal(prim.positions, [[0, 0, 0], [1, 0, 0], [0.5, 0.5, 0]])
    np.testing.assert_array_equal(prim.targets[0]["POSITION"], [[0, 0, 0], [0, 0, 0],
                                                                [-1, 1, 0]])
    np.testing.assert_array_equal(prim.targets[1]["POSITION"], [[0, 0, 0], [0, 0, 0],
                                                                [1, 1, 0]])
    assert asset.json["meshes"][0]["weights"] == [0.5, 0.5]
    assert asset.morph_target_names(0) is None


def test_every_accessor_of_every_model_decodes_within_its_min_max(gltf_dir: Path) -> None:
    for model in MODELS:
        asset = load_model(gltf_dir, model.name)
        for i, acc in enumerate(asset.json["accessors"]):
            arr = asset.accessor(i)
            assert arr.shape[0] == acc["count"]
            if "min" in acc and "max" in acc:
                flat = arr.reshape(acc["count"], -1)
                assert (flat.min(axis=0) >= np.array(acc["min"], dtype=np.float32) - 1e-6).all()
                assert (flat.max(axis=0) <= np.array(acc["max"], dtype=np.float32) + 1e-6).all()


def test_animation_sampler_accessors_decode(gltf_dir: Path) -> None:
    asset = load_model(gltf_dir, "RiggedSimple")
    sampler = asset.json["animations"][0]["samplers"][0]
    times = asset.accessor(sampler["input"])
    assert times.shape == (50,) and bool(np.all(np.diff(times) > 0))


def test_same_model_as_glb_gives_the_same_arrays(gltf_dir: Path) -> None:
    """Repack the single-buffer model into a GLB BIN chunk: the GLB path on real data."""
    text = (gltf_dir / "RiggedFigure" / "RiggedFigure.gltf").read_text()
    doc = json.loads(text)
    (buffer,) = doc["buffers"]
    payload = base64.b64decode(buffer["uri"].split(",", 1)[1])
    glb_doc = copy.deepcopy(doc)
    del glb_doc["buffers"][0]["uri"]
    from_glb = load_gltf(glb(glb_doc, payload)).mesh_primitives(0)[0]
    from_text = load_gltf(text.encode()).mesh_primitives(0)[0]
    np.testing.assert_array_equal(from_glb.positions, from_text.positions)
    np.testing.assert_array_equal(from_glb.joints[0], from_text.joints[0])
    assert from_glb.indices is not None and from_text.indices is not None
    np.testing.assert_array_equal(from_glb.indices, from_text.indices)
