"""Conversion rules the four sample models do not reach: every weight set, several primitives,
strips and fans, mirrored and scaled mesh nodes, identity IBMs, the glTF writer's scene parts."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from arfsec.animator import Animator
from arfsec.avatar import Avatar
from arfsec.codec.glb_writer import (
    AnimationData,
    ChannelData,
    MeshData,
    NodeData,
    PrimitiveData,
    SamplerData,
    SkinData,
    write_glb,
)
from arfsec.codec.gltf import load_gltf
from arfsec.exchange import ImportOptions, export_gltf, import_gltf
from arfsec.validate import validate_package
from tests.exchange.builder import Doc
from tests.exchange.conftest import errors_of, khronos_validate
from tests.exchange.reference import Reference

GRID = np.array([[x, y, 0.0] for y in (0.0, 1.0, 2.0, 3.0) for x in (0.0, 1.0)])
GRID_TRIS = np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4], [3, 5, 4], [4, 5, 6], [5, 7, 6]]).reshape(-1)


def write(tmp_path: Path, data: bytes, name: str, **opts: object) -> tuple[Path, Reference]:
    result = import_gltf(data, filename=f"{name}.glb", options=ImportOptions(age=30, **opts))  # type: ignore[arg-type]
    out = tmp_path / f"{name}.arf"
    result.write(out)
    report = validate_package(out, mode="strict")
    assert report.ok and report.warnings == [], (report.errors, report.warnings)
    return out, Reference(data)


def eight_influence_model() -> bytes:
    """8 joints in a chain, every vertex weighted over all 8 through JOINTS_0/1 (normalized ubyte
    weights that do not sum to exactly 1, as real exporters write them)."""
    d = Doc()
    n = GRID.shape[0]
    rng = np.random.default_rng(5)
    joints0 = np.tile(np.arange(4, dtype="<u1"), (n, 1))
    joints1 = np.tile(np.arange(4, 8, dtype="<u1"), (n, 1))
    w = rng.integers(1, 60, size=(n, 8)).astype("<u1")
    mesh = d.mesh(d.prim(GRID, GRID_TRIS, JOINTS_0=joints0, JOINTS_1=joints1))
    d.json["meshes"][mesh]["primitives"][0]["attributes"]["WEIGHTS_0"] = d.acc(w[:, :4], normalized=True)
    d.json["meshes"][mesh]["primitives"][0]["attributes"]["WEIGHTS_1"] = d.acc(w[:, 4:], normalized=True)
    chain = [d.node(translation=[0.0, 0.4, 0.0], rotation=[0.0, 0.0, float(np.sin(0.05 * k)),
                                                           float(np.cos(0.05 * k))]) for k in range(8)]
    for a, b in itertools.pairwise(chain):
        d.json["nodes"][a]["children"] = [b]
    skin_node = d.node(mesh=mesh, skin=0)
    d.json["skins"] = [{"joints": chain}]  # no inverseBindMatrices: identities
    times = d.acc(np.array([0.0, 1.0], dtype="<f4"), bounds=True)
    rot = d.acc(np.array([[0, 0, 0, 1], [0, 0, 0.3826834, 0.9238795]], dtype="<f4"))
    d.json["animations"] = [{"samplers": [{"input": times, "output": rot}],
                             "channels": [{"sampler": 0, "target": {"node": chain[3], "path": "rotation"}}]}]
    return d.glb([chain[0], skin_node])


def test_every_weight_set_is_summed_and_renormalised(tmp_path: Path) -> None:
    out, ref = write(tmp_path, eight_influence_model(), "eight", rate=4)
    avatar = Avatar.load(out, influences=8)
    (mesh,) = avatar.meshes
    assert mesh.skin_weights is not None and mesh.skin_weights.shape == (8, 8)
    np.testing.assert_allclose(mesh.skin_weights.sum(axis=1), 1.0, atol=1e-6)
    (node,) = ref.mesh_nodes()
    np.testing.assert_allclose(Animator(avatar).frame().positions, ref.positions(node), atol=1e-5)
    from arfsec.tracks import extract_track

    for frame in Animator(avatar).play(extract_track(out, "animation0")):
        np.testing.assert_allclose(frame.positions, ref.positions(node, 0, frame.time), atol=1e-4)


def test_primitives_strips_fans_and_mirrored_nodes(tmp_path: Path) -> None:
    d = Doc()
    strip = np.array([0, 1, 2, 3, 4, 5, 6, 7])
    fan_pos = np.array([[0, 0, 1.0], [1, 0, 1], [1, 1, 1], [0, 1, 1], [-1, 1, 1]])
    nrm = np.tile([0.0, 0.0, 1.0], (GRID.shape[0], 1)).astype("<f4")
    mesh = d.mesh(d.prim(GRID, strip, mode=5, NORMAL=nrm), d.prim(fan_pos, None, mode=6),
                  d.prim(GRID[:3], None, mode=1), name="parts")
    d.json["materials"] = [{"name": "red", "pbrMetallicRoughness": {"baseColorFactor": [1, 0, 0, 1]}}]
    d.json["meshes"][mesh]["primitives"][1]["material"] = 0
    mirrored = d.node(mesh=mesh, scale=[-1.0, 2.0, 1.0], translation=[0.0, 0.0, 5.0])
    result = import_gltf(d.glb([mirrored]), options=ImportOptions(age=30))
    assert any("mode 1" in w for w in result.warnings)  # lines are dropped, and said so
    out = tmp_path / "parts.arf"
    result.write(out)
    (mesh_data,) = Avatar.load(out).meshes
    assert mesh_data.vertex_count == 8 + 5 and mesh_data.faces.shape == (6 + 3, 3)
    # Baked world positions: x mirrored, y doubled, z moved.
    np.testing.assert_allclose(mesh_data.positions[:8], GRID * [-1, 2, 1] + [0, 0, 5], atol=1e-6)
    # A mirroring transform flips the winding, so the faces keep facing where the normals point.
    tri = mesh_data.positions[mesh_data.faces[0]].astype(np.float64)
    face_normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    assert float(face_normal @ [0.0, 0.0, 1.0]) > 0  # the baked normal: (0, 0, 1) stays (0, 0, 1)
    gl = load_gltf(export_gltf(out).glb)
    assert [p.material for p in gl.mesh_primitives(0)] == [None, 0]
    assert gl.json["materials"][0]["name"] == "red"


def test_writer_scene_parts_are_checked() -> None:
    mesh = MeshData(primitives=[PrimitiveData(positions=GRID, indices=GRID_TRIS, joints=np.zeros((8, 4), int),
                                              weights=np.tile([1.0, 0, 0, 0], (8, 1)))])
    nodes = [NodeData(name="root", children=[1]), NodeData(name="bone"), NodeData(mesh=0, skin=0)]
    anim = AnimationData(samplers=[SamplerData([0.0, 1.0], [[0, 0, 0, 1], [0, 0, 0.6, 0.8]])],
                         channels=[ChannelData(0, 1, "rotation")], name="a")
    data = write_glb([mesh], nodes=nodes, skins=[SkinData(joints=[1], inverse_bind_matrices=np.eye(4)[None])],
                     animations=[anim])
    assert data == write_glb([mesh], nodes=nodes, skins=[SkinData(joints=[1], inverse_bind_matrices=np.eye(4)[None])],
                             animations=[anim])
    gl = load_gltf(data)
    assert gl.json["scenes"] == [{"nodes": [0, 2]}] and gl.json["nodes"][0]["children"] == [1]
    assert len(data) % 4 == 0 and all(v["byteOffset"] % 4 == 0 for v in gl.json["bufferViews"])
    bad = [
        dict(nodes=[NodeData(children=[1]), NodeData(children=[0])]),  # a cycle
        dict(nodes=[NodeData(children=[1]), NodeData(), NodeData(children=[1])]),  # two parents
        dict(nodes=nodes, skins=[SkinData(joints=[1, 1])]),
        dict(nodes=nodes, skins=[SkinData(joints=[1])], animations=[AnimationData(
            samplers=[SamplerData([1.0, 0.5], [[0, 0, 0, 1]] * 2)], channels=[ChannelData(0, 1, "rotation")])]),
        dict(nodes=nodes, skins=[SkinData(joints=[1])], animations=[AnimationData(
            samplers=[SamplerData([0.0, 1.0], [[0, 0, 0, 2]] * 2)], channels=[ChannelData(0, 1, "rotation")])]),
        dict(nodes=nodes, skins=[SkinData(joints=[1])], animations=[AnimationData(
            samplers=[SamplerData([0.0], [[0, 0, 0]])], channels=[ChannelData(0, 2, "weights")])]),
        dict(skins=[SkinData(joints=[0])]),  # skins need nodes
    ]
    for kwargs in bad:
        with pytest.raises(ValueError):
            write_glb([mesh], **kwargs)  # type: ignore[arg-type]


def test_hand_built_models_export_cleanly(tmp_path: Path) -> None:
    out, _ = write(tmp_path, eight_influence_model(), "eight")
    glb = tmp_path / "eight.glb"
    glb.write_bytes(export_gltf(out).glb)
    (report,) = khronos_validate([glb])
    assert errors_of(report) == []
