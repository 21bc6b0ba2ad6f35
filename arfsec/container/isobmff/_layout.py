"""The constants of arfsec's ISOBMFF layout (docs/format-decisions.md, "ISOBMFF container").

ARF's ISOBMFF clause has no public 4CCs (ARF-RESEARCH.md section 3.2), so every number arfsec
chose is here, to be corrected in one place once the DIS text is available.
"""

from __future__ import annotations

__all__ = ["BRAND", "COMPATIBLE", "CONTENT_TYPES", "DOCUMENT_ITEM", "HANDLER", "HANDLER_NAME",
           "ITEM_TYPE", "MAGIC_OFFSET", "RECORDING", "content_type"]

#: Major brand and first compatible brand: "ARF, version 1".
BRAND = "arf1"
#: `isom`: a plain ISOBMFF file, so general tools (ffprobe, MP4Box) read the box structure.
COMPATIBLE = ("arf1", "isom")
#: A compatible brand of a recording (decision I18): tracks whose samples arrived live, in movie
#: fragments after the items, with no item of their own until the file is converted.
RECORDING = "arfr"
#: Handler of the file-level `meta` box: "ARF document".
HANDLER = "arfd"
HANDLER_NAME = "ARF avatar"
#: Every item is a MIME item (14496-12 section 8.11.6): its name is the package entry name
#: (`data[].uri`), its content type says what the bytes are.
ITEM_TYPE = "mime"
#: The primary item (`pitm`): the ARF document, stored in `idat`.
DOCUMENT_ITEM = "arf.json"
#: Where `ftyp` begins: the magic is `....ftyp` at offset 0.
MAGIC_OFFSET = 4

CONTENT_TYPES = {
    ".json": "application/json",
    ".glb": "model/gltf-binary",
    ".gltf": "model/gltf+json",
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".ktx2": "image/ktx2",
    ".webp": "image/webp",
}


def content_type(name: str) -> str:
    dot = name.rfind(".")
    return CONTENT_TYPES.get(name[dot:].lower() if dot > name.rfind("/") else "", "application/octet-stream")
