"""Packages as the public producers write them, byte for byte, without arfsec's writer.

Two producers are reproduced from what ARF-RESEARCH.md (sections 2, 4 and 7) and ARF.md section 9
describe, cross-checked against their published writers:

- **libarf** (ARFPlayer's C library, `arf_writer.c`/`arf_format.h`): `arf.json` printed field by
  field (one-line objects, `%.9g` floats, `byteLength` on every item), a zip written by libzip
  with DEFLATE level 1 in the writer's entry order (`arf.json`, `id_map.txt`, the tensors, each
  stream after its tensor), centimetres, mesh geometry as two dense tensors, the sparse weight
  tensor, face blendshapes as one dense `[S, V, 3]` delta tensor (`arf_format.h`: "raw deltas
  here, GLB targets in the spec"), undeclared streams at `animations/joints.bin`, `face.bin`,
  `landmarks.bin` with one CONFIG, every joint/shape/landmark in every frame, profiles
  `arf-body-v1`/`arf-face-v1`/`arf-landmark-v1`, set ids 0, LANDMARK flags 0x20, and a texture
  set of opaque PNG bytes at `data/texture_material.bin`/`texture_target_<i>.bin`. Its document
  has no `Asset.id`, no `metadata.age`/`gender` and `supportedAnimations` as a list of profiles.
- **blender2arf** (b3760f6): `json.dump(indent=4)`, a Python `zipfile` of the export directory
  (everything DEFLATEd, `arf.json` first as `os.walk` lists it), GLBs as its SimpleGLBGenerator
  writes them (POSITION/NORMAL/TEXCOORD_0, uint32 indices, an accessor `byteOffset` of 0 on every
  accessor), defects 1-5 and 7-8 of ARF-RESEARCH.md 7.4: mesh `data` holding an array position,
  blendshape data ids from `hash() % 10000` (one of them colliding with a weight tensor's id), a
  set whose counter `shapes` ids hit two dense tensors and the *Shirt's* GLB, pair weights with
  Blender vertex counts, no inverse bind matrices, both `transform` (armature space) and a
  corrupted TRS on every node, every LOD listing the skins, `data[].transform`,
  `skeleton.transform` and `animationLinks`.

The meshes are small (a 12-vertex column for the body, an 8-vertex box for the shirt) so the
tests can compute expected poses by hand.
"""

from __future__ import annotations

import json
import os
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# --- shared bits ---------------------------------------------------------------------------------


def dense(arr: np.ndarray, dtype_code: int) -> bytes:
    """ARF dense tensor: LE int32 ndims, dims, componentType, then row-major data."""
    head = struct.pack(f"<i{arr.ndim}ii", arr.ndim, *arr.shape, dtype_code)
    return head + np.ascontiguousarray(arr).tobytes()


def aau(unit_type: int, payload: bytes, reserved: int = 0) -> bytes:
    return bytes([(unit_type << 1) | reserved]) + struct.pack(">I", len(payload)) + payload


def aau_config(profile: str, timescale: float, reserved: int = 0) -> bytes:
    p = profile.encode()
    return aau(0, struct.pack(">IB", 0, len(p)) + p + struct.pack(">f", timescale), reserved)


def aau_joint(ts: int, set_id: int, matrices: np.ndarray) -> bytes:
    """Every joint listed, in order, as libarf's writer emits them (velocity flag clear)."""
    out = struct.pack(">IHBH", ts, set_id, 0, len(matrices) - 1)
    for j, m in enumerate(matrices):
        out += struct.pack(">H", j) + struct.pack(">16f", *np.asarray(m, dtype=np.float32).reshape(16))
    return aau(2, out)


def aau_blendshape(ts: int, set_id: int, weights: list[float]) -> bytes:
    out = struct.pack(">IHBH", ts, set_id, 0, len(weights) - 1)
    for s, w in enumerate(weights):
        out += struct.pack(">Hf", s, w)
    return aau(1, out)


def aau_landmark(ts: int, set_id: int, coords: np.ndarray) -> bytes:
    out = struct.pack(">IHBH", ts, set_id, 1 << 5, len(coords) - 1)
    for i, c in enumerate(coords):
        out += struct.pack(">H3f", i, *c)
    return aau(3, out)


def translation(x: float, y: float, z: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def rot_x(deg: float) -> np.ndarray:
    a = np.radians(deg)
    m = np.eye(4)
    m[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return m


def column_mesh(heights: tuple[float, ...], half: float) -> tuple[np.ndarray, np.ndarray]:
    """A square column: 4 vertices per level, two triangles per side between levels."""
    ring = [(-half, half), (half, half), (half, -half), (-half, -half)]
    pos = np.array([(x, y, z) for y in heights for (x, z) in ring], dtype=np.float32)
    tris = []
    for lv in range(len(heights) - 1):
        for s in range(4):
            a, b = lv * 4 + s, lv * 4 + (s + 1) % 4
            c, d = a + 4, b + 4
            tris += [(a, b, d), (a, d, c)]
    return pos, np.array(tris, dtype=np.uint32)


# --- libarf --------------------------------------------------------------------------------------

LIBARF_JOINTS = ("hips", "spine", "head")
LIBARF_PARENTS = (-1, 0, 1)
#: Rest translations in centimetres (libarf's unit), parent-relative.
LIBARF_REST_CM = ((0.0, 95.0, 0.0), (0.0, 30.0, 0.0), (0.0, 40.5, 0.0))
LIBARF_HEIGHTS_CM = (80.0, 125.0, 170.0)


def _g9(v: float) -> str:
    """C's printf("%.9g", (double) v) for a float32 value."""
    return f"{float(np.float32(v)):.9g}"


@dataclass
class LibarfPackage:
    path: Path
    positions: np.ndarray  # [V, 3] cm
    faces: np.ndarray
    rest_global: np.ndarray  # [J, 4, 4] cm
    weights: np.ndarray  # dense [V, J]
    deltas: np.ndarray  # [S, V, 3] cm
    landmarks: np.ndarray  # [L] vertex indices
    frames: list[np.ndarray]  # per frame [J, 4, 4] local matrices, cm
    face_frames: list[list[float]]


def _libarf_json(n_verts_bytes: dict[str, int], nodes: list[tuple[str, int, tuple[float, ...]]],
                 *, with_face: bool, with_landmarks: bool, targets: int = 0) -> str:
    s = "{\n"
    sa = '["arf-body-v1"' + (', "arf-face-v1"' if with_face else "") + (
        ', "arf-landmark-v1"' if with_landmarks else "") + "]"
    s += f'  "preamble": {{"signature": "ARF", "version": "1.0", "supportedAnimations": {sa}}},\n'
    s += '  "metadata": {"name": "avatar", "id": "0"},\n'
    s += '  "structure": {"assets": [{"name": "body", "isMain": true, "lods": [\n'
    s += '    {"name": "lod0", "skins": [0], "meshes": [0], "skeletons": [0]'
    if with_face:
        s += ', "blendshapeSets": [0]'
    if with_landmarks:
        s += ', "landmarkSets": [0]'
    if targets:
        s += ', "textureSets": [0]'
    s += "}\n  ]}]},\n"
    s += '  "components": {\n'
    s += '    "nodes": [\n'
    for j, (name, parent, t) in enumerate(nodes):
        s += f'      {{"id": {j}, "name": "{name}", "mapping": "{name}"'
        if parent >= 0:
            s += f', "parent": {parent}'
        s += ', "translation": [' + ", ".join(_g9(x) for x in t) + "]"
        s += ', "rotation": [' + ", ".join(_g9(x) for x in (0, 0, 0, 1)) + "]"
        s += ', "scale": [' + ", ".join(_g9(x) for x in (1, 1, 1)) + "]"
        s += "},\n" if j + 1 < len(nodes) else "}\n"
    s += "    ],\n"
    joints = ", ".join(str(j) for j in range(len(nodes)))
    s += f'    "skeletons": [{{"id": 0, "name": "skeleton0", "root": 0, "joints": [{joints}], ' \
         '"inverseBindMatrix": 3}],\n'
    s += '    "skins": [{"id": 0, "name": "skin0", "mapping": "skin0", "skeleton": 0, "mesh": 0, "weights": 2'
    s += ', "textureSet": 0}],\n' if targets else '}],\n'
    s += '    "meshes": [{"id": 0, "name": "mesh0", "path": "mesh0", "data": [0, 1]}]'
    if with_face:
        s += ',\n    "blendshapeSets": [{"id": 0, "name": "face_expression", "baseMesh": 0, "shapes": [4]}]'
    if with_landmarks:
        s += ',\n    "landmarkSets": [{"id": 0, "name": "landmarks", "baseMesh": 0, "vertices": 5}]'
    if targets:
        s += ',\n    "textureSets": [{"id": 0, "name": "skin", "animationInfo": [], "material": 6, ' \
             '"materialPath": "", "targets": ['
        s += ", ".join(f'{{"id": {t}, "name": "tint{t}", "texture": {7 + t}, "texturePath": ""}}'
                       for t in range(targets))
        s += "]}]"
    s += "\n  },\n"
    s += '  "data": [\n'
    items = [(0, "mesh_positions", "data/mesh_positions.bin", "application/mpeg.arf.dense"),
             (1, "mesh_indices", "data/mesh_indices.bin", "application/mpeg.arf.dense"),
             (2, "skin_weights", "data/skin_weights.bin", "application/mpeg.arf.sparse"),
             (3, "inverse_bind_matrices", "data/inv_bind_pose.bin", "application/mpeg.arf.dense")]
    if with_face:
        items.append((4, "face_blendshape_deltas", "data/face_blendshapes.bin", "application/mpeg.arf.dense"))
    if with_landmarks:
        items.append((5, "landmark_vertices", "data/landmark_vertices.bin", "application/mpeg.arf.dense"))
    if targets:
        items.append((6, "texture_material", "data/texture_material.bin", "image/png"))
        items += [(7 + t, f"texture_target_{t}", f"data/texture_target_{t}.bin", "image/png") for t in range(targets)]
    for i, (id_, name, uri, mime) in enumerate(items):
        s += f'    {{"id": {id_}, "name": "{name}", "uri": "{uri}", "type": "{mime}", ' \
             f'"byteLength": {n_verts_bytes[uri]}' + ("}\n" if i + 1 == len(items) else "},\n")
    s += "  ]\n}\n"
    return s


def libarf_rest() -> np.ndarray:
    J = len(LIBARF_JOINTS)
    g = np.empty((J, 4, 4))
    for j in range(J):
        local = translation(*LIBARF_REST_CM[j])
        g[j] = local if LIBARF_PARENTS[j] < 0 else g[LIBARF_PARENTS[j]] @ local
    return g


def png(width: int, height: int, rgb: tuple[int, int, int]) -> bytes:
    """A solid-colour 8-bit RGB PNG (the opaque image bytes libarf stores for a texture set)."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    rows = b"".join(b"\x00" + bytes(rgb) * width for _ in range(height))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def build_libarf(path: Path, *, with_face: bool = True, with_landmarks: bool = True, texture_targets: int = 2,
                 later_config: float | None = 60.0, frames: int = 4) -> LibarfPackage:
    """A libarf `.arfz`: the JSON text, tensors, streams and zip as its writer emits them.

    `later_config` appends a second CONFIG with that timescale after the second JOINT frame
    (ARFPlayer's reader ignores it; the issue's report). None leaves the stream as written.
    """
    pos, tri = column_mesh(LIBARF_HEIGHTS_CM, 15.0)
    V, J = pos.shape[0], len(LIBARF_JOINTS)
    rest = libarf_rest()
    # Bottom ring on the hips, middle ring half hips half spine, top ring on the head.
    weights = np.zeros((V, J), dtype=np.float32)
    weights[0:4, 0] = 1.0
    weights[4:8, 0] = 0.5
    weights[4:8, 1] = 0.5
    weights[8:12, 2] = 1.0
    # libarf keeps the non-zero entries in its own order; write them joint-major (not vertex-major).
    nz = [(v, j) for j in range(J) for v in range(V) if weights[v, j] != 0]
    flat = np.array([v * J + j for v, j in nz], dtype=np.uint32)
    wv = np.array([weights[v, j] for v, j in nz], dtype=np.float32)
    sparse = struct.pack("<6i", 2, V, J, len(nz), 5125, 5126) + flat.astype("<u4").tobytes() + wv.astype(
        "<f4").tobytes()
    ibm = np.linalg.inv(rest).reshape(J, 16).astype(np.float32)
    deltas = np.zeros((2, V, 3), dtype=np.float32)
    deltas[0, 8:12, 2] = 3.0  # "jaw": the top ring moves 3 cm forward
    deltas[1, 8:12, 1] = -1.5  # "squash": 1.5 cm down
    lm = np.array([8, 10, 0], dtype=np.uint32)

    # Frames: the spine bends about X by 10 degrees per frame, the head keeps its rest offset.
    local_frames = []
    for f in range(frames):
        mats = np.stack([translation(*LIBARF_REST_CM[0]),
                         translation(*LIBARF_REST_CM[1]) @ rot_x(10.0 * f),
                         translation(*LIBARF_REST_CM[2])])
        local_frames.append(mats)
    face_frames = [[0.25 * f, 1.0 - 0.25 * f] for f in range(frames)]

    entries: dict[str, bytes] = {}
    entries["data/mesh_positions.bin"] = dense(pos.astype("<f4"), 5126)
    entries["data/mesh_indices.bin"] = dense(tri.astype("<u4"), 5125)
    entries["data/skin_weights.bin"] = sparse
    entries["data/inv_bind_pose.bin"] = dense(ibm.astype("<f4"), 5126)
    joints = aau_config("arf-body-v1", 30.0)
    for f, mats in enumerate(local_frames):
        joints += aau_joint(f, 0, mats)
        if f == 1 and later_config is not None:
            joints += aau_config("arf-body-v1", later_config)
    entries["animations/joints.bin"] = joints
    if with_face:
        entries["data/face_blendshapes.bin"] = dense(deltas.astype("<f4"), 5126)
        entries["animations/face.bin"] = aau_config("arf-face-v1", 30.0) + b"".join(
            aau_blendshape(f, 0, w) for f, w in enumerate(face_frames))
    if with_landmarks:
        entries["data/landmark_vertices.bin"] = dense(lm.astype("<u4"), 5125)
        entries["animations/landmarks.bin"] = aau_config("arf-landmark-v1", 30.0) + b"".join(
            aau_landmark(f, 0, pos[lm] + np.float32(f)) for f in range(frames))
    if texture_targets:
        entries["data/texture_material.bin"] = png(4, 4, (200, 160, 140))
        for t in range(texture_targets):
            entries[f"data/texture_target_{t}.bin"] = png(4, 4, (200, 100 + 40 * t, 140))
    nodes = [(LIBARF_JOINTS[j], LIBARF_PARENTS[j], LIBARF_REST_CM[j]) for j in range(J)]
    text = _libarf_json({k: len(v) for k, v in entries.items()}, nodes, with_face=with_face,
                        with_landmarks=with_landmarks, targets=texture_targets)
    id_map = "".join(f"node\t{j}\t{n}\n" for j, n in enumerate(LIBARF_JOINTS))
    id_map += "mesh\t0\tmesh0\nskin\t0\tskin0\nskeleton\t0\tskeleton0\n"
    if with_face:
        id_map += "blendshapeSet\t0\tface_expression\n"
    if with_landmarks:
        id_map += "landmarkSet\t0\tlandmarks\n"
    if texture_targets:
        id_map += "textureSet\t0\tskin\n" + "".join(f"textureTarget\t{t}\ttint{t}\n" for t in range(texture_targets))
    order = ["arf.json", "id_map.txt", "data/mesh_positions.bin", "data/mesh_indices.bin",
             "data/skin_weights.bin", "data/inv_bind_pose.bin", "animations/joints.bin"]
    if with_face:
        order += ["data/face_blendshapes.bin", "animations/face.bin"]
    if with_landmarks:
        order += ["data/landmark_vertices.bin", "animations/landmarks.bin"]
    if texture_targets:
        order += ["data/texture_material.bin"] + [f"data/texture_target_{t}.bin" for t in range(texture_targets)]
    entries["arf.json"] = text.encode()
    entries["id_map.txt"] = id_map.encode()
    with zipfile.ZipFile(path, "w") as zf:
        for name in order:
            info = zipfile.ZipInfo(name, date_time=(2026, 1, 5, 12, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.flag_bits |= 0x800  # ZIP_FL_ENC_UTF_8
            zf.writestr(info, entries[name], compresslevel=1)
    return LibarfPackage(path, pos, tri, rest, weights, deltas, lm, local_frames, face_frames)


# --- blender2arf ---------------------------------------------------------------------------------

B2A_BONES = ("CC_Base_Hip", "CC_Base_Spine01", "CC_Base_Head")
#: Bone rest matrices in armature space, Blender coordinates (Z up): bones point up (+Z), so
#: Blender's bone Y axis is rotated onto +Z (a -90 degree turn about X... here +90, Blender's
#: convention for a bone along +Z).
B2A_BONE_HEADS = ((0.0, 0.0, 0.9), (0.0, 0.0, 1.2), (0.0, 0.0, 1.55))
B2A_PARENTS = (-1, 0, 1)
_C = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)


def _to_gltf(m: np.ndarray) -> np.ndarray:
    return _C @ m @ _C.T


def _quat_wxyz(m: np.ndarray) -> tuple[float, float, float, float]:
    """mathutils' Matrix.decompose() rotation as (w, x, y, z), for a pure rotation block."""
    r = m[:3, :3]
    w = np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = (r[2, 1] - r[1, 2]) / (4 * w)
    y = (r[0, 2] - r[2, 0]) / (4 * w)
    z = (r[1, 0] - r[0, 1]) / (4 * w)
    return float(w), float(x), float(y), float(z)


def b2a_bone_matrices() -> list[np.ndarray]:
    """`bone.matrix_local` of each bone (armature space, Blender axes)."""
    return [translation(*h) @ rot_x(-90.0) for h in B2A_BONE_HEADS]


def b2a_rest_global_gltf() -> np.ndarray:
    """The armature-space rest matrices in glTF axes, as the node `transform`s carry them."""
    return np.stack([_to_gltf(m) for m in b2a_bone_matrices()])


def glb_b2a(name: str, positions: np.ndarray, normals: np.ndarray, uvs: np.ndarray, indices: np.ndarray,
            *, material: bool) -> bytes:
    """A GLB laid out as blender2arf's SimpleGLBGenerator writes it (compact JSON, 4-byte aligned)."""
    buf = bytearray()
    accessors: list[dict[str, object]] = []
    views: list[dict[str, object]] = []

    def add(data: np.ndarray, ctype: int, atype: str, target: int) -> int:
        pad = (4 - len(buf) % 4) % 4
        buf.extend(b"\x00" * pad)
        off = len(buf)
        raw = np.ascontiguousarray(data).tobytes()
        buf.extend(raw)
        views.append({"buffer": 0, "byteOffset": off, "byteLength": len(raw), "target": target})
        acc: dict[str, object] = {"bufferView": len(views) - 1, "byteOffset": 0, "componentType": ctype,
                                  "count": len(data), "type": atype}
        if atype == "VEC3" and data.shape[1] == 3:
            acc["min"] = data.min(axis=0).tolist()
            acc["max"] = data.max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    prim: dict[str, object] = {"attributes": {}, "mode": 4}
    attrs: dict[str, int] = {}
    attrs["POSITION"] = add(positions.astype("<f4"), 5126, "VEC3", 34962)
    attrs["NORMAL"] = add(normals.astype("<f4"), 5126, "VEC3", 34962)
    attrs["TEXCOORD_0"] = add(uvs.astype("<f4"), 5126, "VEC2", 34962)
    prim["attributes"] = attrs
    prim["indices"] = add(indices.reshape(-1).astype("<u4"), 5125, "SCALAR", 34963)
    gltf: dict[str, object] = {"asset": {"version": "2.0", "generator": "Blender ARF Exporter"}, "scene": 0,
                               "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}], "meshes": [],
                               "accessors": [], "bufferViews": [], "buffers": []}
    if material:
        prim["material"] = 0
        gltf["materials"] = [{"name": f"{name}_mat", "pbrMetallicRoughness": {
            "baseColorFactor": [0.8, 0.7, 0.6, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.5}}]
    gltf["meshes"] = [{"name": name, "primitives": [prim]}]
    gltf["accessors"] = accessors
    gltf["bufferViews"] = views
    gltf["buffers"] = [{"byteLength": len(buf)}]
    js = json.dumps(gltf, separators=(",", ":")).encode()
    js += b" " * ((4 - len(js) % 4) % 4)
    data = bytes(buf) + b"\x00" * ((4 - len(buf) % 4) % 4)
    total = 12 + 8 + len(js) + 8 + len(data)
    return (b"glTF" + struct.pack("<II", 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(data), 0x004E4942) + data)


@dataclass
class B2APackage:
    path: Path
    body_positions: np.ndarray
    body_faces: np.ndarray
    shape_positions: dict[str, np.ndarray]
    shirt_positions: np.ndarray
    rest_global: np.ndarray  # [J, 4, 4] glTF axes
    joints: np.ndarray  # [V, 4]
    weights: np.ndarray  # [V, 4]


B2A_SHAPES = ("Mouth_Smile_L", "Eye_Blink_L", "Jaw_Open")
#: `hash(f"Body_{key}") % 10000` of one run (Python salts str hashes per process): the first
#: collides with the body's weight tensor id, as ARF-RESEARCH.md 7.4 #2 warns.
B2A_SHAPE_IDS = (2, 7730, 5183)


def _flat(m: np.ndarray) -> list[float]:
    return [float(x) for x in m.reshape(16)]


def build_b2a(directory: Path, shape_ids: tuple[int, ...] = B2A_SHAPE_IDS, *, lods: bool = False) -> B2APackage:
    """blender2arf's export of a body (3 shape keys) and a shirt on a 3-bone armature.

    `lods=True` is its `--lods` option: decimated `lods/<mesh>_LOD2.glb` and `_LOD3.glb` items
    (with `level`) whose data ids the medium and low LODs list as mesh ids.
    """
    temp = directory / "arf_temp"
    body_pos, body_tri = column_mesh((0.8, 1.25, 1.7), 0.15)
    V = body_pos.shape[0]
    nrm = np.zeros_like(body_pos)
    nrm[:, [0, 2]] = body_pos[:, [0, 2]]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    uv = np.stack([np.tile([0.0, 0.25, 0.5, 0.75], 3), np.repeat([1.0, 0.5, 0.0], 4)], axis=1).astype(np.float32)
    shirt_pos, shirt_tri = column_mesh((1.1, 1.4), 0.2)
    shirt_nrm = np.tile(np.array([[0.0, 1.0, 0.0]], dtype=np.float32), (8, 1))
    shirt_uv = np.zeros((8, 2), dtype=np.float32)
    shape_pos = {}
    for k, key in enumerate(B2A_SHAPES):
        p = body_pos.copy()
        p[8:12, 2] += 0.01 * (k + 1)
        shape_pos[key] = p
    # Bone indices follow armature.bones order; Blender vertex count == GLB count for the body
    # (no UV seam), 6 Blender vertices for the shirt whose GLB splits them into 8.
    joints = np.zeros((V, 4), dtype=np.uint16)
    weights = np.zeros((V, 4), dtype=np.float32)
    weights[0:4, 0] = 1.0
    joints[4:8, :2] = (0, 1)
    weights[4:8, :2] = 0.5
    joints[8:12, 0] = 2
    weights[8:12, 0] = 1.0
    shirt_joints = np.zeros((6, 4), dtype=np.uint16)
    shirt_weights = np.zeros((6, 4), dtype=np.float32)
    shirt_joints[:, 0] = 1
    shirt_weights[:, 0] = 1.0

    bones = b2a_bone_matrices()
    nodes = []
    for i, name in enumerate(B2A_BONES):
        parent = B2A_PARENTS[i]
        local = bones[i] if parent < 0 else np.linalg.inv(bones[parent]) @ bones[i]
        w, x, y, z = _quat_wxyz(local)
        loc = local[:3, 3]
        node: dict[str, object] = {
            "name": name, "id": i, "mapping": f"avatar/skeleton/{name}",
            "transform": _flat(_to_gltf(bones[i])),
            "translation": [float(loc[0]), float(loc[2]), float(-loc[1])],
            # blender2arf passes (x, y, z, w) to a helper that expects (w, x, y, z): [y, w, -z, x].
            "rotation": [y, w, -z, x],
            "scale": [1.0, 1.0, 1.0],
        }
        if parent >= 0:
            node["parent"] = parent
        nodes.append(node)
    for node in nodes:
        children = [n["id"] for n in nodes if n.get("parent") == node["id"]]
        if children:
            node["children"] = children

    files: dict[str, bytes] = {}
    files["meshes/Body.glb"] = glb_b2a("Body", body_pos, nrm, uv, body_tri, material=True)
    files["meshes/Shirt.glb"] = glb_b2a("Shirt", shirt_pos, shirt_nrm, shirt_uv, shirt_tri, material=True)
    for key in B2A_SHAPES:
        files[f"blendshapes/Body_{key}.glb"] = glb_b2a("Body", shape_pos[key], nrm, uv, body_tri, material=False)
    files["data/Body_skin_joints.bin"] = dense(joints.astype("<u2"), 5123)
    files["data/Body_skin_weights.bin"] = dense(weights.astype("<f4"), 5126)
    files["data/Shirt_skin_joints.bin"] = dense(shirt_joints.astype("<u2"), 5123)
    files["data/Shirt_skin_weights.bin"] = dense(shirt_weights.astype("<f4"), 5126)

    ident = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    # blender2arf's _data_counter: every GLB and tensor takes the next number (shapes take hashes).
    counter = iter(range(100))
    data: list[dict[str, object]] = []
    ids: dict[str, int] = {}
    lod_ids: dict[str, list[int]] = {"Body": [], "Shirt": []}
    positions: dict[str, int] = {}

    def add(name: str, mime: str, uri: str, **extra: object) -> int:
        ids[name] = next(counter)
        data.append({"id": ids[name], "name": name, "type": mime, "uri": uri, **extra})
        return ids[name]

    for mesh in ("Body", "Shirt"):
        add(mesh, "model/gltf-binary", f"meshes/{mesh}.glb", transform=ident)
        positions[mesh] = len(data) - 1
        add(f"{mesh}_skin_joints", "application/mpeg.arf.dense", f"data/{mesh}_skin_joints.bin")
        add(f"{mesh}_skin_weights", "application/mpeg.arf.dense", f"data/{mesh}_skin_weights.bin")
        if mesh == "Body":
            for key, hid in zip(B2A_SHAPES, shape_ids, strict=True):
                data.append({"id": hid, "name": key, "type": "model/gltf-binary",
                             "uri": f"blendshapes/Body_{key}.glb"})
        if lods:  # create_lod(mesh, 2) and (mesh, 3): decimated GLBs with a `level`
            for level in (2, 3):
                lod_ids[mesh].append(add(f"{mesh}_LOD{level}", "model/gltf-binary", f"lods/{mesh}_LOD{level}.glb",
                                         level=level))
    body_id, shirt_id = ids["Body"], ids["Shirt"]
    if lods:
        files["lods/Body_LOD2.glb"] = glb_b2a("Body_LOD2", body_pos[:8], nrm[:8], uv[:8], body_tri[:8], material=True)
        files["lods/Body_LOD3.glb"] = glb_b2a("Body_LOD3", body_pos[:8], nrm[:8], uv[:8], body_tri[:4], material=True)
        files["lods/Shirt_LOD2.glb"] = glb_b2a("Shirt_LOD2", shirt_pos, shirt_nrm, shirt_uv, shirt_tri[:6],
                                               material=True)
        files["lods/Shirt_LOD3.glb"] = glb_b2a("Shirt_LOD3", shirt_pos, shirt_nrm, shirt_uv, shirt_tri[:4],
                                               material=True)

    def lods_of(mesh: str, skins: list[int], sets: list[int]) -> list[dict[str, object]]:
        # medium/low list the LOD GLBs' *data* ids as meshes (no mesh component is written for them).
        medium, low = (lod_ids[mesh] or [None, None])
        return [{"name": "high_quality", "skins": skins, "meshes": [ids[mesh]], "skeletons": [0],
                 "blendshapeSets": sets},
                {"name": "medium_quality", "skins": skins, "meshes": [] if medium is None else [medium],
                 "skeletons": [0], "blendshapeSets": sets},
                {"name": "low_quality", "skins": skins, "meshes": [] if low is None else [low], "skeletons": [0],
                 "blendshapeSets": sets}]

    face_link = {"id": 8, "name": "OpenXR_Face_Tracking_Link",
                 "animationStandard": "urn:khronos:openxr:facial-animation:fb-tracking2", "version": "1.0",
                 "mappings": [{"id": 6, "name": "Mouth_Smile_L_mapping", "source": "Mouth_Smile_L",
                               "target": "XR_FACE_EXPRESSION2_LIP_CORNER_PULLER_L_FB", "mappingType": "blendshape"},
                              {"id": 7, "name": "Jaw_Open_mapping", "source": "Jaw_Open",
                               "target": "XR_FACE_EXPRESSION2_JAW_DROP_FB", "mappingType": "blendshape"}]}
    body_link = {"id": 12, "name": "OpenXR_Body_Tracking_Link",
                 "animationStandard": "urn:khronos:openxr:body-tracking:fb-body", "version": "1.0",
                 "mappings": [{"id": 9 + i, "name": f"{b}_mapping", "source": b, "target": t, "mappingType": "bone"}
                              for i, (b, t) in enumerate(zip(B2A_BONES, ("XR_BODY_JOINT_HIPS_FB",
                                                                         "XR_BODY_JOINT_SPINE_LOWER_FB",
                                                                         "XR_BODY_JOINT_HEAD_FB"), strict=True))]}
    doc = {
        "preamble": {"signature": "ARF", "version": "1.0", "supportedAnimations": {
            "faceAnimations": ["urn:khronos:openxr:facial-animation:fb-tracking2"],
            "bodyAnimations": ["urn:mpeg:avatar:animation:body:2024"],
            "handAnimations": ["urn:mpeg:avatar:animation:hand:2024"],
            "landmarkAnimations": [], "proprietaryAnimations": []}},
        "metadata": {"name": "Imed", "id": "1b4e28ba-2fa1-41d2-883f-0016d3cca427", "age": 25,
                     "gender": "unspecified"},
        "structure": {"assets": [
            {"name": "body", "id": 0, "lods": lods_of("Body", [0], [0])},
            {"name": "shirt", "id": 1, "lods": lods_of("Shirt", [1], [])},
        ]},
        "components": {
            "skeletons": [{"name": "Armature", "id": 0, "root": 0, "joints": [0, 1, 2], "transform": ident}],
            "skins": [{"id": 0, "name": "Body_skin", "mapping": [], "skeleton": 0, "mesh": body_id,
                       "weights": [ids["Body_skin_joints"], ids["Body_skin_weights"]]},
                      {"id": 1, "name": "Shirt_skin", "mapping": [], "skeleton": 0, "mesh": shirt_id,
                       "weights": [ids["Shirt_skin_joints"], ids["Shirt_skin_weights"]]}],
            # `data` holds the GLB's array position (len(data) - 1 when it was appended), not its id.
            "meshes": [{"name": "Body", "id": body_id, "path": "meshes/Body", "data": [positions["Body"]]},
                       {"name": "Shirt", "id": shirt_id, "path": "meshes/Shirt", "data": [positions["Shirt"]]}],
            "nodes": nodes,
            # The set and its shapes share one counter: set 0, shapes 1, 2, 3 (matching no shape item).
            "blendshapeSets": [{"name": "Body_blendshapes", "id": 0, "shapes": [1, 2, 3], "baseMesh": body_id}],
            "animationLinks": [face_link, body_link],
        },
        "data": data,
    }
    for rel, content in files.items():
        p = temp / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content)
    (temp / "arf.json").write_text(json.dumps(doc, indent=4))
    out = directory / "untitled.zip"
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zipf:
        for root, _dirs, names in sorted(os.walk(temp)):
            for name in sorted(names):
                fp = os.path.join(root, name)
                zipf.write(fp, os.path.relpath(fp, temp))
    return B2APackage(out, body_pos, body_tri, shape_pos, shirt_pos, b2a_rest_global_gltf(), joints, weights)
