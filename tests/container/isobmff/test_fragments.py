"""The fragmented layout of the ISOBMFF form (format decision I15): the tracks' samples in movie
fragments (`moof`/`traf`/`trun`) instead of `moov`'s sample tables. Read as the same tracks,
sequences included; lossless back to zip; signed and verified like the plain layout; and every
hostile fragment refused with its typed error."""

from __future__ import annotations

import datetime as dt
import io
import json
import shutil
import struct
import subprocess
from pathlib import Path

import pytest

from arfsec import IsobmffReader, convert_package
from arfsec.container import ZipReader
from arfsec.container.isobmff.track import FRAGMENT_SAMPLES
from arfsec.errors import ContainerNotCanonical, ExtentOutOfBounds, IsobmffError, LimitExceeded
from arfsec.security import TrustPolicy, sign_package, verify_package
from arfsec.tracks import add_track
from tests.security.helpers import ALICE

UNITS = FRAGMENT_SAMPLES * 3 + 17  # several fragments, the last one short
SEQ = ("across", FRAGMENT_SAMPLES - 40, FRAGMENT_SAMPLES * 2 + 9)  # spans three fragments


def _long_stream(face: bytes) -> bytes:
    """The face track's units cycled to `UNITS` samples, one tick apart (AAU framing only)."""
    raw, pos = [], 0
    while pos < len(face):
        length = int.from_bytes(face[pos + 1:pos + 5], "big")
        raw.append(bytearray(face[pos:pos + 5 + length]))
        pos += 5 + length
    parts = [bytes(raw[0])]
    for i in range(UNITS):
        u = raw[1 + i % (len(raw) - 1)]
        struct.pack_into(">I", u, 5, i)
        parts.append(bytes(u))
    return b"".join(parts)


@pytest.fixture(scope="module")
def forms(animated_sample: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    d = tmp_path_factory.mktemp("fragments")
    arf, plain, frag = d / "a.arf", d / "plain.mp4", d / "frag.mp4"
    shutil.copyfile(animated_sample, arf)
    with ZipReader(arf) as r:
        face = r.read("animations/face.aau")
    add_track(arf, "long", _long_stream(face), sequences=[(SEQ[0], SEQ[1], SEQ[2])])
    convert_package(arf, plain)
    convert_package(arf, frag, fragmented=True)
    return arf, plain, frag


def test_the_fragmented_layout_reads_as_the_same_tracks(forms: tuple[Path, Path, Path]) -> None:
    _, plain, frag = forms
    with IsobmffReader(plain) as p, IsobmffReader(frag) as f:
        assert not p.fragmented and f.fragmented
        assert [t.item for t in f.tracks] == [t.item for t in p.tracks]
        for a, b in zip(p.tracks, f.tracks, strict=True):
            assert (a.config, a.timescale, a.offsets, a.sizes, a.times, a.sequences) == \
                   (b.config, b.timescale, b.offsets, b.sizes, b.times, b.sequences)
        long = f.track("animations/long.aau")
        assert long.sample_count == UNITS and long.sequences[SEQ[0]] == (SEQ[1], SEQ[2] - SEQ[1] + 1)
        for seq in ("across", "wave", "dance"):
            item = "animations/long.aau" if seq == "across" else "animations/body.aau"
            assert list(f.read_samples(item, seq)) == list(p.read_samples(item, seq))
    data = frag.read_bytes()
    assert data.count(b"moof") == sum(-(-n // FRAGMENT_SAMPLES) for n in (UNITS, 181, 61))


def test_the_fragmented_layout_goes_back_to_the_same_zip(forms: tuple[Path, Path, Path], tmp_path: Path) -> None:
    arf, _, frag = forms
    back = tmp_path / "back.arf"
    convert_package(frag, back)
    assert back.read_bytes() == arf.read_bytes()


def test_ffprobe_and_pymp4_read_the_fragments(forms: tuple[Path, Path, Path]) -> None:
    _, plain, frag = forms
    pymp4 = pytest.importorskip("pymp4.parser", reason="pymp4 is a dev dependency")
    data = frag.read_bytes()
    stream, kinds = io.BytesIO(data), []
    while stream.tell() < len(data):
        kinds.append(pymp4.Box.parse_stream(stream).type)
    assert kinds[:4] == [b"ftyp", b"meta", b"mdat", b"moov"] and set(kinds[4:]) == {b"moof"}
    ffprobe = shutil.which("ffprobe")
    if ffprobe is None:
        pytest.skip("ffprobe not installed (Debian package ffmpeg; .ci/run installs it)")

    def packets(path: Path) -> list[tuple[int, int, int]]:
        probe = json.loads(subprocess.run([ffprobe, "-v", "error", "-show_packets", "-of", "json", str(path)],
                                          check=True, capture_output=True, timeout=60).stdout)
        return sorted((int(p["stream_index"]), int(p["pts"]), int(p["size"])) for p in probe["packets"])

    assert packets(frag) == packets(plain)


def test_a_signed_fragmented_package_stays_fragmented_and_verifies(forms: tuple[Path, Path, Path],
                                                                   tmp_path: Path) -> None:
    _, _, frag = forms
    signed = tmp_path / "signed.mp4"
    shutil.copyfile(frag, signed)
    sign_package(signed, ALICE, name="alice/robot", version="1.0.0", now=dt.datetime(2026, 12, 1, tzinfo=dt.UTC))
    with IsobmffReader(signed) as r:
        assert r.fragmented
    policy = TrustPolicy([ALICE.public_key])
    assert verify_package(signed, policy=policy).name == "alice/robot"
    data = bytearray(signed.read_bytes())
    at = data.rfind(b"trun") + 20  # the last fragment's first sample duration: a value, not a size
    data[at] ^= 1
    signed.write_bytes(bytes(data))
    with pytest.raises(ContainerNotCanonical):
        verify_package(signed, policy=policy)


# --- hostile fragments ---------------------------------------------------------------------


def _patched(frag: Path, tmp_path: Path, tag: bytes, at: int, fmt: str, value: int, nth: int = 0) -> Path:
    data = bytearray(frag.read_bytes())
    pos = -1
    if nth < 0:  # the last one: a later fragment of the longest track
        pos = data.rindex(tag)
    for _ in range(nth + 1):
        pos = data.index(tag, pos + 1)
    struct.pack_into(fmt, data, pos + at, value)
    out = tmp_path / "hostile.mp4"
    out.write_bytes(bytes(data))
    return out


def _tracks(path: Path) -> None:
    with IsobmffReader(path) as r:
        r.tracks  # noqa: B018 (the sample tables and fragments are read on first use)


def test_a_huge_trun_count_is_refused_before_allocation(forms: tuple[Path, Path, Path], tmp_path: Path) -> None:
    bad = _patched(forms[2], tmp_path, b"trun", 8, ">I", 0xFFFFFFF0)
    with pytest.raises(LimitExceeded, match="max_aau_units"):
        _tracks(bad)


def test_a_trun_count_that_cannot_fit_is_refused(forms: tuple[Path, Path, Path], tmp_path: Path) -> None:
    bad = _patched(forms[2], tmp_path, b"trun", 8, ">I", 100_000)
    with pytest.raises(IsobmffError, match="cannot fit"):
        _tracks(bad)


def test_a_fragment_pointing_outside_the_file_is_refused(forms: tuple[Path, Path, Path], tmp_path: Path) -> None:
    bad = _patched(forms[2], tmp_path, b"tfhd", 12, ">Q", 1 << 40)  # base data offset
    with pytest.raises(ExtentOutOfBounds):
        _tracks(bad)


def test_a_fragment_of_an_unknown_track_is_refused(forms: tuple[Path, Path, Path], tmp_path: Path) -> None:
    bad = _patched(forms[2], tmp_path, b"tfhd", 8, ">I", 99)  # track id
    with pytest.raises(IsobmffError, match="track moov does not have"):
        _tracks(bad)


def test_a_fragment_going_back_in_time_is_refused(forms: tuple[Path, Path, Path], tmp_path: Path) -> None:
    bad = _patched(forms[2], tmp_path, b"tfdt", 8, ">Q", 0, nth=-1)  # the long track's last fragment restarts at 0
    with pytest.raises(IsobmffError, match="before the previous one"):
        _tracks(bad)


def test_fragments_without_mvex_are_refused(forms: tuple[Path, Path, Path], tmp_path: Path) -> None:
    data = bytearray(forms[2].read_bytes())
    at = data.index(b"mvex")
    data[at:at + 4] = b"free"
    bad = tmp_path / "no-mvex.mp4"
    bad.write_bytes(bytes(data))
    with pytest.raises(IsobmffError, match="without mvex"):
        _tracks(bad)


def test_a_moof_before_moov_is_refused_at_open(forms: tuple[Path, Path, Path], tmp_path: Path) -> None:
    data = forms[2].read_bytes()
    moov = data.index(b"moov") - 4
    (moov_size,) = struct.unpack(">I", data[moov:moov + 4])
    first = moov + moov_size
    (moof_size,) = struct.unpack(">I", data[first:first + 4])
    swapped = data[:moov] + data[first:first + moof_size] + data[moov:first] + data[first + moof_size:]
    bad = tmp_path / "early-moof.mp4"
    bad.write_bytes(swapped)
    with pytest.raises(IsobmffError, match="before moov"):
        IsobmffReader(bad).close()
