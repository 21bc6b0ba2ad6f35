"""Writing protected and decrypted entries into the new container, each written once.

The `EntryWriter`s that `protect_package` and `unprotect_package` hand to the rewrite
primitive (`container/rewrite.py`). All stream through `ZipWriter.add_streamed`: the
entry's size is known from the header arithmetic before the first record is made
(`protected_size`, the stream's length and its tag unit for `arfsec-cenc-v1`, or the
plaintext length in the header), its CRC-32 is computed as the
bytes pass and patched into the local header afterwards. So memory is one batch of records,
nothing goes through a temporary file first, and the output of the atomic write is the only
copy. Encrypting reads the source through `ZipReader.open` (its CRC-32 checked as it
streams); decrypting authenticates every record before its bytes are written, and a record
that fails aborts the atomic write, so no partly decrypted package is ever produced.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

from arfsec.container import ZipReader, ZipWriter
from arfsec.container.rewrite import EntryWriter
from arfsec.errors import UsageError
from arfsec.limits import Limits
from arfsec.security import cenc
from arfsec.security.itemkeys import ItemKey
from arfsec.security.protect import encrypt_stream, protected_size
from arfsec.security.protected_read import ItemReader

__all__ = ["cenc_entry", "check_output", "decrypting_entry", "encrypting_entry"]


def check_output(dst: Path) -> None:
    """The output's directory exists and the output is not a directory (before any work)."""
    if not dst.absolute().parent.is_dir():
        raise UsageError(f"cannot write {dst}: directory {dst.absolute().parent} does not exist")
    if dst.is_dir():
        raise UsageError(f"cannot write {dst}: it is a directory")


class _Sink:
    """`encrypt_stream` writes to a file-like object; this one forwards to `add_streamed`'s `write`."""

    __slots__ = ("write",)

    def __init__(self, write: Callable[[bytes], object]) -> None:
        self.write = write


def _encrypt(writer: ZipWriter, name: str, *, reader: ZipReader, key: ItemKey, avatar_id: str, seg_size: int) -> None:
    size = reader.info(name).size
    with reader.open(name) as plain:
        writer.add_streamed(name, protected_size(size, seg_size), lambda write: encrypt_stream(
            plain, size, _Sink(write), key.secret(), avatar_id=avatar_id, uri=name,  # type: ignore[arg-type]
            kid=key.kid_bytes, seg_size=seg_size))


def encrypting_entry(reader: ZipReader, key: ItemKey, avatar_id: str, seg_size: int) -> EntryWriter:
    """The entry writer that stores `reader`'s entry encrypted under `key` (STORED: random access)."""
    return functools.partial(_encrypt, reader=reader, key=key, avatar_id=avatar_id, seg_size=seg_size)


def _encrypt_cenc(writer: ZipWriter, name: str, *, reader: ZipReader, key: ItemKey, avatar_id: str,
                  limits: Limits) -> None:
    size = reader.info(name).size
    with reader.open(name) as plain:
        writer.add_streamed(name, size + cenc.TAG_UNIT_SIZE, lambda write: cenc.encrypt_cenc_into(
            plain, size, write, key.secret(), avatar_id=avatar_id, uri=name, kid=key.kid_bytes,
            limits=limits))


def cenc_entry(reader: ZipReader, key: ItemKey, avatar_id: str, limits: Limits) -> EntryWriter:
    """The entry writer that stores `reader`'s AAU stream entry as `arfsec-cenc-v1`, window by
    window (`cenc.encrypt_cenc_into`): the protected size is the stream's and its tag unit."""
    return functools.partial(_encrypt_cenc, reader=reader, key=key, avatar_id=avatar_id, limits=limits)


def _decrypt(writer: ZipWriter, name: str, *, item: ItemReader) -> None:
    writer.add_streamed(name, item.length, item.write_to)


def decrypting_entry(item: ItemReader) -> EntryWriter:
    """The entry writer that stores `item`'s plaintext, decrypted batch by batch into one buffer."""
    return functools.partial(_decrypt, item=item)
