"""Blobs as files under one directory: `sha256/ab/<hex>` (see `registry.blobs`)."""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from registry._fs import TEMP_PREFIX, fsync_dir

__all__ = ["FileBlobStore"]


class FileBlobStore:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.url = f"file:{root}"
        (root / "sha256").mkdir(parents=True, exist_ok=True)

    def path(self, sha256: str) -> Path:
        return self.root / "sha256" / sha256[:2] / sha256

    def put_file(self, path: Path, sha256: str, size: int) -> None:
        final = self.path(sha256)
        if final.exists() and final.stat().st_size == size:
            path.unlink(missing_ok=True)  # same name, same content: content addressing
            return
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(f"{TEMP_PREFIX}{secrets.token_hex(8)}")
        try:
            try:
                os.link(path, tmp)  # same file system: no copy
            except OSError:
                shutil.copyfile(path, tmp)
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            tmp.chmod(0o444)
            tmp.replace(final)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        fsync_dir(final.parent)
        path.unlink(missing_ok=True)

    def size(self, sha256: str) -> int | None:
        try:
            return self.path(sha256).stat().st_size
        except FileNotFoundError:
            return None

    def open(self, sha256: str) -> BinaryIO:
        return open(self.path(sha256), "rb")

    def iter_range(self, sha256: str, start: int, end: int, chunk: int) -> Iterator[bytes]:
        with open(self.path(sha256), "rb", buffering=0) as f:
            f.seek(start)
            left = end - start + 1
            while left > 0:
                data = f.read(min(chunk, left))
                if not data:
                    raise OSError(f"blob {sha256} is shorter than recorded")
                left -= len(data)
                yield data

    def delete(self, sha256: str) -> None:
        path = self.path(sha256)
        path.unlink(missing_ok=True)
        fsync_dir(path.parent)

    def list(self) -> Iterator[tuple[str, float]]:
        base = self.root / "sha256"
        for sub in sorted(base.iterdir()):
            if not sub.is_dir():
                continue
            for p in sorted(sub.iterdir()):
                if not p.name.startswith(TEMP_PREFIX):
                    yield p.name, p.stat().st_mtime

    def presign(self, sha256: str, seconds: int) -> str | None:
        return None

    def clean_temp(self) -> int:
        n = 0
        for p in (self.root / "sha256").glob(f"*/{TEMP_PREFIX}*"):
            p.unlink(missing_ok=True)
            n += 1
        return n
