"""The one rule for a test whose real tool or service is not on this machine (the brief: with
`CI=true`, such a test fails instead of skipping, so a failed install in `.ci/run` shows)."""

from __future__ import annotations

import os
from typing import NoReturn

import pytest


def missing(reason: str, *, ci: str) -> NoReturn:
    """Skip with `reason`; under `CI=true`, fail with it and `ci` (what CI should have done)."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (CI=true: {ci})")
    pytest.skip(reason)
