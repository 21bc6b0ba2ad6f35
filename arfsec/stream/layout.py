"""Every byte-layout constant of the AAU animation stream, in one module.

ISO/IEC 23090-39 is at DIS stage and its stream syntax is not public. arfsec reads and writes the
only public layout, libarf's (ARF.md section 7; ARF-RESEARCH.md sections 4.2 and 4.3). When the
normative text appears, a correction should touch this file only: the codec, live and batch
decoders derive every offset, width and dtype from the names below.

```
unit       = header payload                   (bare concatenation, no stream header, no padding)
header     = u8 (type << 1) | reserved        (7-bit type, reserved bit written as 0)
             u32 payload_length               (big-endian, bytes that follow)
CONFIG     = u32 timestamp, u8 profile_length, profile[profile_length] (UTF-8), f32 timescale
sample     = u32 timestamp, u16 set_id, u8 flags, u16 count_minus1, entry[count]
BLENDSHAPE = entry: u16 index, f32 weight, [f32 confidence]        flags bit7 confidence
JOINT      = entry: u16 index, f32 matrix[16] (row-major), [f32 velocity[16]]   bit7 velocity
LANDMARK   = entry: u16 index, f32 coord[is_3d ? 3 : 2], [f32 velocity], [f32 confidence]
             flags bit7 velocity, bit6 confidence, bit5 is_3d
TEXTURE    = as BLENDSHAPE (type 4 is arfsec's assumption; libarf has no texture sample)
```
All numbers are big-endian; floats are IEEE-754 binary32.
"""

from __future__ import annotations

import struct
from functools import lru_cache
from typing import Final

import numpy as np

__all__ = [
    "BLENDSHAPE",
    "BLENDSHAPE_CONFIDENCE",
    "CONFIG",
    "COUNT_AT",
    "COUNT_BIAS",
    "DEFINED_FLAGS",
    "ENTRY_FLOAT",
    "ENTRY_INDEX",
    "FLAGS_AT",
    "HEADER",
    "HEADER_SIZE",
    "JOINT",
    "JOINT_VELOCITY",
    "KINDS",
    "KIND_CODES",
    "KIND_OF",
    "LANDMARK",
    "LANDMARK_3D",
    "LANDMARK_CONFIDENCE",
    "LANDMARK_VELOCITY",
    "MATRIX_FLOATS",
    "MAX_COUNT",
    "MAX_PROFILE_BYTES",
    "MAX_SET_ID",
    "MAX_TIMESTAMP",
    "MAX_TYPE_CODE",
    "PROFILE_AT",
    "PROFILE_LENGTH_AT",
    "RESERVED_HEADER_MASK",
    "SAMPLE_HEAD",
    "SAMPLE_HEAD_SIZE",
    "SAMPLE_PREFIX",
    "SAMPLE_PREFIX_SIZE",
    "SAMPLE_TYPES",
    "SET_AT",
    "TEXTURE",
    "TEXTURE_CONFIDENCE",
    "TIMESCALE",
    "TIMESCALE_SIZE",
    "TIMESTAMP_AT",
    "TYPE_NAMES",
    "TYPE_SHIFT",
    "entry_dtype",
    "entry_size",
    "header_byte",
    "prefix_dtype",
    "unit_dtype",
]

# --- header --------------------------------------------------------------------------------
HEADER: Final = struct.Struct(">BI")  # header byte, payload length
HEADER_SIZE: Final = HEADER.size  # 5
TYPE_SHIFT: Final = 1  # header byte = (type << TYPE_SHIFT) | reserved
RESERVED_HEADER_MASK: Final = 0x01
MAX_TYPE_CODE: Final = 0xFF >> TYPE_SHIFT  # 127

# --- type codes (ARF-RESEARCH.md 4.1) ------------------------------------------------------
CONFIG: Final = 0
BLENDSHAPE: Final = 1
JOINT: Final = 2
LANDMARK: Final = 3
TEXTURE: Final = 4  # arfsec's assumption (ARF.md section 9: "code 4 is ours")
SAMPLE_TYPES: Final = frozenset({BLENDSHAPE, JOINT, LANDMARK, TEXTURE})
TYPE_NAMES: Final = {
    CONFIG: "CONFIG",
    BLENDSHAPE: "BLENDSHAPE",
    JOINT: "JOINT",
    LANDMARK: "LANDMARK",
    TEXTURE: "TEXTURE",
}
#: Names used by `StreamConstraints` and the batch decoder's per-kind tracks.
KIND_OF: Final = {
    BLENDSHAPE: "blendshape",
    JOINT: "joint",
    LANDMARK: "landmark",
    TEXTURE: "texture",
}
KIND_CODES: Final = {name: code for code, name in KIND_OF.items()}
KINDS: Final = tuple(KIND_OF.values())

# --- CONFIG payload ------------------------------------------------------------------------
TIMESTAMP_AT: Final = 0  # every payload starts with u32 timestamp (ticks)
PROFILE_LENGTH_AT: Final = 4  # u8
PROFILE_AT: Final = 5
MAX_PROFILE_BYTES: Final = 0xFF
TIMESCALE: Final = struct.Struct(">f")
TIMESCALE_SIZE: Final = TIMESCALE.size

# --- sample payload head --------------------------------------------------------------------
SAMPLE_HEAD: Final = struct.Struct(">IHBH")  # timestamp, set id, flags, count_minus1
SAMPLE_HEAD_SIZE: Final = SAMPLE_HEAD.size  # 9
SET_AT: Final = 4
FLAGS_AT: Final = 6
COUNT_AT: Final = 7
COUNT_BIAS: Final = 1  # the field stores count - 1, so a sample holds 1..65536 entries
MAX_COUNT: Final = 0xFFFF + COUNT_BIAS
MAX_SET_ID: Final = 0xFFFF
MAX_TIMESTAMP: Final = 0xFFFF_FFFF
#: Header plus sample head, read in one call by the batch header walk: header byte, length,
#: (timestamp and set id skipped), flags, count_minus1.
SAMPLE_PREFIX: Final = struct.Struct(">BI6xBH")
SAMPLE_PREFIX_SIZE: Final = SAMPLE_PREFIX.size  # 14

# --- flags (bit 7 is the MSB of the flags byte) ----------------------------------------------
BLENDSHAPE_CONFIDENCE: Final = 0x80
TEXTURE_CONFIDENCE: Final = 0x80
JOINT_VELOCITY: Final = 0x80
LANDMARK_VELOCITY: Final = 0x80
LANDMARK_CONFIDENCE: Final = 0x40
LANDMARK_3D: Final = 0x20
#: Bits with a meaning per type; any other bit is reserved (written 0, warned about on read).
DEFINED_FLAGS: Final = {
    BLENDSHAPE: BLENDSHAPE_CONFIDENCE,
    JOINT: JOINT_VELOCITY,
    LANDMARK: LANDMARK_VELOCITY | LANDMARK_CONFIDENCE | LANDMARK_3D,
    TEXTURE: TEXTURE_CONFIDENCE,
}

# --- entry fields ----------------------------------------------------------------------------
ENTRY_INDEX: Final = ">u2"
ENTRY_FLOAT: Final = ">f4"
MATRIX_FLOATS: Final = 16  # 4x4 row-major (ARF.md section 1)
JOINT_VELOCITY_FLOATS: Final = 16
# libarf stores one float per landmark velocity (ARF-RESEARCH.md 4.3 flags it as a GAP).
LANDMARK_2D_FLOATS: Final = 2
LANDMARK_3D_FLOATS: Final = 3


def header_byte(type_code: int) -> int:
    """The first header byte arfsec writes: reserved bit 0."""
    return type_code << TYPE_SHIFT


@lru_cache(maxsize=64)
def entry_dtype(type_code: int, flags: int) -> np.dtype[np.void]:
    """Packed big-endian dtype of one entry; field names are the JSON names of vectors.json."""
    fields: list[tuple[str, str] | tuple[str, str, tuple[int, ...]]] = [("index", ENTRY_INDEX)]
    if type_code in (BLENDSHAPE, TEXTURE):
        fields.append(("weight", ENTRY_FLOAT))
        if flags & BLENDSHAPE_CONFIDENCE:
            fields.append(("confidence", ENTRY_FLOAT))
    elif type_code == JOINT:
        fields.append(("matrix", ENTRY_FLOAT, (MATRIX_FLOATS,)))
        if flags & JOINT_VELOCITY:
            fields.append(("velocity", ENTRY_FLOAT, (JOINT_VELOCITY_FLOATS,)))
    elif type_code == LANDMARK:
        dims = LANDMARK_3D_FLOATS if flags & LANDMARK_3D else LANDMARK_2D_FLOATS
        fields.append(("coord", ENTRY_FLOAT, (dims,)))
        if flags & LANDMARK_VELOCITY:
            fields.append(("velocity", ENTRY_FLOAT))
        if flags & LANDMARK_CONFIDENCE:
            fields.append(("confidence", ENTRY_FLOAT))
    else:
        raise ValueError(f"type {type_code} has no entries")
    return np.dtype(fields)


def entry_size(type_code: int, flags: int) -> int:
    return entry_dtype(type_code, flags).itemsize


@lru_cache(maxsize=256)
def unit_dtype(type_code: int, flags: int, count: int) -> np.dtype[np.void]:
    """A whole sample unit (header, head, `count` entries) as one packed record.

    A run of same-shaped units is then one `np.frombuffer` (or strided view) away from columns.
    """
    return np.dtype(
        [
            ("header", "u1"),
            ("length", ">u4"),
            ("timestamp", ">u4"),
            ("set", ">u2"),
            ("flags", "u1"),
            ("count_minus1", ">u2"),
            ("entries", entry_dtype(type_code, flags), (count,)),
        ]
    )


@lru_cache(maxsize=256)
def prefix_dtype(sizes: tuple[int, ...]) -> np.dtype[np.void]:
    """Header and sample head of each unit of a repeating period of units of the given sizes.

    One record per period, so a homogeneous run (one size) or a regularly interleaved one
    (face, body, landmarks, ...) has all its headers checked in one numpy expression.
    Fields are `header{i}`, `length{i}`, `flags{i}`, `count_minus1{i}` for member i.
    """
    names: list[str] = []
    formats: list[str] = []
    offsets: list[int] = []
    at = 0
    for i, size in enumerate(sizes):
        names += [f"header{i}", f"length{i}", f"flags{i}", f"count_minus1{i}"]
        formats += ["u1", ">u4", "u1", ">u2"]
        offsets += [at, at + 1, at + HEADER_SIZE + FLAGS_AT, at + HEADER_SIZE + COUNT_AT]
        at += size
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": at})
