"""glTF animations converted to AAU tracks deform like glTF says (issue 4's acceptance test too).

The posed vertices come from the ARF package alone (`Avatar.load` + `Animator` playing the
stored track), the expected ones from the plain reference (tests/exchange/reference.py) reading
the original glTF at the same times.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from arfsec.animate.pose import PoseSolver
from arfsec.animate.skin import SkinKernel
from arfsec.animator import Animator
from arfsec.avatar import Avatar
from arfsec.exchange import ImportOptions, import_gltf
from arfsec.exchange.animation import Sampler, decompose, matrix_to_quat
from arfsec.stream import decode_stream
from arfsec.tracks import extract_track, list_tracks
from tests.codec.gltf_factory import glb
from tests.exchange.conftest import SKINNED, Converter, model_path
from tests.exchange.reference import Reference, quat_matrix, slerp

TOL = 1e-4


def frames_vs_reference(package: Path, src: bytes, note: str = "") -> int:
    """Play the package's one stored track (converted from glTF animation 0); compare every
    frame with the reference at the frame's time. Returns the number of frames checked."""
    ref = Reference(src)
    (node,) = ref.mesh_nodes()
    (info,) = list_tracks(package).tracks
    animator = Animator(Avatar.load(package))
    checked = 0
    for frame in animator.play(extract_track(package, info.name)):
        expected = ref.positions(node, 0, frame.time)
        err = float(np.abs(frame.positions - expected).max())
        assert err < TOL, f"{info.name}{note} at t={frame.time}: {err}"
        checked += 1
    return checked


@pytest.mark.parametrize("name", SKINNED)
def test_skinned_model_animation_matches_gltf(gltf_dir: Path, converter: Converter, name: str) -> None:
    src = model_path(gltf_dir, name)
    conv = converter.get(src)
    (track,) = conv.result.tracks
    assert track.profile == "urn:mpeg:avatar:animation:body:2024"
    checked = frames_vs_reference(conv.package, src.read_bytes())
    assert checked == track.frames >= 2


def test_resampled_animation_matches_between_keys(gltf_dir: Path, converter: Converter) -> None:
    """At 60 Hz most frames fall between keys: slerp and lerp are checked, not only the keys."""
    src = model_path(gltf_dir, "SimpleSkin")
    conv = converter.get(src, ImportOptions(age=30, rate=60))
    (track,) = conv.result.tracks
    assert track.timescale == 60 and track.frames == 331  # 0 .. 5.5 s
    assert frames_vs_reference(conv.package, src.read_bytes(), " @60Hz") == 331


def test_simplemorph_weights_animation(gltf_dir: Path, converter: Converter) -> None:
    src = model_path(gltf_dir, "SimpleMorph")
    conv = converter.get(src, ImportOptions(age=30, rate=10))
    (track,) = conv.result.tracks
    assert track.profile == "urn:arfsec:framework:arf:blendshapes" and track.shapes == 2
    assert frames_vs_reference(conv.package, src.read_bytes()) == 41


def test_pose_solver_and_skin_kernel_path(gltf_dir: Path, converter: Converter) -> None:
    """The same result without the Animator: decoded JOINT units -> PoseSolver -> SkinKernel."""
    src = model_path(gltf_dir, "RiggedFigure")
    conv = converter.get(src)
    avatar = Avatar.load(conv.package)
    (mesh,) = avatar.meshes
    assert mesh.skin_joints is not None and mesh.skin_weights is not None and mesh.skeleton is not None
    sk = avatar.skeletons[mesh.skeleton]
    solver = PoseSolver(sk.parents, sk.rest_local, sk.pre, sk.inverse_bind)
    kernel = SkinKernel(mesh.skin_joints, mesh.skin_weights, sk.joint_count, backend="numpy")
    ref = Reference(src.read_bytes())
    (node,) = ref.mesh_nodes()
    units = decode_stream(extract_track(conv.package, "animation0")).units
    timescale = units[0].timescale  # type: ignore[union-attr]
    out = np.empty_like(mesh.positions)
    for unit in units[1:]:
        solver.set_local(unit.indices, unit.matrices)  # type: ignore[union-attr]
        kernel.apply(solver.solve(), mesh.positions, out)
        t = unit.timestamp / timescale
        np.testing.assert_allclose(out, ref.positions(node, 0, t), atol=TOL)


# --- samplers on hand-made models ---------------------------------------------------------------


def two_bone_model(interpolation: str, times: list[float], rotations: list[list[float]],
                   translations: list[list[float]] | None = None) -> bytes:
    """A 2-joint strip (6 vertices) with an animated second joint; samplers of one kind."""
    pos = np.array([[x, y, 0] for y in (0.0, 1.0, 2.0) for x in (-0.2, 0.2)], dtype="<f4")
    idx = np.array([0, 1, 2, 1, 3, 2, 2, 3, 4, 3, 5, 4], dtype="<u2")
    joints = np.array([[0, 1, 0, 0]] * 6, dtype="<u2")
    w = np.array([[1, 0, 0, 0], [1, 0, 0, 0], [0.5, 0.5, 0, 0], [0.5, 0.5, 0, 0], [0, 1, 0, 0], [0, 1, 0, 0]],
                 dtype="<f4")
    ibm = np.stack([np.eye(4), np.eye(4)]).astype("<f4")
    ibm[1, 3, 1] = -1.0  # column-major: translation (0, -1, 0) in the last column
    t = np.array(times, dtype="<f4")
    rot = np.array(rotations, dtype="<f4")
    blobs = [pos, idx, joints, w, ibm, t, rot]
    if translations is not None:
        blobs.append(np.array(translations, dtype="<f4"))
    bin_data = b""
    views = []
    for b in blobs:
        bin_data += b"\0" * (-len(bin_data) % 4)
        views.append({"buffer": 0, "byteOffset": len(bin_data), "byteLength": b.nbytes})
        bin_data += b.tobytes()
    per = 3 if interpolation == "CUBICSPLINE" else 1
    acc = [
        {"bufferView": 0, "componentType": 5126, "count": 6, "type": "VEC3", "min": [-0.2, 0, 0], "max": [0.2, 2, 0]},
        {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"},
        {"bufferView": 2, "componentType": 5123, "count": 6, "type": "VEC4"},
        {"bufferView": 3, "componentType": 5126, "count": 6, "type": "VEC4"},
        {"bufferView": 4, "componentType": 5126, "count": 2, "type": "MAT4"},
        {"bufferView": 5, "componentType": 5126, "count": len(times), "type": "SCALAR",
         "min": [min(times)], "max": [max(times)]},
        {"bufferView": 6, "componentType": 5126, "count": len(times) * per, "type": "VEC4"},
    ]
    samplers = [{"input": 5, "output": 6, "interpolation": interpolation}]
    channels = [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}]
    if translations is not None:
        acc.append({"bufferView": 7, "componentType": 5126, "count": len(times) * per, "type": "VEC3"})
        samplers.append({"input": 5, "output": 7, "interpolation": interpolation})
        channels.append({"sampler": 1, "target": {"node": 2, "path": "translation"}})
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0, "skin": 0}, {"children": [2], "translation": [0, 0, 0]},
                  {"translation": [0, 1, 0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 2, "WEIGHTS_0": 3}, "indices": 1}]}],
        "skins": [{"joints": [1, 2], "inverseBindMatrices": 4}],
        "animations": [{"name": f"{interpolation.lower()}-test", "samplers": samplers, "channels": channels}],
        "accessors": acc, "bufferViews": views, "buffers": [{"byteLength": len(bin_data)}],
    }
    return glb(doc, bin_data)


def q_axis(angle: float, axis: str = "z") -> list[float]:
    s, c = np.sin(angle / 2), np.cos(angle / 2)
    return {"x": [s, 0, 0, c], "y": [0, s, 0, c], "z": [0, 0, s, c]}[axis]


@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP", "CUBICSPLINE"])
def test_interpolation_modes_between_keys(tmp_path: Path, interpolation: str) -> None:
    times = [0.0, 0.5, 1.25]
    keys = [q_axis(0.0), q_axis(1.2), q_axis(-0.7, "x")]
    moves = [[0, 1, 0], [0.3, 1.2, 0], [0, 0.8, 0.4]]
    if interpolation == "CUBICSPLINE":
        rot = [v for q in keys for v in ([0.1, 0, 0.2, 0], q, [0, 0.3, 0, -0.1])]
        tra = [v for m in moves for v in ([0.5, 0, 0], m, [0, -0.4, 0.2])]
    else:
        rot, tra = keys, moves
    data = two_bone_model(interpolation, times, rot, tra)
    result = import_gltf(data, options=ImportOptions(age=30, rate=20))
    out = tmp_path / f"{interpolation}.arf"
    result.write(out)
    (track,) = result.tracks
    assert track.name == f"{interpolation.lower()}-test" and track.frames == 26
    frames_vs_reference(out, data, f" {interpolation}")


def test_sampler_evaluation_matches_the_reference_formulas() -> None:
    times = np.array([0.0, 1.0, 3.0])
    q = np.array([q_axis(0.0), q_axis(2.0, "y"), q_axis(-1.0, "x")], dtype=np.float64)
    s = Sampler(times, q, "LINEAR", rotation=True)
    for t in (-1.0, 0.0, 0.25, 1.0, 2.2, 3.0, 9.0):
        k = 0 if t < 1 else 1
        u = min(max((t - times[k]) / (times[k + 1] - times[k]), 0), 1)
        np.testing.assert_allclose(s.evaluate([t])[0], slerp(list(q[k]), list(q[k + 1]), u), atol=1e-12)
    step = Sampler(times, np.array([[1.0], [2.0], [3.0]]), "STEP")
    assert step.evaluate([0.0, 0.99, 1.0, 2.9, 3.5]).ravel().tolist() == [1, 1, 2, 2, 3]


def test_matrix_to_quat_and_decompose_invert_compose() -> None:
    rng = np.random.default_rng(7)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    r = np.array([quat_matrix(list(x)) for x in q])
    got = matrix_to_quat(r)
    np.testing.assert_allclose(np.abs(np.sum(got * q, axis=1)), 1.0, atol=1e-12)
    from arfsec.animate.transforms import compose_trs

    t, s = rng.normal(size=(200, 3)), rng.uniform(0.2, 3, size=(200, 3)) * rng.choice([-1, 1], size=(200, 3))
    m = compose_trs(t, q, s)
    t2, q2, s2, err = decompose(m)
    assert float(err.max()) < 1e-9
    np.testing.assert_allclose(compose_trs(t2, q2, s2), m, atol=1e-9)


def test_animated_non_joint_ancestor_becomes_a_zero_weight_joint(tmp_path: Path) -> None:
    """An animated node above the skeleton (an armature object) still moves the mesh."""
    data = two_bone_model("LINEAR", [0.0, 1.0], [q_axis(0.0), q_axis(0.9)])
    gl = json.loads(data[20:20 + int.from_bytes(data[12:16], "little")])
    bin_data = data[28 + int.from_bytes(data[12:16], "little"):]
    gl["nodes"].append({"children": [1], "name": "Armature"})
    gl["scenes"][0]["nodes"] = [0, 3]
    gl["animations"][0]["channels"][0]["target"]["node"] = 3  # rotate the armature, not the bone
    src = glb(gl, bin_data)
    result = import_gltf(src, options=ImportOptions(age=30, rate=8))
    (skel,) = result.document.components.skeletons or []
    assert skel.joints == [1, 2, 3]
    assert any("became joints" in w for w in result.warnings)
    out = tmp_path / "armature.arf"
    result.write(out)
    assert frames_vs_reference(out, src) == 9


def test_animated_unskinned_mesh_node_is_skinned_to_itself(tmp_path: Path) -> None:
    """Rigid animation of an unskinned mesh node: the node becomes the one joint of a skeleton
    and the mesh follows it (it used to be skipped)."""
    data = two_bone_model("LINEAR", [0.0, 1.0], [q_axis(0.0), q_axis(0.9)])
    gl = json.loads(data[20:20 + int.from_bytes(data[12:16], "little")])
    bin_data = data[28 + int.from_bytes(data[12:16], "little"):]
    del gl["nodes"][0]["skin"]
    del gl["skins"]
    attrs = gl["meshes"][0]["primitives"][0]["attributes"]
    del attrs["JOINTS_0"], attrs["WEIGHTS_0"]
    gl["nodes"][0]["translation"] = [0.5, 0.0, 0.0]
    gl["animations"][0]["channels"][0]["target"]["node"] = 0
    src = glb(gl, bin_data)
    result = import_gltf(src, options=ImportOptions(age=30, rate=8))
    (skel,) = result.document.components.skeletons or []
    assert skel.joints == [0] and skel.name == "rigid_attachments"
    assert any("rides on bone nodes[0]" in w for w in result.warnings)
    out = tmp_path / "rigid.arf"
    result.write(out)
    assert frames_vs_reference(out, src) == 9
