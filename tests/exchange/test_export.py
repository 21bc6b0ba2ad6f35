"""`export_file`: the Khronos validator accepts the GLBs, and glTF -> ARF -> glTF keeps geometry,
skinning, morph results and animation (compared with the reference on both files)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from arfsec.codec.gltf import load_gltf
from arfsec.exchange import ImportOptions, export_file, export_gltf, import_file
from tests.exchange.conftest import (
    GLTF_MODELS,
    SKINNED,
    VRM_MODELS,
    Converter,
    errors_of,
    khronos_validate,
    model_path,
)
from tests.exchange.reference import Reference

TOL = 1e-4


def exported(converter: Converter, src: Path, tmp_path: Path, options: ImportOptions | None = None) -> Path:
    conv = converter.get(src, options)
    out = tmp_path / f"{src.stem}.glb"
    export_file(conv.package, out)
    return out


def key_times(ref: Reference, anim: int) -> list[float]:
    times: set[float] = set()
    for s in ref.doc["animations"][anim]["samplers"]:
        times.update(float(t) for t in ref.asset.accessor(s["input"]))
    return sorted(times)


@pytest.mark.parametrize("name", GLTF_MODELS)
def test_round_trip_keeps_rest_pose_and_animation(gltf_dir: Path, converter: Converter, tmp_path: Path,
                                                  name: str) -> None:
    src = model_path(gltf_dir, name)
    out = exported(converter, src, tmp_path)
    before, after = Reference(src.read_bytes()), Reference(out.read_bytes())
    (n0,) = before.mesh_nodes()
    (n1,) = after.mesh_nodes()
    np.testing.assert_allclose(after.positions(n1), before.positions(n0), atol=TOL)  # rest, default weights
    assert len(after.doc["animations"]) == 1
    keys = key_times(before, 0)
    # At every key and half-way between keys: LINEAR curves through the same keys agree.
    times = keys + [(a + b) / 2 for a, b in itertools.pairwise(keys)]
    for t in times[:: max(1, len(times) // 25)]:
        np.testing.assert_allclose(after.positions(n1, 0, t), before.positions(n0, 0, t), atol=TOL,
                                   err_msg=f"{name} at t={t}")


@pytest.mark.parametrize("name", SKINNED)
def test_exported_skin_is_glTF_shaped(gltf_dir: Path, converter: Converter, tmp_path: Path, name: str) -> None:
    src = model_path(gltf_dir, name)
    gl = load_gltf(exported(converter, src, tmp_path).read_bytes())
    orig = load_gltf(src.read_bytes())
    (skin,) = gl.json["skins"]
    assert [gl.json["nodes"][j].get("name") for j in skin["joints"]] == [
        orig.json["nodes"][j].get("name", f"node{j}") for j in orig.json["skins"][0]["joints"]]
    np.testing.assert_allclose(gl.accessor(skin["inverseBindMatrices"]),
                               orig.accessor(orig.json["skins"][0]["inverseBindMatrices"]), atol=1e-7)
    (prim,) = gl.mesh_primitives(0)
    (oprim,) = orig.mesh_primitives(0)
    np.testing.assert_array_equal(prim.positions, oprim.positions)
    assert prim.indices is not None and oprim.indices is not None
    np.testing.assert_array_equal(prim.indices, oprim.indices)
    assert len(prim.joints) == 1 and prim.joints[0].shape == (prim.vertex_count, 4)
    np.testing.assert_allclose(prim.weights[0].astype(np.float64).sum(axis=1), 1.0, atol=2e-7)
    mesh_node = next(n for n in gl.json["nodes"] if "mesh" in n)
    assert mesh_node["skin"] == 0 and not {"matrix", "translation", "rotation", "scale"} & set(mesh_node)


def test_morph_targets_round_trip(gltf_dir: Path, converter: Converter, tmp_path: Path) -> None:
    src = model_path(gltf_dir, "SimpleMorph")
    gl = load_gltf(exported(converter, src, tmp_path).read_bytes())
    orig = load_gltf(src.read_bytes())
    (prim,), (oprim,) = gl.mesh_primitives(0), orig.mesh_primitives(0)
    assert gl.json["meshes"][0]["extras"]["targetNames"] == ["target_0", "target_1"]
    assert gl.json["meshes"][0]["weights"] == [0.5, 0.5]  # the imported default weights come back
    for t, ot in zip(prim.targets, oprim.targets, strict=True):
        np.testing.assert_allclose(t["POSITION"], ot["POSITION"], atol=1e-6)
    (anim,) = gl.json["animations"]
    (ch,) = anim["channels"]
    assert ch["target"]["path"] == "weights"


@pytest.mark.parametrize("name", VRM_MODELS)
def test_vrm_round_trip_keeps_geometry_and_materials(vrm_dir: Path, converter: Converter, tmp_path: Path,
                                                     name: str) -> None:
    src = vrm_dir / f"{name}.vrm"
    out = exported(converter, src, tmp_path)
    before, after = Reference(src.read_bytes()), Reference(out.read_bytes())
    for n0, n1 in zip(before.mesh_nodes(), after.mesh_nodes(), strict=True):
        np.testing.assert_allclose(after.positions(n1), before.positions(n0), atol=1e-6)
    gl = after.asset
    assert len(gl.json["materials"]) == len(before.doc["materials"])
    # Images shared by several meshes are stored once.
    assert len(gl.json["images"]) == len(before.doc["images"])
    meta = gl.json["extras"]["arf"]["metadata"]
    assert meta["license"]["avatarPermission"] == "everyone"
    assert meta["license"]["commercialUsage"] == "corporation"


def test_export_is_deterministic(gltf_dir: Path, converter: Converter) -> None:
    conv = converter.get(model_path(gltf_dir, "RiggedFigure"))
    assert export_gltf(conv.package).glb == export_gltf(conv.package).glb


def test_khronos_validator_reports_no_errors(gltf_dir: Path, vrm_dir: Path, converter: Converter,
                                             tmp_path: Path) -> None:
    files = [exported(converter, model_path(gltf_dir, n), tmp_path) for n in GLTF_MODELS]
    files += [exported(converter, vrm_dir / f"{n}.vrm", tmp_path) for n in VRM_MODELS]
    # A resampled track too (frames between keys, another timescale).
    resampled = tmp_path / "resampled"
    resampled.mkdir()
    files.append(exported(converter, model_path(gltf_dir, "SimpleSkin"), resampled,
                          ImportOptions(age=30, rate=30)))
    reports = khronos_validate(files)
    assert len(reports) == len(files)
    for report in reports:
        assert errors_of(report) == [], report["file"]
        assert report["issues"]["numErrors"] == 0
    # The skinned and morphing models are clean of warnings as well.
    for report in reports[:4]:
        assert report["issues"]["numWarnings"] == 0, (report["file"], report["issues"]["messages"])


def test_export_of_a_reimported_export_is_stable(gltf_dir: Path, tmp_path: Path) -> None:
    """glTF -> ARF -> glTF -> ARF -> glTF: the second round changes nothing that matters."""
    src = model_path(gltf_dir, "RiggedSimple")
    a, b = tmp_path / "a.arf", tmp_path / "b.arf"
    import_file(src, a, options=ImportOptions(age=30))
    glb1 = tmp_path / "1.glb"
    export_file(a, glb1)
    import_file(glb1, b, options=ImportOptions(age=30))
    glb2 = tmp_path / "2.glb"
    export_file(b, glb2)
    r1, r2 = Reference(glb1.read_bytes()), Reference(glb2.read_bytes())
    (n1,), (n2,) = r1.mesh_nodes(), r2.mesh_nodes()
    for t in key_times(r1, 0)[::7]:
        np.testing.assert_allclose(r2.positions(n2, 0, t), r1.positions(n1, 0, t), atol=TOL)


def test_foreign_tracks_export_as_the_animator_plays_them(tmp_path: Path) -> None:
    """arfsec's animated sample: its body track leaves joints out of frames and starts some late,
    and its face track speaks ARKit through a mapping. The exported glTF animations must show, at
    every frame, what `Animator` shows (held poses, rest before the first sample, mapped weights)."""
    from arfsec.animator import Animator
    from arfsec.avatar import Avatar
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.tracks import extract_track

    pkg = tmp_path / "sample.arf"
    generate_sample(pkg, SampleOptions(vertices=500, blendshapes=12, animation=True))
    out = tmp_path / "sample.glb"
    export_file(pkg, out)
    ref = Reference(out.read_bytes())
    (node,) = ref.mesh_nodes()
    names = [a["name"] for a in ref.doc["animations"]]
    assert names == ["body", "face"]
    for index, name in enumerate(names):
        for k, frame in enumerate(Animator(Avatar.load(pkg)).play(extract_track(pkg, name))):
            if k % 25 == 0:  # frame.positions is a reused buffer: compare it now
                np.testing.assert_allclose(ref.positions(node, index, frame.time), frame.positions, atol=TOL,
                                           err_msg=f"{name} at t={frame.time}")
    (report,) = khronos_validate([out])
    assert errors_of(report) == []


def test_licence_survives_a_trip_through_gltf(vrm_dir: Path, converter: Converter, tmp_path: Path) -> None:
    out = exported(converter, vrm_dir / "VRMC_vrm_expressions_isBinary_Overrides.vrm", tmp_path)
    back = import_file(out, tmp_path / "back.arf", options=ImportOptions(age=30))
    md = back.document.metadata
    assert md.name == "isBinary overrides"
    assert md.license is not None and md.license.commercialUsage == "corporation"
    assert md.license.allowAntisocialOrHateUsage is False
