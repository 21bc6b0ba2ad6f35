"""Which container a package is, by its first bytes (format decision I7), and a reader for it.

The magic decides, never the file name: `PK\\x03\\x04` (or an empty zip's `PK\\x05\\x06`) is the
zip form, `ftyp` at offset 4 the ISOBMFF form. Anything else goes to the zip reader, whose
errors already explain a file that is neither.
"""

from __future__ import annotations

import os
from typing import BinaryIO

from arfsec.container.isobmff.reader import IsobmffReader, is_isobmff
from arfsec.container.reader import ZipReader
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["ContainerReader", "Source", "is_isobmff_source", "open_container"]

Source = str | os.PathLike[str] | bytes | bytearray | memoryview | BinaryIO
#: What `Package.reader` is: both answer names/info/read/read_range/open/entries/close.
ContainerReader = ZipReader | IsobmffReader


def _head(source: Source) -> bytes:
    if isinstance(source, bytes | bytearray | memoryview):
        return bytes(source[:8])
    if isinstance(source, str | os.PathLike):
        with open(source, "rb", buffering=0) as f:
            return f.read(8)
    if callable(getattr(source, "seek", None)) and callable(getattr(source, "tell", None)):
        where = source.tell()
        try:
            source.seek(0)
            return source.read(8) or b""
        finally:
            source.seek(where)
    return b""


def is_isobmff_source(source: Source) -> bool:
    """Whether `source` starts like an ISOBMFF file (reads at most 8 bytes, position kept)."""
    try:
        return is_isobmff(_head(source))
    except OSError:
        return False


def open_container(source: Source, *, limits: Limits = DEFAULT_LIMITS) -> ContainerReader:
    """The validated reader for `source`'s container (see the module docstring)."""
    if is_isobmff_source(source):
        return IsobmffReader(source, limits=limits)
    return ZipReader(source, limits=limits)
