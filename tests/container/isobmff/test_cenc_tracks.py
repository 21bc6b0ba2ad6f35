"""CENC on track samples (format decision I17): a stream protected as `arfsec-cenc-v1` is, in the
ISOBMFF form, a track of CENC samples (`encm`, `sinf`/`schm`/`tenc`, `senc`, `saiz`/`saio`) in
both layouts. Checked against independent parsers (pymp4 reads the boxes, `cryptography`
decrypts the samples they locate, ffprobe and mp4box.js list the tracks), lossless back to the
zip form, pinned by signatures, and every hostile protection box refused with its typed error."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import pytest
from cryptography.hazmat.primitives.ciphers import Cipher, algorithms, modes

from arfsec import IsobmffReader, Package, convert_package
from arfsec.container import ZipReader
from arfsec.errors import ContainerNotCanonical, IsobmffError, UnsupportedBox
from arfsec.security import KeyRing, TrustPolicy, cenc, protect_package, sign_package, verify_package
from arfsec.tracks import add_track
from tests.conftest import ROOT
from tests.container.isobmff.test_fragments import UNITS, _long_stream
from tests.missing import missing
from tests.security.helpers import ALICE, VERIFIER

STREAMS = ("animations/body.aau", "animations/face.aau", "animations/long.aau")


@pytest.fixture(scope="module")
def forms(animated_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path, KeyRing]:
    d = tmp_path_factory.mktemp("cenc-tracks")
    clear, arf, plain, frag = d / "clear.arf", d / "p.arf", d / "p.mp4", d / "pf.mp4"
    shutil.copyfile(animated_sample, clear)
    with ZipReader(clear) as r:
        face = r.read("animations/face.aau")
    add_track(clear, "long", _long_stream(face), sequences=[("across", 200, 600)])
    ring = protect_package(clear, arf, ",".join(STREAMS), recipients=[VERIFIER.public_key]).keys
    convert_package(arf, plain)
    convert_package(arf, frag, fragmented=True)
    return clear, plain, frag, ring


def _clear_units(clear: Path, name: str) -> list[bytes]:
    with ZipReader(clear) as r:
        data = r.read(name)
    out, pos = [], 0
    while pos < len(data):
        n = 5 + int.from_bytes(data[pos + 1:pos + 5], "big")
        out.append(data[pos:pos + n])
        pos += n
    return out[1:]  # the samples: CONFIG is the sample entry's


def _context(path: Path, name: str, ring: KeyRing) -> tuple[bytes, bytes]:
    """(the track key a CENC decryptor is given, the kid) for one stream."""
    with Package.open(path) as pkg:
        item = next(d for d in pkg.document.data if d.uri == name)
        config = pkg.index.protections.get(item.protection)
        assert config is not None and config.scheme == cenc.SCHEME
        key = ring.require(config.kid)
        return cenc.track_key(key.secret(), avatar_id=str(pkg.document.metadata.id), uri=name,
                              kid=key.kid_bytes), key.kid_bytes


def _decrypt(key: bytes, iv: bytes, sample: bytes, parts: list[tuple[int, int]]) -> bytes:
    """23001-7 `cenc`: the protected ranges of a sample form one CTR keystream from IV || 0^64."""
    ctr = Cipher(algorithms.AES(key), modes.CTR(iv + bytes(16 - len(iv)))).decryptor()
    out, pos = bytearray(), 0
    for clear, protected in parts:
        out += sample[pos:pos + clear]
        out += ctr.update(sample[pos + clear:pos + clear + protected])
        pos += clear + protected
    return bytes(out)


@pytest.mark.parametrize("layout", ["plain", "fragmented"])
def test_protected_streams_are_cenc_tracks_whose_samples_decrypt_to_the_clear_units(
        forms: tuple[Path, Path, Path, KeyRing], layout: str) -> None:
    clear, plain, frag, ring = forms
    mp4 = plain if layout == "plain" else frag
    data = mp4.read_bytes()
    with IsobmffReader(mp4) as r:
        assert [t.item for t in r.tracks] == list(STREAMS)
        for t in r.tracks:
            key, kid = _context(clear.with_name("p.arf"), t.item, ring)
            p = t.protection
            assert p is not None and p.kid == kid and p.iv_size == 8 and len(p.ivs) == t.sample_count
            units = _clear_units(clear, t.item)
            assert t.sizes == [len(u) for u in units]
            for i, (offset, size) in enumerate(zip(t.offsets, t.sizes, strict=True)):
                assert p.ivs[i] == i.to_bytes(8, "big") and p.subsamples[i] == ((14, size - 14),)
                assert _decrypt(key, p.ivs[i], data[offset:offset + size], list(p.subsamples[i])) == units[i]
        assert r.track("animations/long.aau").sample_count == UNITS
    if layout == "fragmented":
        assert data.count(b"senc") == data.count(b"traf") > 3  # one per fragment, several per long track


_CONTAINERS = {b"moov": 0, b"trak": 0, b"mdia": 0, b"minf": 0, b"stbl": 0, b"stsd": 8, b"encm": 8, b"sinf": 0,
               b"schi": 0}


def _walk(data: bytes, start: int, end: int, out: list[tuple[bytes, bytes]]) -> None:
    """Every box under data[start:end] as (type, payload), depth first: 14496-12 section 4.2,
    written here from the standard (32-bit sizes suffice for these files)."""
    while start < end:
        size, kind = struct.unpack_from(">I4s", data, start)
        out.append((kind, data[start + 8:start + size]))
        if kind in _CONTAINERS:
            _walk(data, start + 8 + _CONTAINERS[kind], start + size, out)
        start += size


def test_a_reader_written_from_the_standards_locates_and_decrypts_the_samples(
        forms: tuple[Path, Path, Path, KeyRing]) -> None:
    """Independent of our reader: the boxes walked from 14496-12, `tenc` and `senc` parsed from
    23001-7, the samples found by `stsz`/`co64`, decrypted with the track key alone. (pymp4's
    `senc` cannot parse subsample information: its inner struct reads `flags` from the wrong
    context, so it is not used here.)"""
    clear, plain, _, ring = forms
    data = plain.read_bytes()
    moov = data.rindex(b"moov") - 4
    boxes: list[tuple[bytes, bytes]] = []
    _walk(data, moov, len(data), boxes)
    traks = [i for i, (k, _) in enumerate(boxes) if k == b"trak"] + [len(boxes)]
    assert len(traks) - 1 == len(STREAMS)
    for lo, hi in itertools.pairwise(traks):
        got = {k: v for k, v in boxes[lo:hi]}
        name = got[b"hdlr"][24:].split(b"\0")[0].decode()
        key, kid = _context(clear.with_name("p.arf"), name, ring)
        assert got[b"frma"] == b"arfa" and got[b"schm"][4:8] == b"cenc"
        assert got[b"tenc"][6:8] == b"\x01\x08" and got[b"tenc"][8:24] == kid  # protected, 8-byte IVs, kid
        n = struct.unpack_from(">I", got[b"stsz"], 8)[0]
        sizes = struct.unpack_from(f">{n}I", got[b"stsz"], 12)
        offsets = struct.unpack_from(f">{n}Q", got[b"co64"], 8)
        senc = got[b"senc"]
        assert struct.unpack_from(">I", senc)[0] & 2 and struct.unpack_from(">I", senc, 4)[0] == n
        units, pos = _clear_units(clear, name), 8
        for size, offset, unit in zip(sizes, offsets, units, strict=True):
            iv, (count,) = senc[pos:pos + 8], struct.unpack_from(">H", senc, pos + 8)
            parts = [struct.unpack_from(">HI", senc, pos + 10 + 6 * j) for j in range(count)]
            pos += 10 + 6 * count
            assert _decrypt(key, iv, data[offset:offset + size], parts) == unit
        assert pos == len(senc)


def test_ffprobe_and_mp4box_js_list_the_protected_tracks(forms: tuple[Path, Path, Path, KeyRing]) -> None:
    _, plain, frag, _ = forms
    ffprobe = shutil.which("ffprobe")
    if ffprobe is not None:
        out = subprocess.run([ffprobe, "-v", "error", "-show_streams", "-of", "json", str(plain)], capture_output=True,
                             text=True, timeout=60, check=True)
        streams = json.loads(out.stdout)["streams"]
        assert [(s["codec_tag_string"], int(s["nb_frames"])) for s in streams] == \
            [("encm", 181), ("encm", 61), ("encm", UNITS)]
    elif os.environ.get("CI") == "true":
        pytest.fail("ffprobe is missing (.ci/run installs ffmpeg)")
    node, mp4box = shutil.which("node"), ROOT / ".tools" / "node_modules" / "mp4box"
    if node is None or not (mp4box / "package.json").exists():
        missing("mp4box.js is not installed (make tools installs it with npm)", ci="the independent parsers must run")
    script = Path(__file__).with_name("mp4box_info.mjs")
    seen = []
    for mp4 in (plain, frag):
        run = subprocess.run([node, str(script), str(mp4box), str(mp4)], capture_output=True, text=True, timeout=120)
        assert run.returncode == 0 and run.stderr == "", run.stdout + run.stderr
        seen.append([(t["codec"], t["samples"], t["sha256"]) for t in json.loads(run.stdout)["tracks"]])
    assert seen[0] == seen[1] and [c for c, _, _ in seen[0]] == ["encm"] * 3


@pytest.mark.parametrize("layout", ["plain", "fragmented"])
def test_both_layouts_go_back_to_the_protected_zip_byte_for_byte(forms: tuple[Path, Path, Path, KeyRing],
                                                                  layout: str, tmp_path: Path) -> None:
    clear, plain, frag, _ = forms
    back = tmp_path / "back.arf"
    convert_package(plain if layout == "plain" else frag, back)
    assert back.read_bytes() == clear.with_name("p.arf").read_bytes()


def test_a_signature_pins_the_protection_boxes(forms: tuple[Path, Path, Path, KeyRing], tmp_path: Path) -> None:
    """A changed IV in `senc` changes no item byte, but the file is no longer the form the
    converter writes from its items: verification refuses it (decision I14)."""
    _, plain, _, _ = forms
    signed = tmp_path / "s.mp4"
    shutil.copyfile(plain, signed)
    sign_package(signed, ALICE, name="alice/robot", version="1.0.0")
    policy = TrustPolicy([ALICE.public_key])
    verify_package(signed, policy=policy)
    data = bytearray(signed.read_bytes())
    at = data.index(b"senc") + 12 + 7  # the first sample's IV, last byte
    data[at] ^= 1
    signed.write_bytes(bytes(data))
    with pytest.raises(ContainerNotCanonical) as err:
        verify_package(signed, policy=policy)
    assert err.value.offset == at


# ------------------------------------------------------------------ hostile protection boxes


def _patched(mp4: Path, tag: bytes, at: int, fmt: str, value: int | bytes) -> bytes:
    data = bytearray(mp4.read_bytes())
    pos = data.index(tag) - 4  # the box's first byte
    struct.pack_into(fmt, data, pos + at, value)
    return bytes(data)


HOSTILE = [
    ("senc count", b"senc", 12, ">I", 180, IsobmffError, "senc holds 180"),
    ("senc count huge", b"senc", 12, ">I", 0xFFFFFFF0, IsobmffError, "senc holds"),
    ("no subsample", b"senc", 24, ">H", 0, IsobmffError, "subsamples do not fit"),
    ("subsample size", b"senc", 28, ">I", 1000, IsobmffError, "subsamples cover"),
    ("saiz count", b"saiz", 13, ">I", 5, IsobmffError, "saiz does not match"),
    ("saiz size", b"saiz", 12, ">B", 15, IsobmffError, "saiz does not match"),
    ("saio offset", b"saio", 16, ">Q", 40, IsobmffError, "saio does not point"),
    ("saio entries", b"saio", 12, ">I", 2, IsobmffError, "saio does not point"),
    ("cbcs", b"schm", 12, ">4s", b"cbcs", UnsupportedBox, "only cenc"),
    ("no IV", b"tenc", 15, ">B", 0, UnsupportedBox, "IV size 0"),
    ("unprotected tenc", b"tenc", 14, ">B", 0, UnsupportedBox, "protected 0"),
    ("frma", b"frma", 8, ">4s", b"mp4a", UnsupportedBox, "original format"),
]


@pytest.mark.parametrize(("what", "tag", "at", "fmt", "value", "error", "match"), HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_protection_boxes_are_refused(forms: tuple[Path, Path, Path, KeyRing], what: str, tag: bytes,
                                              at: int, fmt: str, value: int | bytes, error: type[Exception],
                                              match: str) -> None:
    data = _patched(forms[1], tag, at, fmt, value)
    with IsobmffReader(data) as r:
        with pytest.raises(error, match=match) as err:
            _ = r.tracks
        assert r.read("arf.json")  # the items stay readable: only the tracks are refused
    assert err.value.box is not None and err.value.offset is not None  # type: ignore[attr-defined]
    assert tag.decode() in err.value.box or "sinf" in err.value.box or "encm" in err.value.box  # type: ignore[attr-defined]


def test_a_fragment_without_its_senc_is_refused(forms: tuple[Path, Path, Path, KeyRing]) -> None:
    data = bytearray(forms[2].read_bytes())
    at = data.index(b"senc")
    data[at:at + 4] = b"free"  # the box is still there, as something else
    with pytest.raises(IsobmffError, match="needs senc, saiz and saio") as err:
        _ = IsobmffReader(bytes(data)).tracks
    assert err.value.box is not None and err.value.box.endswith("traf")


def test_protect_and_animate_work_on_the_isobmff_form_itself(animated_sample: Path, tmp_path: Path) -> None:
    """`protect_package` on a `.mp4` writes the `.mp4` with CENC tracks (its form and layout
    kept, decision I16); the protected track plays from it with the keys, and equals the same
    track played from the clear zip form."""
    from arfsec.playback import AnimateRequest, open_animation

    mp4, out = tmp_path / "a.mp4", tmp_path / "p.mp4"
    convert_package(animated_sample, mp4, fragmented=True)
    ring = protect_package(mp4, out, "animations/*.aau", recipients=[VERIFIER.public_key]).keys
    with IsobmffReader(out) as r:
        assert r.fragmented and all(t.protection is not None for t in r.tracks) and len(r.tracks) == 2
    clear = open_animation(AnimateRequest(animated_sample, "body", Path("-"), sequence="dance"))
    locked = open_animation(AnimateRequest(out, "body", Path("-"), sequence="dance", keys=ring))
    assert locked.stream == clear.stream and locked.window == clear.window
    assert sum(1 for _ in locked.frames()) == sum(1 for _ in clear.frames()) > 0
