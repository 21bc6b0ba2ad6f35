"""Pydantic models of the ARF document (`arf.json`), ARF.md section 2.

This module is the one place that spells the document's key names, so a correction once
the DIS text is public is a change here. The models check *shape* only (types, lengths,
required members); rules that need the whole document (references, hierarchy, ids) live
in `arfsec.model.checks`.

Unknown members and collections are kept (`extra="allow"`) and serialised back, so a
document from a newer producer round-trips unchanged. Types are strict: `"1"` is not an
id and `true` is not a number; coercion would make round trips lossy and signatures
ambiguous. Where known producers write a different shape (ARF-RESEARCH.md section 7),
the field admits both shapes and the checks report the deviation.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "DOCUMENT_ENTRY",
    "Asset",
    "AuthenticationFeatures",
    "BlendshapeSet",
    "Components",
    "DataItem",
    "DataType",
    "Document",
    "FeatureEnvelope",
    "LandmarkSet",
    "License",
    "Lod",
    "Mapping",
    "MappingEntry",
    "Mesh",
    "Metadata",
    "Node",
    "Preamble",
    "ProtectionConfiguration",
    "ShapeRef",
    "Skeleton",
    "Skin",
    "Structure",
    "SupportedAnimations",
    "TextureSet",
    "TextureTarget",
    "WrappedKey",
]

#: Name of the document entry in a zip container (every known producer uses it).
DOCUMENT_ENTRY = "arf.json"

Id = int
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Quat = Annotated[list[float], Field(min_length=4, max_length=4)]
Mat4 = Annotated[list[float], Field(min_length=16, max_length=16)]


class DataType:
    """MIME types of data items (ARF.md section 2)."""

    GLB = "model/gltf-binary"
    DENSE = "application/mpeg.arf.dense"
    SPARSE = "application/mpeg.arf.sparse"  # libarf's weight tensor (ARF.md section 9)
    PNG = "image/png"
    JPEG = "image/jpeg"
    AAU = "application/mpeg.arf.aau"
    CANONICAL = frozenset({GLB, DENSE, PNG, JPEG, AAU})


class ArfModel(BaseModel):
    model_config = ConfigDict(strict=True, extra="allow", populate_by_name=True)

    def unknown_members(self) -> dict[str, Any]:
        """Members this model does not define; kept for round trips."""
        return dict(self.__pydantic_extra__ or {})


# --- preamble -----------------------------------------------------------------------------


class FeatureEnvelope(ArfModel):
    """One HPKE-sealed feature vector (ARF.md section 2, arfsec definition)."""

    alg: str
    enc: str
    ct: str
    info: str
    dtype: str
    shape: list[int]


class AuthenticationFeatures(ArfModel):
    publicKeyUri: str
    faceFeatures: FeatureEnvelope | None = None
    voiceFeatures: FeatureEnvelope | None = None


class SupportedAnimations(ArfModel):
    faceAnimations: list[str] | None = None
    bodyAnimations: list[str] | None = None
    handAnimations: list[str] | None = None
    landmarkAnimations: list[str] | None = None
    textureAnimations: list[str] | None = None


class Preamble(ArfModel):
    signature: str
    version: str
    supportedAnimations: SupportedAnimations | None = None
    authenticationFeatures: AuthenticationFeatures | None = None
    proprietaryAnimations: list[Any] | dict[str, Any] | None = None


# --- metadata -----------------------------------------------------------------------------


class License(ArfModel):
    """Licence and permissions in the VRM 1.0 `meta` vocabulary (ECOSYSTEM.md section 1.1).

    Missing members mean the most restrictive value; that is the policy engine's rule,
    not a default filled in here, so a round trip does not invent permissions.
    """

    licenseUrl: str | None = None
    avatarPermission: Literal["onlyAuthor", "onlySeparatelyLicensedPerson", "everyone"] | None = None
    commercialUsage: Literal["personalNonProfit", "personalProfit", "corporation"] | None = None
    allowExcessivelyViolentUsage: bool | None = None
    allowExcessivelySexualUsage: bool | None = None
    allowPoliticalOrReligiousUsage: bool | None = None
    allowAntisocialOrHateUsage: bool | None = None
    creditNotation: Literal["required", "unnecessary"] | None = None
    allowRedistribution: bool | None = None
    modification: Literal["prohibited", "allowModification", "allowModificationRedistribution"] | None = None
    otherLicenseUrl: str | None = None


class Metadata(ArfModel):
    name: str
    # A UUID string is canonical; some producers write integers (reported by the checks).
    id: str | int
    age: int | float
    gender: str
    license: License | None = None


# --- structure ----------------------------------------------------------------------------


class Lod(ArfModel):
    name: str
    meshes: list[Id] = Field(default_factory=list)
    skins: list[Id] = Field(default_factory=list)
    skeletons: list[Id] = Field(default_factory=list)
    blendshapeSets: list[Id] = Field(default_factory=list)
    landmarkSets: list[Id] = Field(default_factory=list)
    textureSets: list[Id] = Field(default_factory=list)


class Asset(ArfModel):
    id: Id
    name: str
    isMain: bool | None = None
    lods: list[Lod]


class WrappedKey(ArfModel):
    recipient: str
    enc: str
    ct: str


class ProtectionConfiguration(ArfModel):
    """How protected data items are encrypted (ARF.md section 5, arfsec definition)."""

    id: Id
    scheme: str
    kid: str
    keyUri: str | None = None
    wrappedKeys: list[WrappedKey] | None = None


class Structure(ArfModel):
    assets: list[Asset]
    protectionConfigurations: list[ProtectionConfiguration] | None = None


# --- components ---------------------------------------------------------------------------


class Node(ArfModel):
    id: Id
    name: str
    mapping: str | None = None
    parent: Id | None = None
    children: list[Id] | None = None
    translation: Vec3 | None = None
    rotation: Quat | None = None  # [x, y, z, w]
    scale: Vec3 | None = None
    transform: Mat4 | None = None  # row-major, translation at 3, 7, 11


class Skeleton(ArfModel):
    id: Id
    name: str
    root: Id | None = None
    joints: list[Id]
    inverseBindMatrix: Id | None = None
    animationInfo: list[Any] | None = None


class Skin(ArfModel):
    id: Id
    name: str
    skeleton: Id
    mesh: Id
    # Canonical: one dense [V, J] tensor. blender2arf writes [joints_id, weights_id].
    weights: Id | list[Id]
    mapping: str | list[Any] | None = None
    blendshapeSet: Id | None = None
    landmarkSet: Id | None = None
    textureSet: Id | None = None


class Mesh(ArfModel):
    id: Id
    name: str
    path: str | None = None
    data: list[Id]


class ShapeRef(ArfModel):
    """IDCC's newest object form of a blendshape entry; canonical form is a bare data id."""

    id: Id | None = None
    name: str | None = None
    shape: Id


class BlendshapeSet(ArfModel):
    id: Id
    name: str
    baseMesh: Id
    shapes: list[Id | ShapeRef]


class LandmarkSet(ArfModel):
    """Landmarks on a mesh: vertex indices, or faces with barycentric weights.

    `vertices` names a 1-D uint32 tensor of vertex indices (libarf's reading of the CD).
    arfsec adds `faces` (uint32 [L] triangle indices) with `barycentrics` (float32 [L, 3]),
    and `names` for readable landmark labels (docs/format-decisions.md).
    """

    id: Id
    name: str
    baseMesh: Id
    vertices: Id | None = None
    faces: Id | None = None
    barycentrics: Id | None = None
    names: list[str] | None = None
    animationInfo: list[Any] | None = None


class TextureTarget(ArfModel):
    id: Id
    name: str
    texture: Id
    texturePath: str | None = None


class TextureSet(ArfModel):
    id: Id
    name: str
    animationInfo: list[Any] | None = None
    material: Id | None = None
    materialPath: str | None = None
    targets: list[TextureTarget]


class MappingEntry(ArfModel):
    """One framework parameter mapped onto one ARF blendshape or joint."""

    id: Id | None = None
    name: str | None = None
    source: str  # ARF-side name (blendshape data item name, joint node name)
    target: str  # framework parameter name
    mappingType: str  # "blendshape" | "bone"
    weight: float | None = None  # linear association factor, 1.0 when absent


class Mapping(ArfModel):
    """An animation link: how one framework URN drives this avatar (B2A's shape)."""

    id: Id
    name: str
    animationStandard: str
    version: str | None = None
    mappings: list[MappingEntry]


class Components(ArfModel):
    nodes: list[Node] | None = None
    skeletons: list[Skeleton] | None = None
    skins: list[Skin] | None = None
    meshes: list[Mesh] | None = None
    blendshapeSets: list[BlendshapeSet] | None = None
    landmarkSets: list[LandmarkSet] | None = None
    textureSets: list[TextureSet] | None = None
    mappings: list[Mapping] | None = None
    # blender2arf's name for `mappings` (read, reported, never written by us).
    animationLinks: list[Mapping] | None = None


# --- data ---------------------------------------------------------------------------------


class DataItem(ArfModel):
    id: Id
    name: str | None = None
    type: str
    uri: str
    byteLength: int | None = None
    offset: int | None = None
    compression: str | None = None
    protection: Id | None = None


class Document(ArfModel):
    """The whole ARF document. `Document.model_validate(obj)` checks shape only."""

    preamble: Preamble
    metadata: Metadata
    structure: Structure
    components: Components
    data: list[DataItem]

    def to_json_obj(self) -> dict[str, Any]:
        """The JSON object, with exactly the members that were read or set."""
        return self.model_dump(mode="json", exclude_unset=True, by_alias=True)
