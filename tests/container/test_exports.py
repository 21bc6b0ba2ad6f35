"""The public surface of arfsec.container is exactly its __all__ (httpx test_exported_members)."""

from __future__ import annotations

import dataclasses

import arfsec.container as container


def test_all_is_the_public_surface():
    assert sorted(container.__all__) == [
        "EntryInfo",
        "PackageRewrite",
        "RangeDigest",
        "ReceivedScanner",
        "Recovery",
        "RewriteOutcome",
        "SECURITY_PREFIX",
        "ZipReader",
        "ZipWriter",
        "canonical_order",
        "open_container",
        "recover",
        "safe_extract",
        "write_package",
    ]
    for name in container.__all__:
        assert getattr(container, name) is not None


def test_entry_info_is_frozen():
    info = container.EntryInfo("a", 0, 1, 1, 0, 0, 0x800, False)
    assert dataclasses.is_dataclass(info)
    try:
        info.name = "b"  # type: ignore[misc]
    except dataclasses.FrozenInstanceError:
        pass
    else:
        raise AssertionError("EntryInfo must be frozen")
