"""VRM (1.0 `VRMC_vrm`, 0.x `VRM`) metadata, humanoid bones and expressions, read from glTF JSON.

VRM's `meta` is the permission vocabulary arfsec's policies speak (ECOSYSTEM.md section 1.1),
so it lands in `metadata.license` exactly: VRM 1.0 values are copied member by member, VRM 0.x
values are migrated the way UniVRM's reference migration does (`MigrationVrmMeta`): its rule
is "a migration may tighten a permission, never loosen one". So every 1.0 permission starts at
its most restrictive value, `allowedUserName`/`violentUssageName`/`sexualUssageName`/
`commercialUssageName` are translated (`Allow` commercial use becomes `personalProfit`, not
`corporation`), and the Creative Commons `licenseName` is kept as written but never read as
a permission (CC0 does not silently become "modification allowed").

A VRM file is outside input like any glTF: a value of the wrong type or outside its enum is
dropped with a warning (a missing permission means "denied"), never guessed.

Expressions (1.0 `expressions.preset/custom`, 0.x `blendShapeMaster.blendShapeGroups`) become
`Expression` objects whose morph-target binds name glTF meshes; the importer turns them into
blendshape names and `components.mappings` (a VRM-expression framework, and ARKit where the
names allow, see `ARKIT_FROM_VRM`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from arfsec.model import License

__all__ = [
    "ARKIT_FROM_VRM",
    "VRM0_PRESETS",
    "VRM1_PRESETS",
    "VRM_EXPRESSIONS_URN",
    "Expression",
    "MorphBind",
    "VrmInfo",
    "arkit_correspondences",
    "read_vrm",
    "vrm0_license",
    "vrm1_license",
]

Warn = Callable[[str], None]

#: Framework URN of VRM expressions as animation parameters (ours: no URN is registered).
VRM_EXPRESSIONS_URN = "urn:arfsec:framework:vrm:expressions:1.0"

#: VRM 1.0 preset expression names (VRMC_vrm-1.0/expressions.md).
VRM1_PRESETS: tuple[str, ...] = (
    "happy", "angry", "sad", "relaxed", "surprised", "aa", "ih", "ou", "ee", "oh",
    "blink", "blinkLeft", "blinkRight", "lookUp", "lookDown", "lookLeft", "lookRight", "neutral",
)

#: VRM 0.x `presetName` -> VRM 1.0 preset (UniVRM's MigrationVrmExpression).
VRM0_PRESETS: dict[str, str] = {
    "neutral": "neutral", "a": "aa", "i": "ih", "u": "ou", "e": "ee", "o": "oh",
    "blink": "blink", "blink_l": "blinkLeft", "blink_r": "blinkRight",
    "joy": "happy", "angry": "angry", "sorrow": "sad", "fun": "relaxed",
    "lookup": "lookUp", "lookdown": "lookDown", "lookleft": "lookLeft", "lookright": "lookRight",
}

#: (VRM expression, ARKit blendshape, factor): linear ARKit -> VRM correspondences. Only pairs
#: whose meaning is the same are listed; `ih`/`ee` (no ARKit counterpart), `relaxed`,
#: `surprised` and `neutral` drive nothing. A both-eyes expression is split in halves so that
#: ARKit's left + right at 1 give it 1. `blink` is used only when the model lacks the sided
#: blinks, the gaze expressions likewise per eye (see `arkit_correspondences`).
ARKIT_FROM_VRM: tuple[tuple[str, str, float], ...] = (
    ("blinkLeft", "eyeBlinkLeft", 1.0),
    ("blinkRight", "eyeBlinkRight", 1.0),
    ("blink", "eyeBlinkLeft", 0.5),
    ("blink", "eyeBlinkRight", 0.5),
    ("aa", "jawOpen", 1.0),
    ("ou", "mouthPucker", 1.0),
    ("oh", "mouthFunnel", 1.0),
    ("happy", "mouthSmileLeft", 0.5),
    ("happy", "mouthSmileRight", 0.5),
    ("sad", "mouthFrownLeft", 0.5),
    ("sad", "mouthFrownRight", 0.5),
    ("angry", "browDownLeft", 0.5),
    ("angry", "browDownRight", 0.5),
    ("lookUp", "eyeLookUpLeft", 0.5),
    ("lookUp", "eyeLookUpRight", 0.5),
    ("lookDown", "eyeLookDownLeft", 0.5),
    ("lookDown", "eyeLookDownRight", 0.5),
    # VRM's lookLeft turns both eyes to the avatar's left: outward for the left eye.
    ("lookLeft", "eyeLookOutLeft", 0.5),
    ("lookLeft", "eyeLookInRight", 0.5),
    ("lookRight", "eyeLookInLeft", 0.5),
    ("lookRight", "eyeLookOutRight", 0.5),
)

_AVATAR_PERMISSION = ("onlyAuthor", "onlySeparatelyLicensedPerson", "everyone")
_COMMERCIAL = ("personalNonProfit", "personalProfit", "corporation")
_CREDIT = ("required", "unnecessary")
_MODIFICATION = ("prohibited", "allowModification", "allowModificationRedistribution")
_BOOLS = ("allowExcessivelyViolentUsage", "allowExcessivelySexualUsage",
          "allowPoliticalOrReligiousUsage", "allowAntisocialOrHateUsage", "allowRedistribution")
_ENUMS: dict[str, tuple[str, ...]] = {
    "avatarPermission": _AVATAR_PERMISSION, "commercialUsage": _COMMERCIAL,
    "creditNotation": _CREDIT, "modification": _MODIFICATION,
}
# VRM 0.x thumb bones were renamed in 1.0 (a thumb has a metacarpal, not an intermediate).
_VRM0_BONES = {
    "leftThumbProximal": "leftThumbMetacarpal", "leftThumbIntermediate": "leftThumbProximal",
    "rightThumbProximal": "rightThumbMetacarpal", "rightThumbIntermediate": "rightThumbProximal",
}


@dataclass(frozen=True, slots=True)
class MorphBind:
    """One morph target an expression drives: glTF mesh, target index, weight in [0, 1].

    VRM 1.0 binds by node (`node` is kept), 0.x by mesh.
    """

    mesh: int
    index: int
    weight: float
    node: int | None = None


@dataclass(frozen=True, slots=True)
class Expression:
    name: str
    preset: bool
    binds: tuple[MorphBind, ...]
    is_binary: bool = False
    #: materialColorBinds + textureTransformBinds (1.0) or materialValues (0.x): not converted.
    other_binds: int = 0


@dataclass
class VrmInfo:
    """What the importer takes from a VRM extension."""

    version: str  # "1.0" (VRMC_vrm specVersion) or "0.x"
    name: str | None
    license: License
    #: Descriptive meta for `metadata` (authors, version, copyrightInformation, ...).
    metadata: dict[str, Any] = field(default_factory=dict)
    expressions: list[Expression] = field(default_factory=list)
    #: VRM 1.0 humanoid bone name -> glTF node index.
    humanoid: dict[str, int] = field(default_factory=dict)


# --- helpers ------------------------------------------------------------------------------------


class _Reader:
    """Typed access to untrusted JSON that warns and drops instead of raising."""

    def __init__(self, where: str, warn: Warn) -> None:
        self.where = where
        self.warn = warn

    def obj(self, value: Any, path: str) -> dict[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, dict):
            self.warn(f"{self.where}.{path} is not an object; ignored")
            return {}
        return value

    def arr(self, value: Any, path: str) -> list[Any]:
        if value is None:
            return []
        if not isinstance(value, list):
            self.warn(f"{self.where}.{path} is not an array; ignored")
            return []
        return value

    def text(self, parent: Mapping[str, Any], key: str, path: str) -> str | None:
        v = parent.get(key)
        if v is None:
            return None
        if not isinstance(v, str):
            self.warn(f"{self.where}.{path}.{key} is not a string; ignored")
            return None
        return v

    def index(self, value: Any, size: int, path: str) -> int | None:
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < size:
            self.warn(f"{self.where}.{path} = {value!r} is not an index below {size}; ignored")
            return None
        return value

    def number(self, value: Any, path: str) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.warn(f"{self.where}.{path} = {value!r} is not a number; ignored")
            return None
        return float(value)


def _strings(r: _Reader, value: Any, path: str) -> list[str]:
    out = []
    for i, v in enumerate(r.arr(value, path)):
        if isinstance(v, str):
            out.append(v)
        else:
            r.warn(f"{r.where}.{path}[{i}] is not a string; ignored")
    return out


# --- licences -----------------------------------------------------------------------------------


def vrm1_license(meta: Mapping[str, Any], warn: Warn, where: str = "VRMC_vrm.meta") -> License:
    """VRM 1.0 permissions, copied as written. Absent members stay absent (= most restrictive)."""
    r = _Reader(where, warn)
    fields: dict[str, Any] = {}
    for key in ("licenseUrl", "otherLicenseUrl", "thirdPartyLicenses"):
        v = r.text(meta, key, "")
        if v is not None:
            fields[key] = v
    for key, allowed in _ENUMS.items():
        v = meta.get(key)
        if v is None:
            continue
        if v in allowed:
            fields[key] = v
        else:
            warn(f"{where}.{key} = {v!r} is not one of {', '.join(allowed)}; dropped (treated as the "
                 "most restrictive value)")
    for key in _BOOLS:
        v = meta.get(key)
        if v is None:
            continue
        if isinstance(v, bool):
            fields[key] = v
        else:
            warn(f"{where}.{key} = {v!r} is not a boolean; dropped (treated as false)")
    if fields.get("licenseUrl") not in (None, "https://vrm.dev/licenses/1.0/"):
        warn(f"{where}.licenseUrl is {fields['licenseUrl']!r}, not the VRM Public License 1.0 URL")
    return License.model_validate(fields)


def vrm0_license(meta: Mapping[str, Any], warn: Warn, where: str = "VRM.meta") -> License:
    """VRM 0.x permissions migrated to the 1.0 vocabulary (UniVRM's MigrationVrmMeta).

    Every permission starts most restrictive; the 0.x answers can only grant what they say.
    `licenseName` and `otherPermissionUrl` are kept verbatim as extra members, uninterpreted.
    """
    fields: dict[str, Any] = {
        "avatarPermission": "onlyAuthor", "commercialUsage": "personalNonProfit",
        "creditNotation": "required", "modification": "prohibited",
        "allowRedistribution": False, "allowExcessivelyViolentUsage": False,
        "allowExcessivelySexualUsage": False, "allowPoliticalOrReligiousUsage": False,
        "allowAntisocialOrHateUsage": False,
    }
    users = {"OnlyAuthor": "onlyAuthor", "ExplicitlyLicensedPerson": "onlySeparatelyLicensedPerson",
             "Everyone": "everyone"}
    allow = {"Allow": True, "Disallow": False}

    def pick(key: str, table: Mapping[str, Any]) -> Any:
        v = meta.get(key)
        if v is None:
            return None
        if v not in table:
            warn(f"{where}.{key} = {v!r} is not one of {', '.join(table)}; kept most restrictive")
            return None
        return table[v]

    if (v := pick("allowedUserName", users)) is not None:
        fields["avatarPermission"] = v
    if (v := pick("violentUssageName", allow)) is not None:
        fields["allowExcessivelyViolentUsage"] = v
    if (v := pick("sexualUssageName", allow)) is not None:
        fields["allowExcessivelySexualUsage"] = v
    if (v := pick("commercialUssageName", allow)) is not None:
        fields["commercialUsage"] = "personalProfit" if v else "personalNonProfit"
    r = _Reader(where, warn)
    other = r.text(meta, "otherLicenseUrl", "") or None
    permission_url = r.text(meta, "otherPermissionUrl", "") or None
    if other or permission_url:
        fields["otherLicenseUrl"] = other or permission_url
    if permission_url:
        fields["otherPermissionUrl"] = permission_url
    name = r.text(meta, "licenseName", "")
    if name:
        fields["licenseName"] = name
    return License.model_validate(fields)


# --- expressions --------------------------------------------------------------------------------


def _vrm1_expressions(r: _Reader, ext: Mapping[str, Any], doc: Mapping[str, Any]) -> list[Expression]:
    nodes = doc.get("nodes") or []
    meshes = doc.get("meshes") or []
    out: list[Expression] = []
    groups = r.obj(ext.get("expressions"), "expressions")
    for kind in ("preset", "custom"):
        for name, expr in r.obj(groups.get(kind), f"expressions.{kind}").items():
            path = f"expressions.{kind}.{name}"
            if kind == "preset" and name not in VRM1_PRESETS:
                r.warn(f"{r.where}.{path}: {name!r} is not a VRM 1.0 preset; read as custom")
            e = r.obj(expr, path)
            binds = []
            for i, b in enumerate(r.arr(e.get("morphTargetBinds"), f"{path}.morphTargetBinds")):
                bpath = f"{path}.morphTargetBinds[{i}]"
                b = r.obj(b, bpath)
                node = r.index(b.get("node"), len(nodes), f"{bpath}.node")
                if node is None:
                    continue
                mesh = nodes[node].get("mesh") if isinstance(nodes[node], dict) else None
                if not isinstance(mesh, int) or not 0 <= mesh < len(meshes):
                    r.warn(f"{r.where}.{bpath}: node {node} has no mesh; ignored")
                    continue
                index, weight = b.get("index"), r.number(b.get("weight"), f"{bpath}.weight")
                if isinstance(index, bool) or not isinstance(index, int) or index < 0 or weight is None:
                    r.warn(f"{r.where}.{bpath} needs an index and a weight; ignored")
                    continue
                binds.append(MorphBind(mesh, index, min(max(weight, 0.0), 1.0), node))
            other = sum(len(e[k]) for k in ("materialColorBinds", "textureTransformBinds")
                        if isinstance(e.get(k), list))
            out.append(Expression(str(name), kind == "preset" and name in VRM1_PRESETS, tuple(binds),
                                  e.get("isBinary") is True, other))
    return out


def _vrm0_expressions(r: _Reader, ext: Mapping[str, Any], doc: Mapping[str, Any]) -> list[Expression]:
    meshes = doc.get("meshes") or []
    master = r.obj(ext.get("blendShapeMaster"), "blendShapeMaster")
    out: list[Expression] = []
    for g, group in enumerate(r.arr(master.get("blendShapeGroups"), "blendShapeMaster.blendShapeGroups")):
        path = f"blendShapeMaster.blendShapeGroups[{g}]"
        group = r.obj(group, path)
        preset = group.get("presetName")
        name = r.text(group, "name", path) or f"group{g}"
        mapped = VRM0_PRESETS.get(preset) if isinstance(preset, str) else None
        binds = []
        for i, b in enumerate(r.arr(group.get("binds"), f"{path}.binds")):
            bpath = f"{path}.binds[{i}]"
            b = r.obj(b, bpath)
            mesh = r.index(b.get("mesh"), len(meshes), f"{bpath}.mesh")
            index, weight = b.get("index"), r.number(b.get("weight"), f"{bpath}.weight")
            if mesh is None or isinstance(index, bool) or not isinstance(index, int) or index < 0 or weight is None:
                continue
            # 0.x weights are percentages.
            binds.append(MorphBind(mesh, index, min(max(weight / 100.0, 0.0), 1.0)))
        other = len(group["materialValues"]) if isinstance(group.get("materialValues"), list) else 0
        out.append(Expression(mapped or name, mapped is not None, tuple(binds), group.get("isBinary") is True,
                              other))
    return out


def _unique(r: _Reader, expressions: list[Expression]) -> list[Expression]:
    seen: set[str] = set()
    out = []
    for e in expressions:
        if e.name in seen:
            r.warn(f"{r.where}: expression {e.name!r} is defined twice; the first is kept")
            continue
        seen.add(e.name)
        out.append(e)
    return out


# --- humanoid -----------------------------------------------------------------------------------


def _humanoid(r: _Reader, ext: Mapping[str, Any], n_nodes: int, vrm0: bool) -> dict[str, int]:
    hum = r.obj(ext.get("humanoid"), "humanoid")
    out: dict[str, int] = {}
    if vrm0:
        for i, b in enumerate(r.arr(hum.get("humanBones"), "humanoid.humanBones")):
            b = r.obj(b, f"humanoid.humanBones[{i}]")
            bone = b.get("bone")
            node = r.index(b.get("node"), n_nodes, f"humanoid.humanBones[{i}].node")
            if isinstance(bone, str) and node is not None:
                out.setdefault(_VRM0_BONES.get(bone, bone), node)
    else:
        for bone, b in r.obj(hum.get("humanBones"), "humanoid.humanBones").items():
            node = r.index(r.obj(b, f"humanoid.humanBones.{bone}").get("node"), n_nodes,
                           f"humanoid.humanBones.{bone}.node")
            if node is not None:
                out[str(bone)] = node
    return out


# --- entry point --------------------------------------------------------------------------------


def read_vrm(doc: Mapping[str, Any], warn: Warn) -> VrmInfo | None:
    """The VRM content of a glTF document, or None when it has no VRM extension.

    `VRMC_vrm` (1.0) wins when a file carries both (a 0.x file migrated in place).
    """
    exts = doc.get("extensions")
    if not isinstance(exts, dict):
        return None
    n_nodes = len(doc.get("nodes") or [])
    if isinstance(exts.get("VRMC_vrm"), dict):
        ext = exts["VRMC_vrm"]
        r = _Reader("extensions.VRMC_vrm", warn)
        spec = r.text(ext, "specVersion", "") or "1.0"
        meta = r.obj(ext.get("meta"), "meta")
        md: dict[str, Any] = {}
        authors = _strings(r, meta.get("authors"), "meta.authors")
        if authors:
            md["authors"] = authors
        for key in ("version", "copyrightInformation", "contactInformation"):
            v = r.text(meta, key, "meta")
            if v:
                md[key] = v
        refs = _strings(r, meta.get("references"), "meta.references")
        if refs:
            md["references"] = refs
        return VrmInfo(spec, r.text(meta, "name", "meta"), vrm1_license(meta, warn), md,
                       _unique(r, _vrm1_expressions(r, ext, doc)), _humanoid(r, ext, n_nodes, False))
    if isinstance(exts.get("VRM"), dict):
        ext = exts["VRM"]
        r = _Reader("extensions.VRM", warn)
        meta = r.obj(ext.get("meta"), "meta")
        md = {}
        author = r.text(meta, "author", "meta")
        if author:
            md["authors"] = [author]
        for src, dst in (("version", "version"), ("contactInformation", "contactInformation")):
            v = r.text(meta, src, "meta")
            if v:
                md[dst] = v
        ref = r.text(meta, "reference", "meta")
        if ref:
            md["references"] = [ref]
        return VrmInfo("0.x", r.text(meta, "title", "meta"), vrm0_license(meta, warn), md,
                       _unique(r, _vrm0_expressions(r, ext, doc)), _humanoid(r, ext, n_nodes, True))
    return None


def arkit_correspondences(expression_names: set[str]) -> list[tuple[str, str, float]]:
    """The `ARKIT_FROM_VRM` rows that apply to a model with these expressions.

    The both-eyes `blink` stands in for a sided blink only when that side is missing, so a model
    with `blink`, `blinkLeft` and `blinkRight` is not driven twice.
    """
    out = []
    for expr, arkit, factor in ARKIT_FROM_VRM:
        if expr not in expression_names:
            continue
        if expr == "blink" and (("blinkLeft" if arkit.endswith("Left") else "blinkRight") in expression_names):
            continue
        out.append((expr, arkit, factor))
    return out
