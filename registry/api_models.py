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


class KeyReleaseInfo(BaseModel):
    keyid: str
    publicKeyPem: str
    endpoint: str
    signature: str


class RegistryInfo(BaseModel):
    name: str
    apiVersion: int
    tuf: TufUrls
    countersignKey: CountersignKey
    keyRelease: KeyReleaseInfo | None = None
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


Visibility = Literal["public", "private", "gated"]


class PackageOut(BaseModel):
    name: str
    owner: str
    visibility: Visibility = "public"
    versions: list[VersionOut]


class SearchHit(BaseModel):
    name: str
    latest: str | None
    description: str | None
    visibility: Visibility = "public"


class SearchOut(BaseModel):
    results: list[SearchHit]


class YankIn(_Strict):
    reason: str = Field(max_length=1000)


# --- accounts, tokens, access, licences, audit (issue 14) ------------------------------------


class UserIn(_Strict):
    name: str = Field(max_length=64)
    verifiedAge: int | None = Field(default=None, ge=0, le=150)
    admin: bool = False


class SignupIn(_Strict):
    name: str = Field(max_length=64)


class UserPatch(_Strict):
    verifiedAge: int | None = Field(default=None, ge=0, le=150)


class TokenInfo(BaseModel):
    id: int
    name: str | None
    scopes: list[str]
    createdAt: str
    expiresAt: str | None
    revoked: bool
    current: bool = False


class UserCreated(BaseModel):
    user: str
    admin: bool
    verifiedAge: int | None
    token: str
    tokenInfo: TokenInfo


class UserOut(BaseModel):
    user: str
    admin: bool
    verifiedAge: int | None
    createdAt: str | None = None


class UserList(BaseModel):
    users: list[UserOut]


class TokenIn(_Strict):
    scopes: list[str] = Field(max_length=8)
    name: str | None = Field(default=None, max_length=64)
    expiresInDays: int | None = Field(default=None, ge=1, le=366)


class TokenCreated(TokenInfo):
    token: str


class TokenList(BaseModel):
    tokens: list[TokenInfo]


class AccessRequestOut(BaseModel):
    user: str
    status: Literal["pending", "approved", "rejected"]
    message: str | None
    createdAt: str
    decidedAt: str | None
    decidedBy: str | None


class AccessOut(BaseModel):
    name: str
    visibility: Visibility
    maintainers: list[str]
    allow: list[str]
    requests: list[AccessRequestOut]


class AccessRequestIn(_Strict):
    message: str | None = Field(default=None, max_length=1000)


class VisibilityIn(_Strict):
    visibility: Visibility


class MemberIn(_Strict):
    user: str = Field(max_length=64)
    role: Literal["maintainer", "allow"] = "allow"


class LicenceIn(_Strict):
    days: int = Field(default=30, ge=1, le=365)


class LicenceOut(BaseModel):
    id: str
    name: str
    version: str
    user: str
    issuedAt: str
    expiresAt: str
    revoked: bool
    live: bool


class LicenceList(BaseModel):
    licences: list[LicenceOut]


class LicenceRevoked(BaseModel):
    id: str
    revoked: bool
    name: str
    version: str


class AuditLine(BaseModel):
    seq: int
    at: str
    actor: str | None
    action: str
    package: str | None
    version: str | None
    digest: str | None
    address: str | None
    detail: dict[str, Any]
    hash: str


class AuditOut(BaseModel):
    lines: list[AuditLine]


class KeyReleaseIn(_Strict):
    name: str = Field(max_length=129)
    version: str = Field(max_length=64)
    kids: list[str] = Field(max_length=64)
    recipient: str = Field(max_length=64)


class ReleasedKey(BaseModel):
    kid: str
    wrapped: dict[str, str]


class RefusedKey(BaseModel):
    kid: str
    rule: str
    reason: str


class KeyReleaseOut(BaseModel):
    name: str
    version: str
    licence: str | None
    expiresAt: str | None
    recipient: str
    avatarId: str
    keys: list[ReleasedKey]
    refused: list[RefusedKey]
