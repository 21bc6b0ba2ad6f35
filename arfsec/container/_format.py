"""Zip record layouts (PKWARE APPNOTE 6.3.x), shared by the reader and the writer.

Kept in one place so the reader and the writer cannot drift apart: every structure both of them
touch is defined here once, as a `struct.Struct`, with its signature.
"""

from __future__ import annotations

import struct

__all__ = [
    "CENTRAL",
    "DD32",
    "DD64",
    "DEFLATED",
    "EOCD",
    "EOCD64",
    "EXTRA_UNICODE_PATH",
    "EXTRA_ZIP64",
    "FLAG_DATA_DESCRIPTOR",
    "FLAG_ENCRYPTED",
    "FLAG_MASKED_HEADERS",
    "FLAG_PATCHED",
    "FLAG_STRONG_ENCRYPTION",
    "FLAG_UTF8",
    "LOCAL",
    "LOCATOR",
    "SIG_CENTRAL",
    "SIG_DATA_DESCRIPTOR",
    "SIG_EOCD",
    "SIG_EOCD64",
    "SIG_LOCAL",
    "SIG_LOCATOR",
    "STORED",
    "SYSTEM_DARWIN",
    "SYSTEM_UNIX",
    "U16_MAX",
    "U32_MAX",
    "parse_extra",
]

# Local file header: signature, version needed, flags, method, mod time, mod date, crc-32,
# compressed size, uncompressed size, name length, extra length (30 bytes).
LOCAL = struct.Struct("<IHHHHHIIIHH")
# Central directory file header: signature, version made by, version needed, flags, method,
# mod time, mod date, crc-32, compressed size, uncompressed size, name length, extra length,
# comment length, disk number start, internal attributes, external attributes, local header
# offset (46 bytes).
CENTRAL = struct.Struct("<IHHHHHHIIIHHHHHII")
# End of central directory: signature, this disk, disk with CD, entries on this disk, entries
# total, CD size, CD offset, comment length (22 bytes).
EOCD = struct.Struct("<IHHHHIIH")
# ZIP64 end of central directory record: signature, size of the rest of the record, version
# made by, version needed, this disk, disk with CD, entries on this disk, entries total, CD
# size, CD offset (56 bytes; we refuse the optional "extensible data sector").
EOCD64 = struct.Struct("<IQHHIIQQQQ")
# ZIP64 end of central directory locator: signature, disk with the ZIP64 EOCD, its offset,
# total number of disks (20 bytes).
LOCATOR = struct.Struct("<IIQI")
# Data descriptor bodies (after the optional signature): crc-32, compressed, uncompressed.
DD32 = struct.Struct("<III")
DD64 = struct.Struct("<IQQ")

SIG_LOCAL = 0x04034B50
SIG_CENTRAL = 0x02014B50
SIG_EOCD = 0x06054B50
SIG_EOCD64 = 0x06064B50
SIG_LOCATOR = 0x07064B50
SIG_DATA_DESCRIPTOR = 0x08074B50

EXTRA_ZIP64 = 0x0001
EXTRA_UNICODE_PATH = 0x7075  # Info-ZIP: a second, UTF-8 copy of the name

FLAG_ENCRYPTED = 0x0001
FLAG_DATA_DESCRIPTOR = 0x0008
FLAG_PATCHED = 0x0020
FLAG_STRONG_ENCRYPTION = 0x0040
FLAG_UTF8 = 0x0800
FLAG_MASKED_HEADERS = 0x2000  # central directory encryption hides local header values

STORED = 0
DEFLATED = 8

SYSTEM_UNIX = 3
SYSTEM_DARWIN = 19  # "OS X (Darwin)": unix mode bits in the high half, like SYSTEM_UNIX

U16_MAX = 0xFFFF
U32_MAX = 0xFFFFFFFF

_EXTRA_HEADER = struct.Struct("<HH")


def parse_extra(extra: bytes) -> dict[int, bytes]:
    """Split an extra field into its records.

    Raises `ValueError` (the caller turns it into a located `ContainerError`) when a record
    runs past the end or an id repeats: a repeated ZIP64 or Unicode-path record is exactly the
    kind of ambiguity two parsers resolve differently.
    """
    fields: dict[int, bytes] = {}
    pos = 0
    end = len(extra)
    while pos < end:
        if end - pos < 4:
            raise ValueError(f"extra field has {end - pos} stray trailing bytes")
        header_id, size = _EXTRA_HEADER.unpack_from(extra, pos)
        pos += 4
        if pos + size > end:
            raise ValueError(f"extra record 0x{header_id:04x} runs past the end of the field")
        if header_id in fields:
            raise ValueError(f"extra record 0x{header_id:04x} appears twice")
        fields[header_id] = extra[pos : pos + size]
        pos += size
    return fields
