"""VRM meta -> metadata.license (1.0 as written, 0.x migrated as UniVRM does), shown by `arf inspect`;
VRM expressions -> blendshape names and mappings that the Animator can drive."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from arfsec.animate.frameworks import ARKIT_BLENDSHAPES, ARKIT_URN
from arfsec.animator import Animator
from arfsec.avatar import Avatar
from arfsec.cli import app
from arfsec.exchange import VRM_EXPRESSIONS_URN, ImportOptions, import_gltf
from arfsec.exchange.vrm import read_vrm, vrm0_license
from arfsec.stream import BlendshapeUnit, ConfigUnit, encode_stream
from arfsec.validate import validate_package
from tests.codec.gltf_factory import add_accessor, add_view, glb, triangle
from tests.exchange.conftest import VRM_MODELS, Converter

runner = CliRunner()

VRM1_FIELDS = ("licenseUrl", "avatarPermission", "commercialUsage", "allowExcessivelyViolentUsage",
               "allowExcessivelySexualUsage", "allowPoliticalOrReligiousUsage", "allowAntisocialOrHateUsage",
               "creditNotation", "allowRedistribution", "modification")


@pytest.mark.parametrize("name", VRM_MODELS)
def test_vrm1_permissions_land_in_metadata_license(vrm_dir: Path, converter: Converter, name: str) -> None:
    src = vrm_dir / f"{name}.vrm"
    conv = converter.get(src)
    raw = src.read_bytes()
    meta = json.loads(raw[20:20 + int.from_bytes(raw[12:16], "little")])["extensions"]["VRMC_vrm"]["meta"]
    md = conv.result.document.metadata
    assert md.name == meta["name"]
    assert md.license is not None
    lic = md.license.model_dump(mode="json", exclude_none=True)
    assert {k: lic[k] for k in VRM1_FIELDS} == {k: meta[k] for k in VRM1_FIELDS}
    extra = md.unknown_members()
    assert extra["authors"] == ["pixiv Inc."] and extra["version"] == "v1.0.0"
    assert extra["source"]["format"] == "VRM 1.0"


def test_inspect_shows_the_vrm_permissions(vrm_dir: Path, converter: Converter) -> None:
    conv = converter.get(vrm_dir / "VRMC_vrm_expressions_isBinary_Overrides.vrm")
    res = runner.invoke(app, ["inspect", "--json", str(conv.package)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    shown = json.loads(res.stdout)
    assert shown["license"]["avatarPermission"] == "everyone"
    assert shown["license"]["allowAntisocialOrHateUsage"] is False
    assert shown["license"]["modification"] == "allowModificationRedistribution"
    assert shown["metadata"]["authors"] == ["pixiv Inc."]
    human = runner.invoke(app, ["inspect", str(conv.package)], catch_exceptions=False)
    assert "license (VRM vocabulary)" in human.stdout
    assert "allowExcessivelySexualUsage: True" in human.stdout
    assert "commercialUsage: corporation" in human.stdout


def test_expressions_that_bind_textures_are_reported(vrm_dir: Path, converter: Converter) -> None:
    conv = converter.get(vrm_dir / "VRMC_vrm_expressions_isBinary_Overrides.vrm")
    assert any("'happy'" in w and "texture transform" in w for w in conv.result.warnings)
    assert conv.result.document.components.mappings == []


# --- VRM 0.x ---------------------------------------------------------------------------------


def test_vrm0_meta_is_migrated_without_loosening() -> None:
    warnings: list[str] = []
    lic = vrm0_license({
        "allowedUserName": "ExplicitlyLicensedPerson", "violentUssageName": "Disallow",
        "sexualUssageName": "Allow", "commercialUssageName": "Allow", "licenseName": "CC0",
        "otherPermissionUrl": "https://example.org/perm", "otherLicenseUrl": "",
    }, warnings.append)
    assert lic.model_dump(exclude_none=True) == {
        "avatarPermission": "onlySeparatelyLicensedPerson", "commercialUsage": "personalProfit",
        "allowExcessivelyViolentUsage": False, "allowExcessivelySexualUsage": True,
        "allowPoliticalOrReligiousUsage": False, "allowAntisocialOrHateUsage": False,
        # CC0 is kept as written but grants nothing: UniVRM's "never loosen" rule.
        "creditNotation": "required", "allowRedistribution": False, "modification": "prohibited",
        "otherLicenseUrl": "https://example.org/perm", "otherPermissionUrl": "https://example.org/perm",
        "licenseName": "CC0",
    }
    assert warnings == []
    strictest = vrm0_license({"allowedUserName": "Anyone", "commercialUssageName": 1}, warnings.append)
    assert strictest.avatarPermission == "onlyAuthor" and strictest.commercialUsage == "personalNonProfit"
    assert len(warnings) == 2 and "Anyone" in warnings[0]


def test_vrm1_values_of_the_wrong_type_are_dropped_not_guessed() -> None:
    warnings: list[str] = []
    info = read_vrm({"extensions": {"VRMC_vrm": {"meta": {
        "name": "x", "authors": ["a", 3], "avatarPermission": "anyone", "allowRedistribution": "yes",
        "commercialUsage": "personalProfit"}}}}, warnings.append)
    assert info is not None
    assert info.license.model_dump(exclude_none=True) == {"commercialUsage": "personalProfit"}
    assert info.metadata["authors"] == ["a"]
    assert len(warnings) == 3


# --- expressions with morph targets ------------------------------------------------------------


def morph_vrm(extension: str, ext: dict[str, Any]) -> bytes:
    """A triangle with 3 morph targets (no targetNames) and a VRM extension."""
    doc, bin_data = triangle()
    targets = []
    for k in range(3):
        d = np.zeros((3, 3), dtype="<f4")
        d[k] = [0.0, 0.0, 1.0 + k]
        view, bin_data = add_view(doc, bin_data, d.tobytes())
        acc = add_accessor(doc, bufferView=view, componentType=5126, count=3, type="VEC3",
                           min=[0, 0, 0], max=[0, 0, 1.0 + k])
        targets.append({"POSITION": acc})
    doc["meshes"][0]["primitives"][0]["targets"] = targets
    doc["extensionsUsed"] = [extension]
    doc["extensions"] = {extension: ext}
    return glb(doc, bin_data)


VRM1_EXPRESSIONS = {"specVersion": "1.0", "meta": {"name": "Face", "authors": ["me"],
                                                   "licenseUrl": "https://vrm.dev/licenses/1.0/"},
                    "humanoid": {"humanBones": {"head": {"node": 0}}},
                    "expressions": {"preset": {
                        "blinkLeft": {"morphTargetBinds": [{"node": 0, "index": 0, "weight": 1.0}]},
                        "blinkRight": {"morphTargetBinds": [{"node": 0, "index": 1, "weight": 1.0}]},
                        "aa": {"morphTargetBinds": [{"node": 0, "index": 2, "weight": 0.8}]},
                    }, "custom": {"smirk": {"morphTargetBinds": [{"node": 0, "index": 2, "weight": 0.25},
                                                                 {"node": 7, "index": 0, "weight": 1}]}}}}


def test_vrm1_expressions_name_shapes_and_map_arkit(tmp_path: Path) -> None:
    result = import_gltf(morph_vrm("VRMC_vrm", VRM1_EXPRESSIONS), options=ImportOptions(age=20))
    assert any("smirk.morphTargetBinds[1].node = 7" in w for w in result.warnings)  # dangling bind
    out = tmp_path / "face.arf"
    result.write(out)
    assert validate_package(out, mode="strict").ok
    avatar = Avatar.load(out)
    (mesh,) = avatar.meshes
    assert mesh.blendshapes is not None
    # target 2 is driven by aa and smirk: no single name, so it keeps its index name.
    assert mesh.blendshapes.names == ["blinkLeft", "blinkRight", "target_2"]
    maps = {m.animationStandard: m for m in result.document.components.mappings or []}
    assert set(maps) == {VRM_EXPRESSIONS_URN, ARKIT_URN}
    arkit = {(e.source, e.target, e.weight) for e in maps[ARKIT_URN].mappings}
    assert arkit == {("blinkLeft", "eyeBlinkLeft", None), ("blinkRight", "eyeBlinkRight", None),
                     ("target_2", "jawOpen", 0.8)}
    vrm = {(e.source, e.target, e.weight) for e in maps[VRM_EXPRESSIONS_URN].mappings}
    assert ("target_2", "smirk", 0.25) in vrm and ("target_2", "aa", 0.8) in vrm
    assert result.document.preamble.supportedAnimations is not None
    assert ARKIT_URN in (result.document.preamble.supportedAnimations.faceAnimations or [])
    # An ARKit stream drives the shapes through the mapping.
    jaw = ARKIT_BLENDSHAPES.index("jawOpen")
    blink = ARKIT_BLENDSHAPES.index("eyeBlinkRight")
    stream = encode_stream([ConfigUnit(0, ARKIT_URN, 30.0),
                            BlendshapeUnit(0, mesh.blendshapes.id, [jaw, blink], [1.0, 0.5])])
    (frame,) = Animator(avatar).play(stream)
    expected = mesh.positions + 0.8 * mesh.blendshapes.deltas[2] + 0.5 * mesh.blendshapes.deltas[1]
    np.testing.assert_allclose(frame.positions, expected, atol=1e-6)


def test_vrm0_blend_shape_groups_are_migrated(tmp_path: Path) -> None:
    ext = {"meta": {"title": "Old", "author": "someone", "allowedUserName": "Everyone",
                    "commercialUssageName": "Disallow", "licenseName": "CC_BY"},
           "humanoid": {"humanBones": [{"bone": "head", "node": 0}, {"bone": "leftThumbProximal", "node": 0}]},
           "blendShapeMaster": {"blendShapeGroups": [
               {"name": "A", "presetName": "a", "binds": [{"mesh": 0, "index": 2, "weight": 100}]},
               {"name": "Blink_L", "presetName": "blink_l", "binds": [{"mesh": 0, "index": 0, "weight": 50}]},
               {"name": "Wink", "presetName": "unknown", "binds": [{"mesh": 0, "index": 1, "weight": 100}]},
           ]}}
    result = import_gltf(morph_vrm("VRM", ext), options=ImportOptions(age=20))
    assert result.source_format == "VRM 0.x"
    md = result.document.metadata
    assert md.name == "Old" and md.unknown_members()["authors"] == ["someone"]
    assert md.license is not None and md.license.avatarPermission == "everyone"
    assert md.license.unknown_members()["licenseName"] == "CC_BY"
    info = read_vrm(json.loads(json.dumps({"extensions": {"VRM": ext}, "nodes": [{"mesh": 0}],
                                           "meshes": [{"primitives": []}]})), lambda _m: None)
    assert info is not None and info.humanoid == {"head": 0, "leftThumbMetacarpal": 0}
    maps = {m.animationStandard: m for m in result.document.components.mappings or []}
    arkit = {(e.source, e.target, e.weight) for e in maps[ARKIT_URN].mappings}
    assert arkit == {("aa", "jawOpen", None), ("blinkLeft", "eyeBlinkLeft", 0.5)}
    names = [e.target for e in maps[VRM_EXPRESSIONS_URN].mappings]
    assert names == ["aa", "blinkLeft", "Wink"]


def test_arkit_named_targets_map_one_to_one(tmp_path: Path) -> None:
    data = morph_vrm("VRMC_vrm", {"specVersion": "1.0", "meta": {"name": "n"}})
    doc = json.loads(data[20:20 + int.from_bytes(data[12:16], "little")])
    bin_data = data[28 + int.from_bytes(data[12:16], "little"):]
    doc = copy.deepcopy(doc)
    del doc["extensions"], doc["extensionsUsed"]
    doc["meshes"][0]["extras"] = {"targetNames": ["jawOpen", "mouthSmileLeft", "custom"]}
    result = import_gltf(glb(doc, bin_data), options=ImportOptions(age=20))
    (m,) = result.document.components.mappings or []
    assert m.animationStandard == ARKIT_URN
    assert [(e.source, e.target) for e in m.mappings] == [("jawOpen", "jawOpen"), ("mouthSmileLeft", "mouthSmileLeft")]
