"""Recordings (format decision I18): a live AAU stream appended to the ISOBMFF form of a package
fragment by fragment. After every fragment the file opens as a package whose recorded track is
the entry `animations/NAME.aau`; it plays, converts, signs into the canonical form; and every
bad unit or hostile recording ends with a typed error and a file cut at a whole fragment."""

from __future__ import annotations

import json
import random
import shutil
import struct
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec import IsobmffReader, Package, TrackRecorder, convert_package
from arfsec.cli import app
from arfsec.container import ZipReader
from arfsec.errors import (
    ContainerError,
    IsobmffError,
    LimitExceeded,
    OverlappingExtents,
    StreamError,
    UnsafePath,
    UsageError,
)
from arfsec.limits import DEFAULT_LIMITS
from arfsec.playback import AnimateRequest, open_animation
from arfsec.security import TrustPolicy, sign_package, verify_package
from arfsec.tracks import stored_streams
from tests.security.helpers import ALICE

LIVE = "animations/live.aau"


@pytest.fixture(scope="module")
def face(animated_sample: Path) -> bytes:
    with ZipReader(animated_sample) as r:
        return r.read("animations/face.aau")


def _units(stream: bytes) -> list[bytes]:
    out, pos = [], 0
    while pos < len(stream):
        n = 5 + int.from_bytes(stream[pos + 1:pos + 5], "big")
        out.append(stream[pos:pos + n])
        pos += n
    return out


def test_a_stream_fed_in_any_chunks_is_recorded_as_an_entry(animated_sample: Path, face: bytes,
                                                            tmp_path: Path) -> None:
    out = tmp_path / "rec.mp4"
    rng = random.Random(7)
    with TrackRecorder(animated_sample, out, "live", flush_every=16, durable=False) as rec:
        pos = 0
        while pos < len(face):
            n = rng.randint(1, 200)
            rec.feed(face[pos:pos + n])
            pos += n
        result = rec.close()
    n = len(_units(face)) - 1
    assert (result.entry, result.samples, result.fragments) == (LIVE, n, -(-n // 16))
    with IsobmffReader(out) as r:
        assert "arfr" in r.brands and r.fragmented
        assert r.read(LIVE) == face  # CONFIG (from the sample entry), then every sample in order
        assert r.track(LIVE).sample_count == n
        r.verify_layout()  # every mdat byte belongs to an entry
    with Package.open(out) as pkg:
        assert "live" in [s.name for s in stored_streams(pkg)]


def test_the_file_is_a_recording_after_every_fragment(animated_sample: Path, face: bytes, tmp_path: Path) -> None:
    """What a player opening the file mid-recording sees: every whole fragment so far."""
    out = tmp_path / "rec.mp4"
    units = _units(face)
    with TrackRecorder(animated_sample, out, "live", flush_every=10, durable=False) as rec:
        rec.append(units[0])
        for k, unit in enumerate(units[1:], 1):
            rec.append(unit)
            if k % 10 == 0:
                with IsobmffReader(out) as r:
                    assert r.read(LIVE) == b"".join(units[:k + 1])


def test_a_recording_plays_converts_and_signs_into_the_canonical_form(animated_sample: Path, face: bytes,
                                                                      tmp_path: Path) -> None:
    out = tmp_path / "rec.mp4"
    with TrackRecorder(animated_sample, out, "live", durable=False) as rec:
        rec.feed(face)
    played = open_animation(AnimateRequest(out, "live", Path("-")))
    direct = open_animation(AnimateRequest(animated_sample, "face", Path("-")))  # the same bytes, stored
    assert played.stream == direct.stream == face
    assert sum(1 for _ in played.frames()) == sum(1 for _ in direct.frames())
    zipped = tmp_path / "rec.arf"
    convert_package(out, zipped)
    with ZipReader(zipped) as z, ZipReader(animated_sample) as base:
        assert z.read(LIVE) == face and set(z.names()) == set(base.names()) | {LIVE}
    signed = tmp_path / "signed.mp4"
    shutil.copyfile(out, signed)
    sign_package(signed, ALICE, name="alice/rec", version="1.0.0")
    assert b"arfr" not in signed.read_bytes()[:64]  # signing writes the canonical form
    verify_package(signed, policy=TrustPolicy([ALICE.public_key]))
    with IsobmffReader(signed) as r:
        assert r.read(LIVE) == face


def test_a_signed_base_loses_its_signature(animated_sample: Path, face: bytes, tmp_path: Path) -> None:
    base = tmp_path / "base.arf"
    shutil.copyfile(animated_sample, base)
    sign_package(base, ALICE, name="alice/base", version="1.0.0")
    with TrackRecorder(base, tmp_path / "rec.mp4", "live", durable=False) as rec:
        rec.feed(face)
        assert rec.close().dropped_signature
    with IsobmffReader(tmp_path / "rec.mp4") as r:
        assert "META-INF/arfsec/signature.dsse.json" not in r.names()


BAD_UNITS = [
    ("second CONFIG", lambda u: u[0], StreamError, "second CONFIG"),
    ("time goes back", lambda u: u[5][:5] + struct.pack(">I", 0) + u[5][9:], StreamError, "goes back"),
    ("tag unit", lambda u: bytes([0xFE]) + struct.pack(">I", 32) + bytes(32), StreamError, "not a sample"),
]


@pytest.mark.parametrize(("what", "bad", "error", "match"), BAD_UNITS, ids=[b[0] for b in BAD_UNITS])
def test_a_bad_unit_ends_the_recording_keeping_the_units_before_it(animated_sample: Path, face: bytes,
                                                                    tmp_path: Path, what: str, bad: object,
                                                                    error: type[Exception], match: str) -> None:
    units = _units(face)
    out = tmp_path / "rec.mp4"
    rec = TrackRecorder(animated_sample, out, "live", flush_every=4, durable=False)
    for unit in units[:11]:  # CONFIG and 10 samples: 2 fragments written, 2 samples waiting
        rec.append(unit)
    with pytest.raises(error, match=match) as err:
        rec.append(bad(units))  # type: ignore[operator]
    assert isinstance(err.value, StreamError) is False or err.value.offset == sum(len(u) for u in units[:11])
    with pytest.raises(UsageError, match="earlier error"):
        rec.append(units[11])
    rec.close()
    with IsobmffReader(out) as r:
        assert r.read(LIVE) == b"".join(units[:11])  # the waiting samples were written, nothing after


def test_an_oversized_unit_is_refused_before_it_is_buffered(animated_sample: Path, face: bytes,
                                                            tmp_path: Path) -> None:
    rec = TrackRecorder(animated_sample, tmp_path / "rec.mp4", "live", durable=False)
    rec.feed(_units(face)[0])
    with pytest.raises(LimitExceeded, match="max_aau_payload"):
        rec.feed(bytes([2]) + struct.pack(">I", DEFAULT_LIMITS.max_aau_payload + 1))
    rec.close()
    small = DEFAULT_LIMITS.with_(max_aau_payload=64)
    whole = TrackRecorder(animated_sample, tmp_path / "rec2.mp4", "live", durable=False, limits=small)
    whole.append(_units(face)[0])
    with pytest.raises(LimitExceeded, match="max_aau_payload"):
        whole.append(bytes([2]) + struct.pack(">I", 65) + bytes(65))  # a whole unit, given whole
    whole.close()


def test_a_recording_stops_at_the_fragment_a_reader_would_refuse(animated_sample: Path, face: bytes,
                                                                  tmp_path: Path) -> None:
    """One fragment per sample walks 7 boxes each: without the recorder's own count, a small
    `flush_every` recorded files past `max_boxes` that no reader under the same limits opens."""
    units = _units(face)
    with TrackRecorder(animated_sample, tmp_path / "head.mp4", "live", durable=False) as rec:
        rec.append(units[0])
    with IsobmffReader(tmp_path / "head.mp4") as r:
        head = r.boxes
    small = DEFAULT_LIMITS.with_(max_boxes=head + 3 * 7 + 6)  # room for 3 fragments, not 4
    out = tmp_path / "rec.mp4"
    rec = TrackRecorder(animated_sample, out, "live", flush_every=1, durable=False, limits=small)
    for unit in units[:4]:
        rec.append(unit)
    written = out.read_bytes()
    with pytest.raises(LimitExceeded, match="max_boxes") as err:
        rec.append(units[4])
    assert "fragment 4" in str(err.value) and "more per fragment" in str(err.value)
    assert out.read_bytes() == written  # nothing moved: the refused sample wrote nothing
    assert rec.close().samples == 3
    with IsobmffReader(out, limits=small) as r:  # opens under the limits it was recorded with
        assert r.boxes == head + 3 * 7
        assert r.read(LIVE) == b"".join(units[:4])
    # the same four samples as four fragments, recorded without the limit, are what it refused
    loose = tmp_path / "loose.mp4"
    with TrackRecorder(animated_sample, loose, "live", flush_every=1, durable=False) as rec:
        for unit in units[:5]:
            rec.append(unit)
    with pytest.raises(LimitExceeded, match="max_boxes"):
        IsobmffReader(loose, limits=small)
    # more samples per fragment record longer under the same limits
    longer = TrackRecorder(animated_sample, tmp_path / "longer.mp4", "live", flush_every=4, durable=False,
                           limits=small)
    for unit in units[:13]:
        longer.append(unit)
    assert longer.close().samples == 12


def test_a_stream_cut_inside_a_unit_keeps_the_whole_units(animated_sample: Path, face: bytes, tmp_path: Path) -> None:
    units = _units(face)
    out = tmp_path / "rec.mp4"
    rec = TrackRecorder(animated_sample, out, "live", durable=False)
    rec.feed(b"".join(units[:21]) + units[21][:7])
    with pytest.raises(StreamError, match="ended inside a unit"):
        rec.close()
    assert rec.close().samples == 20  # closing again gives the result
    with IsobmffReader(out) as r:
        assert r.read(LIVE) == b"".join(units[:21])


def test_names_and_inputs_a_recorder_refuses(animated_sample: Path, face: bytes, tmp_path: Path) -> None:
    for bad in ("../x", "", "a\udcff"):  # the last: a command-line argument that was not UTF-8
        with pytest.raises(UsageError, match="track name"):
            TrackRecorder(animated_sample, tmp_path / "a.mp4", bad)
    with pytest.raises(UsageError, match="already holds"):
        TrackRecorder(animated_sample, tmp_path / "b.mp4", "face", durable=False).feed(face)
    assert not (tmp_path / "b.mp4").exists()
    with pytest.raises(StreamError, match="CONFIG"):
        TrackRecorder(animated_sample, tmp_path / "c.mp4", "live").append(_units(face)[1])
    (tmp_path / "d.mp4").write_bytes(b"")
    with pytest.raises(FileExistsError):
        TrackRecorder(animated_sample, tmp_path / "d.mp4", "live").feed(face)


# ------------------------------------------------------------------ hostile recordings


@pytest.fixture(scope="module")
def recording(animated_sample: Path, face: bytes, tmp_path_factory: pytest.TempPathFactory) -> bytes:
    out = tmp_path_factory.mktemp("rec") / "rec.mp4"
    with TrackRecorder(animated_sample, out, "live", flush_every=20, durable=False) as rec:
        rec.feed(face)
    return out.read_bytes()


def _handler_name(data: bytes, old: bytes, new: bytes) -> bytes:
    """The recorded track's handler name changed in place (same length, so no size moves)."""
    assert len(old) == len(new)
    at = data.rindex(old + b"\0")
    return data[:at] + new + data[at + len(old):]


def test_a_recorded_track_outside_animations_is_refused(recording: bytes) -> None:
    with pytest.raises(UnsafePath):
        IsobmffReader(_handler_name(recording, LIVE.encode(), b"animations/../x.aau"))
    with pytest.raises(IsobmffError, match=r"not animations/NAME\.aau") as err:
        IsobmffReader(_handler_name(recording, LIVE.encode(), b"meshes/livexxxx.aau"))
    assert err.value.box == "moov" and err.value.offset is not None


def test_recorded_samples_pointing_into_an_item_are_refused(recording: bytes) -> None:
    """The twin of overlapping items: a recorded sample read from another entry's bytes."""
    data = bytearray(recording)
    moof = data.rindex(b"moof") - 4
    trun = data.index(b"trun", moof)
    # data_offset (after version/flags and sample count) pointed back at the first mdat's items
    first_mdat = data.index(b"mdat") + 4
    struct.pack_into(">i", data, trun + 12, first_mdat - moof)
    with pytest.raises(OverlappingExtents) as err:
        IsobmffReader(bytes(data))
    assert err.value.offset is not None


def test_a_truncated_last_fragment_is_refused_naming_the_box(recording: bytes) -> None:
    with pytest.raises(ContainerError) as err:
        IsobmffReader(recording[:-10])
    assert err.value.offset is not None  # type: ignore[attr-defined]


def test_cli_record_then_animate(animated_sample: Path, face: bytes, tmp_path: Path) -> None:
    src = tmp_path / "face.aau"
    src.write_bytes(face)
    out = tmp_path / "rec.mp4"
    runner = CliRunner()
    res = runner.invoke(app, ["record", str(animated_sample), "-o", str(out), "--name", "live", "--input", str(src),
                              "--flush-every", "8", "--json"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)
    n = len(_units(face)) - 1
    assert (got["samples"], got["fragments"], got["received"]) == (n, -(-n // 8), len(face))
    res = runner.invoke(app, ["record", str(animated_sample), "-o", str(out), "--name", "live", "--input", str(src)])
    assert res.exit_code == 2 and "exists" in res.output
    for name in ("a b", "x.y", "a\udcff"):  # the track-name rule of `arf tracks add`
        other = tmp_path / "other.mp4"
        res = runner.invoke(app, ["record", str(animated_sample), "-o", str(other), "--name", name, "--input",
                                  str(src), "--json"])
        assert res.exit_code == 2 and json.loads(res.stdout)["error"] == "usage" and not other.exists(), res.output
    res = runner.invoke(app, ["record", str(animated_sample), "-o", str(tmp_path / "o2.mp4"), "--name", "live",
                              "--input", str(tmp_path / "missing.aau"), "--json"])
    assert res.exit_code == 2 and json.loads(res.stdout)["error"] == "path_not_found"
    res = runner.invoke(app, ["animate", str(out), "live", "-o", str(tmp_path / "o.npz"), "--json"],
                        catch_exceptions=False)
    assert res.exit_code == 0 and json.loads(res.stdout)["frames"] == n


def test_cli_record_from_a_pipe(animated_sample: Path, face: bytes, tmp_path: Path) -> None:
    """The live case: bytes arrive on stdin in pieces, and the command ends when they stop."""
    import sys

    out = tmp_path / "rec.mp4"
    arf = str(Path(sys.executable).parent / "arf")
    proc = subprocess.Popen([arf, "record", str(animated_sample), "-o", str(out), "--name", "live", "--json"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdin is not None
    for i in range(0, len(face), 500):
        proc.stdin.write(face[i:i + 500])
        proc.stdin.flush()
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["samples"] == len(_units(face)) - 1
    with IsobmffReader(out) as r:
        assert r.read(LIVE) == face
