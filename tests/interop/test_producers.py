"""Packages written by libarf and by blender2arf (producers.py: their bytes, not our writer's)
load leniently with warnings, animate, and fail strict validation with the reasons."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from arfsec import Avatar, MalformedError, validate_package
from arfsec.cli import app
from arfsec.package import Package
from arfsec.tracks import check_stored_streams
from tests.interop.producers import (
    B2A_SHAPES,
    LIBARF_PARENTS,
    aau_config,
    aau_joint,
    build_b2a,
    build_libarf,
    libarf_rest,
    rot_x,
)

runner = CliRunner()


def _lbs(positions: np.ndarray, dense_w: np.ndarray, local: np.ndarray, parents: tuple[int, ...],
         ibm: np.ndarray) -> np.ndarray:
    """Independent linear blend skinning: G_j = G_parent . L_j, v' = sum_j w_vj G_j IBM_j v."""
    g = np.empty_like(local)
    for j, p in enumerate(parents):
        g[j] = local[j] if p < 0 else g[p] @ local[j]
    m = g @ ibm
    hom = np.concatenate([positions.astype(np.float64), np.ones((len(positions), 1))], axis=1)
    per_joint = np.einsum("jab,vb->vja", m, hom)[..., :3]
    return np.einsum("vj,vja->va", dense_w.astype(np.float64), per_joint)


def _messages(problems: list) -> str:  # type: ignore[type-arg]
    return "\n".join(f"{p.path}: {p.message}" for p in problems)


# --- libarf ---------------------------------------------------------------------------------


@pytest.fixture
def libarf(tmp_path: Path):  # type: ignore[no-untyped-def]
    return build_libarf(tmp_path / "avatar.arfz")


def test_libarf_bytes_are_the_writers_layout(libarf) -> None:  # type: ignore[no-untyped-def]
    with zipfile.ZipFile(libarf.path) as zf:
        names = zf.namelist()
        text = zf.read("arf.json").decode()
    assert names[:2] == ["arf.json", "id_map.txt"] and "animations/joints.bin" in names
    doc = json.loads(text)
    assert "id" not in doc["structure"]["assets"][0]
    assert set(doc["metadata"]) == {"name", "id"}
    assert doc["preamble"]["supportedAnimations"] == ["arf-body-v1", "arf-face-v1", "arf-landmark-v1"]
    assert '"translation": [0, 95, 0]' in text  # %.9g: whole numbers without a decimal point


# One row per variant libarf writes: (JSON path, fragment of the reason).
LIBARF_REASONS = [
    ("$.structure.assets[0].id", "asset has no id (libarf)"),
    ("$.metadata.age", "missing (libarf)"),
    ("$.metadata.gender", "missing (libarf)"),
    ("$.preamble.supportedAnimations", "a list of profiles (libarf)"),
    ("$.components.meshes[0].data", "plain tensors (libarf)"),
    ("$.components.skins[0].weights", "libarf sparse"),
    ("$.components.blendshapeSets[0].shapes", "one dense delta tensor"),
    ("$.components.nodes[1].parent", "does not list 1 in its children"),
]


@pytest.mark.parametrize(("path", "fragment"), LIBARF_REASONS, ids=[r[0] for r in LIBARF_REASONS])
def test_libarf_variant_warns_lenient_and_fails_strict(libarf, path: str, fragment: str) -> None:  # type: ignore[no-untyped-def]
    lenient = validate_package(libarf.path, mode="lenient")
    assert lenient.ok, _messages(lenient.errors)
    assert any(w.path == path and fragment in w.message for w in lenient.warnings), _messages(lenient.warnings)
    strict = validate_package(libarf.path, mode="strict")
    assert any(e.path == path and fragment in e.message for e in strict.errors), _messages(strict.errors)


def test_libarf_streams_are_checked_leniently_and_refused_strictly(libarf) -> None:  # type: ignore[no-untyped-def]
    report = validate_package(libarf.path)
    assert report.streams_checked == 3
    later = [w for w in report.warnings if w.path == "animations/joints.bin" and "first CONFIG governs" in w.message]
    # CONFIG 5 + 20 bytes, two JOINT units of 5 + 9 + 3 x 66 bytes: the later CONFIG starts at
    # 25 + 2 x 212 = 449, its timescale field at 449 + 5 + 4 + 1 + 11 = 470.
    assert later and "at byte offset 470" in later[0].message, _messages(report.warnings)
    with Package.open(libarf.path) as pkg:
        strict = check_stored_streams(pkg, mode="strict")
    assert any(e.path == "animations/joints.bin" and "changes the timescale from 30.0 to 60.0" in e.message
               for e in strict.errors), _messages(strict.errors)


def test_reserved_header_bit_is_reported_lenient_and_refused_strict(tmp_path: Path) -> None:
    pkg_path = build_libarf(tmp_path / "a.arfz", later_config=None)
    with zipfile.ZipFile(pkg_path.path) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()}
    data = bytearray(entries["animations/face.bin"])
    data[0] |= 1  # the CONFIG unit's reserved bit
    entries["animations/face.bin"] = bytes(data)
    bad = tmp_path / "b.arfz"
    with zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, content in entries.items():
            zf.writestr(name, content)
    report = validate_package(bad)
    assert report.ok and any(w.path == "animations/face.bin" and "reserved bit" in w.message
                             for w in report.warnings)
    with Package.open(bad) as pkg:
        strict = check_stored_streams(pkg, mode="strict")
    assert any(e.path == "animations/face.bin" and "reserved bit" in e.message and e.code == "reserved_header"
               for e in strict.errors)


def test_libarf_cli_validate_exit_codes(libarf) -> None:  # type: ignore[no-untyped-def]
    r = runner.invoke(app, ["validate", str(libarf.path)])
    assert r.exit_code == 0, r.output
    assert "warning" in r.output and "asset has no id" in r.output
    r = runner.invoke(app, ["validate", "--strict", str(libarf.path)])
    assert r.exit_code == 1
    assert "asset has no id (libarf)" in r.output


def test_libarf_avatar_loads_in_metres_with_scale(libarf) -> None:  # type: ignore[no-untyped-def]
    avatar = Avatar.load(libarf.path, scale=0.01)
    body = avatar.meshes[0]
    assert np.allclose(body.positions, libarf.positions * 0.01, atol=1e-7)
    assert body.skeleton == 0 and body.skin_weights is not None
    assert body.blendshapes is not None and body.blendshapes.deltas.shape == (2, 12, 3)
    assert np.allclose(body.blendshapes.deltas, libarf.deltas * 0.01, atol=1e-7)
    assert body.landmarks and body.landmarks[0].vertices is not None
    assert body.landmarks[0].vertices.tolist() == libarf.landmarks.tolist()
    assert body.textures and body.textures[0].target_names == ["tint0", "tint1"]
    assert all(mime == "image/png" and data.startswith(b"\x89PNG") for mime, data in body.textures[0].images)
    assert any("centimetres" in w.message for w in Avatar.load(libarf.path).warnings)


def test_libarf_joints_stream_animates_with_the_first_timescale(libarf, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "joints.npz"
    r = runner.invoke(app, ["animate", str(libarf.path), "animations/joints.bin", "-o", str(out), "--lenient"])
    assert r.exit_code == 0, r.output
    frames = np.load(out)
    assert frames["positions"].shape == (4, 12, 3)
    assert np.allclose(frames["times"], np.arange(4) / 30.0)  # the later CONFIG (60 Hz) is ignored
    ibm = np.linalg.inv(libarf_rest())
    for f, local in enumerate(libarf.frames):
        expected = _lbs(libarf.positions, libarf.weights, local, LIBARF_PARENTS, ibm)
        assert np.allclose(frames["positions"][f], expected, atol=1e-3), f
    assert not np.allclose(frames["positions"][3], libarf.positions, atol=1.0)  # the spine did bend
    strict = runner.invoke(app, ["animate", str(libarf.path), "animations/joints.bin", "-o", str(out)])
    assert strict.exit_code == 1 and "changes the timescale" in strict.output


def test_libarf_face_stream_animates(libarf, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "face.npz"
    r = runner.invoke(app, ["animate", str(libarf.path), "animations/face.bin", "-o", str(out)])
    assert r.exit_code == 0, r.output
    pos = np.load(out)["positions"]
    for f, (w0, w1) in enumerate(libarf.face_frames):
        expected = libarf.positions + w0 * libarf.deltas[0] + w1 * libarf.deltas[1]
        assert np.allclose(pos[f], expected, atol=1e-4), f


# --- blender2arf ----------------------------------------------------------------------------


@pytest.fixture
def b2a(tmp_path: Path):  # type: ignore[no-untyped-def]
    return build_b2a(tmp_path)


B2A_REASONS = [
    ("$.components.meshes[1].data[0]", "array position (blender2arf)"),
    ("$.components.blendshapeSets[0].shapes[2]", "meshes/Shirt.glb, the geometry of mesh 3"),
    ("$.components.blendshapeSets[0].shapes[0]", "data/Body_skin_joints.bin"),
    ("$.data[3].id", "duplicate data id 2"),
    ("$.components.skins[0].weights", "two tensors"),
    ("$.components.skeletons[0].inverseBindMatrix", "derived from the rest pose"),
    ("$.components.nodes[1]", "both transform and TRS"),
    ("$.components.animationLinks", "blender2arf's name"),
    ("$.data[0].transform", "blender2arf"),
    ("$.preamble.supportedAnimations.proprietaryAnimations", "CD placement"),
    ("$.structure.assets[0].lods[1].skins[0]", "which this LOD does not list"),
]


@pytest.mark.parametrize(("path", "fragment"), B2A_REASONS, ids=[r[0] for r in B2A_REASONS])
def test_b2a_variant_warns_lenient_and_fails_strict(b2a, path: str, fragment: str) -> None:  # type: ignore[no-untyped-def]
    lenient = validate_package(b2a.path, mode="lenient")
    assert lenient.ok, _messages(lenient.errors)
    assert any(w.path == path and fragment in w.message for w in lenient.warnings), _messages(lenient.warnings)
    strict = validate_package(b2a.path, mode="strict")
    assert any(e.path == path and fragment in e.message for e in strict.errors), _messages(strict.errors)


def test_b2a_shape_reference_names_both_items(b2a) -> None:  # type: ignore[no-untyped-def]
    report = validate_package(b2a.path)
    w = next(w for w in report.warnings if w.path == "$.components.blendshapeSets[0].shapes[2]")
    assert "'blendshapes/Body_Jaw_Open.glb'" in w.message and "meshes/Shirt.glb" in w.message


def test_b2a_cli_validate_exit_codes(b2a) -> None:  # type: ignore[no-untyped-def]
    assert runner.invoke(app, ["validate", str(b2a.path)]).exit_code == 0
    r = runner.invoke(app, ["validate", "--strict", str(b2a.path)])
    assert r.exit_code == 1 and "array position (blender2arf)" in r.output


def test_b2a_avatar_resolves_shapes_by_uri_and_skins_the_body(b2a) -> None:  # type: ignore[no-untyped-def]
    avatar = Avatar.load(b2a.path, asset="body")
    body = avatar.mesh("Body")
    assert np.allclose(body.positions, b2a.body_positions)
    assert body.blendshapes is not None
    assert body.blendshapes.names == list(B2A_SHAPES)
    for k, key in enumerate(B2A_SHAPES):
        assert np.allclose(body.blendshapes.deltas[k], b2a.shape_positions[key] - b2a.body_positions, atol=1e-6)
    assert body.skin_weights is not None and body.skeleton == 0
    sk = avatar.skeletons[0]
    assert np.allclose(sk.inverse_bind, np.linalg.inv(b2a.rest_global), atol=1e-9)
    shirt = Avatar.load(b2a.path, asset="shirt")
    assert shirt.meshes[0].skin_weights is None
    assert any("6 rows but the mesh has 8 vertices" in w.message for w in shirt.warnings)


def test_b2a_shape_id_hitting_another_shape_is_resolved_by_uri(tmp_path: Path) -> None:
    # The first shape's hash id is 3, which the set's counter uses for its third shape: by id it
    # names a GLB of the right type and topology, and only the uri says it is the wrong shape.
    pkg = build_b2a(tmp_path, shape_ids=(3, 7730, 5183))
    avatar = Avatar.load(pkg.path, asset="body")
    deltas = avatar.mesh("Body").blendshapes.deltas  # type: ignore[union-attr]
    assert np.allclose(deltas[2], pkg.shape_positions["Jaw_Open"] - pkg.body_positions, atol=1e-6)
    report = validate_package(pkg.path)
    assert report.ok, _messages(report.errors)
    w = next(w for w in report.warnings if w.path == "$.components.blendshapeSets[0].shapes[2]")
    assert "blendshapes/Body_Mouth_Smile_L.glb" in w.message and "'blendshapes/Body_Jaw_Open.glb'" in w.message


def test_b2a_animates_a_stream(b2a, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    rest = b2a.rest_global
    local_rest = np.stack([rest[0], np.linalg.inv(rest[0]) @ rest[1], np.linalg.inv(rest[1]) @ rest[2]])
    bent = local_rest.copy()
    bent[1] = local_rest[1] @ rot_x(30.0)
    stream = aau_config("urn:mpeg:avatar:animation:body:2024", 30.0) + aau_joint(0, 0, local_rest) + aau_joint(
        1, 0, bent)
    (tmp_path / "bend.aau").write_bytes(stream)
    out = tmp_path / "bend.npz"
    r = runner.invoke(app, ["animate", str(b2a.path), str(tmp_path / "bend.aau"), "-o", str(out),
                            "--asset", "body", "--lenient"])
    assert r.exit_code == 0, r.output
    pos = np.load(out)["positions"]
    dense_w = np.zeros((12, 3))
    np.add.at(dense_w, (np.repeat(np.arange(12), 4), b2a.joints.reshape(-1)), b2a.weights.reshape(-1))
    ibm = np.linalg.inv(rest)
    assert np.allclose(pos[0], b2a.body_positions, atol=1e-5)
    assert np.allclose(pos[1], _lbs(b2a.body_positions, dense_w, bent, (-1, 0, 1), ibm), atol=1e-5)
    assert not np.allclose(pos[1], pos[0], atol=1e-3)


def test_shape_id_hitting_a_glb_of_another_topology_falls_back_at_load(tmp_path: Path) -> None:
    """No blender2arf marks, so the id is taken; the loader finds 8 vertices where the base has 12
    and takes the item the naming pattern gives instead, naming both (lenient only)."""
    from tests.interop.producers import column_mesh, glb_b2a

    base, tri = column_mesh((0.0, 1.0, 2.0), 0.5)
    other, other_tri = column_mesh((0.0, 1.0), 0.5)
    smile = base.copy()
    smile[8:, 2] += 0.1
    n12, uv12 = np.tile([[0.0, 1.0, 0.0]], (12, 1)), np.zeros((12, 2))
    doc = {"preamble": {"signature": "ARF", "version": "1.0", "supportedAnimations": {}},
           "metadata": {"name": "x", "id": "x", "age": 30, "gender": "f"},
           "structure": {"assets": [{"id": 0, "name": "a", "lods": [{"name": "l", "meshes": [0],
                                                                        "blendshapeSets": [0]}]}]},
           "components": {"meshes": [{"id": 0, "name": "Body", "data": [0]}],
                          "blendshapeSets": [{"id": 0, "name": "s", "baseMesh": 0, "shapes": [7]}]},
           "data": [{"id": 0, "name": "Body", "type": "model/gltf-binary", "uri": "meshes/Body.glb"},
                    {"id": 7, "name": "prop", "type": "model/gltf-binary", "uri": "props/prop.glb"},
                    {"id": 9, "name": "Smile", "type": "model/gltf-binary", "uri": "blendshapes/Body_Smile.glb"}]}
    path = tmp_path / "x.arf"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("arf.json", json.dumps(doc))
        zf.writestr("meshes/Body.glb", glb_b2a("Body", base, n12, uv12, tri, material=False))
        zf.writestr("props/prop.glb", glb_b2a("prop", other, n12[:8], uv12[:8], other_tri, material=False))
        zf.writestr("blendshapes/Body_Smile.glb", glb_b2a("Body", smile, n12, uv12, tri, material=False))
    avatar = Avatar.load(path)
    assert np.allclose(avatar.meshes[0].blendshapes.deltas[0], smile - base)  # type: ignore[union-attr]
    w = [x for x in avatar.warnings if x.path == "$.components.blendshapeSets[?(@.id==0)].shapes[0]"]
    assert w and "props/prop.glb has 8 vertices" in w[0].message and "blendshapes/Body_Smile.glb" in w[0].message
    with pytest.raises(MalformedError, match="topology must match"):
        Avatar.load(Package.open(path, mode="strict"))


def test_b2a_with_lods_loads_every_lod(tmp_path: Path) -> None:
    """`--lods`: LOD GLBs listed by data id as meshes, one of them at the Shirt's array position."""
    pkg = build_b2a(tmp_path, lods=True)
    report = validate_package(pkg.path)
    assert report.ok, _messages(report.errors)
    assert report.lods_checked == 6
    reasons = {
        "$.components.meshes[2]": "lods/Body_LOD2.glb, level 2) as a mesh (blender2arf --lods)",
        "$.components.meshes[1].data[0]": "names data item 8 (lods/Shirt_LOD2.glb)",
        "$.components.blendshapeSets[0].shapes[2]": "lods/Body_LOD2.glb, the geometry of mesh 3",
    }
    strict = validate_package(pkg.path, mode="strict")
    for path, fragment in reasons.items():
        assert any(w.path == path and fragment in w.message for w in report.warnings), path
        assert any(e.path == path and fragment in e.message for e in strict.errors), path
    assert Avatar.load(pkg.path, asset="shirt").meshes[0].vertex_count == 8  # Shirt.glb, not its LOD
    medium = Avatar.load(pkg.path, asset="body", lod="medium_quality")
    assert [m.name for m in medium.meshes] == ["Body_LOD2"] and medium.meshes[0].vertex_count == 8
    body = Avatar.load(pkg.path, asset="body").mesh("Body")
    assert np.allclose(body.blendshapes.deltas[2],  # type: ignore[union-attr]
                       pkg.shape_positions["Jaw_Open"] - pkg.body_positions, atol=1e-6)


def test_b2a_weight_id_hit_by_a_shape_hash_resolves_by_naming(tmp_path: Path) -> None:
    # The second shape's hash id is 4, the Shirt's joint tensor's counter id; the shape item comes
    # first in data[], so by id the Shirt's skin would get a GLB for its joint indices.
    pkg = build_b2a(tmp_path, shape_ids=(7730, 4, 5183))
    report = validate_package(pkg.path)
    assert report.ok, _messages(report.errors)
    w = next(w for w in report.warnings if w.path == "$.components.skins[1].weights[0]")
    assert "'data/Shirt_skin_joints.bin'" in w.message and "blendshapes/Body_Eye_Blink_L.glb" in w.message
    strict = validate_package(pkg.path, mode="strict")
    assert any(e.path == "$.components.skins[1].weights[0]" for e in strict.errors)
    shirt = Avatar.load(pkg.path, asset="shirt")
    assert any("6 rows but the mesh has 8 vertices" in x.message for x in shirt.warnings)
