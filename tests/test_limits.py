"""`Limits` behaves as the frozen, keyword-only record its type says (it is built without
`dataclasses` to keep every command's start-up low; arfsec/limits.py)."""

from __future__ import annotations

import pytest

from arfsec.limits import DEFAULT_LIMITS, Limits, MiB


def test_a_copy_changes_only_what_it_names() -> None:
    tight = DEFAULT_LIMITS.with_(max_entries=3, max_compression_ratio=2.5)
    assert (tight.max_entries, tight.max_compression_ratio) == (3, 2.5)
    assert tight.max_entry_size == DEFAULT_LIMITS.max_entry_size
    assert DEFAULT_LIMITS.max_entries == 100_000  # the original is untouched
    assert tight.with_(max_total_size=MiB).max_entries == 3
    assert repr(tight) == "Limits(max_entries=3, max_compression_ratio=2.5)" and repr(Limits()) == "Limits()"


def test_equality_and_hash_are_by_value() -> None:
    assert Limits() == DEFAULT_LIMITS and hash(Limits()) == hash(DEFAULT_LIMITS)
    assert Limits(max_entries=3) == DEFAULT_LIMITS.with_(max_entries=3) != DEFAULT_LIMITS
    assert Limits(max_entries=100_000) == Limits()  # a default given explicitly is the default
    assert len({Limits(), Limits(max_entries=100_000), Limits(max_entries=3)}) == 2


def test_limits_are_frozen_and_names_are_checked() -> None:
    with pytest.raises(AttributeError, match="frozen"):
        DEFAULT_LIMITS.max_entries = 1  # type: ignore[misc]
    with pytest.raises(AttributeError, match="frozen"):
        del DEFAULT_LIMITS.max_entries  # type: ignore[misc]
    with pytest.raises(TypeError, match=r"unknown limit.*max_entriez"):
        Limits(max_entriez=1)  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="unknown limit"):
        DEFAULT_LIMITS.with_(nope=1)
    assert DEFAULT_LIMITS.max_entries == 100_000
