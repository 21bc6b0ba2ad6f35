"""`arfsec-cenc-v1`: protected AAU streams whose samples are ISO/IEC 23001-7 `cenc` samples
(format decision I17; docs/format-decisions.md).

A stream protected with the segmented AEAD scheme (`protect.py`) is ciphertext throughout, so
its ISOBMFF form can carry no track. This scheme keeps the stream's framing in clear and
encrypts each sample's entries the way Common Encryption encrypts a video sample's slices, so
the ISOBMFF form's track samples are CENC samples (`encm` sample entry, `sinf`/`schm` `cenc`/
`tenc`, `senc`, `saiz`/`saio`) that any CENC decryptor holding the track key can read, while
the item stays the truth (decision I12) and both containers carry the same bytes. The item,
inside its ordinary STORED entry:

    unit 0 (CONFIG)   clear
    unit i >= 1       5-byte header and 9-byte sample head clear (type, length, timestamp,
                      set id, flags, count), the rest AES-128-CTR, counter block
                      IV(i) || 0^64, IV(i) = uint64(i - 1) big-endian: one CENC subsample
                      (14 clear bytes, the rest protected) with an 8-byte per-sample IV
    tag unit          type 127 (header byte 0xFE), a 32-byte payload:
                      HMAC-SHA256(K_mac, every byte before the tag unit)

    K_enc = HKDF-SHA256(content key, info = "arfsec-cenc-v1 enc\\0" avatarId "\\0" uri "\\0" kid, 16)
    K_mac = HKDF-SHA256(content key, info = "arfsec-cenc-v1 mac\\0" avatarId "\\0" uri "\\0" kid, 32)

CENC's `cenc` scheme is AES-128-CTR and authenticates nothing; the tag makes the item
encrypt-then-MAC, with the same guarantees as the AEAD scheme: bound to the avatar, the item's
uri and the kid (through the keys), nothing reordered, dropped, truncated or appended. The
content key is the item's ordinary 32-byte content key, released as any other.

Opening (`decrypt_cenc`), in order, each a `ProtectedItemMalformed` found before a key is used
except the tag: the framing of every unit fits the item exactly; the first unit is CONFIG; the
last is the tag unit of exactly 37 bytes; no sample unit is shorter than its 14 clear bytes;
at most `Limits.max_aau_units` units; then the tag (constant time, the one `DecryptionError`);
only then is anything decrypted.

Protecting (`encrypt_cenc_into`, which `protect_package` streams into the new entry) makes the
same checks on the clear stream, window by window of whole units (`_windows`), so a long
stream is never held; `check_cenc_stream` makes them alone, before anything is written.

```python
key, kid = os.urandom(32), os.urandom(16)
ct = encrypt_cenc(stream, key, avatar_id="av", uri="animations/body.aau", kid=kid)
assert decrypt_cenc(ct, key, avatar_id="av", uri="animations/body.aau", kid=kid) == stream
```
"""

from __future__ import annotations

import hashlib
import hmac
import io
from collections.abc import Callable, Iterator
from typing import BinaryIO

from arfsec.container.isobmff.cencform import (
    CLEAR_BYTES,
    IV_SIZE,
    SCHEME,
    TAG_SIZE,
    TAG_TYPE,
    TAG_UNIT_SIZE,
    CencLayout,
    cenc_layout,
    walk_samples,
)
from arfsec.errors import DecryptionError, ProtectedItemMalformed
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["CLEAR_BYTES", "IV_SIZE", "SCHEME", "TAG_UNIT_SIZE", "CencLayout", "cenc_layout", "check_cenc_stream",
           "decrypt_cenc", "encrypt_cenc", "encrypt_cenc_into", "track_key"]

_TAG_HEAD = TAG_UNIT_SIZE - TAG_SIZE  # the tag unit's own 5-byte header
_HEADER = 5


def _derive(content_key: bytes, label: bytes, avatar_id: str, uri: str, kid: bytes, size: int) -> bytes:
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.kdf.hkdf import HKDF

    if len(content_key) != 32:
        raise ValueError("content keys are 32 bytes")
    info = b"arfsec-cenc-v1 " + label + b"\0" + avatar_id.encode() + b"\0" + uri.encode() + b"\0" + kid
    return HKDF(algorithm=hashes.SHA256(), length=size, salt=None, info=info).derive(content_key)


def track_key(content_key: bytes, *, avatar_id: str, uri: str, kid: bytes) -> bytes:
    """The 16-byte AES-128 key of the item's CENC samples: what a CENC decryptor needs."""
    return _derive(content_key, b"enc", avatar_id, uri, kid, 16)


def _mac_key(content_key: bytes, avatar_id: str, uri: str, kid: bytes) -> bytes:
    return _derive(content_key, b"mac", avatar_id, uri, kid, 32)


#: Samples whose keystream is made by one AES call: bounds the batch's arrays (~2 MiB of
#: counter blocks and masks for 150-byte samples) while keeping the calls few.
_BATCH = 8192


def _xor_keystream(buf: bytearray | memoryview, layout: CencLayout, key: bytes, *, first: int = 0) -> None:
    """XOR every sample's protected bytes in `buf` with its CENC keystream, in place: AES-128-CTR
    from IV(i) || 0^64, i.e. the AES-ECB encryption of the counter blocks (i, 0), (i, 1), ...
    (23001-7 section 9.5 with 8-byte IVs). One AES call and a few array operations per batch
    of samples instead of a cipher object per sample (10 us each). `first` is the stream index
    of the layout's first sample (a window of a longer stream)."""
    import numpy as np
    from cryptography.hazmat.primitives.ciphers import Cipher, algorithms, modes

    # ECB over distinct counter blocks is exactly the CTR keystream (no block is encrypted twice)
    ecb = Cipher(algorithms.AES(key), modes.ECB()).encryptor()  # noqa: S305
    data = np.frombuffer(buf, dtype=np.uint8)
    table = np.array(layout.samples, dtype=np.int64).reshape(-1, 2)
    for lo in range(0, len(table), _BATCH):
        rows = table[lo:lo + _BATCH]
        length = rows[:, 1] - CLEAR_BYTES
        blocks = (length + 15) // 16
        total = int(blocks.sum())
        if total == 0:
            continue
        if np.any(rows[1:, 0] != rows[:-1, 0] + rows[:-1, 1]):
            raise ValueError("the samples of a CENC layout are back to back")
        block0 = np.cumsum(blocks) - blocks  # each sample's first block in the batch
        counters = np.empty((total, 2), dtype=">u8")
        counters[:, 0] = np.repeat(np.arange(first + lo, first + lo + len(rows), dtype=np.uint64), blocks)
        counters[:, 1] = np.arange(total, dtype=np.uint64) - np.repeat(block0, blocks).astype(np.uint64)
        stream = np.frombuffer(ecb.update(counters.tobytes()), dtype=np.uint8)
        # Samples are back to back (the framing fills the item), so the batch's bytes alternate
        # 14 clear / `length` protected, and the keystream `length` used / the rest of a block.
        n = len(rows)
        flags = np.tile(np.array([False, True]), n)
        where = np.repeat(flags, np.column_stack((np.full(n, CLEAR_BYTES), length)).ravel())
        keep = np.repeat(~flags, np.column_stack((length, blocks * 16 - length)).ravel())
        base = int(rows[0, 0])
        span = data[base:base + where.size]
        span[where] ^= stream[keep]


#: Plaintext bytes held at a time while a stream is encrypted (whole units: more when one unit
#: is longer), so protecting a long stream never holds the stream. The keystream, its counter
#: blocks and masks take ~5x the window again.
_WINDOW = 1 << 20


def _windows(src: BinaryIO, size: int, limits: Limits,
             window: int = _WINDOW) -> Iterator[tuple[memoryview, list[tuple[int, int]], int]]:
    """The `size` bytes of the clear stream `src` as windows of whole units, each after the
    framing rules of the item (`cencform.walk_samples`, as a reader of the protected item
    applies them) hold for it, and nothing after the `size` bytes (read for, so a zip
    entry's stream checks its CRC-32). Yields the window (valid until the next step), its
    samples as (offset in the window, size), and the stream index of its first sample."""
    buf = bytearray()
    base = units = sample = 0  # stream offset of buf[0], units and samples so far
    need = window
    if size == 0:
        raise ProtectedItemMalformed(f"{SCHEME}: the stream does not start with a CONFIG unit")
    while base < size:
        if len(buf) < need and base + len(buf) < size:
            chunk = src.read(min(need - len(buf), size - base - len(buf)))
            if not chunk:
                raise ProtectedItemMalformed(f"{SCHEME}: the stream ends at byte {base + len(buf)} of its {size}")
            buf += chunk
            continue
        samples, pos, units = walk_samples(buf, len(buf), base=base, size=size, units=units, limits=limits)
        if pos == 0:  # no whole unit buffered: read on to the end of the one that starts here
            if base + len(buf) >= size:
                raise ProtectedItemMalformed(f"{SCHEME}: a unit header is cut at byte {base}")
            need = max(window, _HEADER + (int.from_bytes(buf[1:5], "big") if len(buf) >= _HEADER else 0))
            continue
        view = memoryview(buf)[:pos]
        yield view, samples, sample
        view.release()
        del buf[:pos]
        base, sample, need = base + pos, sample + len(samples), window
    if src.read(1):  # and the read to the end is what has a zip entry's CRC-32 checked
        raise ProtectedItemMalformed(f"{SCHEME}: the stream holds more than its {size} bytes")


def check_cenc_stream(src: BinaryIO, size: int, *, limits: Limits = DEFAULT_LIMITS) -> None:
    """Whether the clear stream can take this scheme (`ProtectedItemMalformed` if not), read
    window by window: what `protect_package` asks before it writes anything."""
    for _window in _windows(src, size, limits):
        pass


def encrypt_cenc_into(src: BinaryIO, size: int, write: Callable[[memoryview | bytes], object], content_key: bytes,
                      *, avatar_id: str, uri: str, kid: bytes, limits: Limits = DEFAULT_LIMITS,
                      window: int = _WINDOW) -> None:
    """The protected form of the `size`-byte clear stream `src`, handed to `write` window by
    window (`size + TAG_UNIT_SIZE` bytes in all; a window may be reused once `write` returns):
    each window's samples encrypted in place and added to the tag, then the tag unit.
    `ProtectedItemMalformed` for a stream that is not CONFIG-first AAU framing."""
    key = track_key(content_key, avatar_id=avatar_id, uri=uri, kid=kid)
    mac = hmac.new(_mac_key(content_key, avatar_id, uri, kid), digestmod=hashlib.sha256)
    for view, samples, first in _windows(src, size, limits, window):
        if samples:
            _xor_keystream(view, CencLayout(samples, len(view)), key, first=first)
        mac.update(view)
        write(view)
    write(bytes([TAG_TYPE << 1]) + TAG_SIZE.to_bytes(4, "big") + mac.digest())


def encrypt_cenc(stream: bytes | bytearray | memoryview, content_key: bytes, *, avatar_id: str, uri: str,
                 kid: bytes, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """The protected form of a CONFIG-first AAU stream (`ProtectedItemMalformed` for another)."""
    out = bytearray()
    encrypt_cenc_into(io.BytesIO(stream), len(stream), out.extend, content_key, avatar_id=avatar_id, uri=uri,
                      kid=kid, limits=limits)
    return bytes(out)


def decrypt_cenc(item: bytes | bytearray | memoryview, content_key: bytes, *, avatar_id: str, uri: str,
                 kid: bytes, out: bytearray | memoryview | None = None, layout: CencLayout | None = None,
                 limits: Limits = DEFAULT_LIMITS) -> memoryview:
    """The plaintext stream, checked before a byte is decrypted (module docstring), into `out`
    (at least `len(item) - TAG_UNIT_SIZE` bytes) or a new buffer; a view of its first bytes.
    `layout` is `cenc_layout(item)` when the caller already made it.

    Raises:
        ProtectedItemMalformed: the framing is not this scheme's (no key used yet).
        DecryptionError: the tag does not match: wrong key, item, avatar or kid, or any byte
            changed, moved, dropped or appended.
    """
    layout = layout if layout is not None else cenc_layout(item, limits=limits)
    body = memoryview(item)[:layout.tag_at]
    tag = bytes(memoryview(item)[layout.tag_at + _TAG_HEAD:])
    expected = hmac.new(_mac_key(content_key, avatar_id, uri, kid), body, hashlib.sha256).digest()
    if not hmac.compare_digest(tag, expected):
        raise DecryptionError(f"{uri}: the {SCHEME} tag does not match (wrong key, wrong item or avatar, or the "
                              "item was changed)")
    buf = memoryview(out if out is not None else bytearray(layout.tag_at))
    if len(buf) < layout.tag_at:
        raise ValueError(f"out holds {len(buf)} bytes; the stream needs {layout.tag_at}")
    view = buf[:layout.tag_at]
    view[:] = body
    _xor_keystream(view, layout, track_key(content_key, avatar_id=avatar_id, uri=uri, kid=kid))
    return view
