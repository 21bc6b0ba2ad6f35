"""Stored tracks on real packages: add/list/extract, sequences, refusals, libarf tracks, validation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from arfsec.animate.frameworks import ARKIT_URN, FB_FACE2_URN
from arfsec.avatar import Avatar
from arfsec.container import ZipReader, write_package
from arfsec.errors import MalformedError, StreamError, UsageError
from arfsec.package import Package
from arfsec.sample.build import BODY_URN
from arfsec.stream import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    UnknownUnit,
    encode_stream,
    encode_unit,
)
from arfsec.tracks import (
    add_track,
    check_index,
    check_track_name,
    extract_track,
    list_tracks,
    parse_sequence_spec,
    stream_constraints,
    track_uri,
)
from arfsec.validate import validate_package
from tests.conftest import CountingFile

JOINTS, SHAPES = 65, 52  # the sample avatar's skeleton and blendshape set
EYE = np.eye(4, dtype=np.float32).reshape(16)


def face_stream(frames: int = 31, profile: str = ARKIT_URN) -> bytes:
    units = [ConfigUnit(0, profile, 30.0)]
    units += [BlendshapeUnit(f, 0, [24, 43], [f / frames, 0.5]) for f in range(frames)]
    return encode_stream(units)


def body_stream(frames: int = 10, profile: str = BODY_URN, index: int = 1) -> bytes:
    units = [ConfigUnit(0, profile, 30.0)]
    units += [JointUnit(f, 0, [index, 2], np.stack([EYE, EYE])) for f in range(frames)]
    return encode_stream(units)


def entries_of(path: Path) -> dict[str, bytes]:
    with ZipReader(path) as r:
        return {n: r.read(n) for n in r.names()}


def document(path: Path) -> dict:
    return json.loads(entries_of(path)["arf.json"])


@pytest.fixture
def pkg(small_sample: Path, tmp_path: Path) -> Path:
    """A private copy of the session's sample avatar (the fixture itself must stay untouched)."""
    p = tmp_path / "avatar.arf"
    shutil.copyfile(small_sample, p)
    return p


# --- add / list / extract ---------------------------------------------------------------------
def test_add_list_extract_round_trip_is_byte_exact(pkg: Path) -> None:
    face, body = face_stream(), body_stream(frames=40)
    before = document(pkg)
    r1 = add_track(pkg, "smile", face, sequences=[("smile", 0, 30)])
    r2 = add_track(pkg, "moves", body, sequences=[("wave", 0, 19), ("dance", 20, 39)])
    assert (r1.uri, r2.uri) == ("animations/smile.aau", "animations/moves.aau")
    assert r1.data_id == max(d["id"] for d in before["data"]) + 1 and r2.data_id == r1.data_id + 1
    listing = list_tracks(pkg)
    assert [(t.name, t.declared, t.size) for t in listing.tracks] == [("smile", True, len(face)),
                                                                     ("moves", True, len(body))]
    assert [(s.name, s.start, s.end) for s in listing.tracks[1].sequences] == [("wave", 0, 19), ("dance", 20, 39)]
    assert extract_track(pkg, "smile") == face and extract_track(pkg, "animations/moves.aau") == body
    doc = document(pkg)
    assert {"id": r1.data_id, "name": "smile", "type": "application/mpeg.arf.aau",
            "uri": "animations/smile.aau"} in doc["data"]
    index = json.loads(entries_of(pkg)["animations/index.json"])
    assert index[0] == {"name": "smile", "uri": "animations/smile.aau", "start": 0, "end": 30}
    report = validate_package(pkg, mode="strict")
    assert report.ok, report.errors
    assert report.streams_checked == 2
    assert not any(w.path.startswith("animations/") for w in report.warnings)


def test_stream_is_stored_as_given_not_reencoded(pkg: Path) -> None:
    # An unknown unit and a reserved header bit: a re-encoder would drop or clear them.
    data = bytearray(face_stream(3) + encode_unit(UnknownUnit(17, -1, b"\x01\x02")))
    data[0] |= 1
    result = add_track(pkg, "odd", bytes(data))
    assert extract_track(pkg, "odd") == bytes(data)
    assert result.check.skipped == 1 and len(result.check.warnings) == 2


def test_profile_is_listed_in_the_group_of_each_kind(pkg: Path) -> None:
    urn = "urn:example:capture:v1"
    units = [ConfigUnit(0, urn, 60.0), JointUnit(0, 0, [0], EYE[None]),
             LandmarkUnit(0, 0, True, [0, 1], np.zeros((2, 3), np.float32))]
    result = add_track(pkg, "capture", encode_stream(units))
    assert result.listed_in == ["bodyAnimations", "landmarkAnimations"]
    sa = document(pkg)["preamble"]["supportedAnimations"]
    assert urn in sa["bodyAnimations"] and urn in sa["landmarkAnimations"] and urn not in sa["faceAnimations"]
    # Already listed (the sample lists ARKit): nothing added; a non-URN profile is never listed.
    assert add_track(pkg, "smile", face_stream()).listed_in == []
    libarf = add_track(pkg, "libarf", body_stream(profile="arf-body-v1"))
    assert libarf.listed_in == [] and any("not a URN" in n for n in libarf.notes)
    assert "arf-body-v1" not in json.dumps(document(pkg)["preamble"])
    assert add_track(pkg, "quiet", body_stream(profile="urn:x:y"), declare_profile=False).listed_in == []


# --- refusals ---------------------------------------------------------------------------------
def test_invalid_stream_is_refused_with_its_offset_and_nothing_is_written(pkg: Path) -> None:
    original = pkg.read_bytes()
    bad = body_stream(frames=3, index=JOINTS)  # joint 65 of a 65-joint skeleton
    config_size = len(encode_unit(ConfigUnit(0, BODY_URN, 30.0)))
    with pytest.raises(StreamError) as info:
        add_track(pkg, "bad", bad)
    # First JOINT unit, 5-byte header + 9-byte head: its first entry's index is the fault.
    assert info.value.offset == config_size + 5 + 9
    assert "joint index 65 out of range for set 0 of 65" in info.value.message
    with pytest.raises(StreamError, match="blendshape set 4 is not in the avatar"):
        add_track(pkg, "bad", encode_stream([ConfigUnit(0, ARKIT_URN, 30.0), BlendshapeUnit(0, 4, [0], [1.0])]))
    with pytest.raises(StreamError, match="before the CONFIG"):
        add_track(pkg, "bad", encode_stream([BlendshapeUnit(0, 0, [0], [1.0])]))
    with pytest.raises(StreamError, match="no CONFIG"):
        add_track(pkg, "bad", b"")
    assert pkg.read_bytes() == original
    assert sorted(p.name for p in pkg.parent.iterdir()) == ["avatar.arf"]  # no temporary file left


@pytest.mark.parametrize("name", ["", "../evil", "a/b", "a.b", "smile.aau", "a b", "-x", "con", "NUL", "x" * 65])
def test_unsafe_track_names_are_refused(pkg: Path, name: str) -> None:
    with pytest.raises(UsageError, match="safe file stem"):
        add_track(pkg, name, face_stream())


def test_safe_names() -> None:
    assert check_track_name("smile_2-b") == "smile_2-b"
    assert track_uri("_x") == "animations/_x.aau"


def test_replacing_needs_replace_and_keeps_the_item_id(pkg: Path) -> None:
    first = add_track(pkg, "smile", face_stream(31), sequences=[("smile", 0, 30), ("blink", 5, 6)])
    with pytest.raises(UsageError, match="--replace"):
        add_track(pkg, "smile", face_stream(10))
    shorter = face_stream(10)
    second = add_track(pkg, "smile", shorter, replace=True, sequences=[("smile", 0, 9)])
    assert second.replaced and second.data_id == first.data_id
    assert [s.name for s in second.dropped_sequences] == ["smile", "blink"]
    assert extract_track(pkg, "smile") == shorter
    assert [d["uri"] for d in document(pkg)["data"]].count("animations/smile.aau") == 1
    assert [(s.name, s.end) for s in list_tracks(pkg).tracks[0].sequences] == [("smile", 9)]
    assert validate_package(pkg, mode="strict").ok


def test_sequences_are_checked_against_the_stream(pkg: Path) -> None:
    original = pkg.read_bytes()
    with pytest.raises(UsageError, match=r"outside the samples of animations/smile.aau, \[0, 30\]"):
        add_track(pkg, "smile", face_stream(31), sequences=[("smile", 0, 31)])
    with pytest.raises(UsageError, match="after its end"):
        add_track(pkg, "smile", face_stream(31), sequences=[("smile", 9, 3)])
    with pytest.raises(UsageError, match="listed twice"):
        add_track(pkg, "smile", face_stream(31), sequences=[("a", 0, 3), ("a", 4, 5)])
    with pytest.raises(UsageError, match="ticks"):
        add_track(pkg, "smile", face_stream(31), sequences=[("a", -1, 3)])
    assert pkg.read_bytes() == original


def test_sequence_specs() -> None:
    assert parse_sequence_spec("smile:0:30") == ("smile", 0, 30)
    assert parse_sequence_spec("a:b:1:2") == ("a:b", 1, 2)
    for bad in ("smile", "smile:1", ":1:2", "s:-1:2", "s:1:x", "s:١:2"):
        with pytest.raises(UsageError):
            parse_sequence_spec(bad)


def test_rewrite_drops_security_entries_and_says_so(pkg: Path, tmp_path: Path) -> None:
    entries = entries_of(pkg)
    entries["META-INF/arfsec/signature.json"] = b'{"signatures": []}'
    signed = tmp_path / "signed.arf"
    write_package(signed, entries)
    out = tmp_path / "out.arf"
    result = add_track(signed, "smile", face_stream(), output=out)
    assert result.dropped_security_entries == ["META-INF/arfsec/signature.json"]
    assert any("META-INF/arfsec/" in n for n in result.notes) and any("sign" in n for n in result.notes)
    with ZipReader(out) as r:
        assert not any(n.startswith("META-INF/") for n in r.names())
    # -o leaves the source as it was; every other entry is carried over byte for byte.
    assert "META-INF/arfsec/signature.json" in entries_of(signed)
    new = entries_of(out)
    assert all(new[n] == b for n, b in entries.items() if n not in ("arf.json", "META-INF/arfsec/signature.json"))


# --- partial reads ----------------------------------------------------------------------------
def test_listing_and_extracting_read_only_what_they_need(pkg: Path) -> None:
    big = face_stream(3000)  # ~ 75 kB, larger than arf.json and the directory together
    add_track(pkg, "long", big, sequences=[("all", 0, 2999)])
    data = pkg.read_bytes()
    listing_file = CountingFile(data)
    listing = list_tracks(listing_file)
    assert listing.tracks[0].sequences[0].name == "all"
    assert listing_file.bytes_read < len(big) // 2
    extract_file = CountingFile(data)
    assert extract_track(extract_file, "long") == big
    with Package.open(CountingFile(data)) as p:
        overhead = p.reader.info("arf.json").compressed_size + 64 * 1024
    assert extract_file.bytes_read < len(big) + overhead < len(data) // 10


# --- validation of stored streams -------------------------------------------------------------
def _libarf_package(pkg: Path, tmp_path: Path, stream: bytes) -> Path:
    entries = entries_of(pkg)
    entries["animations/joints.bin"] = stream
    out = tmp_path / "libarf.arf"
    write_package(out, entries)
    return out


def test_libarf_undeclared_track_is_validated_with_entry_and_offset(pkg: Path, tmp_path: Path) -> None:
    config = ConfigUnit(0, "arf-body-v1", 30.0)
    frame0 = JointUnit(0, 0, np.arange(JOINTS), np.tile(EYE, (JOINTS, 1)))
    frame1 = JointUnit(1, 0, [3, 70], np.stack([EYE, EYE]))  # joint 70 of 65
    stream = encode_stream([config, frame0, frame1])
    bad_offset = len(encode_unit(config)) + len(encode_unit(frame0)) + 5 + 9 + 66  # second entry of frame1
    path = _libarf_package(pkg, tmp_path, stream)

    strict = validate_package(path, mode="strict")
    assert not strict.ok
    [error] = [e for e in strict.errors if e.path == "animations/joints.bin"]
    assert f"joint index 70 out of range for set 0 of 65 at byte offset {bad_offset} (unit 2)" in error.message

    lenient = validate_package(path)
    assert lenient.ok, lenient.errors
    assert lenient.streams_checked == 1
    found = [w for w in lenient.warnings if w.path == "animations/joints.bin"]
    assert any("joint index 70 out of range" in w.message and f"byte offset {bad_offset}" in w.message
               for w in found)
    assert any(w.code == "undeclared_track" for w in found)
    assert not any(w.code == "unreferenced_entry" and w.path == "animations/joints.bin" for w in lenient.warnings)


def test_structural_stream_errors_are_errors_in_both_modes(pkg: Path, tmp_path: Path) -> None:
    stream = body_stream(frames=3)[:-7]  # cut inside the last unit
    path = _libarf_package(pkg, tmp_path, stream)
    for mode in ("strict", "lenient"):
        report = validate_package(path, mode=mode)
        [error] = [e for e in report.errors if e.path == "animations/joints.bin"]
        assert "payload bytes" in error.message and "at byte offset" in error.message


def test_declared_track_is_validated_and_many_warnings_are_capped(pkg: Path, tmp_path: Path) -> None:
    add_track(pkg, "smile", face_stream())
    entries = entries_of(pkg)
    # 30 frames, each with an out-of-range shape index: 30 warnings in lenient mode, capped at 20.
    units = [ConfigUnit(0, "arf-face-v1", 30.0)] + [BlendshapeUnit(f, 0, [SHAPES], [1.0]) for f in range(30)]
    entries["animations/smile.aau"] = encode_stream(units)
    path = tmp_path / "declared.arf"
    write_package(path, entries)
    warnings = [w for w in validate_package(path).warnings if w.path == "animations/smile.aau"]
    assert len(warnings) == 21 and warnings[-1].message == "10 more warnings in this stream"
    errors = validate_package(path, mode="strict").errors
    assert [e.path for e in errors] == ["animations/smile.aau"]


def test_index_json_is_checked_strictly(pkg: Path, tmp_path: Path) -> None:
    add_track(pkg, "smile", face_stream(31))
    entries = entries_of(pkg)
    entries["animations/index.json"] = json.dumps([
        {"name": "ok", "uri": "animations/smile.aau", "start": 0, "end": 30},
        {"name": "ghost", "uri": "animations/none.aau", "start": 0, "end": 1},
        {"name": "late", "uri": "animations/smile.aau", "start": 10, "end": 31},
        {"name": "back", "uri": "animations/smile.aau", "start": 5, "end": 4},
        {"name": "ok", "uri": "animations/smile.aau", "start": 1, "end": 2},
        {"name": "", "uri": "animations/smile.aau", "start": True, "end": 2},
        {"name": "x", "uri": "animations/smile.aau", "start": 1, "end": 2, "loop": True},
    ]).encode()
    path = tmp_path / "index.arf"
    write_package(path, entries)
    strict = {(e.path, e.code) for e in validate_package(path, mode="strict").errors}
    assert strict == {
        ("animations/index.json[1].uri", "index_unknown_uri"),
        ("animations/index.json[2]", "index_range"),
        ("animations/index.json[3]", "index_range"),
        ("animations/index.json[4]", "index_duplicate"),
        ("animations/index.json[5].name", "index_invalid"),
        ("animations/index.json[5].start", "index_invalid"),
        ("animations/index.json[6]", "index_unknown_member"),
    }
    lenient = validate_package(path)
    assert ("animations/index.json[6]", "index_unknown_member") not in {(e.path, e.code) for e in lenient.errors}
    assert any(w.path == "animations/index.json[6]" for w in lenient.warnings)
    with pytest.raises(MalformedError, match=r"index\.json\[5\]\.name"):
        list_tracks(path)  # readers refuse a malformed index
    _, problems = check_index(b'{"name": 1, "name": 2}')
    assert problems[0].code == "json" and "duplicate" in problems[0].message
    assert check_index(b'{"sequences": []}')[1][0].message.startswith("must be a JSON array")


def test_sequences_of_other_tracks_survive_an_add(pkg: Path, tmp_path: Path) -> None:
    entries = entries_of(pkg)
    entries["animations/index.json"] = b'[{"name": "old", "uri": "animations/gone.aau", "start": 0, "end": 1}]'
    path = tmp_path / "orphan.arf"
    write_package(path, entries)
    assert [s.name for s in list_tracks(path).unattached] == ["old"]
    add_track(path, "smile", face_stream(31), sequences=[("smile", 0, 30)])
    listing = list_tracks(path)
    assert [s.name for s in listing.unattached] == ["old"]
    assert [s.name for s in listing.tracks[0].sequences] == ["smile"]


# --- constraints ------------------------------------------------------------------------------
def test_stream_constraints_cover_every_set_of_the_package(small_sample: Path) -> None:
    with Package.open(small_sample) as p:
        landmarks = len(p.document.components.landmarkSets[0].names)
        sets = dict(stream_constraints(p).sets)
        assert stream_constraints(p, profile=FB_FACE2_URN).count("blendshape", 0) == 70
        assert stream_constraints(p, profile=ARKIT_URN).count("blendshape", 0) == SHAPES
        assert stream_constraints(p, profile="urn:unmapped").count("blendshape", 0) == SHAPES
    assert sets == {("joint", 0): JOINTS, ("blendshape", 0): SHAPES, ("landmark", 0): landmarks,
                    ("texture", 0): 2}
    avatar = Avatar.load(small_sample)
    assert dict(stream_constraints(avatar).sets) == sets
    assert not stream_constraints(small_sample, strict=False).strict


def test_landmark_count_comes_from_the_tensor_header_without_names(pkg: Path, tmp_path: Path) -> None:
    entries = entries_of(pkg)
    doc = json.loads(entries["arf.json"])
    count = len(doc["components"]["landmarkSets"][0].pop("names"))
    entries["arf.json"] = json.dumps(doc).encode()
    path = tmp_path / "nonames.arf"
    write_package(path, entries)
    assert stream_constraints(path).count("landmark", 0) == count
