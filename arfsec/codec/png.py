"""PNG encode and a bounded decode for 8-bit greyscale/RGB/RGBA images.

Texture targets and previews need only the common case; pulling in an imaging library
for it would be the largest dependency we have. Decoding checks every chunk CRC and
caps the inflated size from the header before inflating (a PNG bomb inflates tiny IDAT
data into gigabytes).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import numpy.typing as npt

from arfsec.errors import LimitExceeded, MalformedError
from arfsec.limits import DEFAULT_LIMITS

__all__ = ["PNG_SIGNATURE", "decode_png", "encode_png", "png_info"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS_TO_COLOR = {1: 0, 3: 2, 4: 6}
_COLOR_TO_CHANNELS = {v: k for k, v in _CHANNELS_TO_COLOR.items()}
MAX_PIXELS = DEFAULT_LIMITS.max_png_pixels


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def encode_png(image: npt.NDArray[np.uint8], level: int = 6) -> bytes:
    """PNG bytes of an [H, W] or [H, W, C] uint8 image (C in 1, 3, 4); deterministic."""
    if image.dtype != np.uint8:
        raise TypeError(f"PNG images must be uint8, not {image.dtype}")
    img = image[:, :, None] if image.ndim == 2 else image
    if img.ndim != 3 or img.shape[2] not in _CHANNELS_TO_COLOR:
        raise ValueError(f"image shape {image.shape} is not [H, W] or [H, W, 1|3|4]")
    h, w, c = img.shape
    rows = np.zeros((h, 1 + w * c), dtype=np.uint8)  # filter type 0 for every row
    rows[:, 1:] = np.ascontiguousarray(img).reshape(h, w * c)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, _CHANNELS_TO_COLOR[c], 0, 0, 0)
    return (PNG_SIGNATURE + _chunk(b"IHDR", ihdr)
            + _chunk(b"IDAT", zlib.compress(rows.tobytes(), level)) + _chunk(b"IEND", b""))


def _unfilter(raw: npt.NDArray[np.uint8], h: int, stride: int, bpp: int) -> npt.NDArray[np.uint8]:
    out = np.zeros((h, stride), dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.int32)
    for y in range(h):
        ftype = int(raw[y, 0])
        line = raw[y, 1:].astype(np.int32)
        if ftype == 0:
            cur = line
        elif ftype == 2:
            cur = (line + prev) & 0xFF
        elif ftype == 1:
            # Sub: a running sum per channel along the row.
            cur = np.cumsum(line.reshape(-1, bpp), axis=0).reshape(-1) & 0xFF
        elif ftype in (3, 4):
            # Average and Paeth depend on the reconstructed left pixel: sequential by nature.
            cur = np.zeros(stride, dtype=np.int32)
            for x in range(stride):
                a = cur[x - bpp] if x >= bpp else 0
                b = prev[x]
                if ftype == 3:
                    pred = (a + b) >> 1
                else:
                    c = prev[x - bpp] if x >= bpp else 0
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[x] = (line[x] + pred) & 0xFF
        else:
            raise MalformedError(f"PNG row {y} has unknown filter type {ftype}")
        out[y] = cur
        prev = cur
    return out


def _read_chunks(data: bytes) -> tuple[tuple[int, ...], list[bytes]]:
    """Walk the chunks, checking lengths and CRCs; return IHDR fields and IDAT bodies."""
    if not data.startswith(PNG_SIGNATURE):
        raise MalformedError("not a PNG (bad signature at byte offset 0)")
    pos = len(PNG_SIGNATURE)
    header: tuple[int, ...] | None = None
    idat: list[bytes] = []
    while True:
        if pos + 12 > len(data):
            raise MalformedError(f"PNG truncated at byte offset {pos}")
        (length,) = struct.unpack_from(">I", data, pos)
        kind = data[pos + 4 : pos + 8]
        end = pos + 12 + length
        if end > len(data):
            raise MalformedError(f"PNG chunk {kind!r} at byte offset {pos} runs past the end")
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack_from(">I", data, pos + 8 + length)
        if zlib.crc32(kind + body) != crc:
            raise MalformedError(f"PNG chunk {kind!r} at byte offset {pos} fails its CRC")
        if kind == b"IHDR":
            if length != 13:
                raise MalformedError(f"PNG IHDR at byte offset {pos} has length {length}, not 13")
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        pos = end
    if header is None:
        raise MalformedError("PNG has no IHDR chunk")
    return header, idat


def png_info(data: bytes) -> tuple[int, int, int]:
    """(width, height, bit depth) after checking every chunk; pixels are not decoded."""
    header, idat = _read_chunks(data)
    if not idat:
        raise MalformedError("PNG has no image data (IDAT)")
    w, h, depth = header[0], header[1], header[2]
    if w == 0 or h == 0:
        raise MalformedError(f"PNG size {w}x{h} is empty")
    return w, h, depth


def decode_png(data: bytes, *, max_pixels: int = MAX_PIXELS) -> npt.NDArray[np.uint8]:
    """[H, W, C] uint8 pixels of a non-interlaced 8-bit PNG."""
    header, idat = _read_chunks(data)
    w, h, depth, color, _comp, _filter, interlace = header
    if depth != 8 or color not in _COLOR_TO_CHANNELS or interlace != 0:
        raise MalformedError(f"unsupported PNG: bit depth {depth}, colour type {color}, interlace {interlace}")
    if w * h > max_pixels:
        raise LimitExceeded("max_png_pixels", w * h, max_pixels)
    c = _COLOR_TO_CHANNELS[color]
    expected = h * (1 + w * c)
    d = zlib.decompressobj()
    raw = d.decompress(b"".join(idat), expected + 1)
    if len(raw) != expected or d.unconsumed_tail:
        raise MalformedError(f"PNG image data inflates to {len(raw)} bytes where {expected} are expected")
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(h, 1 + w * c)
    return _unfilter(rows, h, w * c, c).reshape(h, w, c)
