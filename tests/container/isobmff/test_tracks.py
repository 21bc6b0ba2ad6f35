"""Animation tracks of the ISOBMFF form: one timed-metadata track per stored AAU stream, one AAU
per sample, CONFIG in the sample entry, sequences as sample groups; checked against the zip
package's own streams and index.json, against ffprobe and pymp4, and against hostile sample tables."""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import struct
import subprocess
from pathlib import Path
from typing import Any

import pytest

from arfsec import IsobmffReader, Package, convert_package
from arfsec.errors import ExtentOutOfBounds, IsobmffError, LimitExceeded
from arfsec.limits import DEFAULT_LIMITS
from arfsec.sample.build import SampleOptions, generate_sample
from tests.conftest import ROOT, CountingFile
from tests.missing import missing


@pytest.fixture(scope="module")
def pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("tracks")
    arf, mp4 = d / "a.arf", d / "a.mp4"
    generate_sample(arf, SampleOptions(vertices=2000, seed=7, animation=True))
    convert_package(arf, mp4)
    return arf, mp4


def _units(stream: bytes) -> list[tuple[int, bytes, int]]:
    """(type, unit bytes, timestamp) by the AAU framing, independently of the code under test."""
    out, pos = [], 0
    while pos < len(stream):
        length = int.from_bytes(stream[pos + 1:pos + 5], "big")
        unit = stream[pos:pos + 5 + length]
        out.append((stream[pos] >> 1, unit, int.from_bytes(unit[5:9], "big")))
        pos += 5 + length
    return out


def test_one_track_per_stream_with_config_in_the_sample_entry(pair: tuple[Path, Path]) -> None:
    arf, mp4 = pair
    with Package.open(arf) as z, IsobmffReader(mp4) as r:
        streams = sorted(n for n in z.reader.names() if n.endswith(".aau"))
        assert [t.item for t in r.tracks] == streams
        for t in r.tracks:
            units = _units(z.read_entry(t.item))
            assert units[0][0] == 0 and t.config == units[0][1]  # CONFIG, header included
            cfg = units[0][1][5:]
            (timescale,) = struct.unpack(">f", cfg[5 + cfg[4]:9 + cfg[4]])
            assert t.timescale == timescale
            samples = list(r.read_samples(t.item))
            assert [u for _, u in samples] == [u for _, u, _ in units[1:]]
            assert [ts for ts, _ in samples] == [ts for _, _, ts in units[1:]]


def test_a_sequence_from_sample_groups_equals_the_zip_index(pair: tuple[Path, Path]) -> None:
    arf, mp4 = pair
    with Package.open(arf) as z, IsobmffReader(mp4) as r:
        index = json.loads(z.read_entry("animations/index.json"))
        assert {s["name"] for s in index} == {n for t in r.tracks for n in t.sequences}
        for seq in index:
            want = [u for _, u, ts in _units(z.read_entry(seq["uri"]))[1:] if seq["start"] <= ts <= seq["end"]]
            got = [u for _, u in r.read_samples(seq["uri"], seq["name"])]
            assert got == want and got


def test_seeking_to_a_sequence_reads_only_its_samples(pair: tuple[Path, Path]) -> None:
    _, mp4 = pair
    f = CountingFile(mp4.read_bytes())
    with IsobmffReader(f) as r:
        t = r.track("animations/body.aau")
        first, count = t.sequences["dance"]
        before = f.bytes_read
        got = list(r.read_samples(t.item, "dance"))
        assert len(got) == count and f.bytes_read - before == sum(t.sizes[first:first + count])


def test_ffprobe_lists_each_track_with_its_samples_and_times(pair: tuple[Path, Path]) -> None:
    ffprobe = shutil.which("ffprobe")
    if ffprobe is None:
        missing("ffprobe not installed (Debian package ffmpeg; .ci/run installs it)",
                ci="the independent parsers must run")
    _, mp4 = pair
    probe = json.loads(subprocess.run(
        [ffprobe, "-v", "error", "-show_streams", "-show_packets", "-of", "json", str(mp4)],
        check=True, capture_output=True, timeout=60).stdout)
    with IsobmffReader(mp4) as r:
        assert len(probe["streams"]) == len(r.tracks)
        for stream, t in zip(probe["streams"], r.tracks, strict=True):
            assert stream["codec_tag_string"] == "arfa"
            assert stream["time_base"] == f"1/{t.timescale}"
            assert int(stream["nb_frames"]) == t.sample_count
            pts = [int(p["pts"]) for p in probe["packets"] if p["stream_index"] == stream["index"]]
            sizes = [int(p["size"]) for p in probe["packets"] if p["stream_index"] == stream["index"]]
            assert pts == t.times and sizes == t.sizes


def test_pymp4_parses_every_box_and_agrees_on_the_sample_tables(pair: tuple[Path, Path]) -> None:
    """pymp4 (an independent parser, PyPI) walks the file's boxes: back to back to the end, and
    each track's timescale, sample count and sizes as our reader reads them."""
    pymp4 = pytest.importorskip("pymp4.parser", reason="pymp4 is a dev dependency (pip install -e '.[dev]')")
    _, mp4 = pair
    data = mp4.read_bytes()
    stream, boxes = io.BytesIO(data), []
    while stream.tell() < len(data):
        boxes.append(pymp4.Box.parse_stream(stream))
    assert [b.type for b in boxes] == [b"ftyp", b"meta", b"mdat", b"moov"]
    assert [b.offset for b in boxes[1:]] == [b.end for b in boxes[:-1]] and boxes[-1].end == len(data)
    assert boxes[0].major_brand == b"arf1"
    traks = [c for c in boxes[-1].children if c.type == b"trak"]

    def child(box: Any, *path: bytes) -> Any:
        for kind in path:
            box = next(c for c in box.children if c.type == kind)
        return box

    with IsobmffReader(mp4) as r:
        assert len(traks) == len(r.tracks)
        for trak, t in zip(traks, r.tracks, strict=True):
            assert child(trak, b"mdia", b"mdhd").timescale == t.timescale
            stsz = child(trak, b"mdia", b"minf", b"stbl", b"stsz")
            assert stsz.sample_count == t.sample_count and list(stsz.entry_sizes) == t.sizes


MP4BOX_JS = Path(os.environ.get("ARFSEC_MP4BOX_JS", ROOT / ".tools" / "node_modules" / "mp4box"))


@pytest.mark.parametrize("fragmented", [False, True], ids=["plain", "fragmented"])
def test_mp4box_js_reads_the_items_tracks_and_samples(pair: tuple[Path, Path], fragmented: bool,
                                                      tmp_path: Path) -> None:
    """GPAC's JavaScript MP4Box (npm `mp4box`, installed by `make tools`): without a warning, the
    primary item is the document, every item is listed with its name and content type, and each
    track's samples are the units our reader reads (sizes, times and bytes), in both layouts."""
    node = shutil.which("node")
    if node is None or not (MP4BOX_JS / "package.json").exists():
        missing("mp4box.js is not installed (make tools installs it with npm)", ci="the independent parsers must run")
    arf, mp4 = pair
    if fragmented:
        mp4 = tmp_path / "f.mp4"
        convert_package(arf, mp4, fragmented=True)
    run = subprocess.run([node, str(Path(__file__).with_name("mp4box_info.mjs")), str(MP4BOX_JS), str(mp4)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and run.stderr == "", run.stdout + run.stderr
    got = json.loads(run.stdout)
    assert got["error"] is None and got["handler"] == "arfd" and got["primary"] == 1
    assert got["brands"][0] == "arf1" and "isom" in got["brands"] and got["fragmented"] is fragmented
    with IsobmffReader(mp4) as r:
        assert [name for _, name, _, _ in got["items"]] == r.names()
        assert got["items"][0][1:] == ["arf.json", "mime", "application/json"]
        assert len(got["tracks"]) == len(r.tracks) > 0
        for seen, t in zip(got["tracks"], r.tracks, strict=True):
            assert (seen["codec"], seen["timescale"], seen["handlerName"]) == ("arfa", t.timescale, t.item)
            assert seen["samples"] == t.sample_count and seen["sizes"] == t.sizes and seen["times"] == t.times
            data = mp4.read_bytes()  # the offsets are file offsets (co64, or tfhd's base offset)
            ours = hashlib.sha256(b"".join(data[o:o + n] for o, n in zip(t.offsets, t.sizes, strict=True)))
            assert seen["sha256"] == ours.hexdigest()
            if not fragmented:
                assert seen["groupings"] == ["arfs"]


def test_mp4box_lists_items_and_tracks(pair: tuple[Path, Path]) -> None:
    mp4box = shutil.which("MP4Box")
    if mp4box is None:
        pytest.skip("MP4Box not installed (Debian package gpac; not in this Debian release)")
    _, mp4 = pair
    info = subprocess.run([mp4box, "-info", str(mp4)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stdout + info.stderr


# ---------------------------------------------------------------- hostile sample tables


def _patched(mp4: Path, tag: bytes, at: int, fmt: str, value: int, nth: int = 0) -> bytes:
    data = bytearray(mp4.read_bytes())
    pos = -1
    for _ in range(nth + 1):
        pos = data.index(tag, pos + 1)
    struct.pack_into(fmt, data, pos + at, value)
    return bytes(data)


def test_huge_sample_count_is_refused_before_allocation(pair: tuple[Path, Path]) -> None:
    data = _patched(pair[1], b"stsz", 12, ">I", 0xFFFFFFF0)  # after type, version/flags, sample_size
    with pytest.raises(LimitExceeded, match="max_aau_units") as err:
        _ = IsobmffReader(data).tracks
    assert "stsz" in str(err.value) and "byte offset" in str(err.value)


def test_sample_count_that_cannot_fit_is_refused(pair: tuple[Path, Path]) -> None:
    data = _patched(pair[1], b"stsz", 12, ">I", 100_000)
    with pytest.raises(IsobmffError, match="cannot fit") as err:
        _ = IsobmffReader(data).tracks
    assert err.value.box is not None and err.value.box.endswith("stbl/stsz")


def test_sample_pointing_outside_the_file_is_refused(pair: tuple[Path, Path]) -> None:
    data = _patched(pair[1], b"co64", 12, ">Q", 1 << 40)  # the first chunk offset
    with pytest.raises(ExtentOutOfBounds, match="outside every mdat") as err:
        _ = IsobmffReader(data).tracks
    assert err.value.box is not None and err.value.box.endswith("co64") and err.value.offset


def test_sample_pointing_into_meta_is_refused(pair: tuple[Path, Path]) -> None:
    data = _patched(pair[1], b"co64", 12, ">Q", 40)
    with pytest.raises(ExtentOutOfBounds):
        _ = IsobmffReader(data).tracks


def test_time_table_that_disagrees_with_the_sample_count_is_refused(pair: tuple[Path, Path]) -> None:
    data = _patched(pair[1], b"stts", 12, ">I", 1_000_000)  # first run's sample count
    with pytest.raises(IsobmffError, match="stts covers more"):
        _ = IsobmffReader(data).tracks


def test_sample_group_past_the_samples_is_refused(pair: tuple[Path, Path]) -> None:
    data = _patched(pair[1], b"sbgp", 20, ">I", 1_000_000)  # first run's sample count
    with pytest.raises(IsobmffError, match="sample group runs past"):
        _ = IsobmffReader(data).tracks


def test_tracks_are_limited_like_streams(pair: tuple[Path, Path]) -> None:
    with pytest.raises(LimitExceeded, match="max_aau_units"):
        _ = IsobmffReader(pair[1], limits=DEFAULT_LIMITS.with_(max_aau_units=10)).tracks


def test_a_sample_is_inside_an_mdat_payload_only_when_wholly_inside_one() -> None:
    from arfsec.container.isobmff.track import _Payloads

    payloads = _Payloads([(300, 400), (100, 200), (500, 500)])  # any order; an empty payload too
    assert payloads.hold(100, 100) and payloads.hold(150, 1) and payloads.hold(300, 100)
    assert not payloads.hold(99, 1)  # before the first
    assert not payloads.hold(199, 2)  # runs past the end of its payload
    assert not payloads.hold(200, 1) and not payloads.hold(250, 10)  # between two payloads
    assert not payloads.hold(350, 60)  # straddles the end of the last full one
    assert not payloads.hold(500, 1) and not payloads.hold(10**9, 1)
    assert _Payloads([]).hold(0, 0) is False
