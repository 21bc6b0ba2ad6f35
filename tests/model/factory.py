"""A small valid ARF document as plain JSON data; tests mutate one thing and re-check."""

from __future__ import annotations

import copy
from typing import Any

IDENTITY = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]

_BASE: dict[str, Any] = {
    "preamble": {
        "signature": "ARF",
        "version": "1.0",
        "supportedAnimations": {"faceAnimations": ["urn:x:face"], "bodyAnimations": ["urn:x:body"]},
    },
    "metadata": {"name": "Alice", "id": "7c0e2a1e-8d0b-4c55-9a59-8e0c5b8b9f11", "age": 31, "gender": "female"},
    "structure": {
        "assets": [
            {"id": 0, "name": "body", "isMain": True, "lods": [
                {"name": "high_quality", "meshes": [0], "skins": [0], "skeletons": [0],
                 "blendshapeSets": [0], "landmarkSets": [0], "textureSets": [0]},
                {"name": "low_quality", "meshes": [1], "skins": [], "skeletons": [],
                 "blendshapeSets": [], "landmarkSets": [], "textureSets": []},
            ]}
        ]
    },
    "components": {
        "nodes": [
            {"id": 10, "name": "hips", "children": [11], "translation": [0, 0.95, 0], "rotation": [0, 0, 0, 1]},
            {"id": 11, "name": "spine", "parent": 10, "children": [12], "translation": [0, 0.1, 0]},
            {"id": 12, "name": "head", "parent": 11, "transform": IDENTITY},
        ],
        "skeletons": [{"id": 0, "name": "skel", "root": 10, "joints": [10, 11, 12], "inverseBindMatrix": 3}],
        "meshes": [{"id": 0, "name": "body", "data": [0]}, {"id": 1, "name": "body_low", "data": [1]}],
        "skins": [{"id": 0, "name": "skin", "skeleton": 0, "mesh": 0, "weights": 2, "blendshapeSet": 0}],
        "blendshapeSets": [{"id": 0, "name": "face", "baseMesh": 0, "shapes": [4, 5]}],
        "landmarkSets": [{"id": 0, "name": "lm", "baseMesh": 0, "vertices": 6}],
        "textureSets": [{"id": 0, "name": "skin", "targets": [{"id": 0, "name": "base", "texture": 7}]}],
        "mappings": [{"id": 0, "name": "arkit", "animationStandard": "urn:x:face", "mappings": [
            {"source": "jawOpen", "target": "jawOpen", "mappingType": "blendshape"}]}],
    },
    "data": [
        {"id": 0, "name": "body", "type": "model/gltf-binary", "uri": "meshes/body.glb"},
        {"id": 1, "name": "body_low", "type": "model/gltf-binary", "uri": "meshes/body_low.glb"},
        {"id": 2, "name": "weights", "type": "application/mpeg.arf.dense", "uri": "data/weights.bin"},
        {"id": 3, "name": "ibm", "type": "application/mpeg.arf.dense", "uri": "data/ibm.bin"},
        {"id": 4, "name": "jawOpen", "type": "model/gltf-binary", "uri": "blendshapes/body_jawOpen.glb"},
        {"id": 5, "name": "eyeBlinkLeft", "type": "model/gltf-binary", "uri": "blendshapes/body_eyeBlinkLeft.glb"},
        {"id": 6, "name": "landmarks", "type": "application/mpeg.arf.dense", "uri": "data/landmarks.bin"},
        {"id": 7, "name": "skin", "type": "image/png", "uri": "textures/skin.png"},
    ],
}


def document() -> dict[str, Any]:
    return copy.deepcopy(_BASE)


def entry_names(doc: dict[str, Any]) -> set[str]:
    return {"arf.json", *(d["uri"] for d in doc["data"])}
