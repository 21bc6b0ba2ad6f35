"""Hostile archives, each built byte by byte (craft.py), against ZipReader.

One test per attack, named after it; the C-numbers refer to SECURITY.md section 10 C.
"""

from __future__ import annotations

import io
import sys
import time
import tracemalloc
import zipfile
import zlib

import pytest

from arfsec.container import ZipReader
from arfsec.errors import (
    ArfError,
    ContainerError,
    CorruptEntry,
    EntryNotFound,
    HeaderMismatch,
    LimitExceeded,
    NameCollision,
    OverlappingEntries,
    StrayBytes,
    UnsafePath,
    UnsupportedEntry,
)
from arfsec.limits import DEFAULT_LIMITS, MiB
from tests.conftest import CountingFile
from tests.container import craft
from tests.container.craft import Member, build, build_full

# ---------------------------------------------------------------- sanity: the crafter is valid


def test_crafted_baseline_is_accepted_by_us_and_zipfile():
    data = build([Member("arf.json", b"{}", method=8), Member("a/b.bin", b"x" * 100)])
    with ZipReader(data) as zr:
        zr.verify()
        assert zr.read("a/b.bin") == b"x" * 100
        assert zr.read("arf.json") == b"{}"
    assert zipfile.ZipFile(io.BytesIO(data)).testzip() is None


def test_empty_archive_is_valid():
    data = craft.eocd(0, 0, 0)
    with ZipReader(data) as zr:
        assert zr.names() == []
        zr.verify_layout()


# ---------------------------------------------------------------- C1: unsafe names


BAD_NAMES = [
    "../x",
    "/abs",
    "/",
    "a/../../x",
    "a/..",
    "./a",
    "a/./b",
    "C:\\x",
    "C:x",
    "c:/x",
    "\\\\server\\share\\x",
    "a\\b",
    "a\x00b",
    "a\x01b",
    "a\nb",
    "a\x7fb",
    "a\x85b",  # C1 control (NEL)
    "evil\u202egnp.exe",  # right-to-left override
    "a\u2028b",
    "a//b",
    "",
    "x" * (DEFAULT_LIMITS.max_name_length + 1),
    "/".join(["d"] * (DEFAULT_LIMITS.max_path_depth + 1)),
]


@pytest.mark.parametrize("name", BAD_NAMES, ids=repr)
def test_c1_unsafe_name_is_refused_at_open(name):
    data = build([Member("ok.txt", b"1"), Member(name, b"payload")])
    with pytest.raises(UnsafePath) as err:
        ZipReader(data)
    assert err.value.offset is not None  # located: the central directory record


def test_c1_unsafe_name_error_names_the_entry_and_offset():
    built = build_full([Member("ok.txt", b"1"), Member("../evil1.txt", b"x")])
    with pytest.raises(UnsafePath) as err:
        ZipReader(built.data)
    assert err.value.entry == "../evil1.txt"
    assert err.value.offset == built.cd_offset + craft.CENTRAL.size + len("ok.txt")
    assert "evil1" in str(err.value) and "byte offset" in str(err.value)


def test_c1_trailing_slash_on_a_file_with_data_is_refused():
    with pytest.raises(UnsafePath, match="directory"):
        ZipReader(build([Member("dir/", b"data", external=craft.DIR_MODE)]))


def test_names_at_the_limits_are_accepted():
    longest = "x" * DEFAULT_LIMITS.max_name_length
    deepest = "/".join(["d"] * DEFAULT_LIMITS.max_path_depth)
    data = build([Member(longest, b"1"), Member(deepest, b"2"), Member("textures/é.png", b"3")])
    assert len(ZipReader(data).names()) == 3


def test_name_that_is_not_utf8_is_refused():
    with pytest.raises(UnsafePath, match="UTF-8"):
        ZipReader(build([Member(b"bad\xff\xfe.bin", b"1")]))


def test_non_ascii_name_without_utf8_flag_is_refused():
    # CP437 readers see "Ã©.txt", UTF-8 readers "é.txt": one archive, two names.
    with pytest.raises(UnsafePath, match="bit 11"):
        ZipReader(build([Member("é.txt".encode(), b"1", flags=0)]))


def test_ascii_name_without_utf8_flag_is_accepted():
    assert ZipReader(build([Member("plain.txt", b"1", flags=0)])).names() == ["plain.txt"]


def test_unicode_path_extra_field_naming_another_file_is_refused():
    extra = craft.unicode_path_extra("../../etc/passwd", b"a.txt")
    with pytest.raises(UnsafePath, match="Unicode path"):
        ZipReader(build([Member("a.txt", b"1", flags=0, cd_extra=extra)]))


def test_unicode_path_extra_field_that_agrees_is_accepted():
    extra = craft.unicode_path_extra("a.txt", b"a.txt")
    assert ZipReader(build([Member("a.txt", b"1", flags=0, cd_extra=extra)])).names() == ["a.txt"]


# ---------------------------------------------------------------- duplicates and C7 collisions


def test_duplicate_names_are_refused_master_key():
    # CVE-2013-4787: zipfile keeps both, read() returns the last, infolist()[0] is the first.
    data = build([Member("classes.dex", b"signed"), Member("classes.dex", b"evil")])
    assert zipfile.ZipFile(io.BytesIO(data)).read("classes.dex") == b"evil"
    with pytest.raises(NameCollision, match="duplicate") as err:
        ZipReader(data)
    assert err.value.entry == "classes.dex"


@pytest.mark.parametrize(
    ("first", "second"),
    [
        ("Tex.png", "tex.png"),
        ("textures/A.png", "TEXTURES/a.png"),
        ("\u00e9.txt", "e\u0301.txt"),  # NFC and NFD forms of "é.txt"
        ("Stra\u00dfe.bin", "STRASSE.bin"),  # casefold: ß -> ss
        ("a", "a/b"),  # a file and a directory of the same name
        ("a/b", "A"),
        ("dir/", "dir"),
    ],
)
def test_c7_names_colliding_after_nfc_and_casefold_are_refused(first, second):
    members = [Member(n, b"", external=craft.DIR_MODE) if n.endswith("/") else Member(n, b"1") for n in (first, second)]
    with pytest.raises(NameCollision):
        ZipReader(build(members))


def test_directory_entry_next_to_its_files_is_fine():
    members = [Member("a/", external=craft.DIR_MODE), Member("a/b", b"1"), Member("A/c", b"2")]
    assert len(ZipReader(build(members))) == 3


# ---------------------------------------------------------------- C2: entry types


@pytest.mark.parametrize(
    ("mode", "what"),
    [
        (0o120777, "symbolic link"),
        (0o020644, "character device"),
        (0o060644, "block device"),
        (0o010644, "FIFO"),
        (0o140644, "socket"),
        (0o040755, "directory mode on a file"),
    ],
)
def test_c2_special_file_types_are_refused(mode, what):
    data = build([Member("link", b"/etc/passwd", external=mode << 16)])
    with pytest.raises(UnsupportedEntry, match=what):
        ZipReader(data)


def test_c2_symlink_from_macos_create_system_is_refused():
    data = build([Member("link", b"/etc", external=0o120755 << 16, made_by=(19 << 8) | 20)])
    with pytest.raises(UnsupportedEntry, match="symbolic link"):
        ZipReader(data)


def test_c2_zipfile_extracts_a_symlink_entry_as_a_regular_file_we_refuse():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        info = zipfile.ZipInfo("link")
        info.create_system = 3
        info.external_attr = 0o120777 << 16
        zf.writestr(info, "/etc/passwd")
    with pytest.raises(UnsupportedEntry):
        ZipReader(buf.getvalue())


def test_regular_file_without_type_bits_is_accepted():
    # zipfile.writestr(name, ...) records 0o600 with no file-type bits.
    assert ZipReader(build([Member("a", b"1", external=0o600 << 16)])).names() == ["a"]


# ---------------------------------------------------------------- C11: encryption and methods


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (craft.UTF8 | 0x0001, "encrypted"),  # traditional ZipCrypto
        (craft.UTF8 | 0x0041, "encrypted"),  # strong encryption
        (craft.UTF8 | 0x2000, "encrypted"),  # central directory encryption (masked headers)
        (craft.UTF8 | 0x0020, "patch"),
        (craft.UTF8 | 0x4000, "unknown"),
    ],
)
def test_c11_encryption_and_unknown_flags_are_refused(flags, match):
    with pytest.raises(UnsupportedEntry, match=match):
        ZipReader(build([Member("a.bin", b"1", flags=flags)]))


@pytest.mark.parametrize("method", [1, 9, 12, 14, 93, 95, 98, 99])
def test_c11_compression_methods_other_than_store_and_deflate_are_refused(method):
    # 99 is WinZip AES: the real method hides in an extra field outside any MAC.
    with pytest.raises(UnsupportedEntry, match="method"):
        ZipReader(build([Member("a.bin", b"1", method=method, payload=b"x")]))


# ---------------------------------------------------------------- multi-disk


@pytest.mark.parametrize("kwargs", [{"disk": 1}, {"cd_disk": 1}, {"count_disk": 0}], ids=["disk", "cd_disk", "count"])
def test_multi_disk_archives_are_refused(kwargs):
    with pytest.raises(UnsupportedEntry, match="multi-disk"):
        ZipReader(build([Member("a", b"1")], eocd_kwargs=kwargs))


def test_entry_on_another_disk_is_refused():
    with pytest.raises(UnsupportedEntry, match="disk"):
        ZipReader(build([Member("a", b"1", disk=1)]))


# ---------------------------------------------------------------- C8: counts and sizes


def test_c8_a_million_declared_entries_fail_fast_before_parsing():
    # A count over 65,535 needs the ZIP64 end record.
    data = build([Member("a", b"1")], zip64=True, eocd64_kwargs={"count": 1_000_000})
    f = CountingFile(data)
    start = time.perf_counter()
    with pytest.raises(LimitExceeded) as err:
        ZipReader(f)
    assert time.perf_counter() - start < 0.1
    assert err.value.limit == "max_entries"
    assert f.bytes_read <= 42 + 56  # only the end records were read


def test_c8_classic_count_over_a_lower_limit():
    members = [Member(f"{i}", b"") for i in range(50)]
    with pytest.raises(LimitExceeded, match="max_entries"):
        ZipReader(build(members), limits=DEFAULT_LIMITS.with_(max_entries=49))


def test_c8_central_directory_claiming_more_entries_than_fit_is_refused():
    with pytest.raises(ContainerError, match="claims 5000 entries"):
        ZipReader(build([Member("a", b"1")], count=5000))


def test_c8_central_directory_larger_than_the_limit_is_not_read():
    data = build([Member("a", b"1")], cd_size=100 * MiB)
    f = CountingFile(data)
    with pytest.raises(LimitExceeded, match="max_central_directory"):
        ZipReader(f)
    assert f.bytes_read <= 64


def test_c8_zip64_huge_entry_count_fails_fast():
    data = build([Member("a", b"1")], zip64=True, eocd64_kwargs={"count": 2**40})
    with pytest.raises(LimitExceeded, match="max_entries"):
        ZipReader(data)


def test_c8_forged_compressed_size_does_not_allocate_cpython_151307():
    # 160-byte archive, two same-name entries at offset 0 and a 2 GiB compress_size.
    forged = 0x7FFFFFFF
    m1 = Member("a", b"x", method=8, csize=forged, size=1, local_csize=forged)
    m2 = Member("a", b"x", method=8, csize=forged, size=1, local=False, offset=0)
    data = build([m1, m2])
    assert len(data) < 200
    tracemalloc.start()
    try:
        with pytest.raises(ContainerError):
            ZipReader(data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 * MiB


def test_c8_forged_compressed_size_single_entry_runs_into_central_directory():
    data = build([Member("a", b"x", method=8, csize=0x7FFFFFFF, size=1, local_csize=0x7FFFFFFF)])
    with pytest.raises(OverlappingEntries, match="central directory"):
        ZipReader(data)


def test_declared_entry_size_over_limit_is_refused():
    limits = DEFAULT_LIMITS.with_(max_entry_size=1000)
    with pytest.raises(LimitExceeded, match="max_entry_size") as err:
        ZipReader(build([Member("big", b"x" * 1001)]), limits=limits)
    assert err.value.value == 1001


def test_c3_total_declared_size_over_limit_is_refused():
    limits = DEFAULT_LIMITS.with_(max_total_size=2500)
    members = [Member(f"{i}", b"x" * 1000) for i in range(3)]
    with pytest.raises(LimitExceeded, match="max_total_size"):
        ZipReader(build(members), limits=limits)


def test_c3_ratio_bomb_of_deflated_zeros_is_refused_at_open():
    zeros = b"\0" * (10 * MiB)
    member = Member("bomb.bin", zeros, method=8)
    assert len(member.stored_bytes()) * 1000 < len(zeros)  # > 1000:1
    with pytest.raises(LimitExceeded, match="max_compression_ratio"):
        ZipReader(build([member]))


def test_c3_high_ratio_below_the_exempt_size_is_allowed():
    zeros = b"\0" * (DEFAULT_LIMITS.ratio_exempt_below - 1)
    with ZipReader(build([Member("small.json", zeros, method=8)])) as zr:
        assert zr.read("small.json") == zeros


def test_stored_entry_with_different_sizes_is_a_header_mismatch():
    with pytest.raises(HeaderMismatch, match="STORED"):
        ZipReader(build([Member("a", b"12345", csize=4)]))


# ---------------------------------------------------------------- C5: overlapping entries


def test_c5_fifield_overlapping_bomb_is_refused():
    data = craft.fifield_overlap(3, kernel_size=1 << 16)  # below the ratio exemption
    if sys.version_info < (3, 12) and sys.version_info[:3] <= (3, 11, 7):
        # The interpreter this project pins: zipfile does not notice (CVE-2024-0450).
        zf = zipfile.ZipFile(io.BytesIO(data))
        assert [len(zf.read(n)) for n in zf.namelist()][-1] == 1 << 16
    with pytest.raises(OverlappingEntries, match="overlap") as err:
        ZipReader(data)
    assert err.value.entry == "f0"


def test_c5_fifield_bomb_with_a_large_kernel_is_refused_too():
    with pytest.raises((OverlappingEntries, LimitExceeded)):
        ZipReader(craft.fifield_overlap(10, kernel_size=4 * MiB))


def test_c5_two_central_records_on_one_local_header_are_refused():
    data = build([Member("a", b"hello"), Member("b", b"hello", local=False, offset=0)])
    with pytest.raises(OverlappingEntries):
        ZipReader(data)


def test_c5_entry_overlapping_the_next_by_one_byte_is_refused():
    built = build_full([Member("a", b"hello"), Member("b", b"world")])
    # Claim one more byte of data for "a": it now eats the first byte of "b"'s header.
    data = build([Member("a", b"hello", csize=6, size=6, local_csize=6, local_size=6), Member("b", b"world")])
    assert len(data) == len(built.data)
    with pytest.raises(OverlappingEntries, match="overlaps 'b'"):
        ZipReader(data)


def test_c5_local_extra_field_that_pushes_data_into_the_next_entry_is_refused():
    # The central directory alone looks fine; the local extra length moves the data.
    m1 = Member("a", b"hello", local_extra=craft.extra_record(0xCAFE, b"z" * 40))
    built = build_full([m1, Member("b", b"world")])
    # Rebuild with the CD pointing "b" into the middle of "a"'s extra field.
    data = build([m1, Member("b", b"world", offset=built.offsets[0] + 30 + 1 + 10)])
    zr = ZipReader(data)  # 30 + name + 5 data bytes fit before "b": open cannot tell
    with pytest.raises(OverlappingEntries, match="local extra"):
        zr.read("a")


def test_c5_local_extra_growing_past_next_entry_detected_at_read():
    a = Member("a", b"hello", local_extra=craft.extra_record(0xCAFE, b"z" * 40))
    b = Member("b", b"world")
    built = build_full([a, b])
    data = bytearray(built.data)
    # Make the CD record of "b" claim its header sits 20 bytes earlier, inside a's extra.
    # The CD-only span of "a" (30 + 1 + 5 = 36 bytes) still fits, so open succeeds.
    cd_b = built.cd_offset + craft.CENTRAL.size + 1
    new_offset = built.offsets[1] - 20
    data[cd_b + 42 : cd_b + 46] = new_offset.to_bytes(4, "little")
    zr = ZipReader(bytes(data))
    with pytest.raises(OverlappingEntries, match="local extra"):
        zr.read("a")


# ---------------------------------------------------------------- stray bytes


def test_bytes_prepended_polyglot_are_refused():
    script = b"#!/bin/sh\necho pwned\nexit 0\n"
    data = build([Member("a", b"1")], prefix=script)
    # zipfile still opens it.
    assert zipfile.ZipFile(io.BytesIO(data)).read("a") == b"1"
    with pytest.raises(StrayBytes, match="before the first local header") as err:
        ZipReader(data)
    assert err.value.offset == 0


def test_bytes_appended_after_end_record_are_refused():
    data = build([Member("a", b"1")], suffix=b"appended")
    assert zipfile.ZipFile(io.BytesIO(data)).read("a") == b"1"
    with pytest.raises(StrayBytes, match="after the end") as err:
        ZipReader(data)
    assert err.value.offset == len(data) - len(b"appended")


def test_many_bytes_appended_are_refused_as_stray():
    data = build([Member("a", b"1")], suffix=b"\xaa" * 200_000)
    with pytest.raises(StrayBytes, match="appended") as err:
        ZipReader(data)
    assert err.value.offset == len(data)  # beyond our 64 KiB look-back: only "somewhere"


def test_zip_comment_is_refused():
    data = build([Member("a", b"1")], comment=b"hello")
    with pytest.raises(StrayBytes, match="comment"):
        ZipReader(data)


def test_zip_comment_length_past_end_of_file_is_refused():
    data = build([Member("a", b"1")], eocd_kwargs={"comment_len": 50})
    with pytest.raises(ContainerError):
        ZipReader(data)


def test_gap_between_central_directory_and_end_record_is_refused():
    with pytest.raises(StrayBytes, match="between the central directory"):
        ZipReader(build([Member("a", b"1")], between_cd_and_end=b"junk"))


def test_central_directory_offset_past_its_real_position_is_refused():
    built = build_full([Member("a", b"1")])
    with pytest.raises(ContainerError):
        ZipReader(build([Member("a", b"1")], cd_offset=built.cd_offset + 1))


def test_gap_between_entries_is_found_by_verify_layout():
    built = build_full([Member("a", b"1", after=b"HIDDEN"), Member("b", b"2")])
    zr = ZipReader(built.data)  # the central directory alone cannot see it
    assert zr.read("a") == b"1" and zr.read("b") == b"2"
    with pytest.raises(StrayBytes) as err:
        zr.verify_layout()
    assert err.value.offset == built.offsets[1] - len(b"HIDDEN")
    assert err.value.entry == "b"


def test_gap_before_central_directory_is_found_by_verify_layout():
    built = build_full([Member("a", b"1")], before_cd=b"HIDDEN")
    with pytest.raises(StrayBytes, match="central directory") as err:
        ZipReader(built.data).verify_layout()
    assert err.value.offset == built.cd_offset - 6


def test_empty_archive_with_prefix_is_refused():
    with pytest.raises(StrayBytes):
        ZipReader(b"junk" + craft.eocd(0, 0, 4))


@pytest.mark.parametrize("data", [b"", b"PK", b"\0" * 21, b"not a zip file at all" * 10])
def test_not_a_zip_is_a_container_error(data):
    with pytest.raises(ContainerError):
        ZipReader(data)


# ---------------------------------------------------------------- C6: header mismatches


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ({"local_name": b"b.bin"}, "names"),
        ({"local_name": b"a.binx"}, "names"),
        ({"local_method": 8}, "method"),
        ({"local_flags": 0}, "flags"),
        ({"local_crc": 1234}, "CRC-32"),
        ({"local_csize": 3}, "compressed size"),
        ({"local_size": 3}, "size"),
        ({"local_signature": 0x12345678}, "no local file header"),
    ],
)
def test_c6_local_header_disagreeing_with_central_directory(override, match):
    data = build([Member("a.bin", b"12345", **override), Member("z", b"")])
    zr = ZipReader(data)
    with pytest.raises(HeaderMismatch, match=match):
        zr.read("a.bin")
    with pytest.raises(HeaderMismatch):
        zr.verify_layout()


def test_c6_local_name_differs_zipfile_also_refuses():
    data = build([Member("good.txt", b"1", local_name=b"evil.txt")])
    with pytest.raises(zipfile.BadZipFile):
        zipfile.ZipFile(io.BytesIO(data)).read("good.txt")
    with pytest.raises(HeaderMismatch) as err:
        ZipReader(data).read("good.txt")
    assert "evil.txt" in str(err.value)


def test_c6_mismatch_is_found_by_open_stream_and_read_range_too():
    data = build([Member("a.bin", b"12345", local_crc=1), Member("z", b"")])
    zr = ZipReader(data)
    with pytest.raises(HeaderMismatch):
        zr.open("a.bin")
    with pytest.raises(HeaderMismatch):
        zr.read_range("a.bin", 0, 2)


# ---------------------------------------------------------------- C4: sizes smaller than real


def test_c4_stored_declared_size_smaller_than_real():
    real = b"A" * (1 * MiB)
    m = Member("a.bin", real, payload=real, size=10, csize=10, local_size=10, local_csize=10)
    # CRC is of the real content; only 10 bytes are declared. The rest is stray bytes.
    data = build([m])
    with pytest.raises(CorruptEntry, match="CRC"):
        ZipReader(data).read("a.bin")
    with pytest.raises(StrayBytes):
        ZipReader(data).verify_layout()


def test_c4_deflated_declared_size_smaller_than_real_stops_at_the_cap():
    real = b"\0" * (16 * MiB)
    m = Member("a.bin", real, method=8, size=10, local_size=10)
    data = build([m])
    zr = ZipReader(data)
    tracemalloc.start()
    try:
        with pytest.raises(CorruptEntry, match="more than the declared 10"):
            zr.read("a.bin")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 4 * MiB  # never inflated the 16 MiB


def test_c4_deflated_declared_size_larger_than_real():
    real = b"hello world" * 100
    m = Member("a.bin", real, method=8, size=len(real) + 1, local_size=len(real) + 1)
    with pytest.raises(CorruptEntry, match="declares"):
        ZipReader(build([m])).read("a.bin")


def test_c3_bomb_is_capped_by_max_entry_size_while_inflating():
    # Declared size equal to the cap; the stream holds more: stop at cap + 1.
    real = b"\0" * 300_000
    limits = DEFAULT_LIMITS.with_(max_entry_size=100_000)
    m = Member("a.bin", real, method=8, size=100_000, local_size=100_000)
    with pytest.raises(LimitExceeded, match="max_entry_size"):
        ZipReader(build([m]), limits=limits).read("a.bin")


# ---------------------------------------------------------------- corrupt data


def test_crc_mismatch_is_corrupt_entry():
    data = build([Member("a.bin", b"hello", crc=zlib.crc32(b"hellp"))])
    zr = ZipReader(data)
    with pytest.raises(CorruptEntry, match="CRC-32 mismatch") as err:
        zr.read("a.bin")
    assert err.value.entry == "a.bin"


def test_crc_mismatch_surfaces_at_eof_of_a_stream():
    payload = b"z" * (3 * MiB)
    data = build([Member("a.bin", payload, crc=1)])
    with ZipReader(data).open("a.bin") as stream:
        assert len(stream.read(1 * MiB)) == 1 * MiB
        with pytest.raises(CorruptEntry, match="CRC"):
            stream.read()


def test_crc_mismatch_in_deflated_entry():
    data = build([Member("a.json", b"[1,2,3]" * 50, method=8, crc=7)])
    with pytest.raises(CorruptEntry, match="CRC"):
        ZipReader(data).read("a.json")


def test_truncated_deflate_stream_is_corrupt():
    full = craft.deflate(b"abc" * 10_000)
    data = build([Member("a", b"abc" * 10_000, method=8, payload=full[: len(full) // 2])])
    with pytest.raises(CorruptEntry, match="truncated"):
        ZipReader(data).read("a")


def test_garbage_deflate_stream_is_corrupt():
    data = build([Member("a", b"abc", method=8, payload=b"\xff\xff\xff\xff")])
    with pytest.raises(CorruptEntry):
        ZipReader(data).read("a")


def test_bytes_after_end_of_deflate_stream_are_corrupt():
    payload = craft.deflate(b"abc") + b"SMUGGLED"
    data = build([Member("a", b"abc", method=8, payload=payload)])
    with pytest.raises(CorruptEntry, match="after the end"):
        ZipReader(data).read("a")


def test_empty_entry_with_zero_byte_deflate_payload_is_read_as_empty():
    data = build(
        [Member("empty.json", b"", method=8, payload=b""), Member("d/", method=8, payload=b"", external=craft.DIR_MODE)]
    )
    with ZipReader(data) as zr:
        assert zr.read("empty.json") == b""
        zr.verify()


def test_zero_byte_deflate_payload_claiming_content_is_corrupt():
    data = build([Member("a.json", b"content", method=8, payload=b"")])
    with pytest.raises(CorruptEntry, match="declares 7"):
        ZipReader(data).read("a.json")


def test_directory_entry_with_hidden_deflate_data_fails_verify():
    payload = craft.deflate(b"hidden")
    m = Member("d/", b"", method=8, payload=payload, external=craft.DIR_MODE)
    zr = ZipReader(build([m]))
    with pytest.raises(CorruptEntry):
        zr.verify()


# ---------------------------------------------------------------- data descriptors


def _dd_member(data: bytes, *, signature=True, zip64=False, method=8, **kw) -> Member:
    payload = craft.deflate(data) if method == 8 else data
    descriptor = craft.data_descriptor(zlib.crc32(data), len(payload), len(data), signature=signature, zip64=zip64)
    local_extra = craft.zip64_extra(0, 0) if zip64 else b""
    sizes = {"local_size": 0xFFFFFFFF, "local_csize": 0xFFFFFFFF} if zip64 else {}
    defaults = dict(
        method=method,
        flags=craft.UTF8 | 0x08,
        local_crc=0,
        local_size=0,
        local_csize=0,
        descriptor=descriptor,
        local_extra=local_extra,
    )
    defaults.update(sizes)
    defaults.update(kw)
    return Member("dd.bin", data, **defaults)  # type: ignore[arg-type]


@pytest.mark.parametrize("signature", [True, False])
@pytest.mark.parametrize("zip64", [False, True])
@pytest.mark.parametrize("method", [0, 8])
def test_data_descriptor_forms_are_read(signature, zip64, method):
    content = b"descriptor test " * 500
    data = build([_dd_member(content, signature=signature, zip64=zip64, method=method), Member("next", b"n")])
    with ZipReader(data) as zr:
        assert zr.read("dd.bin") == content
        zr.verify()


def test_data_descriptor_disagreeing_with_central_directory():
    content = b"x" * 1000
    bad = craft.data_descriptor(zlib.crc32(content) ^ 1, len(craft.deflate(content)), 1000)
    data = build([_dd_member(content, descriptor=bad), Member("next", b"n")])
    with pytest.raises(HeaderMismatch, match="data descriptor"):
        ZipReader(data).read("dd.bin")


def test_missing_data_descriptor_is_refused():
    content = b"x" * 1000
    data = build([_dd_member(content, descriptor=b""), Member("next", b"n")])
    with pytest.raises(OverlappingEntries):
        ZipReader(data)
    # With room after it (stray bytes), the descriptor is still checked at read.
    data = build([_dd_member(content, descriptor=b"", after=b"\0" * 16), Member("next", b"n")])
    with pytest.raises(HeaderMismatch, match="data descriptor"):
        ZipReader(data).read("dd.bin")


def test_data_descriptor_entry_with_wrong_nonzero_local_crc():
    content = b"x" * 1000
    data = build([_dd_member(content, local_crc=5)])
    with pytest.raises(HeaderMismatch):
        ZipReader(data).read("dd.bin")


# ---------------------------------------------------------------- ZIP64 structures


def test_zip64_extra_fields_in_central_directory_are_used():
    content = b"zip64 content"
    m = Member(
        "a.bin",
        content,
        size=0xFFFFFFFF,
        csize=0xFFFFFFFF,
        local_size=0xFFFFFFFF,
        local_csize=0xFFFFFFFF,
        cd_extra=craft.zip64_extra(len(content), len(content)),
        local_extra=craft.zip64_extra(len(content), len(content)),
    )
    with ZipReader(build([m], zip64=True)) as zr:
        assert zr.is_zip64
        assert zr.info("a.bin").size == len(content)
        assert zr.read("a.bin") == content
        zr.verify_layout()


def test_zip64_offset_in_extra_field():
    second = Member("b", b"2", offset=0xFFFFFFFF)
    built = build_full([Member("a", b"1"), second])
    second.cd_extra = craft.zip64_extra(built.offsets[1])
    with ZipReader(build([Member("a", b"1"), second])) as zr:
        assert zr.info("b").offset == built.offsets[1]
        assert zr.read("b") == b"2"


def test_saturated_size_without_zip64_extra_is_refused():
    with pytest.raises(ContainerError, match="ZIP64"):
        ZipReader(build([Member("a", b"1", size=0xFFFFFFFF, csize=0xFFFFFFFF)]))


def test_zip64_extra_too_short_is_refused():
    m = Member("a", b"1", size=0xFFFFFFFF, csize=0xFFFFFFFF, cd_extra=craft.zip64_extra(1))
    with pytest.raises(ContainerError, match="too short"):
        ZipReader(build([m]))


def test_malformed_extra_field_is_refused():
    with pytest.raises(ContainerError, match="extra"):
        ZipReader(build([Member("a", b"1", cd_extra=b"\x01\x00\x10\x00abc")]))


def test_duplicate_extra_records_are_refused():
    extra = craft.extra_record(0x5455, b"\x01abcd") * 2
    with pytest.raises(ContainerError, match="twice"):
        ZipReader(build([Member("a", b"1", cd_extra=extra)]))


def test_zip64_end_record_disagreeing_with_classic_record_is_refused():
    data = build(
        [Member("a", b"1"), Member("b", b"2")], zip64=True, saturate=False, eocd_kwargs={}, eocd64_kwargs={"count": 2}
    )
    ZipReader(data)  # consistent and unsaturated: fine
    built = build_full([Member("a", b"1"), Member("b", b"2")])
    # Classic record says 1 entry, ZIP64 record 2: a non-ZIP64 reader sees another archive.
    bad = build([Member("a", b"1"), Member("b", b"2")], zip64=True, saturate=False, count=2, eocd64_kwargs={"count": 2})
    assert built.data != bad
    tampered = bytearray(bad)
    tampered[-12:-10] = (1).to_bytes(2, "little")  # classic total entries
    tampered[-14:-12] = (1).to_bytes(2, "little")  # classic entries on this disk
    with pytest.raises(ContainerError, match="disagrees"):
        ZipReader(bytes(tampered))


def test_zip64_extensible_data_sector_is_refused():
    data = build([Member("a", b"1")], zip64=True, eocd64_kwargs={"extensible": b"x" * 8})
    with pytest.raises(UnsupportedEntry, match="extensible"):
        ZipReader(data)


def test_zip64_locator_pointing_nowhere_is_refused():
    data = build([Member("a", b"1")], zip64=True, locator_kwargs={"eocd64_offset": 3})
    with pytest.raises(ContainerError):
        ZipReader(data)


def test_zip64_locator_multi_disk_is_refused():
    data = build([Member("a", b"1")], zip64=True, locator_kwargs={"total": 2})
    with pytest.raises(UnsupportedEntry, match="multi-disk"):
        ZipReader(data)


# ---------------------------------------------------------------- central directory structure


def test_more_records_than_declared_is_refused():
    with pytest.raises(ContainerError, match="after its 1 declared"):
        ZipReader(build([Member("a", b"1"), Member("b", b"2")], count=1))


def test_bad_central_directory_signature_is_refused():
    with pytest.raises(ContainerError, match="signature"):
        ZipReader(build([Member("a", b"1", cd_signature=0x02014B51)]))


def test_central_record_running_past_the_directory_is_refused():
    m = Member("a", b"1", comment=b"c" * 10)
    built = build_full([m])
    with pytest.raises(ContainerError):
        ZipReader(build([Member("a", b"1", comment=b"c" * 10)], cd_size=built.cd_size - 5))


def test_entry_comment_is_ignored():
    assert ZipReader(build([Member("a", b"1", comment=b"note")])).read("a") == b"1"


# ---------------------------------------------------------------- API behaviour


def test_missing_entry_raises_entry_not_found():
    zr = ZipReader(build([Member("a", b"1")]))
    for call in (zr.info, zr.read, zr.open, zr.data_offset):
        with pytest.raises(EntryNotFound):
            call("nope")
    with pytest.raises(EntryNotFound):
        zr.read_range("nope", 0, 0)
    assert "a" in zr and "nope" not in zr


def test_read_range_of_deflated_entry_is_unsupported():
    zr = ZipReader(build([Member("a.json", b"[]" * 100, method=8)]))
    with pytest.raises(UnsupportedEntry, match="STORED"):
        zr.read_range("a.json", 0, 1)


@pytest.mark.parametrize(("start", "end"), [(-1, 2), (3, 2), (0, 6)])
def test_read_range_outside_the_entry_is_a_value_error(start, end):
    zr = ZipReader(build([Member("a", b"12345")]))
    with pytest.raises(ValueError):
        zr.read_range("a", start, end)


def test_all_errors_are_arf_errors():
    for cls in (
        UnsafePath,
        NameCollision,
        OverlappingEntries,
        HeaderMismatch,
        StrayBytes,
        UnsupportedEntry,
        CorruptEntry,
        EntryNotFound,
        LimitExceeded,
    ):
        assert issubclass(cls, ArfError)
