"""`arfsec-cenc-v1` (format decision I17): protected AAU streams whose samples are CENC samples.

The scheme byte by byte (an independent AES-CTR decryption of each sample gives the clear
units), one test per attack on the item (nothing is returned: the tag is checked before a byte
is decrypted), and the package flows: `arf protect` gives streams this scheme, `arf animate`
plays them with the keys and only with them, `arf unprotect` restores them byte for byte.
"""

from __future__ import annotations

import io
import json
import shutil
import struct
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from cryptography.hazmat.primitives.ciphers import Cipher, algorithms, modes

from arfsec import Package
from arfsec.cli import app
from arfsec.container import ZipReader
from arfsec.errors import CorruptEntry, DecryptionError, NotLicensed, ProtectedItemMalformed, UsageError
from arfsec.limits import DEFAULT_LIMITS
from arfsec.playback import AnimateRequest, open_animation
from arfsec.security import KeyRing, cenc, protect_package, unprotect_package
from arfsec.security.protect import SCHEME as RECORDS
from tests.security.helpers import VERIFIER, read_entries, rewrite

KEY, KID = bytes(range(32)), bytes(range(16))
CTX = {"avatar_id": "avatar-1", "uri": "animations/body.aau", "kid": KID}
BODY = "animations/body.aau"


@pytest.fixture(scope="module")
def stream(animated_sample: Path) -> bytes:
    with ZipReader(animated_sample) as r:
        return r.read(BODY)


@pytest.fixture(scope="module")
def item(stream: bytes) -> bytes:
    return cenc.encrypt_cenc(stream, KEY, **CTX)


def _units(data: bytes) -> list[tuple[int, int]]:
    out, pos = [], 0
    while pos < len(data):
        n = 5 + int.from_bytes(data[pos + 1:pos + 5], "big")
        out.append((pos, n))
        pos += n
    return out


def test_each_sample_is_a_cenc_subsample_any_aes_ctr_decryptor_reads(stream: bytes, item: bytes) -> None:
    """Clear: CONFIG, every unit header and sample head; then AES-128-CTR from IV(i) || 0^64
    with the track key; then the 37-byte tag unit. Decrypted here with `cryptography` alone."""
    units = _units(stream)
    assert len(item) == len(stream) + cenc.TAG_UNIT_SIZE and item[len(stream)] == 0xFE
    assert item[:units[0][1]] == stream[:units[0][1]]  # CONFIG in clear
    key = cenc.track_key(KEY, **CTX)
    assert len(key) == 16
    for i, (pos, n) in enumerate(units[1:]):
        assert item[pos:pos + 14] == stream[pos:pos + 14]  # header and sample head in clear
        counter = i.to_bytes(8, "big") + bytes(8)
        plain = Cipher(algorithms.AES(key), modes.CTR(counter)).decryptor().update(item[pos + 14:pos + n])
        assert plain == stream[pos + 14:pos + n] != item[pos + 14:pos + n]
    assert bytes(cenc.decrypt_cenc(item, KEY, **CTX)) == stream


def _refused(item: bytes, error: type[Exception] = DecryptionError, **ctx: object) -> str:
    """The error's message, after checking that nothing was decrypted into the caller's buffer."""
    out = bytearray(len(item))
    with pytest.raises(error) as err:
        cenc.decrypt_cenc(item, ctx.pop("key", KEY), **{**CTX, **ctx}, out=out)  # type: ignore[arg-type]
    assert out == bytearray(len(item))
    return str(err.value)


NOT_A_KEY = b"not 32 bytes: deriving from it would raise ValueError"


def test_a_changed_ciphertext_byte_is_refused(item: bytes) -> None:
    bad = bytearray(item)
    bad[_units(item)[5][0] + 20] ^= 1
    assert "tag does not match" in _refused(bytes(bad))


def test_a_changed_clear_timestamp_is_refused(item: bytes) -> None:
    bad = bytearray(item)
    bad[_units(item)[5][0] + 8] ^= 1  # the sample head's timestamp, in clear
    assert "tag does not match" in _refused(bytes(bad))


def test_a_dropped_sample_is_refused(item: bytes) -> None:
    pos, n = _units(item)[3]
    dropped = item[:pos] + item[pos + n:]
    assert len(cenc.cenc_layout(dropped).samples) == len(_units(item)) - 3  # the framing still holds
    assert "tag does not match" in _refused(dropped)  # the tag catches it


def test_swapped_samples_are_refused(item: bytes) -> None:
    (a, n), (b, m) = _units(item)[2:4]
    swapped = item[:a] + item[b:b + m] + item[a:a + n] + item[b + m:]
    assert swapped != item and "tag does not match" in _refused(swapped)


def test_a_unit_after_the_tag_is_refused_before_any_key_is_used(item: bytes) -> None:
    pos, n = _units(item)[1]
    message = _refused(item + item[pos:pos + n], ProtectedItemMalformed, key=NOT_A_KEY)
    assert "tag unit" in message  # refused on its framing: the unusable key was never touched


def test_a_truncated_item_is_refused_before_any_key_is_used(item: bytes) -> None:
    assert "tag unit" in _refused(item[:-1], ProtectedItemMalformed, key=NOT_A_KEY)
    dropped_tag = item[:len(item) - cenc.TAG_UNIT_SIZE]
    assert "tag unit" in _refused(dropped_tag, ProtectedItemMalformed, key=NOT_A_KEY)


def test_an_item_moved_to_another_uri_avatar_or_kid_is_refused(item: bytes) -> None:
    assert bytes(cenc.decrypt_cenc(item, KEY, **CTX)) != item  # the right context opens it
    for change in ({"uri": "animations/face.aau"}, {"avatar_id": "avatar-2"}, {"kid": bytes(16)},
                   {"key": bytes(32)}):
        assert "tag does not match" in _refused(item, **change), change


def test_a_stream_that_does_not_start_with_config_cannot_be_protected(stream: bytes) -> None:
    first = _units(stream)[0][1]
    with pytest.raises(ProtectedItemMalformed, match="CONFIG"):
        cenc.encrypt_cenc(stream[first:], KEY, **CTX)


@pytest.mark.parametrize("window", [1, 37, 4096])
def test_the_protected_form_is_the_same_window_by_window(stream: bytes, item: bytes, window: int) -> None:
    """Windows of whole units (a unit longer than the window is read whole): the same bytes as
    in one piece, which the first test decrypts independently; the writes add up to the item."""
    parts: list[bytes] = []
    cenc.encrypt_cenc_into(io.BytesIO(stream), len(stream), lambda b: parts.append(bytes(b)), KEY, **CTX,
                           window=window)
    assert b"".join(parts) == item and len(parts) > (2 if window < 4096 else 1)


def _config_and_sample(stream: bytes) -> tuple[bytes, bytes]:
    (c0, cn), (s0, sn) = _units(stream)[:2]
    return stream[c0:c0 + cn], stream[s0:s0 + sn]


FRAMINGS = [
    ("empty", lambda c, s: b"", "CONFIG"),
    ("no CONFIG first", lambda c, s: s + c, "does not start with a CONFIG"),
    ("cut header", lambda c, s: c + s + s[:3], "header is cut"),
    ("unit past the end", lambda c, s: c + s + s[:-1], "past the end"),
    ("tag unit inside", lambda c, s: c + bytes([0xFE]) + struct.pack(">I", 32) + bytes(32) + s, "tag unit at byte"),
    ("short sample", lambda c, s: c + bytes([4]) + struct.pack(">I", 3) + bytes(3), "shorter than a sample head"),
]


@pytest.mark.parametrize(("what", "make", "match"), FRAMINGS, ids=[f[0] for f in FRAMINGS])
@pytest.mark.parametrize("window", [1, 4096])
def test_a_stream_this_scheme_cannot_take_is_refused_before_a_byte_is_written(
        stream: bytes, what: str, make: object, match: str, window: int) -> None:
    """`check_cenc_stream` is what `protect_package` asks first; encrypting refuses the same."""
    bad = make(*_config_and_sample(stream))  # type: ignore[operator]
    with pytest.raises(ProtectedItemMalformed, match=match):
        cenc.check_cenc_stream(io.BytesIO(bad), len(bad))
    written: list[bytes] = []
    with pytest.raises(ProtectedItemMalformed, match=match):
        cenc.encrypt_cenc_into(io.BytesIO(bad), len(bad), lambda b: written.append(bytes(b)), KEY, **CTX,
                               window=window)
    assert not any(b[0] >> 1 == cenc.TAG_TYPE for b in written if b)  # never a tag: never a whole item


def test_more_units_than_the_budget_are_refused(stream: bytes) -> None:
    config, sample = _config_and_sample(stream)
    small = DEFAULT_LIMITS.with_(max_aau_units=3)
    ok = config + sample * 2
    cenc.check_cenc_stream(io.BytesIO(ok), len(ok), limits=small)
    with pytest.raises(ProtectedItemMalformed, match="max_aau_units"):
        cenc.check_cenc_stream(io.BytesIO(ok + sample), len(ok + sample), limits=small)


# ------------------------------------------------------------------ packages


@pytest.fixture(scope="module")
def protected(animated_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, KeyRing]:
    out = tmp_path_factory.mktemp("cenc") / "p.arf"
    result = protect_package(animated_sample, out, f"{BODY},animations/face.aau,mesh:0",
                             recipients=[VERIFIER.public_key])
    return out, result.keys


def test_protect_gives_streams_the_cenc_scheme_and_other_items_records(protected: tuple[Path, KeyRing]) -> None:
    path, _ = protected
    with Package.open(path) as pkg:
        schemes = {d.uri: pkg.index.protections.get(d.protection).scheme for d in pkg.document.data
                   if d.protection is not None}
    assert schemes[BODY] == schemes["animations/face.aau"] == cenc.SCHEME
    assert {s for u, s in schemes.items() if not u.endswith(".aau")} == {RECORDS}


def test_unprotect_restores_the_streams_byte_for_byte(animated_sample: Path, protected: tuple[Path, KeyRing],
                                                      tmp_path: Path) -> None:
    path, ring = protected
    unprotect_package(path, tmp_path / "u.arf", ring)
    assert (tmp_path / "u.arf").read_bytes() == animated_sample.read_bytes()


def test_a_protected_track_plays_with_the_keys_as_the_clear_one(animated_sample: Path,
                                                                 protected: tuple[Path, KeyRing]) -> None:
    path, ring = protected
    clear = open_animation(AnimateRequest(animated_sample, "body", Path("-"), sequence="wave"))
    locked = open_animation(AnimateRequest(path, "body", Path("-"), sequence="wave", keys=ring))
    assert locked.stream == clear.stream and locked.window == clear.window
    a = [f.positions.copy() for f in clear.frames()]
    b = [f.positions.copy() for f in locked.frames()]
    assert len(a) == len(b) > 0 and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_a_protected_track_without_its_key_is_not_licensed(protected: tuple[Path, KeyRing]) -> None:
    path, ring = protected
    with pytest.raises(NotLicensed) as err:
        open_animation(AnimateRequest(path, "body", Path("-")))
    assert err.value.kid in ring.kids()


def test_records_stay_available_for_streams(animated_sample: Path, tmp_path: Path) -> None:
    result = protect_package(animated_sample, tmp_path / "r.arf", BODY, recipients=[VERIFIER.public_key],
                             stream_scheme="records")
    assert [i.scheme for i in result.items] == [RECORDS]
    with pytest.raises(UsageError, match="stream scheme"):
        protect_package(animated_sample, tmp_path / "x.arf", BODY, recipients=[VERIFIER.public_key],
                        stream_scheme="cbcs")


def test_protecting_a_long_stream_holds_a_window_not_the_stream(animated_sample: Path, stream: bytes,
                                                                tmp_path: Path) -> None:
    """A 32 MB stream: memory stays within a few windows (it was three copies of the stream).
    Its samples are 4 KiB (a sample head, then bytes the scheme does not read) to keep it quick."""
    config, sample = _config_and_sample(stream)
    big = sample[:1] + struct.pack(">I", 4091) + sample[5:14] + (bytes(range(256)) * 16)[:4082]
    long = config + big * (32_000_000 // len(big))

    def longer(entries: dict[str, bytes]) -> None:
        doc = json.loads(entries["arf.json"])
        (entry,) = [d for d in doc["data"] if d["uri"] == BODY]
        entry["byteLength"] = len(long)
        entries["arf.json"], entries[BODY] = json.dumps(doc).encode(), long

    src = rewrite(animated_sample, longer, tmp_path / "long.arf")
    tracemalloc.start()
    try:
        protect_package(src, tmp_path / "p.arf", BODY, recipients=[VERIFIER.public_key])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16_000_000, peak
    ring = KeyRing.from_document(Package.open(tmp_path / "p.arf").document, VERIFIER)
    unprotect_package(tmp_path / "p.arf", tmp_path / "u.arf", ring)
    with ZipReader(tmp_path / "u.arf") as r:
        assert r.read(BODY) == long


def test_a_corrupt_stream_entry_is_not_laundered(animated_sample: Path, stream: bytes, tmp_path: Path) -> None:
    """A byte of the stream flipped in the zip (its CRC-32 no longer matches) is not encrypted
    into a new entry with a fresh CRC: protect refuses, and nothing is written."""
    data = bytearray(animated_sample.read_bytes())
    with ZipReader(animated_sample) as r:
        data[r.data_offset(BODY) + r.info(BODY).size // 2] ^= 0x01
    bad = tmp_path / "bad.arf"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptEntry):
        protect_package(bad, tmp_path / "out.arf", BODY, recipients=[VERIFIER.public_key])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.arf"]
    with pytest.raises(ProtectedItemMalformed, match="more than"):  # a source longer than its size
        cenc.check_cenc_stream(io.BytesIO(stream + b"\0"), len(stream))


def test_a_grouped_key_gets_one_configuration_per_scheme(animated_sample: Path, tmp_path: Path) -> None:
    result = protect_package(animated_sample, tmp_path / "g.arf", f"{BODY},mesh:0", recipients=[VERIFIER.public_key],
                             group=True)
    assert len({i.kid for i in result.items}) == 1 and len({i.configuration for i in result.items}) == 2
    ring = KeyRing.from_document(Package.open(tmp_path / "g.arf").document, VERIFIER)
    unprotect_package(tmp_path / "g.arf", tmp_path / "u.arf", ring)
    assert read_entries(tmp_path / "u.arf") == read_entries(animated_sample)


def test_cli_protect_animate_and_unprotect(animated_sample: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    env = {"ARFSEC_PASSPHRASE": "test passphrase", "ARFSEC_HOME": str(tmp_path / "home")}

    def arf(*args: str) -> tuple[int, str]:
        res = runner.invoke(app, list(args), env=env, catch_exceptions=False)
        return res.exit_code, res.stdout

    pkg = tmp_path / "a.arf"
    shutil.copyfile(animated_sample, pkg)
    assert arf("keys", "generate", "bob", "--type", "x25519")[0] == 0
    code, out = arf("protect", str(pkg), "--items", "animations/*.aau", "--recipient", "bob", "-o",
                    str(tmp_path / "p.arf"), "--json")
    assert code == 0 and {i["scheme"] for i in json.loads(out)["items"]} == {cenc.SCHEME}
    code, out = arf("animate", str(tmp_path / "p.arf"), "face", "-o", str(tmp_path / "f.npz"), "--json")
    assert code == NotLicensed.exit_code and not (tmp_path / "f.npz").exists()
    code, out = arf("animate", str(tmp_path / "p.arf"), "face", "-o", str(tmp_path / "f.npz"), "--key", "bob",
                    "--json")
    assert code == 0 and json.loads(out)["frames"] == 61
    code, _ = arf("unprotect", str(tmp_path / "p.arf"), "-o", str(tmp_path / "u.arf"), "--key", "bob")
    assert code == 0 and (tmp_path / "u.arf").read_bytes() == pkg.read_bytes()
    code, out = arf("validate", str(tmp_path / "p.arf"), "--json")
    assert code == 0 and json.loads(out)["warnings"] == []


def test_validation_checks_a_cenc_stream_under_the_callers_limits(protected: tuple[Path, KeyRing]) -> None:
    from arfsec import DEFAULT_LIMITS, validate_package

    path, _ = protected
    assert validate_package(path).ok
    tight = validate_package(path, limits=DEFAULT_LIMITS.with_(max_aau_units=3))
    assert not tight.ok and any("max_aau_units" in str(e) for e in tight.errors), tight.errors
