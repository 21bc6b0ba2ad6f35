"""Shared fixtures. `../shared/` (specs, real assets, vectors) is optional: tests that need it
skip with a reason when a clone stands alone."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("ARFSEC_SHARED", ROOT.parent / "shared"))


def shared_path(*parts: str) -> Path:
    """Path inside ../shared, or skip the calling test when it is not there."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"{p} not present (../shared is optional for a standalone clone)")
    return p


@pytest.fixture
def vectors_dir() -> Path:
    return shared_path("vectors")


@pytest.fixture
def gltf_dir() -> Path:
    return shared_path("data", "gltf")


@pytest.fixture
def vrm_dir() -> Path:
    return shared_path("data", "vrm")
