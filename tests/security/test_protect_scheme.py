"""`arfsec-aes256gcm-stream-v1` (ARF.md section 5), byte by byte: layout, context binding,
record attacks (SECURITY.md 10 B9, B10), random access and nonce uniqueness (B11)."""

from __future__ import annotations

import os
import struct

import pytest
from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers.aead import AESGCM
from hypothesis import given, settings
from hypothesis import strategies as st

from arfsec.errors import DecryptionError, MalformedError, ProtectedItemMalformed
from arfsec.security import protect as scheme
from tests._hypothesis import examples

KEY = bytes(range(32))
KID = bytes.fromhex("00112233445566778899aabbccddeeff")
CTX = {"avatar_id": "avatar-1", "uri": "meshes/head.glb", "kid": KID}
SEG = 4096


def enc(data: bytes, *, seg: int = SEG, **ctx: object) -> bytes:
    c: dict[str, object] = {**CTX, **ctx}
    return scheme.encrypt_bytes(data, KEY, seg_size=seg, **c)  # type: ignore[arg-type]


def dec(blob: bytes, **ctx: object) -> bytes:
    c: dict[str, object] = {**CTX, **ctx}
    return scheme.decrypt_bytes(blob, c.pop("key", KEY), **c)  # type: ignore[arg-type]


def records(blob: bytes, seg: int = SEG) -> tuple[bytes, list[bytes]]:
    """Split a protected item into its header and records (the attacker's view)."""
    h = scheme.parse_header(blob[:28], len(blob))
    return blob[:28], [blob[off : off + size] for off, size in (h.record_span(i) for i in range(h.records))]


def with_length(header: bytes, length: int) -> bytes:
    return header[:20] + struct.pack(">Q", length)


# --- layout: a known-answer check written from the spec text, not from the module ------------


def test_layout_matches_arf_md_section_5() -> None:
    data = os.urandom(2 * SEG + 100)
    prefix = b"\x01\x02\x03\x04\x05\x06\x07\x08"
    blob = enc(data, prefix=prefix)
    assert blob[:8] == b"ARFSEC1\x00"
    assert struct.unpack(">I", blob[8:12])[0] == SEG
    assert blob[12:20] == prefix
    assert struct.unpack(">Q", blob[20:28])[0] == len(data)
    n = 3
    assert len(blob) == 28 + len(data) + 16 * n == scheme.protected_size(len(data), SEG)
    aead = AESGCM(KEY)
    for i in range(n):
        start = 28 + i * (SEG + 16)
        plain_len = min(SEG, len(data) - i * SEG)
        record = blob[start : start + plain_len + 16]
        nonce = prefix + struct.pack(">I", i)
        aad = (blob[:28] + b"arfsec-seg-v1\x00" + b"avatar-1\x00" + b"meshes/head.glb\x00" + KID
               + struct.pack(">I", i) + bytes([1 if i == n - 1 else 0]))
        assert aead.decrypt(nonce, record, aad) == data[i * SEG : i * SEG + plain_len]
        with pytest.raises(InvalidTag):  # the final flag is really in the AAD
            aead.decrypt(nonce, record, aad[:-1] + bytes([aad[-1] ^ 1]))


@pytest.mark.parametrize("length", [0, 1, SEG - 1, SEG, SEG + 1, 3 * SEG, 3 * SEG + 7])
def test_round_trip_at_segment_boundaries(length: int) -> None:
    data = os.urandom(length)
    blob = enc(data)
    assert len(blob) == scheme.protected_size(length, SEG)
    assert dec(blob) == data
    assert scheme.parse_header(blob[:28], len(blob)).records == max(1, -(-length // SEG))


def test_fresh_prefix_per_encryption() -> None:
    a, b = enc(b"same bytes"), enc(b"same bytes")
    assert a[12:20] != b[12:20] and a[28:] != b[28:]


def test_only_aes_256_keys() -> None:
    for bad in (bytes(16), bytes(24), bytes(31)):
        with pytest.raises(ValueError, match="32 bytes"):
            scheme.encrypt_bytes(b"x", bad, **CTX)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="32 bytes"):
            scheme.decrypt_bytes(enc(b"x"), bad, **CTX)  # type: ignore[arg-type]


def test_bad_arguments_are_value_errors() -> None:
    with pytest.raises(ValueError, match="kid"):
        enc(b"x", kid=b"short")
    with pytest.raises(ValueError, match="NUL"):
        enc(b"x", uri="a\x00b")
    with pytest.raises(ValueError, match="segment"):
        enc(b"x", seg=1024)
    with pytest.raises(ValueError, match="prefix"):
        enc(b"x", prefix=b"123")


def test_source_shorter_or_longer_than_declared() -> None:
    import io

    for data, length, msg in ((b"x" * 5000, 6000, "ended"), (b"x" * 9000, 5000, "more than"),
                              (b"x" * 5000, 4096, "more than")):
        with pytest.raises(ValueError, match=msg):
            scheme.encrypt_stream(io.BytesIO(data), length, io.BytesIO(), KEY, seg_size=SEG, **CTX)  # type: ignore[arg-type]


# --- structure is refused before any decryption -----------------------------------------------


@pytest.mark.parametrize("mutate, where", [
    (lambda b: b[:20], "fewer than"),
    (lambda b: b"ARFSEC2\x00" + b[8:], "magic"),
    (lambda b: b[:8] + struct.pack(">I", 1024) + b[12:], "segment size"),
    (lambda b: b[:8] + struct.pack(">I", 32 << 20) + b[12:], "segment size"),
    (lambda b: b[:-1], "truncated"),
    (lambda b: b + b"\x00", "truncated"),
    (lambda b: b[:-(SEG // 2)], "truncated"),
    (lambda b: with_length(b[:28], 10**9) + b[28:], "truncated"),
])
def test_malformed_items_are_refused_before_decrypting(mutate, where, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    blob = mutate(enc(os.urandom(2 * SEG + 5)))

    class NoAead:
        def __init__(self, _key: bytes) -> None:
            raise AssertionError("decryption was attempted on a malformed item")

    monkeypatch.setattr(scheme, "AESGCM", NoAead)
    with pytest.raises(ProtectedItemMalformed, match=where) as e:
        dec(blob)
    assert isinstance(e.value, MalformedError) and e.value.code == "protected_item_malformed"


def test_record_count_beyond_the_index_is_refused() -> None:
    header = scheme.MAGIC + struct.pack(">I", 4096) + bytes(8) + struct.pack(">Q", 4096 * (1 << 32) + 1)
    with pytest.raises(ProtectedItemMalformed, match="record index"):
        scheme.parse_header(header)


# --- B9: context binding ----------------------------------------------------------------------


@pytest.mark.parametrize("ctx", [
    {"uri": "meshes/body.glb"},  # B9: the entry was renamed
    {"avatar_id": "avatar-2"},  # moved to another avatar
    {"kid": bytes(16)},  # claimed under another kid
    {"key": bytes(32)},  # wrong key
])
def test_wrong_context_fails_as_one_decryption_error(ctx: dict[str, object]) -> None:
    blob = enc(os.urandom(SEG + 1))
    with pytest.raises(DecryptionError) as e:
        dec(blob, **ctx)
    assert e.value.context["segment"] == 0
    assert "wrong key" in e.value.message  # the same vague message for every cause


# --- B10: reorder, duplicate, drop, cut, swap, flip ------------------------------------------


def _attack(name: str, blob: bytes, other: bytes) -> bytes:
    header, recs = records(blob)
    if name == "reorder":
        recs[0], recs[1] = recs[1], recs[0]
    elif name == "duplicate":  # record 0 again in place of record 1
        recs[1] = recs[0]
    elif name == "drop_middle_fix_length":  # drop record 1, shrink the declared length to match
        del recs[1]
        header = with_length(header, 2 * SEG + 10 - SEG)
    elif name == "cut_last_fix_length":  # cut the final record, declare what is left
        del recs[-1]
        header = with_length(header, 2 * SEG)
    elif name == "swap_from_other_item":  # a record of another item under the same key
        recs[1] = records(other)[1][1]
    elif name == "header_from_other_item":
        header = other[:28]
    elif name == "flip_ciphertext":
        r = bytearray(recs[1])
        r[5] ^= 0x01
        recs[1] = bytes(r)
    elif name == "flip_tag":
        r = bytearray(recs[2])
        r[-1] ^= 0x80
        recs[2] = bytes(r)
    return header + b"".join(recs)


@pytest.mark.parametrize("attack", ["reorder", "duplicate", "drop_middle_fix_length", "cut_last_fix_length",
                                    "swap_from_other_item", "header_from_other_item", "flip_ciphertext", "flip_tag"])
def test_record_attacks_fail(attack: str) -> None:
    data = os.urandom(2 * SEG + 10)  # three records
    blob = enc(data)
    other = enc(os.urandom(2 * SEG + 10))  # same key, same context, other item
    tampered = _attack(attack, blob, other)
    with pytest.raises((DecryptionError, ProtectedItemMalformed)):
        dec(tampered)
    if attack in ("drop_middle_fix_length", "cut_last_fix_length", "header_from_other_item", "reorder"):
        # Shaped right, so it gets past the structure checks: the AEAD is what catches it.
        with pytest.raises(DecryptionError):
            dec(tampered)


def test_cut_last_record_is_refused_as_truncated() -> None:
    header, recs = records(enc(os.urandom(2 * SEG + 10)))
    with pytest.raises(ProtectedItemMalformed, match="truncated"):
        dec(header + b"".join(recs[:-1]))


def test_final_flag_stops_truncation_at_a_record_boundary() -> None:
    """Even a cut exactly on a record boundary with a re-forged length fails: the header is
    authenticated and record 1 was sealed as non-final."""
    header, recs = records(enc(os.urandom(2 * SEG)))
    with pytest.raises(DecryptionError) as e:
        dec(with_length(header, SEG) + recs[0])
    assert e.value.context["segment"] == 0  # the forged header fails the very first record


# --- decrypting into buffers; random access ----------------------------------------------------


def _reader(blob: memoryview) -> scheme.ReadAt:
    return lambda o, s: blob[o : o + s]


def test_decrypt_stream_into_a_reused_buffer() -> None:
    buf = bytearray(3 * SEG)
    for length in (3 * SEG, SEG + 5, 0):
        data = os.urandom(length)
        blob = memoryview(enc(data))
        view = scheme.decrypt_stream(_reader(blob), len(blob), KEY, out=buf, **CTX)  # type: ignore[arg-type]
        assert bytes(view) == data and view.obj is buf
    big = memoryview(enc(os.urandom(SEG + 1)))
    with pytest.raises(ValueError, match="output buffer"):
        scheme.decrypt_stream(lambda o, s: big[o : o + s], len(big), KEY, out=bytearray(SEG), **CTX)  # type: ignore[arg-type]


def test_no_partial_plaintext_is_left_in_the_buffer() -> None:
    data = os.urandom(3 * SEG)
    header, recs = records(enc(data))
    r = bytearray(recs[2])
    r[0] ^= 1
    tampered = memoryview(header + recs[0] + recs[1] + bytes(r))
    buf = bytearray(b"\xff" * len(data))
    with pytest.raises(DecryptionError):
        scheme.decrypt_stream(lambda o, s: tampered[o : o + s], len(tampered), KEY, out=buf, **CTX)  # type: ignore[arg-type]
    assert buf == bytes(len(data))  # records 0 and 1 had decrypted: wiped


@pytest.mark.parametrize("batch", [1, SEG + 16, 3 * (SEG + 16), 1 << 20])
def test_batched_reads_cover_every_record_once(batch: int) -> None:
    data = os.urandom(5 * SEG + 3)
    blob = memoryview(enc(data))
    calls: list[tuple[int, int]] = []

    def read_at(o: int, s: int) -> memoryview:
        calls.append((o, s))
        return blob[o : o + s]

    out = scheme.decrypt_stream(read_at, len(blob), KEY, batch=batch, **CTX)  # type: ignore[arg-type]
    assert bytes(out) == data
    assert sum(s for _, s in calls[1:]) == len(blob) - 28  # every record byte fetched exactly once


def test_decrypt_range_reads_only_covering_records() -> None:
    data = os.urandom(10 * SEG)
    blob = memoryview(enc(data))
    fetched: list[tuple[int, int]] = []

    def read_at(o: int, s: int) -> memoryview:
        fetched.append((o, s))
        return blob[o : o + s]

    a, b = 3 * SEG + 100, 5 * SEG + 7  # records 3, 4 and 5
    assert scheme.decrypt_range(read_at, len(blob), KEY, a, b, **CTX) == data[a:b]  # type: ignore[arg-type]
    assert fetched == [(0, 28), (28 + 3 * (SEG + 16), 3 * (SEG + 16))]
    assert scheme.decrypt_range(read_at, len(blob), KEY, 7, 7, **CTX) == b""  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="outside"):
        scheme.decrypt_range(read_at, len(blob), KEY, 0, 10 * SEG + 1, **CTX)  # type: ignore[arg-type]


def test_decrypt_range_refuses_short_reads_and_tampered_records() -> None:
    data = os.urandom(4 * SEG)
    blob = enc(data)
    short = memoryview(blob)
    with pytest.raises(ProtectedItemMalformed, match="short"):
        scheme.decrypt_range(lambda o, s: short[o : o + s - 1] if o else short[:28], len(blob), KEY, SEG, 2 * SEG,
                        **CTX)  # type: ignore[arg-type]
    header, recs = records(blob)
    recs[1], recs[2] = recs[2], recs[1]
    swapped = memoryview(header + b"".join(recs))
    with pytest.raises(DecryptionError) as e:
        scheme.decrypt_range(lambda o, s: swapped[o : o + s], len(swapped), KEY, SEG, SEG + 10, **CTX)  # type: ignore[arg-type]
    assert e.value.context["segment"] == 1
    # Records outside the range are not looked at: the clean ones still read.
    assert scheme.decrypt_range(lambda o, s: swapped[o : o + s], len(swapped), KEY, 0, 100, **CTX) == data[:100]  # type: ignore[arg-type]


@settings(max_examples=examples(60), deadline=None)
@given(length=st.integers(0, 6 * SEG), seg=st.sampled_from([4096, 5000, 8192]), data=st.data())
def test_any_range_equals_the_plaintext_slice(length: int, seg: int, data: st.DataObject) -> None:
    plain = os.urandom(length)
    blob = memoryview(enc(plain, seg=seg))
    a = data.draw(st.integers(0, length))
    b = data.draw(st.integers(a, length))
    assert scheme.decrypt_range(lambda o, s: blob[o : o + s], len(blob), KEY, a, b, **CTX) == plain[a:b]  # type: ignore[arg-type]


# --- B11: nonce uniqueness ----------------------------------------------------------------------


def _nonces(blob: bytes) -> list[bytes]:
    h = scheme.parse_header(blob[:28], len(blob))
    return [h.prefix + struct.pack(">I", i) for i in range(h.records)]


@settings(max_examples=examples(40), deadline=None)
@given(lengths=st.lists(st.integers(0, 5 * SEG), min_size=1, max_size=12))
def test_property_nonces_never_repeat_under_one_key(lengths: list[int]) -> None:
    seen: set[bytes] = set()
    for length in lengths:
        for nonce in _nonces(enc(bytes(length))):
            assert len(nonce) == 12 and nonce not in seen
            seen.add(nonce)


def test_100000_entries_under_one_key_never_repeat_a_nonce() -> None:
    """SECURITY.md 10 B11: 100,000 entries encrypted under one key (the `group` case); ~1 s."""
    import io

    seen: set[bytes] = set()
    total = 0
    for i in range(100_000):
        out = io.BytesIO()
        length = (i % 3) * SEG  # 1, 1 and 2 records
        scheme.encrypt_stream(io.BytesIO(bytes(length)), length, out, KEY, seg_size=SEG, avatar_id="a",
                         uri=f"items/{i}.bin", kid=KID)
        for nonce in _nonces(out.getvalue()):
            seen.add(nonce)
            total += 1
    assert len(seen) == total  # no (key, nonce) pair repeats
