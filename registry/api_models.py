"""Request and response bodies of the HTTP API (they make the published OpenAPI schema)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "ErrorBody", "KeyIn", "KeyList", "KeyOut", "PackageOut", "RegistryInfo", "SearchOut", "UploadIn",
    "UploadOffset", "UploadOut", "UploadStatus", "VersionOut", "WhoAmI", "YankIn",
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class ErrorItem(BaseModel):
    code: str
    message: str
    detail: dict[str, Any]


class ErrorBody(BaseModel):
    errors: list[ErrorItem]


class TufUrls(BaseModel):
    metadataUrl: str
    targetsUrl: str


class CountersignKey(BaseModel):
    keyid: str
    publicKeyPem: str


class RegistryLimits(BaseModel):
    maxPackageBytes: int
    maxOwnerBytes: int
    chunkBytes: int


class RegistryInfo(BaseModel):
    name: str
    apiVersion: int
    tuf: TufUrls
    countersignKey: CountersignKey
    limits: RegistryLimits


class WhoAmI(BaseModel):
    user: str
    scopes: list[str]


class KeyIn(_Strict):
    name: str = Field(max_length=64)
    publicKeyPem: str = Field(max_length=16384)


class KeyCreated(BaseModel):
    keyid: str
    user: str
    name: str


class KeyOut(BaseModel):
    keyid: str
    name: str
    user: str
    publicKeyPem: str
    revoked: bool


class KeyList(BaseModel):
    keys: list[KeyOut]


class UploadIn(_Strict):
    name: str = Field(max_length=129)
    version: str = Field(max_length=64)
    size: int = Field(ge=0, le=1 << 62)


class UploadOut(BaseModel):
    uploadId: str
    location: str
    offset: int


class UploadOffset(BaseModel):
    offset: int


class UploadStatus(BaseModel):
    offset: int
    size: int


class Signer(BaseModel):
    keyid: str
    user: str | None
    registered: bool
    role: Literal["publisher", "registry"]


class Lod(BaseModel):
    asset: str
    lod: str
    bytes: int
    entries: list[str]


class VersionOut(BaseModel):
    name: str
    version: str
    sha256: str
    size: int
    uploadSha256: str
    publishedAt: str
    yanked: bool
    yankReason: str | None
    targetPath: str
    signers: list[Signer]
    metadata: dict[str, Any]
    lods: list[Lod]
    protected: list[str]


class PackageOut(BaseModel):
    name: str
    owner: str
    versions: list[VersionOut]


class SearchHit(BaseModel):
    name: str
    latest: str | None
    description: str | None


class SearchOut(BaseModel):
    results: list[SearchHit]


class YankIn(_Strict):
    reason: str = Field(max_length=1000)
