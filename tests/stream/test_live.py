"""LiveParser: incremental delivery, bounded buffering, truncation at close, fail-closed."""

from __future__ import annotations

import pytest

from arfsec.errors import LimitExceeded, StreamError
from arfsec.stream import LiveParser, Unit, UnknownUnit, decode_stream, encode_stream, encode_unit
from tests.stream.helpers import CONFIG, blend, every_shape, joint, live_units


def test_units_arrive_as_their_last_byte_does() -> None:
    units: list[Unit] = [CONFIG, blend(1), joint(2)]
    parts = [encode_unit(u) for u in units]
    data = b"".join(parts)
    p = LiveParser()
    ends = {sum(map(len, parts[: k + 1])) for k in range(len(parts))}
    seen = []
    for i in range(len(data)):
        got = p.feed(data[i : i + 1])
        if i + 1 in ends:
            assert len(got) == 1
            seen += got
        else:
            assert got == []
    p.close()
    assert seen == units
    assert p.offset == len(data) and p.buffered == 0


@pytest.mark.parametrize("sizes", [[1], [2], [7], [1, 50, 3], [10_000]])
def test_any_chunking_gives_the_whole_stream_units(sizes: list[int]) -> None:
    units = [CONFIG, *every_shape(1), *every_shape(2)]
    data = encode_stream(units)
    assert live_units(data, sizes) == decode_stream(data).units == units


def test_over_cap_length_refused_at_the_header() -> None:
    # A unit declaring 1 MiB + 1 bytes: refused once its 5 header bytes are in, before any
    # payload is buffered.
    p = LiveParser(max_unit_size=1 << 20)
    p.feed(encode_unit(CONFIG))
    header = bytes([0x02]) + ((1 << 20) + 1).to_bytes(4, "big")
    for b in header[:4]:
        assert p.feed(bytes([b])) == []
    assert p.buffered == 4
    with pytest.raises(LimitExceeded) as info:
        p.feed(header[4:])
    assert info.value.limit == "max_aau_payload"
    assert "byte offset 50" in str(info.value)  # the length field of the unit at 49
    assert p.buffered <= 5
    with pytest.raises(LimitExceeded):  # stays failed
        p.feed(b"\0" * 100)


def test_cap_applies_in_large_chunks_too() -> None:
    p = LiveParser(max_unit_size=16)
    data = encode_stream([CONFIG])  # 44-byte payload > 16
    with pytest.raises(LimitExceeded):
        p.feed(data)


def test_buffer_bounded_by_one_unit() -> None:
    units = [CONFIG] + [joint(t, n=20) for t in range(20)]
    data = encode_stream(units)
    p = LiveParser()
    peak = 0
    for i in range(0, len(data), 97):
        p.feed(data[i : i + 97])
        peak = max(peak, p.buffered)
    p.close()
    assert peak < len(encode_unit(units[1]))


def test_close_reports_where_the_incomplete_unit_starts() -> None:
    data = encode_stream([CONFIG, blend(1)])
    for cut in (len(data) - 1, 49 + 3, 49 + 5):
        p = LiveParser()
        p.feed(data[:cut])
        with pytest.raises(StreamError) as info:
            p.close()
        assert info.value.offset == 49  # the blendshape unit after the 49-byte CONFIG
        with pytest.raises(StreamError):
            p.close()


def test_errors_are_sticky_and_close_is_final() -> None:
    p = LiveParser()
    with pytest.raises(StreamError) as info:
        p.feed(encode_unit(blend(1)))  # sample before CONFIG
    assert info.value.offset == 0
    with pytest.raises(StreamError):
        p.feed(encode_unit(CONFIG))
    q = LiveParser()
    q.feed(encode_unit(CONFIG))
    q.close()
    with pytest.raises(ValueError):
        q.feed(b"")


def test_reports_are_bounded() -> None:
    junk = encode_stream([UnknownUnit(9, -1, b"x")] * 50)
    p = LiveParser(report_cap=10)
    assert p.feed(encode_unit(CONFIG) + junk) == [CONFIG]
    assert p.skipped_count == 50 and p.warning_count == 50 and len(p.warnings) == 10
    k = LiveParser(keep_unknown=True)
    got = k.feed(encode_unit(CONFIG) + junk)
    assert len(got) == 51 and isinstance(got[1], UnknownUnit) and got[1].offset == 49
    assert p.config == CONFIG
