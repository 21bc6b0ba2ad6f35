"""Resumable chunked uploads (OCI-like), hashed while they are received.

An upload is a row in `uploads` (who, which name and version, the declared size) and a staging
file `DATA/uploads/<id>`. `PATCH` appends one chunk at the current offset; the bytes go to the
file and into a running SHA-256 in the same pass, so finalising never reads the upload again
to check its digest. A failed chunk (too long, cut off, a write error) is undone: the file is
truncated back and the hash restored, so the upload is exactly as before the request.

The running hash lives in this process. After a restart, or when the chunk reaches another
server process sharing the data directory, the hash is rebuilt from the staging file once
(the only second pass, and only then). Concurrent requests on one upload take its lock (a
thread lock and `flock` on the staging file) in turn.

In the same pass `arfsec.container.received.ReceivedScanner` follows the local headers and
hashes every STORED entry's data (SHA-256 and CRC-32), in a second thread beside the file hash
(hashlib and zlib release the GIL): finalising verifies the entries against the signed
manifest with those digests instead of reading the package again (the signature check still
uses hashes of exactly the bytes stored: `arfsec.security._hashing`). A rollback restores the
scanner too; a rebuilt hash rebuilds it in the same read.

The hash also keeps a checkpoint every `CHECKPOINT` bytes over the last `CHECKPOINTS` of them,
so after the registry countersigns in place (which rewrites only the file's tail) the stored
package's SHA-256 costs only the tail (`Staged.sha256_after_tail_rewrite`).
"""

from __future__ import annotations

import fcntl
import hashlib
import hmac
import os
import re
import threading
from collections import deque
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from arfsec.container import ReceivedScanner
from registry._fs import start_writeback
from registry.errors import RegistryError

__all__ = ["CHECKPOINT", "ContentRange", "Staging", "parse_content_range"]

CHECKPOINT = 1 << 20
CHECKPOINTS = 64
_RANGE = re.compile(r"bytes (\d{1,19})-(\d{1,19})/(\d{1,19})")
_READ = 1 << 20


@dataclass(frozen=True)
class ContentRange:
    start: int
    end: int  # inclusive
    total: int

    @property
    def length(self) -> int:
        return self.end - self.start + 1


def parse_content_range(value: str | None) -> ContentRange:
    if value is None:
        raise RegistryError("BLOB_UPLOAD_INVALID", "a chunk needs a Content-Range: bytes START-END/SIZE header",
                            field="Content-Range")
    m = _RANGE.fullmatch(value.strip())
    if not m:
        raise RegistryError("BLOB_UPLOAD_INVALID", "Content-Range must be 'bytes START-END/SIZE'",
                            field="Content-Range", value=value[:80])
    start, end, total = (int(g) for g in m.groups())
    if end < start or end >= total:
        raise RegistryError("BLOB_UPLOAD_INVALID", "Content-Range END must be >= START and < SIZE",
                            field="Content-Range", value=value[:80])
    return ContentRange(start, end, total)


@dataclass
class Hasher:
    """SHA-256 of the bytes so far, with checkpoints near the end."""

    pos: int = 0
    h: Any = field(default_factory=hashlib.sha256)
    checkpoints: deque[tuple[int, Any]] = field(default_factory=lambda: deque(maxlen=CHECKPOINTS))

    def __post_init__(self) -> None:
        if not self.checkpoints and self.pos == 0:
            self.checkpoints.append((0, self.h.copy()))

    def update(self, data: bytes | memoryview) -> None:
        view = memoryview(data)
        while view:
            boundary = (self.pos // CHECKPOINT + 1) * CHECKPOINT
            take = min(len(view), boundary - self.pos)
            self.h.update(view[:take])
            self.pos += take
            view = view[take:]
            if self.pos == boundary:
                self.checkpoints.append((self.pos, self.h.copy()))

    def snapshot(self) -> Hasher:
        return Hasher(self.pos, self.h.copy(), deque(self.checkpoints, maxlen=CHECKPOINTS))

    def hexdigest(self) -> str:
        return str(self.h.hexdigest())


class Staged:
    """One upload's staging file, held under its lock (`Staging.acquire` .. `Staging.release`)."""

    def __init__(self, upload_id: str, path: Path, fd: int, lock_fd: int, hasher: Hasher,
                 scanner: ReceivedScanner, lock: threading.Lock, pool: ThreadPoolExecutor) -> None:
        self.upload_id = upload_id
        self.path = path
        self.fd = fd
        self.lock_fd = lock_fd
        self.hasher = hasher
        self.scanner = scanner
        self.lock = lock
        self._pool = pool
        self._before: Hasher | None = None
        self._scan_before: tuple[Any, ...] | None = None

    @property
    def offset(self) -> int:
        return self.hasher.pos

    def matches(self, digest_hex: str) -> bool:
        return hmac.compare_digest(self.hasher.hexdigest(), digest_hex)

    def begin(self) -> None:
        """Start a request's writes: `rollback` returns to this point."""
        self._before = self.hasher.snapshot()
        self._scan_before = self.scanner.snapshot()
        os.lseek(self.fd, self.hasher.pos, os.SEEK_SET)

    def write(self, data: bytes) -> None:
        """Write `data` at the offset; the file hash here, the entries' in a second thread."""
        scan = self._pool.submit(self.scanner.feed, data)
        try:
            start = self.hasher.pos
            view = memoryview(data)
            while view:
                view = view[os.write(self.fd, view):]
            start_writeback(self.fd, start, len(data))  # the disk writes overlap the transfer
            self.hasher.update(data)
        finally:
            scan.result()

    def rollback(self) -> None:
        if self._before is not None:
            os.ftruncate(self.fd, self._before.pos)
            self.hasher = self._before
            self._before = None
        if self._scan_before is not None:
            self.scanner.restore(self._scan_before)
            self._scan_before = None

    def fsync(self) -> None:
        os.fsync(self.fd)

    def sha256_after_tail_rewrite(self, tail_offset: int) -> tuple[str, int]:
        """SHA-256 and size of the staging file, whose bytes before `tail_offset` are the ones
        hashed on receipt: from the last checkpoint at or before it, only the rest is read."""
        start: int | None = None
        hasher: Any = None
        for pos, h in reversed(self.hasher.checkpoints):
            if pos <= tail_offset:
                start, hasher = pos, h.copy()
                break
        if start is None or hasher is None:
            start, hasher = 0, hashlib.sha256()
        with open(self.path, "rb", buffering=0) as f:
            f.seek(start)
            size = start
            while data := f.read(_READ):
                hasher.update(data)
                size += len(data)
        return str(hasher.hexdigest()), size


class Staging:
    """Staging files under one directory, with this process's running hashes."""

    def __init__(self, root: Path, max_entries: int = 100_000) -> None:
        self.root = root
        self.max_entries = max_entries
        root.mkdir(parents=True, exist_ok=True)
        # one lock file per upload, beside the staging files (the staging file itself gets the
        # package write lock while it is countersigned, so it cannot also carry ours)
        self.locks = root.with_name(root.name + ".locks")
        self.locks.mkdir(parents=True, exist_ok=True)
        self._hashers: dict[str, Hasher] = {}
        self._scanners: dict[str, ReceivedScanner] = {}
        self._pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="upload-scan")
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()

    def path(self, upload_id: str) -> Path:
        return self.root / upload_id

    def create(self, upload_id: str) -> None:
        fd = os.open(self.path(upload_id), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.close(fd)
        with self._guard:
            self._hashers[upload_id] = Hasher()
            self._scanners[upload_id] = ReceivedScanner(self.max_entries)

    def acquire(self, upload_id: str) -> Staged:
        """The upload under its lock, with a hash that matches the file (rebuilt if needed)."""
        path = self.path(upload_id)
        with self._guard:
            lock = self._locks.setdefault(upload_id, threading.Lock())
        lock.acquire()
        lock_fd = os.open(self.locks / upload_id, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(lock_fd, fcntl.LOCK_EX)
            fd = os.open(path, os.O_RDWR)
        except FileNotFoundError:
            os.close(lock_fd)
            lock.release()
            raise RegistryError("BLOB_UPLOAD_UNKNOWN", "no such upload (finished, cancelled or expired)",
                                upload=upload_id) from None
        except BaseException:
            os.close(lock_fd)
            lock.release()
            raise
        try:
            size = os.fstat(fd).st_size
            with self._guard:
                hasher = self._hashers.get(upload_id)
                scanner = self._scanners.get(upload_id)
            if hasher is None or scanner is None or hasher.pos != size or scanner.pos != size:
                hasher, scanner = _rehash(fd, size, self.max_entries)
        except BaseException:
            os.close(fd)
            os.close(lock_fd)
            lock.release()
            raise
        return Staged(upload_id, path, fd, lock_fd, hasher, scanner, lock, self._pool)

    def release(self, staged: Staged) -> None:
        with self._guard:
            if staged.path.exists():
                self._hashers[staged.upload_id] = staged.hasher
                self._scanners[staged.upload_id] = staged.scanner
        os.close(staged.fd)
        if not staged.path.exists():
            (self.locks / staged.upload_id).unlink(missing_ok=True)
        os.close(staged.lock_fd)
        staged.lock.release()

    @contextmanager
    def opened(self, upload_id: str) -> Iterator[Staged]:
        staged = self.acquire(upload_id)
        try:
            yield staged
        finally:
            self.release(staged)

    def remove(self, upload_id: str) -> None:
        self.path(upload_id).unlink(missing_ok=True)
        with self._guard:
            self._hashers.pop(upload_id, None)
            self._scanners.pop(upload_id, None)

    def ids(self) -> list[str]:
        return sorted(p.name for p in self.root.iterdir() if p.is_file())


def _rehash(fd: int, size: int, max_entries: int) -> tuple[Hasher, ReceivedScanner]:
    hasher, scanner = Hasher(), ReceivedScanner(max_entries)
    os.lseek(fd, 0, os.SEEK_SET)
    while hasher.pos < size:
        data = os.read(fd, min(_READ, size - hasher.pos))
        if not data:
            break
        hasher.update(data)
        scanner.feed(data)
    return hasher, scanner
