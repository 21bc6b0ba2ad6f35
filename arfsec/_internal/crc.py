"""CRC-32 with zip's polynomial, at the speed of the hardware where it can be.

Every entry read is CRC-checked, so the CRC runs over every byte that signing and verification
hash. ISA-L's folding CRC (python-isal, a dependency) runs at 3.3x zlib's `crc32` here
(`benchmarks/bench_crc.py`) and releases the GIL as zlib does. Where no isal wheel exists the
zlib one is used: same values, slower.
"""

from __future__ import annotations

from typing import Protocol, TypeAlias

__all__ = ["IMPLEMENTATION", "crc32"]

_Bytes: TypeAlias = bytes | bytearray | memoryview


class _Crc32(Protocol):
    def __call__(self, data: _Bytes, value: int = 0, /) -> int: ...


try:
    from isal.isal_zlib import crc32 as _crc32

    IMPLEMENTATION = "isal"
except ImportError:  # pragma: no cover (isal is a dependency; this is for platforms without a wheel)
    from zlib import crc32 as _crc32

    IMPLEMENTATION = "zlib"

crc32: _Crc32 = _crc32
