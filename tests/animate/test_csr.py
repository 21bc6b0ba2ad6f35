"""The numpy skinning backend's CSR kernels (`arfsec.animate._csr`): loaded without running
`scipy.sparse`'s package import, and the same coordinates through scipy's public operators
when they cannot be loaded."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from arfsec.animate import skin as skin_module
from arfsec.animate.pose import PoseSolver
from tests.animate import reference as ref
from tests.animate.test_deform import _random_rig

_DRIVER = r"""
import json, sys
import numpy as np
from arfsec.animate.skin import SkinKernel
joints = np.array([[0, 1], [1, 2], [2, 0]])
weights = np.array([[0.25, 0.75], [1.0, 0.0], [0.5, 0.5]], np.float32)
skin = np.zeros((3, 12), np.float32)
skin[:, [0, 5, 10]] = 1.0
skin[:, 3] = [1.0, 2.0, 4.0]  # a translation in x per joint
rest = np.zeros((3, 3), np.float32)
out = SkinKernel(joints, weights, 3, backend="numpy").apply(skin, rest, np.empty_like(rest))
print(json.dumps({"x": out[:, 0].tolist(), "scipy": sorted(m for m in sys.modules if m.startswith("scipy"))}))
"""


def test_skinning_runs_without_importing_scipy_sparse() -> None:
    res = subprocess.run([sys.executable, "-c", _DRIVER], capture_output=True, text=True, check=True, timeout=120)
    got = json.loads(res.stdout)
    assert got["x"] == [0.25 * 1 + 0.75 * 2, 2.0, 0.5 * 4 + 0.5 * 1]
    assert got["scipy"] == ["scipy.sparse._sparsetools"], got["scipy"]


def test_the_kernels_are_scipys_own() -> None:
    from scipy.sparse import _sparsetools

    assert skin_module._csr_matvec is _sparsetools.csr_matvec
    assert skin_module._csr_matvecs is _sparsetools.csr_matvecs


@pytest.mark.parametrize("missing", ["_csr_matvec", "_csr_matvecs"])
def test_without_the_kernels_scipys_operators_give_the_same_coordinates(missing: str,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(5)
    parents, local, ibm, joints, w, pos = _random_rig(rng)
    skin = PoseSolver(parents, local, None, ibm).solve()
    fast = skin_module.SkinKernel(joints, w, len(parents), backend="numpy").apply(skin, pos, np.empty_like(pos))
    monkeypatch.setattr(skin_module, missing, None)
    slow = skin_module.SkinKernel(joints, w, len(parents), backend="numpy").apply(skin, pos, np.empty_like(pos))
    mats = np.concatenate([skin.reshape(-1, 3, 4).astype(np.float64), np.tile([[[0, 0, 0, 1.0]]], (12, 1, 1))], axis=1)
    want = np.array(ref.skin(pos.tolist(), joints.tolist(), w.tolist(), mats.tolist()))
    assert np.abs(slow - want).max() < 1e-4
    np.testing.assert_allclose(slow, fast, rtol=1e-5, atol=1e-5)
