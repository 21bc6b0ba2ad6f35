"""Stream SHA-256 over package entries, on one thread per CPU when the package is a file on disk.

Hashing is the cost of verification (PERF.md section 5: about 1.1 GB/s per core, and hashlib
and the CRC release the GIL), so entries are spread over `workers` threads (one per CPU, up
to 8; two on the machine the benchmarks ran on). Each thread owns a
`ZipReader` with its own file position (the reader has one and is not thread-safe) over the
one descriptor the caller opened: positional reads (`PositionalFile`), never a second open
by name, and the central directory each extra reader parses must equal the primary's.
Memory is bounded: one 1 MiB chunk per thread.

An entry whose bytes the caller already hashed as it wrote the file (`received`: the digests of
`arfsec.container.received`, by data offset) is not read again when its data is exactly that
range: STORED, the reader's data offset, the central directory's size; its CRC-32 is checked
against the central directory as the reader would.

@private: used by `sign` and `verify`.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, BinaryIO, cast

from arfsec.container import ZipReader
from arfsec.container.rewrite import FileIdentity  # one definition, shared with the rewrite primitive
from arfsec.errors import ContainerError, CorruptEntry
from arfsec.limits import Limits

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

    from arfsec.container.received import RangeDigest

__all__ = ["Digest", "FileIdentity", "PositionalFile", "ReaderPool", "digest_entries"]

_CHUNK = 1 << 20


@dataclass(frozen=True)
class Digest:
    size: int
    sha256: bytes


class PositionalFile(io.RawIOBase):
    """A read-only view of an open descriptor with its own position (`os.preadv`).

    Several of them share one descriptor without sharing a file offset, so each hashing
    thread gets its own reader on the very file that was opened and checked, never a second
    open by name (which a rename between the two opens would turn into another file).
    """

    def __init__(self, fd: int) -> None:
        super().__init__()
        self._fd = fd
        self._pos = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        if whence == io.SEEK_SET:
            pos = offset
        elif whence == io.SEEK_CUR:
            pos = self._pos + offset
        else:
            pos = os.fstat(self._fd).st_size + offset
        if pos < 0:
            raise ValueError("negative seek position")
        self._pos = pos
        return pos

    def readinto(self, buffer: WriteableBuffer) -> int:
        view = memoryview(buffer).cast("B")
        n = os.preadv(self._fd, [view], self._pos) if _HAVE_PREADV else _pread_into(self._fd, view, self._pos)
        self._pos += n
        return n


_HAVE_PREADV = hasattr(os, "preadv")


def _pread_into(fd: int, view: memoryview, pos: int) -> int:  # pragma: no cover (no preadv: macOS < 11)
    data = os.pread(fd, len(view), pos)
    view[: len(data)] = data
    return len(data)


class ReaderPool(contextlib.AbstractContextManager["ReaderPool"]):
    """The primary reader plus up to `workers - 1` extra readers on the same open file.

    The extra readers read the primary's descriptor with their own positions
    (`PositionalFile`): the package is opened once, by the caller, and never again by name.
    """

    def __init__(self, primary: ZipReader, fileobj: BinaryIO | None, workers: int, limits: Limits) -> None:
        self.readers = [primary]
        self._stack = contextlib.ExitStack()
        fileno = getattr(fileobj, "fileno", None)
        if fileobj is None or workers <= 1 or not callable(fileno) or not hasattr(os, "pread"):
            return
        try:
            fd = fileno()
        except (OSError, ValueError):
            return
        for _ in range(workers - 1):
            f = self._stack.enter_context(PositionalFile(fd))
            reader = self._stack.enter_context(ZipReader(cast(BinaryIO, f), limits=limits))
            if reader.entries != primary.entries or reader.central_directory != primary.central_directory:
                raise ContainerError("the package changed while it was being read")
            self.readers.append(reader)

    def __exit__(self, *exc: object) -> None:
        self._stack.close()


MAX_WORKERS = 8  # beyond this a file read from one disk stops scaling; each worker holds a handle


def default_workers() -> int:
    """One hashing thread per CPU this process may run on, up to `MAX_WORKERS`."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(MAX_WORKERS, cpus))


def digest_entries(readers: Sequence[ZipReader], names: Sequence[str],
                   received: Mapping[int, RangeDigest] | None = None) -> dict[str, Digest]:
    """SHA-256 and size of each entry's uncompressed bytes, CRC-32 checked by the reader.

    `received`: digests of byte ranges of this file computed as it was written (module
    docstring); an entry that is exactly one of them is not read.

    Raises the error of the first failing entry in `names` order (deterministic whichever
    thread met it first); once one entry fails, the others stop at their next entry.
    """
    if not names:
        return {}
    primary = readers[0]
    results: dict[str, Digest] = {}
    errors: dict[str, BaseException] = {}
    unread = list(names)
    if received:
        unread = []
        for name in names:  # a CRC mismatch raises here: the first in `names` order
            known = _received_digest(primary, name, received)
            if known is None:
                unread.append(name)
            else:
                results[name] = known
    if not unread:
        return results
    names = unread
    # Largest first keeps both threads busy until the end.
    queue = sorted(names, key=lambda n: primary.info(n).compressed_size, reverse=True)
    lock = threading.Lock()
    failed = threading.Event()

    def work(reader: ZipReader) -> None:
        buffer = bytearray(_CHUNK)  # one per thread, reused for every entry
        while not failed.is_set():
            with lock:
                if not queue:
                    return
                name = queue.pop(0)
            try:
                results[name] = _digest_one(reader, name, buffer)
            except BaseException as e:  # re-raised below in the caller's thread
                errors[name] = e
                failed.set()

    if len(readers) == 1 or len(names) == 1:
        work(primary)
    else:
        threads = [threading.Thread(target=work, args=(r,), name=f"arfsec-hash-{i}", daemon=True)
                   for i, r in enumerate(readers)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    if errors:
        first = next(n for n in names if n in errors)
        raise errors[first]
    return results


def _received_digest(reader: ZipReader, name: str, received: Mapping[int, RangeDigest]) -> Digest | None:
    """The caller's digest of `name`'s data when it covers exactly those bytes, else None."""
    info = reader.info(name)
    if not info.is_stored or info.has_data_descriptor or info.compressed_size != info.size:
        return None
    known = received.get(reader.data_offset(name))  # the local header checked by the reader
    if known is None or known.size != info.size:
        return None
    if known.crc32 != info.crc32:
        raise CorruptEntry(f"CRC-32 mismatch: computed {known.crc32:08x}, declared {info.crc32:08x}",
                           entry=name, offset=info.offset)
    return Digest(known.size, known.sha256)


def _digest_one(reader: ZipReader, name: str, buffer: bytearray) -> Digest:
    h = hashlib.sha256()
    size = 0
    for chunk in reader.iter_data_into(name, buffer):
        h.update(chunk)
        size += len(chunk)
    return Digest(size, h.digest())
