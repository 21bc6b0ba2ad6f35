"""Copy glTF materials with their textures, samplers and images from one document into another.

Both directions need it: the importer gives each mesh GLB only the materials its primitives use,
the exporter merges the materials of every mesh GLB into one file. Indices are renumbered on the
way: a material names textures through `textureInfo` objects (every property named `*Texture`,
core and extensions alike, e.g. `baseColorTexture`, MToon's `shadeMultiplyTexture`), a texture
names an image and a sampler.

Image bytes must be inside the source (bufferView or `data:` URI) or resolvable by the caller;
an image that is not (external, missing, or neither PNG nor JPEG) is dropped with a warning, and
so is every texture reference to it, so the output never references what it does not hold.
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Callable
from typing import Any

from arfsec.codec.glb_writer import ImageData
from arfsec.codec.gltf import GltfAsset, GltfImage

__all__ = ["MaterialCopier", "sniff_image"]

Warn = Callable[[str], None]
Resolve = Callable[[str], bytes | None]


def sniff_image(data: bytes) -> str | None:
    """The glTF core image type of `data` by its signature (the declared type may lie)."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "image/png"
    if data.startswith(b"\xff\xd8\xff"):
        return "image/jpeg"
    return None


def _extensions_in(value: Any, out: set[str]) -> None:
    if isinstance(value, dict):
        ext = value.get("extensions")
        if isinstance(ext, dict):
            out.update(str(k) for k in ext)
        for v in value.values():
            _extensions_in(v, out)
    elif isinstance(value, list):
        for v in value:
            _extensions_in(v, out)


class MaterialCopier:
    """Accumulates materials (and what they reference) copied from one or more sources.

    `add(asset, material)` returns the material's index in the output, copying each texture,
    sampler and image once per source. The lists are then handed to `write_glb`.
    """

    def __init__(self, warn: Warn) -> None:
        self.warn = warn
        self.materials: list[dict[str, Any]] = []
        self.textures: list[dict[str, Any]] = []
        self.samplers: list[dict[str, Any]] = []
        self.images: list[ImageData] = []
        self.extensions: set[str] = set()
        self._done: dict[tuple[int, str, int], int] = {}
        # Keyed by id(asset): the assets are kept alive so an id is never reused.
        self._images: dict[int, tuple[GltfAsset, list[GltfImage]]] = {}
        self._by_bytes: dict[bytes, int] = {}

    def _image(self, asset: GltfAsset, index: int, resolve: Resolve | None) -> int | None:
        key = (id(asset), "image", index)
        if key in self._done:
            return self._done[key]
        if id(asset) not in self._images:
            self._images[id(asset)] = (asset, asset.images())
        img = self._images[id(asset)][1][index]
        data = img.data
        if data is None and img.uri is not None and resolve is not None:
            data = resolve(img.uri)
        if data is None:
            self.warn(f"images[{index}] ({img.uri or img.name}) is not inside the file; dropped")
            return None
        mime = sniff_image(data)
        if mime is None:
            self.warn(f"images[{index}] is neither PNG nor JPEG; dropped")
            return None
        if img.mime_type is not None and img.mime_type != mime:
            self.warn(f"images[{index}] declares {img.mime_type} but holds {mime}; written as {mime}")
        digest = hashlib.sha256(data).digest()
        if digest not in self._by_bytes:  # one copy of an image shared by several sources
            self.images.append(ImageData(data=data, mime_type=mime, name=img.name))
            self._by_bytes[digest] = len(self.images) - 1
        self._done[key] = self._by_bytes[digest]
        return self._done[key]

    def _sampler(self, asset: GltfAsset, index: int) -> int:
        key = (id(asset), "sampler", index)
        if key not in self._done:
            src = asset.json["samplers"][index]
            keep = {k: src[k] for k in ("magFilter", "minFilter", "wrapS", "wrapT", "name") if k in src}
            if keep in self.samplers:
                self._done[key] = self.samplers.index(keep)
            else:
                self.samplers.append(keep)
                self._done[key] = len(self.samplers) - 1
        return self._done[key]

    def _texture(self, asset: GltfAsset, index: int, resolve: Resolve | None) -> int | None:
        key = (id(asset), "texture", index)
        if key in self._done:
            return self._done[key]
        textures = asset.json.get("textures") or []
        if not 0 <= index < len(textures):
            self.warn(f"a material names texture {index}, which does not exist; reference dropped")
            return None
        tex = textures[index]
        if "source" not in tex:
            self.warn(f"textures[{index}] has no core image source (an extension image?); dropped")
            return None
        image = self._image(asset, tex["source"], resolve)
        if image is None:
            return None
        out: dict[str, Any] = {"source": image}
        if "sampler" in tex:
            out["sampler"] = self._sampler(asset, tex["sampler"])
        if isinstance(tex.get("name"), str):
            out["name"] = tex["name"]
        if out in self.textures:
            self._done[key] = self.textures.index(out)
        else:
            self.textures.append(out)
            self._done[key] = len(self.textures) - 1
        return self._done[key]

    def _remap(self, asset: GltfAsset, value: Any, resolve: Resolve | None) -> Any:
        """A copy of a material subtree with every textureInfo renumbered (or removed)."""
        if isinstance(value, list):
            return [self._remap(asset, v, resolve) for v in value]
        if not isinstance(value, dict):
            return value
        out: dict[str, Any] = {}
        for k, v in value.items():
            if k.endswith("Texture") and isinstance(v, dict) and "index" in v:
                idx = v.get("index")
                new = (self._texture(asset, idx, resolve)
                       if isinstance(idx, int) and not isinstance(idx, bool) else None)
                if new is None:
                    continue
                info = self._remap(asset, {kk: vv for kk, vv in v.items() if kk != "index"}, resolve)
                out[k] = {"index": new, **info}
            else:
                out[k] = self._remap(asset, v, resolve)
        return out

    def add(self, asset: GltfAsset, material: int, resolve: Resolve | None = None) -> int:
        key = (id(asset), "material", material)
        if key not in self._done:
            src = copy.deepcopy(asset.json["materials"][material])
            mat = self._remap(asset, src, resolve)
            _extensions_in(mat, self.extensions)
            self.materials.append(mat)
            self._done[key] = len(self.materials) - 1
        return self._done[key]
