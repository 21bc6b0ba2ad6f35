"""An unbuffered file that counts what its reader asks for: bytes, reads and seeks.

Shared by the benchmarks that prove partial access (they run as scripts, so this module is
imported from the benchmarks directory).
"""

from __future__ import annotations

import io
from pathlib import Path


class CountingRaw(io.RawIOBase):
    def __init__(self, path: Path) -> None:
        self._f = open(path, "rb", buffering=0)  # noqa: SIM115
        self.bytes_read = 0
        self.reads = 0
        self.seeks = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def readinto(self, b) -> int:  # type: ignore[no-untyped-def]
        n = self._f.readinto(b) or 0
        self.reads += 1
        self.bytes_read += n
        return n

    def seek(self, offset: int, whence: int = 0) -> int:
        self.seeks += 1
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def close(self) -> None:
        self._f.close()
        super().close()
