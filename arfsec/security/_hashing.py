"""Stream SHA-256 over package entries, on one thread per CPU when the package is a file on disk.

Hashing is the cost of verification (PERF.md section 5: about 1.1 GB/s per core, and hashlib
and the CRC release the GIL), so entries are spread over `workers` threads (one per CPU, up
to 8; two on the machine the benchmarks ran on). Each thread owns a
`ZipReader` on its own file handle (the reader has one file position and is not thread-safe).
Extra handles are opened by path and accepted only if they are the same file (device, inode,
size, modification time) with the same central directory as the primary reader; otherwise the
work stays on the primary reader alone. Memory is bounded: one 1 MiB chunk per thread.

@private: used by `sign` and `verify`.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from arfsec.container import ZipReader
from arfsec.errors import ContainerError
from arfsec.limits import Limits

__all__ = ["Digest", "FileIdentity", "ReaderPool", "digest_entries"]

_CHUNK = 1 << 20


@dataclass(frozen=True)
class Digest:
    size: int
    sha256: bytes


@dataclass(frozen=True)
class FileIdentity:
    """What must not change about a file while it is read twice (or by two handles)."""

    device: int
    inode: int
    size: int
    mtime_ns: int

    @classmethod
    def of(cls, f: BinaryIO) -> FileIdentity:
        st = os.fstat(f.fileno())
        return cls(st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


class ReaderPool(contextlib.AbstractContextManager["ReaderPool"]):
    """The primary reader plus up to `workers - 1` extra readers on the same file."""

    def __init__(self, primary: ZipReader, path: Path | None, fileobj: BinaryIO | None, workers: int,
                 limits: Limits) -> None:
        self.readers = [primary]
        self._stack = contextlib.ExitStack()
        if path is None or fileobj is None or workers <= 1:
            return
        identity = FileIdentity.of(fileobj)
        for _ in range(workers - 1):
            f = self._stack.enter_context(open(path, "rb", buffering=0))  # noqa: SIM115 (closed by the stack)
            if FileIdentity.of(f) != identity:
                break  # the path now names another file: stay on the primary handle
            reader = self._stack.enter_context(ZipReader(f, limits=limits))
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


def digest_entries(readers: Sequence[ZipReader], names: Sequence[str]) -> dict[str, Digest]:
    """SHA-256 and size of each entry's uncompressed bytes, CRC-32 checked by the reader.

    Raises the error of the first failing entry in `names` order (deterministic whichever
    thread met it first); once one entry fails, the others stop at their next entry.
    """
    if not names:
        return {}
    primary = readers[0]
    # Largest first keeps both threads busy until the end.
    queue = sorted(names, key=lambda n: primary.info(n).compressed_size, reverse=True)
    lock = threading.Lock()
    results: dict[str, Digest] = {}
    errors: dict[str, BaseException] = {}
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


def _digest_one(reader: ZipReader, name: str, buffer: bytearray) -> Digest:
    h = hashlib.sha256()
    size = 0
    for chunk in reader.iter_data_into(name, buffer):
        h.update(chunk)
        size += len(chunk)
    return Digest(size, h.digest())
