import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arfsec.animate.blend import BlendshapeKernel
from arfsec.animate.pose import PoseSolver
from arfsec.animate.skin import SkinKernel, numba_available
from arfsec.animate.surface import TextureBlender, landmark_positions
from arfsec.animate.transforms import compose_trs, global_transforms, hierarchy_order, quat_to_matrix
from tests._hypothesis import examples
from tests.animate import reference as ref

BACKENDS = ["numpy"] + (["numba"] if numba_available() else [])


def _random_rig(rng, J=12, V=300, k=4):
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, J)]
    t = rng.normal(size=(J, 3)) * 0.2
    q = rng.normal(size=(J, 4))
    s = rng.uniform(0.8, 1.2, size=(J, 3))
    local = compose_trs(t, q, s)
    ibm = np.linalg.inv(global_transforms(compose_trs(t, q, np.ones((J, 3))), parents))
    joints = np.stack([rng.choice(J, size=k, replace=False) for _ in range(V)])
    w = rng.random((V, k)).astype(np.float32)
    w /= w.sum(axis=1, keepdims=True)
    pos = rng.normal(size=(V, 3)).astype(np.float32)
    return parents, local, ibm, joints, w, pos


def test_quaternion_and_trs_match_reference():
    rng = np.random.default_rng(1)
    q = rng.normal(size=4)
    np.testing.assert_allclose(quat_to_matrix(q), ref.quat_matrix(q), atol=1e-12)
    t, s = rng.normal(size=3), rng.uniform(0.5, 2, 3)
    np.testing.assert_allclose(compose_trs(t, q, s), ref.trs(t, q, s), atol=1e-12)


def test_hierarchy_order_and_cycles():
    assert hierarchy_order([-1, 0, 0, 1]) == [0, 1, 3, 2]
    with pytest.raises(ValueError, match="cycle"):
        hierarchy_order([1, 0])
    with pytest.raises(ValueError, match="out of range"):
        hierarchy_order([-1, 5])


@pytest.mark.parametrize("seed", range(3))
def test_pose_solver_matches_reference(seed):
    rng = np.random.default_rng(seed)
    parents, local, ibm, *_ = _random_rig(rng)
    pre = compose_trs(rng.normal(size=(12, 3)) * 0.1, rng.normal(size=(12, 4)))
    solver = PoseSolver(parents, local, pre, ibm)
    got = solver.solve()
    want = ref.skin_matrices(local.tolist(), parents, ibm.tolist(), pre.tolist())
    np.testing.assert_allclose(got, np.array(want)[:, :3, :].reshape(-1, 12), atol=1e-5)
    # A sample replaces some local transforms; the others keep their last pose.
    m = compose_trs([0.1, 0.2, 0.3], [0, 0.3, 0, 1])
    solver.set_local([4], m.reshape(1, 16))
    local2 = local.copy()
    local2[4] = m
    want2 = ref.skin_matrices(local2.tolist(), parents, ibm.tolist(), pre.tolist())
    np.testing.assert_allclose(solver.solve(), np.array(want2)[:, :3, :].reshape(-1, 12), atol=1e-5)
    solver.reset()
    np.testing.assert_allclose(solver.solve(), got, atol=1e-7)


def test_rest_pose_skins_to_identity():
    rng = np.random.default_rng(4)
    parents, local, _, joints, w, pos = _random_rig(rng)
    ibm = np.linalg.inv(global_transforms(local, parents))
    skin = PoseSolver(parents, local, None, ibm).solve()
    out = SkinKernel(joints, w, len(parents), backend="numpy").apply(skin, pos, np.empty_like(pos))
    np.testing.assert_allclose(out, pos, atol=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", range(3))
def test_skinning_matches_reference(backend, seed):
    rng = np.random.default_rng(10 + seed)
    parents, local, ibm, joints, w, pos = _random_rig(rng)
    skin = PoseSolver(parents, local, None, ibm).solve()
    got = SkinKernel(joints, w, len(parents), backend=backend).apply(skin, pos, np.empty_like(pos))
    mats = np.concatenate([skin.reshape(-1, 3, 4).astype(np.float64), np.tile([[[0, 0, 0, 1.0]]], (12, 1, 1))],
                          axis=1)
    want = ref.skin(pos.tolist(), joints.tolist(), w.tolist(), mats.tolist())
    assert np.abs(got - np.array(want)).max() < 1e-4


def test_numpy_skinning_reuses_its_buffers_and_takes_any_output():
    """The numpy kernel accumulates into reused buffers: a second frame must not carry the
    first's sums, and an output that is not a C-contiguous float32 array (the einsum path)
    gets the same coordinates."""
    rng = np.random.default_rng(21)
    parents, local, ibm, joints, w, pos = _random_rig(rng)
    kernel = SkinKernel(joints, w, len(parents), backend="numpy")
    frames = []
    for scale in (1.0, -2.5):
        skin = PoseSolver(parents, local * scale, None, ibm).solve()
        mats = np.concatenate([skin.reshape(-1, 3, 4).astype(np.float64), np.tile([[[0, 0, 0, 1.0]]], (12, 1, 1))],
                              axis=1)
        want = np.array(ref.skin((pos * scale).tolist(), joints.tolist(), w.tolist(), mats.tolist()))
        got = kernel.apply(skin, pos * scale, np.empty_like(pos))
        assert np.abs(got - want).max() < 1e-3
        strided = np.empty((len(pos), 6), np.float32)[:, ::2]
        np.testing.assert_allclose(kernel.apply(skin, pos * scale, strided), got, rtol=1e-5, atol=1e-4)
        as_f64 = kernel.apply(skin, pos * scale, np.empty(pos.shape, np.float64))
        np.testing.assert_allclose(as_f64, got, rtol=1e-5, atol=1e-4)
        frames.append(got)
    assert not np.allclose(frames[0], frames[1])


def test_skin_kernel_refuses_bad_input():
    with pytest.raises(ValueError, match="joint indices"):
        SkinKernel(np.array([[0, 5]]), np.array([[0.5, 0.5]], np.float32), 3)
    with pytest.raises(ValueError, match="do not match"):
        SkinKernel(np.array([[0, 1]]), np.array([[1.0]], np.float32), 3)


@pytest.mark.parametrize("kind", ["dense", "region"])
def test_blendshapes_match_reference(kind):
    rng = np.random.default_rng(7)
    V, K = 200, 9
    base = rng.normal(size=(V, 3)).astype(np.float32)
    deltas = np.zeros((K, V, 3), np.float32)
    deltas[:, :40] = rng.normal(size=(K, 40, 3)) * 0.05  # a "face" region of 20%
    kernel = BlendshapeKernel(base, deltas, kind=kind)
    for weights in (rng.random(K), np.eye(K)[3], np.zeros(K), rng.random(K) * (rng.random(K) > 0.8)):
        got = kernel.apply(weights.astype(np.float32), np.empty_like(base))
        want = ref.blend(base.tolist(), deltas.tolist(), weights.astype(np.float32).tolist())
        assert np.abs(got - np.array(want)).max() < 1e-5


def test_blendshape_kernel_picks_by_density():
    base = np.zeros((100, 3), np.float32)
    sparse = np.zeros((4, 100, 3), np.float32)
    sparse[:, :10] = 1
    assert BlendshapeKernel(base, sparse).kind == "region"
    assert BlendshapeKernel(base, np.ones((4, 100, 3), np.float32)).kind == "dense"


@settings(max_examples=examples(40), deadline=None)
@given(st.lists(st.floats(-2, 2, width=32), min_size=5, max_size=5))
def test_blendshapes_are_linear(ws):
    rng = np.random.default_rng(0)
    base = rng.normal(size=(50, 3)).astype(np.float32)
    deltas = rng.normal(size=(5, 50, 3)).astype(np.float32)
    k = BlendshapeKernel(base, deltas)
    w = np.array(ws, np.float32)
    a = k.apply(w, np.empty_like(base)) - base
    b = k.apply(2 * w, np.empty_like(base)) - base
    np.testing.assert_allclose(b, 2 * a, atol=1e-3)


def test_landmarks_vertex_and_barycentric():
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float32)
    tri = np.array([[0, 1, 2], [1, 3, 2]], np.uint32)
    np.testing.assert_allclose(landmark_positions(pos, vertices=np.array([3, 0], np.uint32)), pos[[3, 0]])
    bary = np.array([[1 / 3, 1 / 3, 1 / 3], [0, 1, 0]], np.float32)
    got = landmark_positions(pos, faces=np.array([0, 1], np.uint32), barycentrics=bary, triangles=tri)
    np.testing.assert_allclose(got, [[1 / 3, 1 / 3, 0], [1, 1, 0]], atol=1e-6)


def test_texture_blend():
    a = np.full((2, 2, 3), 100, np.uint8)
    b = np.full((2, 2, 3), 200, np.uint8)
    t = TextureBlender([a, b])
    assert (t.image() == 100).all()
    t.set_weights([1], [0.5])
    assert (t.image() == 150).all()
    t.set_weights([1], [2.0])
    assert (t.image() == 255).all()  # clipped
    with pytest.raises(ValueError, match="sizes must match"):
        TextureBlender([a, np.zeros((3, 3, 3), np.uint8)])
