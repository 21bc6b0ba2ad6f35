"""Blobs in an S3-compatible store through boto3: `s3://BUCKET[/PREFIX]`, objects
`PREFIX/sha256/ab/<hex>` (see `registry.blobs`).

Endpoint, region and credentials come from boto3's standard sources (AWS_ENDPOINT_URL,
AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, ...); path-style addressing, so any S3-compatible
server works (tested against SeaweedFS). A PUT is durable once S3 acknowledges it; a large file
goes as a multipart upload, which S3 makes visible only when completed, so a crash leaves no
partial object (an unfinished multipart upload is aborted by `clean_temp` after an hour).
"""

from __future__ import annotations

import datetime as dt
import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO, cast

import boto3
from boto3.s3.transfer import TransferConfig
from botocore.config import Config
from botocore.exceptions import ClientError

__all__ = ["S3BlobStore"]

_MiB = 1 << 20
_TRANSFER = TransferConfig(multipart_threshold=64 * _MiB, multipart_chunksize=64 * _MiB, max_concurrency=4)
_STALE_MULTIPART = dt.timedelta(hours=1)


class S3BlobStore:
    def __init__(self, url: str) -> None:
        rest = url[len("s3://"):]
        bucket, _, prefix = rest.partition("/")
        if not bucket:
            raise ValueError(f"--blobs {url!r} names no bucket")
        self.url = url
        self.bucket = bucket
        self.prefix = prefix.strip("/")
        self.client: Any = boto3.client("s3", config=Config(s3={"addressing_style": "path"},
                                                            retries={"max_attempts": 4, "mode": "standard"},
                                                            max_pool_connections=32))

    def key(self, sha256: str) -> str:
        base = f"sha256/{sha256[:2]}/{sha256}"
        return f"{self.prefix}/{base}" if self.prefix else base

    def put_file(self, path: Path, sha256: str, size: int) -> None:
        if self.size(sha256) == size:
            path.unlink(missing_ok=True)
            return
        self.client.upload_file(str(path), self.bucket, self.key(sha256), Config=_TRANSFER)
        path.unlink(missing_ok=True)

    def size(self, sha256: str) -> int | None:
        try:
            head = self.client.head_object(Bucket=self.bucket, Key=self.key(sha256))
        except ClientError as e:
            if e.response.get("Error", {}).get("Code") in ("404", "NoSuchKey", "NotFound"):
                return None
            raise
        return int(head["ContentLength"])

    def open(self, sha256: str) -> BinaryIO:
        size = self.size(sha256)
        if size is None:
            raise FileNotFoundError(sha256)
        return cast(BinaryIO, io.BufferedReader(_RangeReader(self, sha256, size), buffer_size=_MiB))

    def iter_range(self, sha256: str, start: int, end: int, chunk: int) -> Iterator[bytes]:
        body = self.client.get_object(Bucket=self.bucket, Key=self.key(sha256), Range=f"bytes={start}-{end}")["Body"]
        try:
            yield from body.iter_chunks(chunk)
        finally:
            body.close()

    def delete(self, sha256: str) -> None:
        self.client.delete_object(Bucket=self.bucket, Key=self.key(sha256))

    def list(self) -> Iterator[tuple[str, float]]:
        prefix = self.key("00")[: -len("00/00")]
        for page in self.client.get_paginator("list_objects_v2").paginate(Bucket=self.bucket, Prefix=prefix):
            for obj in page.get("Contents", []):
                name = obj["Key"].rsplit("/", 1)[-1]
                if len(name) == 64:
                    yield name, obj["LastModified"].timestamp()

    def presign(self, sha256: str, seconds: int) -> str | None:
        return str(self.client.generate_presigned_url("get_object", Params={"Bucket": self.bucket,
                                                                            "Key": self.key(sha256)},
                                                      ExpiresIn=seconds))

    def clean_temp(self) -> int:
        n = 0
        now = dt.datetime.now(dt.UTC)
        try:
            uploads = self.client.list_multipart_uploads(Bucket=self.bucket, Prefix=self.prefix).get("Uploads", [])
        except ClientError:
            return 0
        for u in uploads:
            if now - u["Initiated"] > _STALE_MULTIPART:
                self.client.abort_multipart_upload(Bucket=self.bucket, Key=u["Key"], UploadId=u["UploadId"])
                n += 1
        return n


class _RangeReader(io.RawIOBase):
    """A seekable raw reader over one object, one ranged GET per read (for the zip reader)."""

    def __init__(self, store: S3BlobStore, sha256: str, size: int) -> None:
        self.store = store
        self.sha = sha256
        self.length = size
        self.pos = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self.pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self.pos, io.SEEK_END: self.length}[whence]
        self.pos = max(0, base + offset)
        return self.pos

    def readinto(self, b: Any) -> int:
        view = memoryview(b).cast("B")
        if self.pos >= self.length or not len(view):
            return 0
        end = min(self.length, self.pos + len(view)) - 1
        data = b"".join(self.store.iter_range(self.sha, self.pos, end, _MiB))
        view[: len(data)] = data
        self.pos += len(data)
        return len(data)
