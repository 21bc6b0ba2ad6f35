"""C10: truncated or mutated packages give a typed ArfError or success, never anything else.

Also bounded: every example must finish quickly (no hang) and without large allocations.
"""

from __future__ import annotations

import io
import time
import tracemalloc
import zlib

from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from arfsec.container import ZipReader, ZipWriter
from arfsec.errors import ArfError
from arfsec.limits import MiB
from tests._hypothesis import examples
from tests.container import craft


def _valid_package() -> bytes:
    buf = io.BytesIO()
    w = ZipWriter(buf)
    w.add("arf.json", b'{"preamble": {"signature": "ARF"}, "data": []}' * 20)
    w.add("animations/index.json", b'[{"name": "smile", "start": 0, "end": 10}]')
    w.add("d/", b"")
    w.add("d/weights.bin", bytes(range(256)) * 8)
    w.add("meshes/body.glb", b"glTF" + bytes(1000))
    w.close()
    return buf.getvalue()


def _descriptor_package() -> bytes:
    content = b"descriptor " * 300
    payload = craft.deflate(content)
    dd = craft.data_descriptor(zlib.crc32(content), len(payload), len(content))
    member = craft.Member(
        "dd.txt", content, method=8, flags=0x808, local_crc=0, local_size=0, local_csize=0, descriptor=dd
    )
    return craft.build([member, craft.Member("x.bin", b"x" * 100)])


BASES = [_valid_package(), _descriptor_package()]


def _exercise(data: bytes) -> None:
    """Everything a client might do with an archive; only ArfError may escape."""
    start = time.perf_counter()
    try:
        with ZipReader(data) as zr:
            for info in zr.entries:
                try:
                    zr.read(info.name)
                    if info.is_stored and info.size:
                        zr.read_range(info.name, 0, min(info.size, 7))
                    with zr.open(info.name) as stream:
                        while stream.read(4096):
                            pass
                except ArfError:
                    pass
            zr.verify_layout()
            zr.verify()
    except ArfError:
        pass
    assert time.perf_counter() - start < 2.0


COMMON = settings(
    max_examples=examples(200),
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)


@seed(20240501)
@COMMON
@given(base=st.sampled_from(BASES), cut=st.integers(min_value=0, max_value=10_000))
def test_truncated_archives(base, cut):
    _exercise(base[: cut % (len(base) + 1)])


@seed(20240502)
@COMMON
@given(
    base=st.sampled_from(BASES),
    edits=st.lists(st.tuples(st.integers(min_value=0), st.integers(0, 255)), min_size=1, max_size=8),
)
def test_mutated_archives(base, edits):
    data = bytearray(base)
    for pos, value in edits:
        data[pos % len(data)] = value
    _exercise(bytes(data))


@seed(20240503)
@COMMON
@given(
    base=st.sampled_from(BASES),
    pos=st.integers(min_value=0),
    blob=st.binary(min_size=1, max_size=64),
    delete=st.integers(min_value=0, max_value=64),
)
def test_spliced_archives(base, pos, blob, delete):
    at = pos % len(base)
    _exercise(base[:at] + blob + base[at + delete :])


@seed(20240504)
@COMMON
@given(
    base=st.sampled_from(BASES),
    field_pos=st.integers(min_value=0),
    value=st.sampled_from([0, 1, 0x7FFF, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF]),
    width=st.sampled_from([2, 4]),
)
def test_extreme_field_values(base, field_pos, value, width):
    # Sizes, counts and offsets set to boundary values: the forged-size family (#151307).
    data = bytearray(base)
    at = field_pos % (len(data) - width)
    data[at : at + width] = (value & ((1 << (8 * width)) - 1)).to_bytes(width, "little")
    tracemalloc.start()
    try:
        _exercise(bytes(data))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8 * MiB
