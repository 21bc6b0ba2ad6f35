"""Content-addressed blob storage behind one small protocol, with two backends.

- `FileBlobStore` (default, under `--data`): `blobs/sha256/ab/<hex>`, written temp file ->
  fsync -> rename -> fsync of the directory, so a crash leaves the blob whole or absent.
- `S3BlobStore` (`--blobs s3://BUCKET[/PREFIX]`): any S3-compatible store through boto3;
  downloads may be redirected to a short-lived presigned URL.

A blob's name is the sha256 of its bytes; nothing is ever overwritten with other content.
A blob no version row references (a crash between blob and commit, SECURITY.md 10 E2) is
never served (every read goes through a version row) and `arf registry gc` removes it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO, Protocol

__all__ = ["BlobStore", "open_blob_store"]

SHA256_HEX = re.compile(r"[0-9a-f]{64}")


class BlobStore(Protocol):
    url: str

    def put_file(self, path: Path, sha256: str, size: int) -> None:
        """Store the file at `path` (which the store may move: the caller gives it up) as `sha256`."""

    def size(self, sha256: str) -> int | None:
        """The stored size, or None when absent."""

    def open(self, sha256: str) -> BinaryIO:
        """A seekable read-only handle."""

    def iter_range(self, sha256: str, start: int, end: int, chunk: int) -> Iterator[bytes]:
        """Bytes `start`..`end` inclusive, in chunks of at most `chunk`."""

    def delete(self, sha256: str) -> None: ...

    def list(self) -> Iterator[tuple[str, float]]:
        """(sha256, modification time as a Unix timestamp) of every stored blob."""

    def presign(self, sha256: str, seconds: int) -> str | None:
        """A URL that serves the blob without credentials for `seconds`, or None (not supported)."""

    def clean_temp(self) -> int:
        """Remove temporary files a crash left behind; returns how many."""


def open_blob_store(url: str | None, data_dir: Path) -> BlobStore:
    if url is None or url.startswith("file:") or "://" not in url:
        from registry.blobs.files import FileBlobStore

        root = Path(url[len("file:"):]) if url and url.startswith("file:") else (Path(url) if url else
                                                                                  data_dir / "blobs")
        return FileBlobStore(root)
    if url.startswith("s3://"):
        from registry.blobs.s3 import S3BlobStore

        return S3BlobStore(url)
    raise ValueError(f"unsupported --blobs URL {url!r} (expected s3://BUCKET[/PREFIX] or a directory)")
