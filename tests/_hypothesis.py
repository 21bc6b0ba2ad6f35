"""Hypothesis budgets by profile: `HYPOTHESIS_PROFILE=fast` (make test-fast) runs a sixth of the
examples each property asks for (at least 5); the default profile runs them all (make test)."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("fast", deadline=None, max_examples=10)
settings.register_profile("full", deadline=None)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "full")
settings.load_profile(PROFILE if PROFILE in ("fast", "full") else "full")


def examples(n: int) -> int:
    """How many examples a property with a budget of `n` runs under the current profile."""
    return max(5, n // 6) if PROFILE == "fast" else n
