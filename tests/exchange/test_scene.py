"""An avatar in a glTF scene (`MPEG_node_avatar`, issue 17 item 6): exported scenes pass the
Khronos validator and are found again; every hostile or stale reference is refused with its
typed error before a byte of the package is used."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from arfsec import Avatar, UsageError, export_scene, load_scene
from arfsec.cli import app
from arfsec.errors import HashMismatch, SceneError, SizeMismatch
from arfsec.exchange.scene import ARF_AVATAR_TYPE, EXTENSION, consistent_mappings
from arfsec.security.sign import sign_package
from tests.exchange.conftest import errors_of, khronos_validate
from tests.security.helpers import ALICE


@pytest.fixture
def here(animated_sample: Path, tmp_path: Path) -> Path:
    """A directory holding a copy of the sample: scenes are written beside it."""
    shutil.copyfile(animated_sample, tmp_path / "avatar.arf")
    return tmp_path


def _json(scene: Path) -> dict[str, Any]:
    data = scene.read_bytes()
    if data[:4] == b"glTF":
        (n,) = struct.unpack("<I", data[12:16])
        return dict(json.loads(data[20:20 + n]))
    return dict(json.loads(data))


def _write_json(scene: Path, doc: dict[str, Any]) -> None:
    scene.write_text(json.dumps(doc))


@pytest.mark.parametrize("kind", [".glb", ".gltf"])
def test_an_exported_scene_places_the_avatar_and_passes_the_validator(here: Path, kind: str) -> None:
    scene = here / f"scene{kind}"
    result = export_scene(here / "avatar.arf", scene)
    doc = _json(scene)
    (root,) = doc["scenes"][doc.get("scene", 0)]["nodes"]
    assert root == result.node and EXTENSION in doc["extensionsUsed"]
    assert EXTENSION not in doc.get("extensionsRequired", [])
    ext = doc["nodes"][root]["extensions"][EXTENSION]
    assert ext["type"] == ARF_AVATAR_TYPE and ext["mappings"] == result.mappings and result.mappings
    ref = ext["extras"]["arf"]
    data = (here / "avatar.arf").read_bytes()
    assert ref["package"] == {"uri": "avatar.arf", "size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    assert {s["name"] for s in ref["streams"]} == {"body", "face"}
    assert {s["name"] for s in ref["streams"][0]["sequences"] + ref["streams"][1]["sequences"]} >= {"smile", "wave"}
    # each mapping names a skeleton node under the avatar node, and the prefix rule holds
    parent = {c: i for i, n in enumerate(doc["nodes"]) for c in n.get("children", [])}
    paths = {m["node"]: m["path"] for m in ext["mappings"]}
    for node, path in paths.items():
        up = parent.get(node)
        while up is not None and up not in paths:
            up = parent.get(up)
        assert up is None or path.startswith(paths[up] + "/"), (node, path)
        top = node
        while top in parent:
            top = parent[top]
        assert top == root
    if kind == ".gltf":
        assert doc["buffers"][0]["uri"] == "scene.bin" and (here / "scene.bin").is_file()
    (report,) = khronos_validate([scene])
    assert errors_of(report) == []


def test_the_scene_finds_and_loads_its_avatar(here: Path) -> None:
    scene = here / "scene.gltf"
    exported = export_scene(here / "avatar.arf", scene, lod="low_quality")
    found = load_scene(scene)
    direct = Avatar.load(here / "avatar.arf", lod="low_quality")
    assert found.package == here / "avatar.arf" and found.node == exported.node
    assert found.avatar.selection.lod.name == direct.selection.lod.name == "low_quality"
    assert [m.positions.tobytes() for m in found.avatar.meshes] == [m.positions.tobytes() for m in direct.meshes]
    assert found.mappings == [(m["path"], m["node"]) for m in exported.mappings]


def test_the_largest_consistent_mapping_drops_a_conflicting_root() -> None:
    # 0 is the root of two chains whose paths it does not prefix: dropping it keeps four
    parent = {1: 0, 2: 1, 3: 0, 4: 3}
    paths = {0: "/full_body/lower_body/pelvis", 1: "/full_body/upper_body", 2: "/full_body/upper_body/head",
             3: "/full_body/lower_body/leg_left", 4: "/full_body/lower_body/leg_left/foot_left"}
    assert consistent_mappings(paths, parent) == {1, 2, 3, 4}
    # a prefix-respecting tree keeps everything; an equal path is no proper prefix
    paths[0] = "/full_body"
    assert consistent_mappings(paths, parent) == {0, 1, 2, 3, 4}
    assert consistent_mappings({0: "/full_body", 1: "/full_body"}, {1: 0}) in ({0}, {1})
    # a deep chain is handled without recursion
    chain = {i: i - 1 for i in range(1, 5000)}
    assert len(consistent_mappings({i: "/full_body" + "/x" * (i + 1) for i in range(5000)}, chain)) == 5000


def test_a_scene_is_written_where_its_reference_can_stay_inside(here: Path) -> None:
    (here / "sub").mkdir()
    with pytest.raises(UsageError, match="directory"):
        export_scene(here / "avatar.arf", here / "sub" / "scene.glb")
    with pytest.raises(UsageError, match=r"\.glb or \.gltf"):
        export_scene(here / "avatar.arf", here / "scene.obj")
    assert sorted(p.name for p in here.iterdir()) == ["avatar.arf", "sub"]


# --- hostile and stale scenes --------------------------------------------------------------------


def _edit(scene: Path, change: Any) -> None:
    doc = _json(scene)
    change(doc, doc["nodes"][-1]["extensions"][EXTENSION])
    _write_json(scene, doc)


ATTACKS: dict[str, tuple[Any, type[Exception], str]] = {
    "parent directory": (lambda d, e: e["extras"]["arf"]["package"].update(uri="../avatar.arf"), SceneError,
                         "leaves"),
    "encoded parent": (lambda d, e: e["extras"]["arf"]["package"].update(uri="%2e%2e/avatar.arf"), SceneError,
                       "leaves"),
    "absolute path": (lambda d, e: e["extras"]["arf"]["package"].update(uri="/etc/passwd"), SceneError, "relative"),
    "URL": (lambda d, e: e["extras"]["arf"]["package"].update(uri="https://evil.example/a.arf"), SceneError,
            "relative"),
    "other bytes": (lambda d, e: e["extras"]["arf"]["package"].update(sha256="0" * 64), HashMismatch, "SHA-256"),
    "other size": (lambda d, e: e["extras"]["arf"]["package"].update(size=1), SizeMismatch, "not the one"),
    "no reference": (lambda d, e: e.pop("extras"), SceneError, "missing"),
    "another type": (lambda d, e: e.update(type="urn:mpeg:sd:2023:avatar"), SceneError, "found types"),
    "mapping past the nodes": (lambda d, e: e["mappings"].append({"path": "/full_body", "node": 10**6}), SceneError,
                               "not a node"),
    "mapping not a path": (lambda d, e: e["mappings"].append({"path": "head", "node": 0}), SceneError,
                           "avatar path"),
    "two avatars": (lambda d, e: d["nodes"][0].setdefault("extensions", {}).update({EXTENSION: dict(e)}),
                    SceneError, "2 ARF avatars"),
    "buffer outside": (lambda d, e: d["buffers"][0].update(uri="../scene.bin"), SceneError, "leaves"),
}


@pytest.mark.parametrize("attack", sorted(ATTACKS))
def test_each_bad_reference_is_refused_before_the_package_is_used(here: Path, attack: str) -> None:
    scene = here / "scene.gltf"
    export_scene(here / "avatar.arf", scene)
    change, error, words = ATTACKS[attack]
    _edit(scene, change)
    before = {p.name: p.read_bytes() for p in here.iterdir() if p.is_file()}
    opened: list[Path] = []
    with pytest.raises(error, match=words):
        load_scene(scene, load=lambda target, **kw: opened.append(target) or Avatar.load(target, **kw))
    assert opened == []  # refused before the package was loaded
    assert {p.name: p.read_bytes() for p in here.iterdir() if p.is_file()} == before


def test_a_package_changed_after_export_is_refused(here: Path) -> None:
    scene = here / "scene.glb"
    export_scene(here / "avatar.arf", scene)
    data = bytearray((here / "avatar.arf").read_bytes())
    data[len(data) // 2] ^= 1
    (here / "avatar.arf").write_bytes(bytes(data))
    with pytest.raises(HashMismatch):
        load_scene(scene)


def test_a_symbolic_link_out_of_the_scene_directory_is_refused(here: Path,
                                                               tmp_path_factory: pytest.TempPathFactory) -> None:
    scene = here / "scene.glb"
    export_scene(here / "avatar.arf", scene)
    outside = tmp_path_factory.mktemp("outside") / "avatar.arf"
    shutil.move(here / "avatar.arf", outside)  # the same bytes, now outside the scene's directory
    os.symlink(outside, here / "avatar.arf")
    with pytest.raises(SceneError, match="outside"):
        load_scene(scene)


def test_the_cli_exports_and_imports_a_scene_through_verification(here: Path, tmp_path: Path) -> None:
    sign_package(here / "avatar.arf", ALICE, name="alice/robot", version="1.0.0")
    key = tmp_path / "alice.pem"
    key.write_bytes(ALICE.public_key.to_pem())
    runner = CliRunner()
    r = runner.invoke(app, ["scene", "export", str(here / "avatar.arf"), "-o", str(here / "scene.glb"), "--json"])
    assert r.exit_code == 0, r.output
    made = json.loads(r.output)
    assert made["mappings"] > 0 and made["streams"] == ["animations/body.aau", "animations/face.aau"]
    r = runner.invoke(app, ["scene", "import", str(here / "scene.glb"), "--trust-file", str(key), "--json"])
    assert r.exit_code == 0, r.output
    found = json.loads(r.output)
    assert found["verified"] is True and found["avatarNode"] == made["avatarNode"]
    data = bytearray((here / "avatar.arf").read_bytes())
    data[-30] ^= 1
    (here / "avatar.arf").write_bytes(bytes(data))
    r = runner.invoke(app, ["scene", "import", str(here / "scene.glb"), "--json"])
    assert r.exit_code == 4 and json.loads(r.output)["error"] == "hash_mismatch", r.output
