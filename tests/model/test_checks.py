"""One row per document rule: mutate the valid factory document, expect one problem at a path."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

from arfsec.errors import DocumentInvalid
from arfsec.model import parse_document
from tests.model.factory import IDENTITY, document, entry_names

Doc = dict[str, Any]


@dataclass(frozen=True)
class Case:
    name: str
    mutate: Callable[[Doc], None]
    path: str
    fragment: str


def _set(path: str, value: Any) -> Callable[[Doc], None]:
    def apply(d: Doc) -> None:
        *parents, last = path.split(".")
        cur: Any = d
        for p in parents:
            cur = cur[int(p)] if p.isdigit() else cur[p]
        if value is _DELETE:
            del cur[int(last) if last.isdigit() else last]
        else:
            cur[int(last) if last.isdigit() else last] = value
    return apply


_DELETE = object()

ERRORS = [
    Case("duplicate node id", _set("components.nodes.1.id", 10), "$.components.nodes[1].id", "duplicate id 10"),
    Case("duplicate mesh id", _set("components.meshes.1.id", 0), "$.components.meshes[1].id", "duplicate id 0"),
    Case("lod mesh dangling", _set("structure.assets.0.lods.0.meshes", [0, 9]),
         "$.structure.assets[0].lods[0].meshes[1]", "no mesh with id 9"),
    Case("lod lists twice", _set("structure.assets.0.lods.0.skins", [0, 0]),
         "$.structure.assets[0].lods[0].skins[1]", "listed twice"),
    Case("lod names repeat", _set("structure.assets.0.lods.1.name", "high_quality"),
         "$.structure.assets[0].lods[1].name", "repeats"),
    Case("skin mesh dangling", _set("components.skins.0.mesh", 5), "$.components.skins[0].mesh", "no mesh"),
    Case("skin skeleton dangling", _set("components.skins.0.skeleton", 5), "$.components.skins[0].skeleton",
         "no skeleton"),
    Case("skin weights dangling", _set("components.skins.0.weights", 99), "$.components.skins[0].weights",
         "no data item with id 99"),
    Case("skin weights wrong type", _set("components.skins.0.weights", 7), "$.components.skins[0].weights",
         "type 'image/png'"),
    Case("skeleton joint dangling", _set("components.skeletons.0.joints", [10, 11, 13]),
         "$.components.skeletons[0].joints[2]", "no node with id 13"),
    Case("skeleton root dangling", _set("components.skeletons.0.root", 99), "$.components.skeletons[0].root",
         "no node"),
    Case("ibm dangling", _set("components.skeletons.0.inverseBindMatrix", 42),
         "$.components.skeletons[0].inverseBindMatrix", "no data item"),
    Case("node parent dangling", _set("components.nodes.1.parent", 77), "$.components.nodes[1].parent",
         "no node with id 77"),
    Case("node child dangling", _set("components.nodes.0.children", [11, 55]), "$.components.nodes[0].children[1]",
         "no node with id 55"),
    Case("parent disagrees with children", _set("components.nodes.2.parent", 10), "$.components.nodes[2].parent",
         "disagrees"),
    Case("self parent", _set("components.nodes.0.parent", 10), "$.components.nodes[0].parent", "own parent"),
    Case("cycle", lambda d: (d["components"]["nodes"][0].update(parent=12),
                             d["components"]["nodes"][2].update(children=[10])),
         "$.components.nodes", "cycle"),
    Case("two parents", lambda d: d["components"]["nodes"][0].update(children=[11, 12]),
         "$.components.nodes[1].children[0]", "also a child"),
    Case("zero quaternion", _set("components.nodes.0.rotation", [0, 0, 0, 0]), "$.components.nodes[0].rotation",
         "quaternion is zero"),
    Case("affine last row", _set("components.nodes.2.transform", [*IDENTITY[:12], 0, 0, 0, 2]),
         "$.components.nodes[2].transform", "last row"),
    Case("blendshape base dangling", _set("components.blendshapeSets.0.baseMesh", 8),
         "$.components.blendshapeSets[0].baseMesh", "no mesh"),
    Case("blendshape shape dangling", _set("components.blendshapeSets.0.shapes", [4, 5, 99]),
         "$.components.blendshapeSets[0].shapes[2]", "no GLB data item with id 99"),
    Case("landmark data", _set("components.landmarkSets.0.vertices", 0), "$.components.landmarkSets[0].vertices",
         "expected application/mpeg.arf.dense"),
    Case("texture target", _set("components.textureSets.0.targets.0.texture", 2),
         "$.components.textureSets[0].targets[0].texture", "type 'application/mpeg.arf.dense'"),
    Case("mesh data dangling", _set("components.meshes.1.data", [1, 99]), "$.components.meshes[1].data[1]",
         "no data item"),
    Case("unsafe uri", _set("data.7.uri", "../etc/passwd"), "$.data[7].uri", "not a safe relative entry name"),
    Case("absolute uri", _set("data.7.uri", "/abs.png"), "$.data[7].uri", "not a safe"),
    Case("reserved uri", _set("data.7.uri", "META-INF/arfsec/x.png"), "$.data[7].uri", "reserved"),
    Case("protection dangling", _set("data.7.protection", 3), "$.data[7].protection", "no protection"),
    Case("bad signature", _set("preamble.signature", "GLTF"), "$.preamble.signature", "must be 'ARF'"),
    Case("negative age", _set("metadata.age", -5), "$.metadata.age", "negative"),
    Case("two main assets", lambda d: d["structure"]["assets"].append(
        {"id": 1, "name": "hat", "isMain": True, "lods": [{"name": "hq"}]}), "$.structure.assets[1].isMain",
         "more than one"),
    Case("kid format", lambda d: d["structure"].update(protectionConfigurations=[
        {"id": 0, "scheme": "arfsec-aes256gcm-stream-v1", "kid": "ABC"}]),
         "$.structure.protectionConfigurations[0].kid", "lower-case hex"),
    Case("missing entry", lambda d: d["data"].append(
        {"id": 8, "type": "image/png", "uri": "textures/missing.png"}), "$.data[8].uri",
         "is not an entry of the container"),
]


def _problems(d: Doc, mode: str, entries: set[str]) -> list[Any]:
    with pytest.raises(DocumentInvalid) as e:
        parse_document(json.dumps(d), mode=mode, entry_names=entries)  # type: ignore[arg-type]
    return e.value.problems


@pytest.mark.parametrize("case", ERRORS, ids=lambda c: c.name)
@pytest.mark.parametrize("mode", ["strict", "lenient"])
def test_rule_is_enforced_in_both_modes(case: Case, mode: str) -> None:
    d = document()
    entries = entry_names(d)
    case.mutate(d)
    problems = _problems(d, mode, entries)
    assert any(p.path.startswith(case.path) and case.fragment in p.message for p in problems), problems


# Producer variants (ARF-RESEARCH.md section 7, ARF.md section 9): warnings when lenient, errors when strict.
VARIANTS = [
    Case("b2a pair weights", lambda d: (d["components"]["skins"][0].update(weights=[2, 8]), d["data"].append(
        {"id": 8, "name": "j", "type": "application/mpeg.arf.dense", "uri": "data/weights.bin"})),
         "$.components.skins[0].weights", "two tensors"),
    Case("b2a no ibm", _set("components.skeletons.0.inverseBindMatrix", _DELETE),
         "$.components.skeletons[0].inverseBindMatrix", "derived from the rest pose"),
    Case("b2a transform and trs", _set("components.nodes.2.translation", [0, 0.1, 0]), "$.components.nodes[2]",
         "both transform and TRS"),
    Case("b2a mesh data as position", _set("components.meshes.1.data", [1000]), "$.components.meshes[1].data[0]",
         "never"),
    Case("b2a data transform", _set("data.0.transform", IDENTITY), "$.data[0].transform", "blender2arf"),
    Case("b2a early signature", _set("preamble.signature", "MPEG-ARF-2025"), "$.preamble.signature",
         "blender2arf"),
    Case("animationLinks", lambda d: d["components"].update(animationLinks=d["components"].pop("mappings")),
         "$.components.animationLinks", "canonical is mappings"),
    Case("proprietary inside supported", _set("preamble.supportedAnimations.proprietaryAnimations", []),
         "$.preamble.supportedAnimations.proprietaryAnimations", "CD placement"),
    Case("idcc shape objects", _set("components.blendshapeSets.0.shapes", [{"id": 0, "name": "jaw", "shape": 4}]),
         "$.components.blendshapeSets[0].shapes", "IDCC"),
    Case("numeric metadata id", _set("metadata.id", 7), "$.metadata.id", "is a number"),
    Case("children only", lambda d: d["components"]["nodes"][1].pop("parent"), "$.components.nodes[1]",
         "no parent member"),
    Case("parent only", lambda d: d["components"]["nodes"][1].pop("children"), "$.components.nodes[2].parent",
         "does not list"),
    Case("libarf sparse weights", _set("data.2.type", "application/mpeg.arf.sparse"),
         "$.components.skins[0].weights", "libarf sparse"),
    Case("column-major transform", _set("components.nodes.2.transform",
                                        [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0.5, 0, 0, 1.0]),
         "$.components.nodes[2].transform", "column-major"),
    Case("duplicate data id", lambda d: d["data"].append(
        {"id": 7, "name": "dup", "type": "image/png", "uri": "textures/skin.png"}), "$.data[8].id",
         "duplicate data id"),
]


@pytest.mark.parametrize("case", VARIANTS, ids=lambda c: c.name)
def test_variant_warns_when_lenient_and_fails_when_strict(case: Case) -> None:
    d = document()
    entries = entry_names(d)
    case.mutate(d)
    if case.name == "b2a mesh data as position":
        d["components"]["meshes"][1]["data"] = [1]  # position 1 == id 1 here; use a real mismatch:
        d["data"][1]["id"] = 41
        d["structure"]["assets"][0]["lods"][1]["meshes"] = [1]
        case = Case(case.name, case.mutate, "$.components.meshes[1].data[0]", "array position")
    parsed = parse_document(json.dumps(d), mode="lenient", entry_names=entries)
    assert any(w.path.startswith(case.path) and case.fragment in w.message for w in parsed.warnings), parsed.warnings
    problems = _problems(d, "strict", entries)
    assert any(p.path.startswith(case.path) and case.fragment in p.message for p in problems), problems


def test_every_problem_is_listed_not_just_the_first():
    d = document()
    d["components"]["skins"][0]["mesh"] = 5
    d["components"]["nodes"][1]["parent"] = 77
    d["data"][7]["uri"] = "../x.png"
    problems = _problems(d, "lenient", entry_names(document()))
    assert len(problems) >= 3


def test_unit_quaternion_warning_and_age_unknown():
    d = document()
    d["components"]["nodes"][0]["rotation"] = [0, 0, 0, 2]
    d["metadata"]["age"] = -1
    parsed = parse_document(json.dumps(d), mode="strict", entry_names=entry_names(d))
    codes = {w.code for w in parsed.warnings}
    assert {"not_unit", "age_unknown"} <= codes
