"""Generate a complete, valid sample avatar package (`arf sample`).

Deterministic for a given seed and size: the same options give the same bytes, so the
sample doubles as a fixture for tests and benchmarks.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from arfsec.animate.frameworks import ARKIT_URN, FB_FACE2_TO_ARKIT, FB_FACE2_URN
from arfsec.animate.transforms import global_transforms
from arfsec.codec.glb_writer import ImageData, MeshData, PrimitiveData, write_glb
from arfsec.codec.png import encode_png
from arfsec.codec.tensor import encode_tensor
from arfsec.errors import UsageError
from arfsec.model import (
    Asset,
    BlendshapeSet,
    Components,
    DataItem,
    DataType,
    Document,
    LandmarkSet,
    License,
    Lod,
    Mapping,
    MappingEntry,
    Mesh,
    Metadata,
    Node,
    Preamble,
    Skeleton,
    Skin,
    Structure,
    SupportedAnimations,
    TextureSet,
    TextureTarget,
)
from arfsec.package import build_package
from arfsec.sample.body import HEAD_RADII, Body, build_body, head_centre
from arfsec.sample.face import ARKIT_BLENDSHAPES, blendshape_targets, landmark_vertices
from arfsec.sample.skeleton import JointSpec, humanoid_joints

__all__ = ["BODY_URN", "SampleOptions", "generate_sample"]

#: The body framework URN the sample declares (blender2arf's).
BODY_URN = "urn:mpeg:avatar:animation:body:2024"

Progress = Callable[[str], None]


@dataclass(frozen=True)
class SampleOptions:
    vertices: int = 30_000
    joints: int = 65
    blendshapes: int = 52
    seed: int = 0
    name: str = "Sample Avatar"
    low_lod_divisor: int = 8
    #: Store generated tracks: `face` (sequence "smile") and `body` ("wave", "dance").
    animation: bool = False


class _Items:
    """Accumulates data items with sequential ids and their bytes."""

    def __init__(self) -> None:
        self.items: list[DataItem] = []
        self.payload: dict[str, bytes] = {}

    def add(self, name: str, type_: str, uri: str, data: bytes) -> int:
        item_id = len(self.items)
        self.items.append(DataItem(id=item_id, name=name, type=type_, uri=uri))
        self.payload[uri] = data
        return item_id


def _texture(seed: int, variant: int, size: int = 256) -> npt.NDArray[np.uint8]:
    """A skin-tone gradient with a soft pattern; variant 1 adds a blush on the cheeks."""
    y, x = np.mgrid[0:size, 0:size] / size
    base = np.array([224, 172, 150], dtype=np.float64)
    shade = 0.85 + 0.15 * np.sin(6 * np.pi * x + seed) * np.cos(4 * np.pi * y)
    img = base[None, None, :] * shade[..., None]
    if variant == 1:
        for cx in (0.3, 0.7):
            blush = np.exp(-(((x - cx) / 0.08) ** 2 + ((y - 0.55) / 0.06) ** 2))
            img += blush[..., None] * np.array([20.0, -40.0, -30.0])
    out: npt.NDArray[np.uint8] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def _ibm(joints: list[JointSpec]) -> npt.NDArray[np.float32]:
    index = {j.name: i for i, j in enumerate(joints)}
    parents = [index[j.parent] if j.parent is not None else -1 for j in joints]
    local = np.repeat(np.eye(4)[None], len(joints), axis=0)
    local[:, :3, 3] = [j.offset for j in joints]
    g = global_transforms(local, parents)
    return np.linalg.inv(g).reshape(len(joints), 16).astype(np.float32)


def _body_glb(body: Body, name: str, textured: bool, texture: bytes | None) -> bytes:
    prim = PrimitiveData(positions=body.positions, indices=body.indices, normals=body.normals,
                         uvs=body.uvs, material=0 if textured else None)
    if not textured:
        return write_glb([MeshData(primitives=[prim], name=name)])
    material = {"name": "skin", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0},
                                                         "metallicFactor": 0.0, "roughnessFactor": 0.8}}
    images = [ImageData(data=texture or b"", mime_type="image/png", name="skin")]
    return write_glb([MeshData(primitives=[prim], name=name)], images=images, materials=[material])


def _mappings(shape_names: tuple[str, ...]) -> list[Mapping]:
    """ARKit drives the ARKit-named shapes one to one; OpenXR FB face tracking through FACS."""
    arkit = [MappingEntry(id=i, name=n, source=n, target=n, mappingType="blendshape")
             for i, n in enumerate(shape_names)]
    present = set(shape_names)
    fb = [MappingEntry.model_validate({"id": i, "source": src, "target": fb_name, "mappingType": "blendshape",
                                       **({} if w == 1.0 else {"weight": w})})
          for i, (fb_name, src, w) in enumerate(e for e in FB_FACE2_TO_ARKIT if e[1] in present)]
    return [Mapping(id=0, name="ARKit face", animationStandard=ARKIT_URN, version="1.0", mappings=arkit),
            Mapping(id=1, name="OpenXR FB face tracking 2", animationStandard=FB_FACE2_URN, version="1.0",
                    mappings=fb)]


def generate_sample(
    out: str | os.PathLike[str],
    options: SampleOptions = SampleOptions(),
    progress: Progress | None = None,
) -> Document:
    """Write a sample package to `out` and return its document."""
    if not 1 <= options.blendshapes <= len(ARKIT_BLENDSHAPES):
        raise UsageError(f"blendshapes must be 1..{len(ARKIT_BLENDSHAPES)}, not {options.blendshapes}")
    if options.joints < 2:
        raise UsageError(f"a sample skeleton needs at least 2 joints (a body segment), not {options.joints}")
    if options.vertices < 200:
        raise UsageError(f"a sample body needs at least 200 vertices, not {options.vertices}")
    say = progress or (lambda _msg: None)
    rng = np.random.default_rng(options.seed)
    joints = humanoid_joints(options.joints)
    names = [j.name for j in joints]
    items = _Items()

    say("skeleton")
    nodes = []
    for i, j in enumerate(joints):
        children = [k for k, x in enumerate(joints) if x.parent == j.name]
        node: dict[str, object] = {"id": i, "name": j.name, "mapping": j.path}
        if j.parent is not None:
            node["parent"] = names.index(j.parent)
        node.update(children=children, translation=list(j.offset), rotation=[0.0, 0.0, 0.0, 1.0],
                    scale=[1.0, 1.0, 1.0])
        nodes.append(Node.model_validate(node))
    ibm_id = items.add("skeleton_ibm", DataType.DENSE, "data/skeleton_ibm.bin", encode_tensor(_ibm(joints)))

    say(f"body mesh ({options.vertices} vertices)")
    body = build_body(joints, options.vertices)
    low = build_body(joints, max(400, options.vertices // options.low_lod_divisor))
    tex_base = encode_png(_texture(options.seed, 0))
    tex_blush = encode_png(_texture(options.seed, 1))
    body_id = items.add("body", DataType.GLB, "meshes/body.glb", _body_glb(body, "body", True, tex_base))
    low_id = items.add("body_low", DataType.GLB, "meshes/body_low.glb", _body_glb(low, "body_low", False, None))
    w_id = items.add("body_weights", DataType.DENSE, "data/body_weights.bin", encode_tensor(body.weights))
    wl_id = items.add("body_low_weights", DataType.DENSE, "data/body_low_weights.bin", encode_tensor(low.weights))

    say(f"{options.blendshapes} blendshapes")
    shape_names = ARKIT_BLENDSHAPES[: options.blendshapes]
    centre = head_centre(joints)
    shape_ids: list[int] = []
    if "head" in names:
        targets = blendshape_targets(body.positions, body.head_vertices, centre, HEAD_RADII, shape_names, rng)
        for name, target in zip(shape_names, targets, strict=True):
            glb = write_glb([MeshData(primitives=[PrimitiveData(positions=target, indices=body.indices)],
                                      name=name)])
            shape_ids.append(items.add(name, DataType.GLB, f"blendshapes/body_{name}.glb", glb))

    say("landmarks and textures")
    lm_names: list[str] = []
    lm_id = -1  # no head, no face: no landmark tensor (an empty tensor is refused by decode_tensor)
    if "head" in names:
        lm_names, lm_idx = landmark_vertices(body.positions, body.head_vertices, centre, HEAD_RADII)
        lm_id = items.add("face_landmarks", DataType.DENSE, "data/face_landmarks.bin", encode_tensor(lm_idx))
    t0 = items.add("skin_base", DataType.PNG, "textures/skin_base.png", tex_base)
    t1 = items.add("skin_blush", DataType.PNG, "textures/skin_blush.png", tex_blush)

    has_face = bool(shape_ids)
    meshes = [Mesh(id=0, name="body", path="meshes/body", data=[body_id]),
              Mesh(id=1, name="body_low", path="meshes/body_low", data=[low_id])]
    face_refs = {"blendshapeSet": 0, "landmarkSet": 0} if has_face else {}
    skins = [Skin.model_validate({"id": 0, "name": "body_skin", "skeleton": 0, "mesh": 0, "weights": w_id,
                                  "textureSet": 0, **face_refs}),
             Skin(id=1, name="body_low_skin", skeleton=0, mesh=1, weights=wl_id)]
    components = Components(
        nodes=nodes,
        skeletons=[Skeleton(id=0, name="humanoid", root=0, joints=list(range(len(joints))),
                            inverseBindMatrix=ibm_id)],
        skins=skins,
        meshes=meshes,
        blendshapeSets=[BlendshapeSet(id=0, name="face", baseMesh=0, shapes=list(shape_ids))] if has_face else [],
        landmarkSets=[LandmarkSet(id=0, name="face_landmarks", baseMesh=0, vertices=lm_id, names=lm_names)]
        if has_face else [],
        textureSets=[TextureSet(id=0, name="skin", material=body_id, materialPath="/materials/0",
                                targets=[TextureTarget(id=0, name="base", texture=t0),
                                         TextureTarget(id=1, name="blush", texture=t1)])],
        mappings=_mappings(shape_names) if has_face else [],
    )
    high = Lod(name="high_quality", meshes=[0], skins=[0], skeletons=[0],
               blendshapeSets=[0] if has_face else [], landmarkSets=[0] if has_face else [], textureSets=[0])
    low_lod = Lod(name="low_quality", meshes=[1], skins=[1], skeletons=[0], blendshapeSets=[],
                  landmarkSets=[], textureSets=[])
    doc = Document(
        preamble=Preamble(
            signature="ARF", version="1.0",
            supportedAnimations=SupportedAnimations(
                faceAnimations=[ARKIT_URN, FB_FACE2_URN] if has_face else [], bodyAnimations=[BODY_URN],
                handAnimations=[], landmarkAnimations=[], textureAnimations=[]),
        ),
        metadata=Metadata(
            name=options.name,
            id=str(uuid.UUID(bytes=rng.bytes(16), version=4)),
            age=30, gender="unspecified",
            license=License(avatarPermission="everyone", commercialUsage="personalNonProfit",
                            allowExcessivelyViolentUsage=False, allowExcessivelySexualUsage=False,
                            allowPoliticalOrReligiousUsage=False, allowAntisocialOrHateUsage=False,
                            creditNotation="required", allowRedistribution=False, modification="prohibited",
                            licenseUrl="https://vrm.dev/licenses/1.0/"),
        ),
        structure=Structure(assets=[Asset(id=0, name="body", isMain=True, lods=[high, low_lod])]),
        components=components,
        data=items.items,
    )
    say("writing package")
    build_package(Path(out), doc, items.payload)
    if options.animation:
        from arfsec.sample.motion import body_track, face_track
        from arfsec.tracks import add_track

        say("animation tracks")
        tracks = [body_track(joints, BODY_URN)] + ([face_track(len(shape_names))] if has_face else [])
        for track in tracks:
            seqs = [(q.name, q.start, q.end) for q in track.sequences]
            add_track(Path(out), track.name, track.data, sequences=seqs, declare_profile=False, mode="strict")
        from arfsec.package import Package

        with Package.open(Path(out)) as pkg:
            return pkg.document
    return doc
