"""The fast CRC-32 gives zlib's values (zip's polynomial), in one call or incrementally."""

from __future__ import annotations

import random
import zlib

import pytest

from arfsec._internal.crc import IMPLEMENTATION, crc32


@pytest.mark.parametrize("size", [0, 1, 15, 4096, 1 << 20])
def test_matches_zlib(size: int) -> None:
    data = random.Random(size).randbytes(size)
    assert crc32(data) == zlib.crc32(data)
    assert crc32(memoryview(data)[1:]) == zlib.crc32(data[1:])
    running = 0
    for start in range(0, size, 777):
        running = crc32(data[start:start + 777], running)
    assert running == zlib.crc32(data)


def test_isal_is_used_where_installed() -> None:
    pytest.importorskip("isal", reason="python-isal has no wheel for this platform")
    assert IMPLEMENTATION == "isal"
