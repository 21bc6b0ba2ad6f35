"""Every skinning backend against the float64 reference, and the rule that picks one."""

import numpy as np
import pytest

from arfsec.animate import skin as skin_mod
from arfsec.animate.pose import PoseSolver
from arfsec.animate.skin import AUTO_NUMBA_MIN_WORK, SkinKernel, choose_backend, numba_available
from arfsec.errors import UsageError
from arfsec.stream import BlendshapeUnit, ConfigUnit, JointUnit, encode_stream
from arfsec.stream.batch import frame_count
from tests.animate import reference as ref
from tests.animate.test_deform import _random_rig

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba (the `fast` extra) is not installed")


def _reference(seed, V=300):
    rng = np.random.default_rng(40 + seed)
    parents, local, ibm, joints, w, pos = _random_rig(rng, V=V)
    skin = PoseSolver(parents, local, None, ibm).solve()
    mats = np.concatenate([skin.reshape(-1, 3, 4).astype(np.float64),
                           np.tile([[[0, 0, 0, 1.0]]], (len(parents), 1, 1))], axis=1)
    want = np.array(ref.skin(pos.tolist(), joints.tolist(), w.tolist(), mats.tolist()))
    return len(parents), joints, w, pos, skin, want


@pytest.mark.parametrize("seed", range(3))
def test_numpy_backend_matches_reference_with_reused_buffers(seed):
    J, joints, w, pos, skin, want = _reference(seed)
    kernel = SkinKernel(joints, w, J, backend="numpy")
    out = np.empty_like(pos)
    kernel.apply(skin, pos, out)
    assert np.abs(out - want).max() < 1e-4
    # a second frame with other positions: the homogeneous buffer must not keep the first frame's
    moved = (pos * 1.5).astype(np.float32)
    kernel.apply(skin, moved, out)
    _, _, _, _, _, want2 = _reference(seed)
    mats = np.concatenate([skin.reshape(-1, 3, 4).astype(np.float64), np.tile([[[0, 0, 0, 1.0]]], (J, 1, 1))], axis=1)
    want2 = np.array(ref.skin(moved.tolist(), joints.tolist(), w.tolist(), mats.tolist()))
    assert np.abs(out - want2).max() < 1e-4


@needs_numba
@pytest.mark.parametrize("build", ["serial", "parallel"])
@pytest.mark.parametrize("seed", range(3))
def test_numba_builds_match_reference(build, seed, monkeypatch):
    monkeypatch.setenv("ARFSEC_NUMBA_PARALLEL", "1" if build == "parallel" else "0")
    J, joints, w, pos, skin, want = _reference(seed)
    kernel = SkinKernel(joints, w, J, backend="numba")
    assert kernel.backend == "numba"
    from arfsec.animate import _numba_kernels

    assert kernel._numba is _numba_kernels.KERNELS[build]
    got = kernel.apply(skin, pos, np.empty_like(pos))
    assert np.abs(got - want).max() < 1e-4


def test_auto_follows_the_work(monkeypatch):
    monkeypatch.delenv("ARFSEC_BACKEND", raising=False)
    monkeypatch.setattr(skin_mod, "_numba_loaded", lambda: False)
    big = "numba" if numba_available() else "numpy"
    assert choose_backend("auto", vertices=30_000, frames=181) == "numpy"  # 5.4 M vertex-frames
    assert choose_backend("auto", vertices=30_000, frames=1000) == "numpy"  # 30 M: numba measured slower
    assert choose_backend("auto", vertices=100_000, frames=600) == big  # 60 M
    assert choose_backend("auto", vertices=AUTO_NUMBA_MIN_WORK, frames=None) == big
    assert choose_backend("auto", vertices=AUTO_NUMBA_MIN_WORK - 1, frames=1) == "numpy"
    assert choose_backend("numpy", vertices=10**9, frames=10**6) == "numpy"
    if numba_available():
        monkeypatch.setattr(skin_mod, "_numba_loaded", lambda: True)  # no load left to pay for
        assert choose_backend("auto", vertices=100, frames=1) == "numba"


def test_environment_and_bad_names(monkeypatch):
    monkeypatch.setattr(skin_mod, "_numba_loaded", lambda: False)
    monkeypatch.setenv("ARFSEC_BACKEND", "numpy")
    assert choose_backend("auto", vertices=10**8, frames=10**4) == "numpy"
    if numba_available():
        monkeypatch.setenv("ARFSEC_BACKEND", "NUMBA")
        assert choose_backend("auto", vertices=10, frames=1) == "numba"
        assert choose_backend("numpy") == "numpy"  # an explicit choice beats the environment
    monkeypatch.setenv("ARFSEC_BACKEND", "cuda")
    with pytest.raises(UsageError, match="ARFSEC_BACKEND") as e:
        choose_backend("auto", vertices=10)
    assert e.value.context["field"] == "ARFSEC_BACKEND"
    with pytest.raises(UsageError, match="'fortran' is not one of auto, numpy, numba"):
        choose_backend("fortran")


def test_numba_asked_for_but_absent(monkeypatch):
    monkeypatch.setattr(skin_mod, "numba_available", lambda: False)
    with pytest.raises(UsageError, match=r"arfsec\[fast\]"):
        choose_backend("numba")
    assert choose_backend("auto", vertices=10**8, frames=10**4) == "numpy"


def test_frame_count_counts_timestamp_changes():
    eye = np.tile(np.eye(4, dtype=np.float32).reshape(16), (2, 1))
    units = [ConfigUnit(0, "arf-face-v1", 30.0)]
    for t in range(7):  # two units per frame: one frame each
        units += [BlendshapeUnit(t, 0, [0], [0.5]), JointUnit(t, 0, [0, 1], eye)]
    data = encode_stream(units)
    assert frame_count(data) == 7
    assert frame_count(data, at_most=3) == 3
    assert frame_count(data[:-5]) == 7  # a cut last unit still has its header and timestamp
    assert frame_count(b"") == 0
    assert frame_count(data[:3]) == 0
