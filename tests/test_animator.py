import numpy as np
import pytest

from arfsec.animate.frameworks import ARKIT_URN, FB_FACE2_EXPRESSIONS, FB_FACE2_URN
from arfsec.animate.transforms import compose_trs
from arfsec.animator import _DECODE_PIECE, Animator
from arfsec.avatar import Avatar
from arfsec.errors import MalformedError, StreamError, UsageError
from arfsec.stream import BlendshapeUnit, ConfigUnit, JointUnit, LandmarkUnit, TextureUnit, encode_stream
from tests.animate import reference as ref


@pytest.fixture(scope="module")
def avatar(small_sample):
    return Avatar.load(small_sample)


def _reference_frame(avatar, shape_weights, local):
    """Blend then skin, straight from the loaded arrays, in float64 loops."""
    m = avatar.meshes[0]
    sk = avatar.skeletons[0]
    blended = ref.blend(m.positions.tolist(), m.blendshapes.deltas.tolist(), list(shape_weights))
    mats = ref.skin_matrices(local.tolist(), sk.parents, sk.inverse_bind.tolist(), sk.pre.tolist())
    return np.array(ref.skin(blended, m.skin_joints.tolist(), m.skin_weights.tolist(), mats))


def test_play_matches_the_plain_reference(avatar):
    m = avatar.meshes[0]
    sk = avatar.skeletons[0]
    jaw = m.blendshapes.names.index("jawOpen")
    arm = sk.names.index("leftUpperArm")
    rot = compose_trs(sk.rest_local[arm][:3, 3], [0, 0, np.sin(-0.4), np.cos(-0.4)])
    units = [ConfigUnit(0, ARKIT_URN, 30.0), BlendshapeUnit(3, 0, [jaw], [0.8]),
             JointUnit(3, 0, [arm], rot.astype(np.float32).reshape(1, 16))]
    frames = [(f.timestamp, f.time, f.positions.copy()) for f in Animator(avatar, backend="numpy").play(
        encode_stream(units))]
    assert [(t, round(s, 6)) for t, s, _ in frames] == [(3, 0.1)]
    w = np.zeros(len(m.blendshapes.names))
    w[jaw] = 0.8
    local = sk.rest_local.copy()
    local[arm] = rot.astype(np.float32).astype(np.float64)
    want = _reference_frame(avatar, w.astype(np.float32), local)
    assert np.abs(frames[0][2] - want).max() < 1e-4


def test_absent_joints_keep_their_last_pose(avatar):
    sk = avatar.skeletons[0]
    arm, leg = sk.names.index("leftUpperArm"), sk.names.index("rightUpperLeg")
    bend = compose_trs(sk.rest_local[arm][:3, 3], [0, 0, 0.3, 0.95]).astype(np.float32).reshape(1, 16)
    kick = compose_trs(sk.rest_local[leg][:3, 3], [0.3, 0, 0, 0.95]).astype(np.float32).reshape(1, 16)
    an = Animator(avatar, backend="numpy")
    frames = [f.positions.copy() for f in an.play([ConfigUnit(0, "urn:x", 30.0), JointUnit(1, 0, [arm], bend),
                                                   JointUnit(2, 0, [leg], kick)])]
    both = Animator(avatar, backend="numpy")
    both.apply(ConfigUnit(0, "urn:x", 30.0))
    both.apply(JointUnit(0, 0, [arm, leg], np.concatenate([bend, kick])))
    np.testing.assert_allclose(frames[1], both.frame().positions, atol=1e-6)


def test_framework_mapping_drives_arf_shapes(avatar):
    names = avatar.meshes[0].blendshapes.names
    jaw_drop = FB_FACE2_EXPRESSIONS.index("XR_FACE_EXPRESSION2_JAW_DROP_FB")
    puff = FB_FACE2_EXPRESSIONS.index("XR_FACE_EXPRESSION2_CHEEK_PUFF_L_FB")
    an = Animator(avatar)
    list(an.play(encode_stream([ConfigUnit(0, FB_FACE2_URN, 60.0), BlendshapeUnit(1, 0, [jaw_drop, puff],
                                                                                  [1.0, 0.8])])))
    assert an.shape_weights[names.index("jawOpen")] == pytest.approx(1.0)
    assert an.shape_weights[names.index("cheekPuff")] == pytest.approx(0.4)
    # Index 69 exists in the 70-parameter FB framework but not among the 52 ARF shapes.
    an2 = Animator(avatar)
    list(an2.play(encode_stream([ConfigUnit(0, FB_FACE2_URN, 60.0), BlendshapeUnit(1, 0, [69], [1.0])])))
    # ...but 70 is beyond what the framework defines: refused with the byte offset.
    with pytest.raises(StreamError, match="offset"):
        list(Animator(avatar).play(encode_stream([ConfigUnit(0, FB_FACE2_URN, 60.0),
                                                  BlendshapeUnit(1, 0, [70], [1.0])])))
    too_many = BlendshapeUnit(1, 0, [*range(70), 0], np.zeros(71, np.float32))
    an3 = Animator(avatar)
    an3.apply(ConfigUnit(0, FB_FACE2_URN, 60.0))
    with pytest.raises(MalformedError, match="exceed the 70 parameters"):
        an3.apply(too_many)


def test_direct_indices_without_mapping_are_checked(avatar):
    an = Animator(avatar)
    with pytest.raises(MalformedError, match="before CONFIG"):
        an.apply(BlendshapeUnit(0, 0, [1], [1.0]))
    an.apply(ConfigUnit(0, "urn:unmapped", 30.0))
    with pytest.raises(MalformedError, match="index 52 >= 52"):
        an.apply(BlendshapeUnit(0, 0, [52], [1.0]))
    with pytest.raises(MalformedError, match="set 5"):
        an.apply(BlendshapeUnit(0, 5, [1], [1.0]))
    with pytest.raises(MalformedError, match="changes the stream"):
        an.apply(ConfigUnit(0, "urn:other", 30.0))


def test_landmarks_follow_the_surface_and_textures_blend(avatar):
    an = Animator(avatar, textures=True)
    an.apply(ConfigUnit(0, ARKIT_URN, 30.0))
    rest = an.frame().landmarks[0].copy()
    jaw = avatar.meshes[0].blendshapes.names.index("jawOpen")
    an.apply(BlendshapeUnit(1, 0, [jaw], [1.0]))
    an.apply(TextureUnit(1, 0, [1], [1.0]))
    an.apply(LandmarkUnit(1, 0, True, [0, 1], np.zeros((2, 3), np.float32)))
    f = an.frame(1)
    chin = avatar.meshes[0].landmarks[0].names.index("chin")
    assert f.landmarks[0][chin, 1] < rest[chin, 1]  # the chin dropped with the jaw
    assert f.observed_landmarks[0].shape == (2, 3)
    assert f.texture_weights[0].tolist() == [0.0, 1.0]
    base = an.textures[0].base.astype(np.uint8)
    assert not np.array_equal(an.texture_image(0), base)


def test_policy_gate_runs_first(avatar):
    class Deny:
        def check(self, avatar):
            raise UsageError("denied by policy: animation is not allowed for this consumer")

    with pytest.raises(UsageError, match="denied by policy"):
        Animator(avatar, gate=Deny())

    seen = []

    class Allow:
        def check(self, avatar):
            seen.append(avatar.avatar_id)

    Animator(avatar, gate=Allow())
    assert seen == [avatar.avatar_id]


def test_play_into_hands_every_frame_to_the_sink_and_decodes_lazily(avatar):
    from arfsec.stream import decode_stream

    m = avatar.meshes[0]
    units = [ConfigUnit(0, "urn:unmapped", 30.0)] + [BlendshapeUnit(t, 0, [t % 52], [0.5]) for t in range(40)]
    data = encode_stream(units)
    kept = []

    class Sink:
        def write(self, frame):
            kept.append((frame.timestamp, frame.positions.copy()))

    assert Animator(avatar, backend="numpy").play_into(data, Sink()) == 40
    want = [f.positions.copy() for f in Animator(avatar, backend="numpy").play(units)]
    assert [t for t, _ in kept] == list(range(40))
    assert all(np.array_equal(p, w) for (_, p), w in zip(kept, want, strict=True))
    assert kept[0][1].shape == (m.vertex_count, 3)
    # A broken unit at the end of a long stream: the frames of the pieces before it come out
    # (the stream is parsed a piece at a time), then the reference decoder's error.
    long = encode_stream([units[0]] + [BlendshapeUnit(t, 0, [t % 52], [0.5]) for t in range(4000)])
    assert len(long) > 2 * _DECODE_PIECE
    broken = long[:-4] + b"\xff\xff\xff\xff"
    with pytest.raises(StreamError) as ref:
        decode_stream(broken, constraints=Animator(avatar).constraints())
    seen = []
    with pytest.raises(StreamError) as got:
        for f in Animator(avatar, backend="numpy").play(broken):
            seen.append(f.timestamp)
    assert got.value.context == ref.value.context and str(got.value) == str(ref.value)
    assert len(seen) > 2000 and seen == list(range(len(seen)))
