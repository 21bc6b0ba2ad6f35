"""`arf export --profile libarf`: one test per requirement of ARF.md section 9 ("What libarf's
reader requires"), each read from the output's bytes the way libarf reads them (zip, JSON,
little-endian tensors, big-endian AAUs), then a pose round trip through arfsec."""

from __future__ import annotations

import json
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from arfsec import Avatar, export_libarf, validate_package
from arfsec.animator import Animator
from arfsec.cli import app
from arfsec.errors import UsageError
from arfsec.sample.build import SampleOptions, generate_sample
from arfsec.security import package_protect as pp
from arfsec.security import sign_package
from arfsec.security.contentkeys import KeyRing, NotLicensed
from arfsec.security.keys import PrivateKey, load_public_key
from arfsec.tracks import extract_track
from tests.conftest import ROOT
from tests.security.helpers import ALICE

runner = CliRunner()
KEYS = ROOT / "keys_test"


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("libarf") / "avatar.arf"
    generate_sample(path, SampleOptions(vertices=1500, seed=5, animation=True))
    return path


@pytest.fixture(scope="module")
def exported(source: Path) -> Path:
    out = source.parent / "avatar.arfz"
    r = runner.invoke(app, ["export", str(source), "-o", str(out), "--profile", "libarf", "--track", "body"])
    assert r.exit_code == 0, r.output
    return out


class Read:
    """The output as libarf sees it."""

    def __init__(self, path: Path) -> None:
        with zipfile.ZipFile(path) as zf:
            self.entries = {i.filename: zf.read(i) for i in zf.infolist()}
        self.doc: dict[str, Any] = json.loads(self.entries["arf.json"])
        self.data = {d["id"]: d for d in self.doc["data"]}

    def item(self, id_: int) -> bytes:
        return self.entries[self.data[id_]["uri"]]


def dense(raw: bytes) -> np.ndarray:
    (n,) = struct.unpack_from("<i", raw, 0)
    dims = struct.unpack_from(f"<{n}i", raw, 4)
    (code,) = struct.unpack_from("<i", raw, 4 + 4 * n)
    dtype = {5126: "<f4", 5125: "<u4", 5123: "<u2"}[code]
    return np.frombuffer(raw, dtype=dtype, offset=8 + 4 * n).reshape(dims)


def units(raw: bytes) -> list[tuple[int, bytes]]:
    out, pos = [], 0
    while pos < len(raw):
        h = raw[pos]
        (n,) = struct.unpack_from(">I", raw, pos + 1)
        out.append((h >> 1, raw[pos + 5 : pos + 5 + n]))
        pos += 5 + n
    return out


@pytest.fixture(scope="module")
def read(exported: Path) -> Read:
    return Read(exported)


# --- ARF.md section 9, one requirement each -----------------------------------------------------


def test_mesh_geometry_is_two_dense_tensors_and_no_mesh_glb(read: Read, source: Path) -> None:
    mesh = read.doc["components"]["meshes"][0]
    pos_id, idx_id = mesh["data"]
    assert read.data[pos_id]["uri"] == "data/mesh_positions.bin" and read.data[idx_id]["uri"] == "data/mesh_indices.bin"
    pos, idx = dense(read.item(pos_id)), dense(read.item(idx_id))
    assert pos.dtype == np.float32 and pos.ndim == 2 and pos.shape[1] == 3
    assert idx.dtype == np.uint32 and idx.ndim == 2 and idx.shape[1] == 3 and int(idx.max()) < pos.shape[0]
    assert all(read.data[d]["type"] == "application/mpeg.arf.dense" for d in mesh["data"])


def test_skin_weights_are_libarf_sparse_tensor(read: Read) -> None:
    skin = read.doc["components"]["skins"][0]
    raw = read.item(skin["weights"])
    assert read.data[skin["weights"]]["type"] == "application/mpeg.arf.sparse"
    ndims, n_verts, n_joints, count, itype, vtype = struct.unpack_from("<6i", raw, 0)
    assert (ndims, itype, vtype) == (2, 5125, 5126)
    assert len(raw) == 24 + 8 * count
    flat = np.frombuffer(raw, "<u4", count, 24)
    w = np.frombuffer(raw, "<f4", count, 24 + 4 * count)
    n_pos = dense(read.item(read.doc["components"]["meshes"][0]["data"][0])).shape[0]
    assert n_verts == n_pos and n_joints == len(read.doc["components"]["skeletons"][0]["joints"])
    sums = np.zeros(n_verts)
    np.add.at(sums, flat // n_joints, w)
    assert np.allclose(sums, 1.0, atol=1e-5)


def test_streams_sit_at_libarfs_paths(read: Read) -> None:
    assert "animations/joints.bin" in read.entries
    assert read.doc["components"].get("blendshapeSets") and "animations/face.bin" in read.entries
    assert read.doc["components"].get("landmarkSets") and "animations/landmarks.bin" in read.entries
    assert not any(d["uri"].startswith("animations/") for d in read.doc["data"])  # undeclared, as libarf has them


def test_blendshape_glbs_use_uint32_indices_and_explicit_byte_offsets(read: Read) -> None:
    shapes = read.doc["components"]["blendshapeSets"][0]["shapes"]
    assert len(shapes) == 52
    for sid in shapes:
        glb = read.item(sid)
        (jlen,) = struct.unpack_from("<I", glb, 12)
        gltf = json.loads(glb[20 : 20 + jlen])
        prim = gltf["meshes"][0]["primitives"][0]
        assert gltf["accessors"][prim["indices"]]["componentType"] == 5125
        assert all("byteOffset" in v for v in gltf["bufferViews"])


def test_nodes_are_the_skeleton_joints_parents_first_one_root(read: Read) -> None:
    c = read.doc["components"]
    assert len(c["skeletons"]) == 1
    nodes, joints = c["nodes"], c["skeletons"][0]["joints"]
    assert [n["id"] for n in nodes] == joints
    position = {n["id"]: i for i, n in enumerate(nodes)}
    assert all(position[n["parent"]] < i for i, n in enumerate(nodes) if "parent" in n)
    assert sum("parent" not in n for n in nodes) == 1


def test_one_set_id_per_stream_and_short_profiles(read: Read) -> None:
    for entry in ("animations/joints.bin", "animations/face.bin", "animations/landmarks.bin"):
        us = units(read.entries[entry])
        assert us[0][0] == 0 and sum(t == 0 for t, _ in us) == 1
        plen = us[0][1][4]
        assert plen < 64 and us[0][1][5 : 5 + plen].decode().startswith("arf-")
        kinds = {t for t, _ in us[1:]}
        assert len(kinds) == 1
        assert {struct.unpack_from(">H", p, 4)[0] for _, p in us[1:]} == {0}


def test_every_joint_in_every_joint_unit(read: Read) -> None:
    n_joints = len(read.doc["components"]["skeletons"][0]["joints"])
    us = units(read.entries["animations/joints.bin"])[1:]
    assert len(us) > 100
    for _, p in us:
        (count_minus1,) = struct.unpack_from(">H", p, 7)
        assert count_minus1 + 1 == n_joints
        assert [struct.unpack_from(">H", p, 9 + 66 * j)[0] for j in range(n_joints)] == list(range(n_joints))


def test_lengths_are_centimetres(read: Read, source: Path) -> None:
    original = Avatar.load(source).meshes[0].positions
    pos = dense(read.item(read.doc["components"]["meshes"][0]["data"][0]))
    assert np.allclose(pos, original * 100, atol=1e-4)
    assert float(np.ptp(pos[:, 1])) > 100  # a person in centimetres


def test_one_asset_one_lod_components_at_zero_unprotected(read: Read) -> None:
    assets = read.doc["structure"]["assets"]
    assert len(assets) == 1 and len(assets[0]["lods"]) == 1
    for key in ("skeletons", "skins", "meshes", "blendshapeSets", "landmarkSets"):
        assert [x["id"] for x in read.doc["components"][key]] == [0]
    assert "protectionConfigurations" not in read.doc["structure"]
    assert not any("protection" in d for d in read.doc["data"])
    assert not any(n.startswith("META-INF/") for n in read.entries)


# --- round trip and what is dropped -------------------------------------------------------------


def _play(avatar: Avatar, stream: bytes) -> np.ndarray:
    return np.stack([f.positions.copy() for f in Animator(avatar).play(stream)])


@pytest.mark.slow
@pytest.mark.parametrize("track", ["body", "face"])
def test_pose_round_trip_matches_within_1e6_of_the_model_size(source: Path, tmp_path: Path, track: str) -> None:
    out = tmp_path / f"{track}.arfz"
    export_libarf(source, out, track=track)
    original = Avatar.load(source)
    expected = _play(original, extract_track(source, track)) * 100
    back = Avatar.load(out)
    stream = Read(out).entries["animations/joints.bin" if track == "body" else "animations/face.bin"]
    got = _play(back, stream)
    size = float(np.linalg.norm(np.ptp(original.meshes[0].positions, axis=0))) * 100
    assert got.shape == expected.shape
    assert float(np.abs(got - expected).max()) <= 1e-6 * size
    assert float(np.abs(expected - expected[0]).max()) > 1e-3 * size  # the track does move the mesh


def test_output_validates_leniently_and_says_why_strict_refuses(exported: Path) -> None:
    report = validate_package(exported)
    assert report.ok, report.errors
    strict = validate_package(exported, mode="strict")
    assert {e.path for e in strict.errors} >= {"$.components.skins[0].weights", "$.components.meshes[0].data"}


def test_a_signed_package_exports_as_a_new_unsigned_one(source: Path, tmp_path: Path) -> None:
    signed = tmp_path / "signed.arf"
    signed.write_bytes(source.read_bytes())
    sign_package(signed, ALICE, name="alice/avatar", version="1.0.0")
    result = export_libarf(signed, tmp_path / "out.arfz")
    assert any("unsigned" in d for d in result.dropped)
    assert not any(n.startswith("META-INF/") for n in Read(tmp_path / "out.arfz").entries)


def test_protected_lod_needs_its_keys_and_comes_out_clear(source: Path, tmp_path: Path) -> None:
    paid = tmp_path / "paid.arf"
    pp.protect_package(source, paid, "lod:high_quality",
                       recipients=[load_public_key((KEYS / "verifier-x25519.pub.pem").read_bytes())])
    out = tmp_path / "out.arfz"
    with pytest.raises(NotLicensed):
        export_libarf(paid, out)
    assert not out.exists()
    from arfsec.package import Package

    verifier = PrivateKey.from_pem((KEYS / "verifier-x25519.key.pem").read_bytes())
    ring = KeyRing.from_document(Package.open(paid).document, verifier)
    result = export_libarf(paid, out, keys=ring)
    assert any("protection" in d for d in result.dropped)
    assert validate_package(out).ok


def test_unknown_track_is_a_usage_error(source: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no stored track 'nope'"):
        export_libarf(source, tmp_path / "x.arfz", track="nope")
    assert not (tmp_path / "x.arfz").exists()


def test_cli_help_says_what_the_profile_drops() -> None:
    r = runner.invoke(app, ["export", "--help"], terminal_width=200)
    text = " ".join(r.output.split())
    for word in ("protection", "LODs", "signatures", "unsigned"):
        assert word in text


def test_cli_json_summary_lists_dropped(source: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.arfz"
    r = runner.invoke(app, ["export", str(source), "-o", str(out), "--profile", "libarf", "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["profile"] == "libarf" and summary["track"] == "body" and summary["scale"] == 100.0
    assert any("low_quality" in d for d in summary["dropped"])


def test_rest_pose_of_every_joint_survives_by_name(exported: Path, source: Path) -> None:
    """Node TRS carry the rest pose (intermediate nodes folded in), x 100, parents first."""

    def rest_globals(sk: Any) -> dict[str, np.ndarray]:
        g: dict[int, np.ndarray] = {}
        for j in sk.order:
            m = sk.pre[j] @ sk.rest_local[j]
            g[j] = m if sk.parents[j] < 0 else g[sk.parents[j]] @ m
        return {sk.names[j]: g[j] for j in g}

    src = rest_globals(next(iter(Avatar.load(source).skeletons.values())))
    out = rest_globals(next(iter(Avatar.load(exported).skeletons.values())))
    assert set(src) <= set(out)
    for name, m in src.items():
        expected = m.copy()
        expected[:3, 3] *= 100
        assert np.allclose(out[name], expected, atol=1e-9 * 200), name


@pytest.mark.slow
@pytest.mark.parametrize("model", ["RiggedSimple", "RiggedFigure", "SimpleSkin", "SimpleMorph"])
def test_real_gltf_round_trip_through_the_profile(model: str, tmp_path: Path) -> None:
    """Khronos sample models (../shared): import, export for libarf, read back, same poses x 100."""
    from arfsec.exchange import import_file
    from arfsec.tracks import list_tracks
    from tests.conftest import shared_path

    src = tmp_path / "model.arf"
    import_file(shared_path("data", "gltf", model, f"{model}.gltf"), src)
    track = list_tracks(src).tracks[0].name
    out = tmp_path / "model.arfz"
    result = export_libarf(src, out, track=track)
    assert result.track == track and validate_package(out).ok
    original = Avatar.load(src)
    mesh = next((m for m in original.meshes if m.skin_weights is not None), original.meshes[0])
    expected = np.stack([f.positions.copy() for f in Animator(original, mesh=mesh.mesh_id).play(
        extract_track(src, track))]) * 100
    entries = Read(out).entries
    stream = entries["animations/joints.bin"] if mesh.skin_weights is not None else entries["animations/face.bin"]
    back = Avatar.load(out)
    got = np.stack([f.positions.copy() for f in Animator(back).play(stream)])
    assert len(original.meshes) == 1  # one mesh, so the merged mesh is that mesh, vertex for vertex
    size = float(np.linalg.norm(np.ptp(mesh.positions, axis=0))) * 100
    assert got.shape == expected.shape
    assert float(np.abs(got - expected).max()) <= 1e-6 * size
    assert float(np.abs(expected - expected[0]).max()) > 1e-3 * size  # the track moves the mesh


@pytest.mark.slow
def test_meshes_of_a_lod_are_merged_into_one(tmp_path: Path) -> None:
    """A VRM with three meshes rigidly attached to `hips` (../shared): one mesh, the importer's skeleton, rest pose.

    The importer skins a mesh hung under a bone to that bone (format decision E15), so the
    merged mesh keeps the one-joint skeleton the import made rather than an identity root.
    """
    from arfsec.exchange import import_file
    from tests.conftest import shared_path

    src = tmp_path / "m.arf"
    import_file(shared_path("data", "vrm", "VRMC_materials_mtoon_UV_Animation_Test.vrm"), src)
    out = tmp_path / "m.arfz"
    result = export_libarf(src, out)
    original = Avatar.load(src)
    assert len(original.meshes) == 3 and any("merged" in w for w in result.warnings)
    back = Avatar.load(out, scale=0.01)
    merged = back.meshes[0]
    assert np.allclose(merged.positions, np.concatenate([m.positions for m in original.meshes]), atol=1e-6)
    base = np.cumsum([0] + [m.vertex_count for m in original.meshes])
    faces = np.concatenate([m.faces + base[i] for i, m in enumerate(original.meshes)])
    assert np.array_equal(merged.faces, faces)
    assert [s.names for s in back.skeletons.values()] == [s.names for s in original.skeletons.values()] == [["hips"]]
    frames = list(Animator(back).play(Read(out).entries["animations/joints.bin"]))
    assert len(frames) == 1 and np.allclose(frames[0].positions, merged.positions, atol=1e-6)
