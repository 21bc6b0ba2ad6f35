import hashlib

import numpy as np
import pytest

from arfsec.animate.frameworks import ARKIT_URN, FB_FACE2_URN
from arfsec.avatar import Avatar
from arfsec.errors import UsageError
from arfsec.package import Package
from arfsec.sample.build import SampleOptions, generate_sample
from arfsec.sample.face import ARKIT_BLENDSHAPES
from arfsec.validate import validate_package


def _sha(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path):
    a, b, c = tmp_path / "a.arf", tmp_path / "b.arf", tmp_path / "c.arf"
    generate_sample(a, SampleOptions(vertices=1500, seed=1))
    generate_sample(b, SampleOptions(vertices=1500, seed=1))
    generate_sample(c, SampleOptions(vertices=1500, seed=2))
    assert _sha(a) == _sha(b)
    assert _sha(a) != _sha(c)


def test_sample_is_strictly_valid_and_complete(small_sample):
    report = validate_package(small_sample, mode="strict")
    assert report.ok, report.errors
    assert report.warnings == []
    assert report.lods_checked == 2
    with Package.open(small_sample, mode="strict") as pkg:
        doc = pkg.document
        assert [lod.name for lod in doc.structure.assets[0].lods] == ["high_quality", "low_quality"]
        nodes = doc.components.nodes or []
        assert len(nodes) == 65
        assert all(n.mapping and n.mapping.startswith("/full_body/") for n in nodes)
        assert doc.preamble.supportedAnimations is not None
        assert doc.preamble.supportedAnimations.faceAnimations == [ARKIT_URN, FB_FACE2_URN]
        assert doc.metadata.license is not None and doc.metadata.license.avatarPermission == "everyone"
        mapping = (doc.components.mappings or [])[0]
        assert [m.target for m in mapping.mappings] == list(ARKIT_BLENDSHAPES)


def test_sample_avatar_arrays(small_sample):
    avatar = Avatar.load(small_sample)
    body = avatar.meshes[0]
    assert 2500 < body.vertex_count < 3500
    assert body.skin_joints is not None and body.skin_joints.shape == (body.vertex_count, 4)
    assert body.skin_weights is not None
    np.testing.assert_allclose(body.skin_weights.sum(axis=1), 1.0, atol=1e-6)
    assert body.blendshapes is not None
    assert body.blendshapes.names == list(ARKIT_BLENDSHAPES)
    # The face is a small region: the sparse kernel has something to win.
    assert 0.0 < body.blendshapes.density < 0.2
    assert len(body.landmarks) == 1 and len(body.landmarks[0].names) == 19
    assert [t.target_names for t in body.textures] == [["base", "blush"]]
    assert body.textures[0].images[0][1].startswith(b"\x89PNG")


@pytest.mark.parametrize(("joints", "shapes", "expected"), [(2, 1, 0), (9, 5, 5), (30, 10, 10), (70, 52, 52)])
def test_sizes_are_options(tmp_path, joints, shapes, expected):
    out = tmp_path / "s.arf"
    generate_sample(out, SampleOptions(vertices=800, joints=joints, blendshapes=shapes, animation=True))
    assert validate_package(out, mode="strict").ok
    avatar = Avatar.load(out)
    assert avatar.skeletons[0].joint_count == joints
    bs = avatar.meshes[0].blendshapes
    assert (len(bs.names) if bs else 0) == expected  # no head below 6 joints, so no face


def test_refuses_impossible_options(tmp_path):
    with pytest.raises(UsageError, match="blendshapes"):
        generate_sample(tmp_path / "x.arf", SampleOptions(blendshapes=53))
    with pytest.raises(UsageError, match="200 vertices"):
        generate_sample(tmp_path / "x.arf", SampleOptions(vertices=10))
    with pytest.raises(UsageError, match="2 joints"):
        generate_sample(tmp_path / "x.arf", SampleOptions(joints=1))
    assert not (tmp_path / "x.arf").exists()


def test_with_animation_stores_valid_named_tracks(tmp_path):
    from arfsec.tracks import list_tracks

    out = tmp_path / "anim.arf"
    doc = generate_sample(out, SampleOptions(vertices=1200, animation=True))
    assert sum(1 for d in doc.data if d.type == "application/mpeg.arf.aau") == 2
    listing = list_tracks(out)
    names = {t.name: [s.name for s in t.sequences] for t in listing.tracks}
    assert names == {"body": ["wave", "dance"], "face": ["smile"]}
    report = validate_package(out, mode="strict")
    assert report.ok and report.streams_checked == 2
