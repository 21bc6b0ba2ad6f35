"""ISOBMFF (ISO/IEC 14496-12) form of an ARF package: boxes, items, reader, writer, conversion.

`boxes` parses and writes box headers with the hardening the zip reader has (depth, sizes,
counts); the item layer (`reader`, `writer`) maps package entries to HEIF-style items of a
file-level `meta` box (docs/format-decisions.md, "ISOBMFF container").
"""

from arfsec.container.isobmff.boxes import Box, box, box_header, full_box

__all__ = ["Box", "box", "box_header", "full_box"]
