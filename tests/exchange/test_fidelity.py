"""Real glTF/VRM fidelity (issue 11, item 3): nothing of a real file is lost silently.

The models are public files stored under tests/data (tests/data/LICENSES.md names source and
licence of each) plus the shared ones. Expected values come from the source files themselves
(decoded accessors) or from the plain reference of tests/exchange/reference.py, never from the
importer.
"""

from __future__ import annotations

import copy
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from arfsec.animator import Animator
from arfsec.avatar import Avatar
from arfsec.codec.gltf import GltfAsset, load_gltf
from arfsec.errors import GltfError, UsageError
from arfsec.exchange import ImportOptions, export_file, import_file, import_gltf, import_vrma
from arfsec.exchange.vrm import read_vrm
from arfsec.package import Package
from arfsec.tracks import extract_track, list_tracks
from arfsec.validate import validate_package
from tests.codec.gltf_factory import glb
from tests.exchange.builder import Doc
from tests.exchange.conftest import ROOT, errors_of, khronos_validate
from tests.exchange.reference import Reference
from tests.exchange.test_animation import q_axis, two_bone_model

SHARED = ROOT.parent / "shared" / "data"
#: The public models of tests/data/LICENSES.md: $ARFSEC_PUBLIC_MODELS, else ../shared/data/public,
#: else tests/data (fetched third-party files are not committed to this repository).
DATA = next((d for d in (Path(os.environ["ARFSEC_PUBLIC_MODELS"]) if os.environ.get("ARFSEC_PUBLIC_MODELS") else None,
                         SHARED / "public", ROOT / "tests" / "data")
             if d is not None and (d / "vrm" / "vrma" / "test.vrma").is_file()), None) or ROOT / "tests" / "data"
VRMA = DATA / "vrm/vrma/test.vrma"
CUBE = DATA / "vrm/three-vrm-core-cube/cube.gltf"
needs_models = pytest.mark.skipif(not (DATA / "vrm" / "vrma" / "test.vrma").is_file(),
                                  reason="the public models of tests/data/LICENSES.md are absent: put them in "
                                         "../shared/data/public (or point ARFSEC_PUBLIC_MODELS at them)")
#: The stored public models (tests/data/LICENSES.md): path relative to tests/data.
STORED = (
    "gltf/AnimatedMorphCube/AnimatedMorphCube.gltf",  # morph targets + weights animation, TANGENT
    "gltf/MorphPrimitivesTest/MorphPrimitivesTest.gltf",  # morph targets over two primitives
    "gltf/BoxTexcoords/boxTexcoords.gltf",  # two UV sets, a material reading TEXCOORD_1
    "gltf/BoxVertexColors/BoxVertexColors.glb",  # COLOR_0
    "gltf/cubevc/cubevc.glb",  # COLOR_0 and TANGENT
    "gltf/quad_skin/quad_skin.glb",  # skin with three JOINTS/WEIGHTS sets, COLOR_0
    "gltf/simple_skin/simple_skin.gltf",  # skin + animation
    "gltf/singleBlendshapeCube_sparse/singleBlendshapeCube_sparse.glb",  # sparse morph accessor, weights animation
    "vrm/EmissionMigration_v0.106.0.vrm",  # VRM 0.x (UniVRM), TEXCOORD_1, secondaryAnimation, materialProperties
    "vrm/three-vrm-core-cube/cube.gltf",  # VRM 1.0, morph expressions, rigid meshes on humanoid bones
    "vrm/springbone-sphere-collider/sphere-collider.gltf",  # VRMC_springBone
    "vrm/node-constraint-cubes/cubes.gltf",  # VRMC_node_constraint
)
SHARED_MODELS = ("gltf/SimpleMorph/SimpleMorph.gltf", "gltf/SimpleSkin/SimpleSkin.gltf",
                 "gltf/RiggedSimple/RiggedSimple.gltf", "gltf/RiggedFigure/RiggedFigure.gltf",
                 "vrm/VRMC_vrm_expressions_isBinary_Overrides.vrm", "vrm/VRMC_materials_mtoon_UV_Animation_Test.vrm")
#: Models with an animation, checked between keys against the reference.
#: (model, rate): AnimatedMorphCube is keyed at every 30 Hz frame, so it is sampled at 60 Hz.
ANIMATED = (("gltf/AnimatedMorphCube/AnimatedMorphCube.gltf", 60.0), ("gltf/simple_skin/simple_skin.gltf", 30.0))
SHARED_ANIMATED = ("gltf/SimpleMorph/SimpleMorph.gltf", "gltf/SimpleSkin/SimpleSkin.gltf",
                   "gltf/RiggedSimple/RiggedSimple.gltf", "gltf/RiggedFigure/RiggedFigure.gltf")


def _source(path: Path) -> bytes:
    return path.read_bytes()


def _resolver(path: Path):  # type: ignore[no-untyped-def]
    return lambda uri: (path.parent / uri).read_bytes()


def _asset(path: Path):  # type: ignore[no-untyped-def]
    return load_gltf(path.read_bytes(), resolve_uri=_resolver(path))


def _all_models(shared: bool) -> list[Path]:
    out = [DATA / p for p in STORED if (DATA / p).is_file()]
    if shared:
        out += [SHARED / p for p in SHARED_MODELS]
    return out


@needs_models
def test_stored_models_are_licensed_and_small() -> None:
    licences = (ROOT / "tests" / "data" / "LICENSES.md").read_text()
    total = sum(f.stat().st_size for f in DATA.rglob("*") if f.is_file())
    assert total < 10 * 1024 * 1024
    for p in STORED:
        assert Path(p).parent.name in licences or Path(p).name in licences, p
    assert "test.vrma" in licences


# --- the Khronos validator -----------------------------------------------------------------------


@pytest.mark.slow
def test_khronos_validator_finds_no_error_in_exports_and_mesh_glbs(tmp_path: Path) -> None:
    """Every export, and every mesh and blendshape GLB inside every imported package."""
    files: list[Path] = []
    models = _all_models(shared=SHARED.is_dir())
    for src in models:
        pkg, out = tmp_path / f"{src.stem}.arf", tmp_path / f"{src.stem}.glb"
        import_file(src, pkg, options=ImportOptions(age=30))
        export_file(pkg, out)
        files.append(out)
        with zipfile.ZipFile(pkg) as z:
            for n in z.namelist():
                if n.endswith(".glb"):
                    f = tmp_path / f"{src.stem}__{n.replace('/', '_')}"
                    f.write_bytes(z.read(n))
                    files.append(f)
    if CUBE.is_file() and VRMA.is_file():  # a VRM avatar with a retargeted .vrma track
        pkg = tmp_path / "cube-vrma.arf"
        import_file(CUBE, pkg, options=ImportOptions(age=30))
        import_vrma(VRMA, pkg)
        out = tmp_path / "cube-vrma.glb"
        assert export_file(pkg, out).counts["animations"] == 1
        files.append(out)
    if not models:
        pytest.skip("neither the public models nor ../shared are present")
    reports = khronos_validate(files)
    assert len(reports) == len(files) > 2 * len(models)
    bad = {Path(r["file"]).name: [(e["code"], e.get("pointer")) for e in errors_of(r)] for r in reports
           if errors_of(r)}
    assert bad == {}


# --- vertex attributes ---------------------------------------------------------------------------


@needs_models
@pytest.mark.parametrize(("model", "names"), [
    ("gltf/BoxTexcoords/boxTexcoords.gltf", ["TEXCOORD_1"]),
    ("gltf/BoxVertexColors/BoxVertexColors.glb", ["COLOR_0"]),
    ("gltf/cubevc/cubevc.glb", ["COLOR_0", "TANGENT"]),
    ("vrm/EmissionMigration_v0.106.0.vrm", ["TEXCOORD_1"]),
])
def test_extra_attributes_survive_import_and_export(tmp_path: Path, model: str, names: list[str]) -> None:
    src = DATA / model
    source = _asset(src)
    pkg, out = tmp_path / "m.arf", tmp_path / "m.glb"
    import_file(src, pkg, options=ImportOptions(age=30))
    export_file(pkg, out)
    exported = load_gltf(out.read_bytes())
    src_prims = [p for m in range(len(source.json["meshes"])) for p in source.mesh_primitives(m)]
    out_prims = [p for m in range(len(exported.json["meshes"])) for p in exported.mesh_primitives(m)]
    for name in names:
        want = [source.accessor(p.attributes[name]) for p in src_prims if name in p.attributes]
        got = [exported.accessor(p.attributes[name]) for p in out_prims if name in p.attributes]
        assert len(got) == len(want) > 0, name
        for w, g in zip(want, got, strict=True):
            # An unskinned mesh is baked into avatar space: tangent directions turn with it.
            cols = slice(3, 4) if name == "TANGENT" else slice(None)
            np.testing.assert_allclose(g[:, cols], np.asarray(w, dtype=np.float64)[:, cols], atol=1e-6)


def _quad(**attrs: np.ndarray) -> tuple[Doc, dict]:  # type: ignore[type-arg]
    d = Doc()
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype="<f4")
    prim = d.prim(pos, np.array([0, 1, 2, 1, 3, 2]), **attrs)
    return d, prim


def test_unknown_attribute_is_named_in_a_warning() -> None:
    d, prim = _quad(_TEMPERATURE=np.arange(4, dtype="<f4"))
    d.node(mesh=d.mesh(prim))
    result = import_gltf(d.glb([0]), options=ImportOptions(age=30))
    assert any("_TEMPERATURE" in w and "dropped" in w for w in result.warnings)


def test_non_unit_normals_are_normalised_with_a_warning() -> None:
    normals = np.array([[0, 0, 2], [0, 0, 1], [0, 0, 0.5], [0, 0, 1]], dtype="<f4")
    d, prim = _quad(NORMAL=normals)
    d.node(mesh=d.mesh(prim))
    result = import_gltf(d.glb([0]), options=ImportOptions(age=30))
    assert any("NORMAL: 2 of 4 vectors are not unit length" in w for w in result.warnings)
    uri = result.document.data[result.document.components.meshes[0].data[0]].uri
    got = load_gltf(result.items[uri]).mesh_primitives(0)[0].normals
    assert got is not None
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-7)


@needs_models
def test_strict_validation_refuses_a_texcoord_the_primitive_lacks(tmp_path: Path) -> None:
    """The importer keeps the defect (and says so); strict validation refuses it, as the
    Khronos validator does; lenient validation reports it."""
    src = DATA / "gltf/BoxTexcoords/boxTexcoords.gltf"
    doc = json.loads(src.read_text())
    del doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_1"]
    broken = tmp_path / "box.gltf"
    broken.write_text(json.dumps(doc))
    for f in ("boxTexcoords.bin", "texture.png"):
        (tmp_path / f).write_bytes((src.parent / f).read_bytes())
    pkg = tmp_path / "box.arf"
    result = import_file(broken, pkg, options=ImportOptions(age=30))
    assert any("reads TEXCOORD_1" in w for w in result.warnings)
    strict = validate_package(pkg, mode="strict")
    assert [e.code for e in strict.errors] == ["texcoord_missing"]
    assert "metallicRoughnessTexture reads TEXCOORD_1" in strict.errors[0].message
    lenient = validate_package(pkg, mode="lenient")
    assert lenient.ok and any(w.code == "texcoord_missing" for w in lenient.warnings)
    with zipfile.ZipFile(pkg) as z:
        mesh = tmp_path / "mesh.glb"
        mesh.write_bytes(z.read("meshes/Cube.glb"))
    (report,) = khronos_validate([mesh])
    assert "MESH_PRIMITIVE_TOO_FEW_TEXCOORDS" in {e["code"] for e in errors_of(report)}
    intact = tmp_path / "intact.arf"
    import_file(src, intact, options=ImportOptions(age=30))
    assert validate_package(intact, mode="strict").ok


# --- rigid attachments ----------------------------------------------------------------------------


def test_mesh_under_an_animated_bone_follows_it(tmp_path: Path) -> None:
    """A second, unskinned mesh hung under the animated joint rides on it (weight 1)."""
    data = two_bone_model("LINEAR", [0.0, 1.0], [q_axis(0.0), q_axis(1.1)], [[0, 1, 0], [0.2, 1.3, 0.1]])
    n = int.from_bytes(data[12:16], "little")
    gl = json.loads(data[20:20 + n])
    bin_data = data[28 + n:]
    gl["meshes"].append(copy.deepcopy(gl["meshes"][0]))
    attrs = gl["meshes"][1]["primitives"][0]["attributes"]
    del attrs["JOINTS_0"], attrs["WEIGHTS_0"]
    gl["nodes"].append({"mesh": 1, "translation": [0.3, 0.5, 0.0], "rotation": q_axis(0.4, "x")})
    gl["nodes"][2].setdefault("children", []).append(len(gl["nodes"]) - 1)
    src = glb(gl, bin_data)
    result = import_gltf(src, options=ImportOptions(age=30, rate=10))
    out = tmp_path / "hung.arf"
    result.write(out)
    assert any("rides on bone nodes[2]" in w for w in result.warnings)
    ref = Reference(src)
    node = len(gl["nodes"]) - 1
    avatar = Avatar.load(out)
    mesh = avatar.meshes[1]
    assert mesh.skeleton == 0  # the joint belongs to the skin's own skeleton
    (info,) = list_tracks(out).tracks
    frames = [(f.time, f.positions.copy()) for f in Animator(avatar, mesh=mesh.name).play(
        extract_track(out, info.name))]
    assert len(frames) == 11
    moved = 0.0
    for t, positions in frames:
        expected = ref.positions(node, 0, t)
        assert float(np.abs(positions - expected).max()) < 1e-5
        moved = max(moved, float(np.abs(expected - ref.positions(node)).max()))
    assert moved > 0.1  # it really moves


# --- animation sampling ---------------------------------------------------------------------------


def _model_size(ref: Reference, node: int) -> float:
    p = ref.positions(node)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def _between_keys(package: Path, src: bytes | GltfAsset, node: int, key_times: np.ndarray, *, mesh: str | None = None,
                  count: int = 5) -> int:
    """Posed vertices at `count` sample times strictly between keys vs the reference, within
    1e-4 of the model size. Returns the number checked."""
    ref = Reference(src)
    size = _model_size(ref, node)
    (info,) = list_tracks(package).tracks
    frames = [(f.time, f.positions.copy()) for f in Animator(Avatar.load(package), mesh=mesh).play(
        extract_track(package, info.name))]
    between = [(t, p) for t, p in frames if np.min(np.abs(key_times - t)) > 1e-6]
    assert len(between) >= count
    picks = [between[round(k * (len(between) - 1) / (count - 1))] for k in range(count)]
    for t, positions in picks:
        err = float(np.abs(positions - ref.positions(node, 0, t)).max())
        assert err < 1e-4 * size, f"t={t}: {err} (size {size})"
    return len(picks)


def _key_times(path: Path) -> np.ndarray:
    asset = _asset(path)
    anim = asset.json["animations"][0]
    return np.unique(np.concatenate([asset.accessor(s["input"]) for s in anim["samplers"]]))


@needs_models
@pytest.mark.parametrize(("model", "rate"), ANIMATED)
def test_stored_animations_match_the_reference_between_keys(tmp_path: Path, model: str, rate: float) -> None:
    src = DATA / model
    pkg = tmp_path / "a.arf"
    result = import_file(src, pkg, options=ImportOptions(age=30, rate=rate))
    (track,) = result.tracks
    assert track.rate == rate and track.frames > track.keys
    assert any(f"resampled at {rate:g} Hz" in w for w in result.warnings)
    ref = Reference(_asset(src))
    (node,) = ref.mesh_nodes()
    assert _between_keys(pkg, _asset(src), node, _key_times(src)) == 5


@pytest.mark.parametrize("model", SHARED_ANIMATED)
def test_shared_animations_match_the_reference_between_keys(tmp_path: Path, model: str) -> None:
    src = SHARED / model
    if not src.is_file():
        pytest.skip(f"{src} is absent (../shared not mounted)")
    pkg = tmp_path / "a.arf"
    import_file(src, pkg, options=ImportOptions(age=30))
    ref = Reference(src.read_bytes())
    (node,) = ref.mesh_nodes()
    assert _between_keys(pkg, src.read_bytes(), node, _key_times(src)) == 5


def test_sparse_two_key_animation_is_no_longer_a_pose_and_a_jump(tmp_path: Path) -> None:
    """Two keys 2 s apart: the default import samples at 30 Hz and at both keys, so half-way
    the joint is half-way (it used to hold the first key until the second)."""
    data = two_bone_model("LINEAR", [0.0, 2.0], [q_axis(0.0), q_axis(1.4)], [[0, 1, 0], [0.5, 1.5, 0]])
    result = import_gltf(data, options=ImportOptions(age=30))
    (track,) = result.tracks
    assert (track.frames, track.keys, track.timescale) == (61, 2, 30)
    assert track.between["rotation"] < 1e-9 and track.between["translation"] < 1e-9  # slerp/lerp curves
    out = tmp_path / "sparse.arf"
    result.write(out)
    assert _between_keys(out, data, 0, np.array([0.0, 2.0])) == 5
    keys_only = import_gltf(data, options=ImportOptions(age=30, rate=None))
    assert keys_only.tracks[0].frames == 2


@needs_models
def test_sparse_morph_accessor_and_single_key_weights(tmp_path: Path) -> None:
    """A sparse morph target (tinygltf's test file) is decoded with its substitutions; its
    one-key weights animation is one frame (there is nothing between keys)."""
    src = DATA / "gltf/singleBlendshapeCube_sparse/singleBlendshapeCube_sparse.glb"
    asset = _asset(src)
    (target,) = asset.json["meshes"][0]["primitives"][0]["targets"]
    assert "sparse" in asset.json["accessors"][target["POSITION"]]
    pkg = tmp_path / "sparse.arf"
    result = import_file(src, pkg, options=ImportOptions(age=30))
    assert result.tracks[0].frames == 1
    ref = Reference(asset)
    (node,) = ref.mesh_nodes()
    (mesh,) = Avatar.load(pkg).meshes
    assert mesh.blendshapes is not None
    np.testing.assert_allclose(mesh.positions + mesh.blendshapes.deltas[0], ref.positions(node, weights=[1.0]),
                               atol=1e-5)


def test_cubicspline_between_samples_error_is_stated() -> None:
    times = [0.0, 1.0]
    rot = [v for q in (q_axis(0.0), q_axis(1.0)) for v in ([0, 0, 2.0, 0], q, [0, 0, 2.0, 0])]
    data = two_bone_model("CUBICSPLINE", times, rot)
    result = import_gltf(data, options=ImportOptions(age=30))
    (track,) = result.tracks
    assert 0 < track.between["rotation"] < 5  # degrees: a curve, interpolated piecewise
    (msg,) = [w for w in result.warnings if "resampled" in w]
    assert f"rotation {track.between['rotation']:.3g} degrees" in msg


# --- VRM -----------------------------------------------------------------------------------------


@needs_models
def test_primitive_level_target_names_name_the_shapes(tmp_path: Path) -> None:
    """UniVRM (VRM 0.x) writes `primitives[].extras.targetNames`."""
    src = DATA / "vrm/three-vrm-core-cube/cube.gltf"
    doc = json.loads(src.read_text())
    for m, mesh in enumerate(doc["meshes"]):
        for prim in mesh["primitives"]:
            prim["extras"] = {"targetNames": [f"m{m}_t{k}" for k in range(len(prim.get("targets", [])))]}
    f = tmp_path / "cube.gltf"
    f.write_text(json.dumps(doc))
    for b in src.parent.iterdir():
        if b.suffix != ".gltf":
            (tmp_path / b.name).write_bytes(b.read_bytes())
    pkg = tmp_path / "cube.arf"
    import_file(f, pkg, options=ImportOptions(age=30))
    with Package.open(pkg) as p:
        source_mesh = {row["mesh"]: row["gltfMesh"] for row in p.document.unknown_members()["arfsecVrm"]["meshes"]}
    sets = [m for m in Avatar.load(pkg).meshes if m.blendshapes is not None]
    assert len(sets) == 18  # 18 mesh nodes show the 3 morphing meshes
    for mesh in sets:
        assert mesh.blendshapes is not None
        m = source_mesh[mesh.mesh_id]
        assert mesh.blendshapes.names == [f"m{m}_t{k}" for k in range(len(mesh.blendshapes.names))]


def _vrm_of(data: bytes) -> tuple[dict, object]:  # type: ignore[type-arg]
    doc = load_gltf(data).json
    return doc, read_vrm(doc, lambda _m: None)


@needs_models
@pytest.mark.parametrize("model", ["vrm/three-vrm-core-cube/cube.gltf", "vrm/EmissionMigration_v0.106.0.vrm",
                                   "shared:vrm/VRMC_vrm_expressions_isBinary_Overrides.vrm"])
def test_vrm_round_trip_keeps_humanoid_expressions_meta_and_licence(tmp_path: Path, model: str) -> None:
    src = SHARED / model[7:] if model.startswith("shared:") else DATA / model
    if not src.is_file():
        pytest.skip(f"{src} is absent")
    source = _asset(src).json
    before = read_vrm(source, lambda _m: None)
    pkg, out = tmp_path / "v.arf", tmp_path / "v.vrm"
    result = import_file(src, pkg, options=ImportOptions(age=30))
    assert any("kept verbatim" in w for w in result.warnings)
    export_file(pkg, out)
    doc = load_gltf(out.read_bytes()).json
    after = read_vrm(doc, lambda _m: None)
    assert before is not None and after is not None
    assert after.version == before.version and after.name == before.name
    assert after.license == before.license and after.metadata == before.metadata

    def bones(d: dict, v: object) -> dict[str, str]:  # type: ignore[type-arg]
        return {b: d["nodes"][n].get("name") for b, n in v.humanoid.items()}  # type: ignore[attr-defined]

    assert bones(doc, after) == bones(source, before) and len(after.humanoid) > 10

    def binds(d: dict, v: object) -> list[tuple[str, list[tuple[str, int, float]]]]:  # type: ignore[type-arg]
        return [(e.name, sorted((d["meshes"][b.mesh].get("primitives")[0].get("targets") is not None
                                 and len(d["meshes"][b.mesh]["primitives"][0]["targets"]), b.index, b.weight)
                                for b in e.binds)) for e in v.expressions]  # type: ignore[attr-defined]

    assert binds(doc, after) == binds(source, before)
    kept = {k for k in source["extensions"] if k.startswith("VRM")}
    assert kept <= set(doc["extensions"]) and kept <= set(doc["extensionsUsed"])
    # A second import of the export reads the same licence back.
    again = import_gltf(out.read_bytes(), options=ImportOptions(age=30))
    assert again.document.metadata.license == result.document.metadata.license


@needs_models
def test_spring_bones_and_node_constraints_are_written_back(tmp_path: Path) -> None:
    for model, name in (("vrm/springbone-sphere-collider/sphere-collider.gltf", "VRMC_springBone"),
                        ("vrm/node-constraint-cubes/cubes.gltf", "VRMC_node_constraint")):
        src = DATA / model
        source = _asset(src).json
        pkg, out = tmp_path / f"{name}.arf", tmp_path / f"{name}.glb"
        import_file(src, pkg, options=ImportOptions(age=30))
        export_file(pkg, out)
        doc = load_gltf(out.read_bytes()).json
        assert name in doc["extensionsUsed"]
        names = [n.get("name") for n in doc["nodes"]]
        src_names = [n.get("name") for n in source["nodes"]]
        if name == "VRMC_springBone":
            got, want = doc["extensions"][name], source["extensions"][name]
            assert [[names[j["node"]] for j in s["joints"]] for s in got["springs"]] == \
                   [[src_names[j["node"]] for j in s["joints"]] for s in want["springs"]]
            assert [names[c["node"]] for c in got["colliders"]] == [src_names[c["node"]] for c in want["colliders"]]
        else:
            got_c = {names[i]: n["extensions"][name] for i, n in enumerate(doc["nodes"]) if "extensions" in n}
            want_c = {src_names[i]: n["extensions"][name] for i, n in enumerate(source["nodes"]) if "extensions" in n}
            assert got_c.keys() == want_c.keys() and len(got_c) == 2
            for k, c in got_c.items():
                (kind, body), = c["constraint"].items()
                assert names[body["source"]] == src_names[want_c[k]["constraint"][kind]["source"]]


def test_a_non_vrm_root_extension_is_named() -> None:
    d, prim = _quad()
    d.node(mesh=d.mesh(prim))
    d.json["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "point"}]}}
    d.json["extensionsUsed"] = ["KHR_lights_punctual"]
    result = import_gltf(d.glb([0]), options=ImportOptions(age=30))
    assert any("extensions.KHR_lights_punctual" in w and "dropped" in w for w in result.warnings)


# --- .vrma ---------------------------------------------------------------------------------------



def _rotation_of(m: list[list[float]]) -> np.ndarray:
    a = np.array(m, dtype=np.float64)[:3, :3]
    return a / np.linalg.norm(a, axis=0)


@needs_models
def test_vrma_track_turns_the_bone_as_the_animation_does(tmp_path: Path) -> None:
    """Retargeting, checked from its definition: the avatar's bone turns in world space by the
    rotation the .vrma's bone turns by (a mesh riding on it shows it), at 5 times between keys."""
    pkg = tmp_path / "cube.arf"
    import_file(CUBE, pkg, options=ImportOptions(age=30))
    result = import_vrma(VRMA, pkg)
    assert result.bones == ["rightUpperArm"] and result.frames == 91
    assert any("expressions and lookAt are not converted" in w for w in result.warnings)
    vref = Reference(VRMA.read_bytes())
    vdoc = vref.doc
    vnode = vdoc["extensions"]["VRMC_vrm_animation"]["humanoid"]["humanBones"]["rightUpperArm"]["node"]
    rest = _rotation_of(vref.world(vnode, {}))
    keys = _key_times(VRMA)
    avatar = Avatar.load(pkg)
    mesh = avatar.mesh("Cube_RightUpperArm")
    base = mesh.positions - mesh.positions[0]
    frames = [(f.time, f.positions.copy()) for f in Animator(avatar, mesh=mesh.name).play(extract_track(pkg, "test"))]
    between = [(t, p) for t, p in frames if np.min(np.abs(keys - t)) > 1e-6]
    size = float(np.linalg.norm(mesh.positions.max(0) - mesh.positions.min(0)))
    turned = 0.0
    for k in range(5):
        t, pos = between[round(k * (len(between) - 1) / 4)]
        delta = _rotation_of(vref.world(vnode, vref.overrides(0, t))) @ rest.T
        expected = base @ delta.T
        got = pos - pos[0]
        assert float(np.abs(got - expected).max()) < 1e-4 * size, t
        turned = max(turned, float(np.abs(expected - base).max()))
    assert turned > 0.1 * size
    assert [t.name for t in list_tracks(pkg).tracks] == ["test"]


@needs_models
def test_vrma_refusals(tmp_path: Path) -> None:
    plain = tmp_path / "plain.arf"
    import_file(DATA / "gltf/BoxVertexColors/BoxVertexColors.glb", plain, options=ImportOptions(age=30))
    before = plain.read_bytes()
    with pytest.raises(UsageError, match="no humanoid map"):
        import_vrma(VRMA, plain)
    assert plain.read_bytes() == before
    with pytest.raises(GltfError, match="VRM Animation"):
        import_gltf(VRMA.read_bytes(), options=ImportOptions(age=30))
    pkg = tmp_path / "cube.arf"
    import_file(CUBE, pkg, options=ImportOptions(age=30))
    before = pkg.read_bytes()
    with pytest.raises(GltfError, match="no VRMC_vrm_animation"):
        import_vrma(DATA / "gltf/BoxVertexColors/BoxVertexColors.glb", pkg)
    assert pkg.read_bytes() == before
    raw = VRMA.read_bytes()
    n = int.from_bytes(raw[12:16], "little")
    doc = json.loads(raw[20:20 + n])
    for bad in (10**6, "0", None, -1):
        hostile = copy.deepcopy(doc)
        hostile["extensions"]["VRMC_vrm_animation"]["humanoid"]["humanBones"]["hips"] = {"node": bad}
        f = tmp_path / "hostile.vrma"
        f.write_bytes(glb(hostile, raw[28 + n:]))
        with pytest.raises(GltfError, match=r"humanBones\.hips\.node"):
            import_vrma(f, pkg)
        assert pkg.read_bytes() == before


@needs_models
def test_vrma_cli(tmp_path: Path) -> None:
    from tests.exchange.test_cli import run

    pkg = tmp_path / "cube.arf"
    assert run("import", str(CUBE), "-o", str(pkg), "--age", "30").exit_code == 0
    res = run("import", str(VRMA), "-o", str(tmp_path / "x.arf"))
    assert res.exit_code == 2 and "arf tracks import" in res.output and not (tmp_path / "x.arf").exists()
    res = run("tracks", "import", str(VRMA), "--avatar", str(pkg), "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["ok"] and summary["bones"] == ["rightUpperArm"] and summary["frames"] == 91


@needs_models
def test_a_hostile_kept_vrm_member_never_crashes_the_export(tmp_path: Path) -> None:
    """`arfsecVrm` comes from the package (outside input): every member of a wrong type is
    skipped or reported, never a traceback, and references are never written unchecked."""
    from arfsec.model import Document

    result = import_file(CUBE, options=ImportOptions(age=30))
    base = result.document.model_dump(mode="json", exclude_none=True)
    hostile = [
        {"extensions": {"VRMC_vrm": {"humanoid": {"humanBones": {"hips": {"node": 999}, "spine": 3}},
                                     "expressions": {"preset": [1, 2], "custom": {"x": {"morphTargetBinds": 5}}},
                                     "firstPerson": {"meshAnnotations": [{"node": "a"}]}},
                        "VRM": {"secondaryAnimation": {"boneGroups": {"a": 1}, "colliderGroups": [None]},
                                "blendShapeMaster": {"blendShapeGroups": [{"binds": [{"mesh": [1]}]}]}},
                        "VRMC_springBone": {"springs": [{"joints": [{"node": -1}], "center": 1.5}], "colliders": 7}},
         "nodeExtensions": {"x": {}, "2": {"VRMC_node_constraint": {"constraint": {"roll": {"source": 10**9}}}}},
         "meshes": 5, "materials": {"a": 1}, "extensionsUsed": 3},
        [1, 2, 3],
        {"extensions": [], "nodeExtensions": [], "meshes": [[1], {"mesh": [0]}]},
    ]
    for k, member in enumerate(hostile):
        doc = Document.model_validate({**base, "arfsecVrm": member})
        result.document = doc
        pkg = tmp_path / f"h{k}.arf"
        result.write(pkg)
        out = tmp_path / f"h{k}.glb"
        exported = export_file(pkg, out)
        gl = load_gltf(out.read_bytes()).json
        n = len(gl["nodes"])
        hb = gl.get("extensions", {}).get("VRMC_vrm", {}).get("humanoid", {}).get("humanBones", {})
        assert all(not isinstance(b, dict) or 0 <= b.get("node", 0) < n for b in hb.values())
        if k == 0:
            assert any("refers to nothing this export writes" in w for w in exported.warnings)
