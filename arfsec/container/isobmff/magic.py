"""Which container a source is, from its first 8 bytes (format decision I7), without importing
either reader: `arf verify` asks this of every package it opens; and the zip form a signature
covers (I14)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import BinaryIO

from arfsec.container.isobmff import _layout as lay
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["Source", "is_isobmff", "is_isobmff_source", "zip_form"]

Source = str | os.PathLike[str] | bytes | bytearray | memoryview | BinaryIO


def is_isobmff(head: bytes) -> bool:
    """Whether the first bytes of a file are an ISOBMFF `ftyp` box (8+ bytes needed)."""
    return len(head) >= 8 and head[lay.MAGIC_OFFSET:lay.MAGIC_OFFSET + 4] == b"ftyp"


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


@contextmanager
def zip_form(source: Source, *, limits: Limits = DEFAULT_LIMITS) -> Iterator[Source]:
    """`source` itself when it is a zip package; for the ISOBMFF form, its zip form rebuilt
    into an anonymous temporary file (format decision I14): the bytes a signature covers.
    Whoever verifies and then reads the zip form uses nothing of the ISOBMFF file but the
    item bytes that went into it (never its tracks or boxes)."""
    if not is_isobmff_source(source):
        yield source
        return
    from arfsec.container.isobmff.convert import rebuild_zip

    with rebuild_zip(source, limits=limits) as rebuilt:
        yield rebuilt
