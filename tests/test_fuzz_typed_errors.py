"""Issue 10: every decoder, fed mutated real bytes, lets only `arfsec.errors` types escape.

One mutation strategy (flip, insert, delete, truncate, splice a hostile token) over a seed of
real bytes per decoder: the zip reader (every entry read), the AAU batch, reference and live
decoders, glTF (every mesh primitive and accessor decoded), strict JSON, the ARF document,
dense and sparse tensors and PNG. `ArfError` is the only acceptable exception: a `ValueError`,
`IndexError`, `UnicodeError` or numpy error escaping is a finding.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arfsec._internal import strictjson
from arfsec.codec import load_gltf
from arfsec.codec.png import png_info
from arfsec.codec.tensor import decode_sparse_weights, decode_tensor, encode_sparse_weights, encode_tensor
from arfsec.container import ZipReader
from arfsec.errors import ArfError
from arfsec.limits import Limits, MiB
from arfsec.model import parse_document
from arfsec.stream import LiveParser, decode_stream, decode_track
from tests._hypothesis import examples
from tests.codec.gltf_factory import glb, triangle
from tests.model.factory import document
from tests.stream.helpers import CONFIG, blend, joint, landmark, texture

# Small enough that a mutated length cannot make a case slow, large enough for real inputs.
LIMITS = Limits(max_entry_size=64 * MiB, max_total_size=128 * MiB, max_gltf_decoded_bytes=64 * MiB,
                max_tensor_elements=1 << 22, max_aau_units=100_000)
HOSTILE = [b"\x00", b"\xff", b"\xff\xff\xff\x7f", b"\x00\x00\x00\x80", b'"\\ud800"', b"NaN", b"1e999", b"[" * 70,
           b"\xed\xa0\x80", b"-0", b"99999999999999999999", b"\x80\x00\x00\x00", b"PK\x03\x04", b"glTF"]


@st.composite
def mutated(draw: st.DrawFn, seed: bytes) -> bytes:
    data = bytearray(seed)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "truncate", "token", "word"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete" and data:
            del data[at : at + draw(st.integers(1, 16))]
        elif op == "truncate":
            del data[at:]
        elif op == "token":
            data[at:at] = draw(st.sampled_from(HOSTILE))
        elif op == "word" and len(data) >= at + 4:
            data[at : at + 4] = draw(st.sampled_from([b"\x00\x00\x00\x00", b"\xff\xff\xff\xff",
                                                     b"\x00\x00\x00\x80", b"\x01\x00\x00\x00"]))
    return bytes(data)


def only_typed(decode: Callable[[bytes], Any], data: bytes) -> None:
    with contextlib.suppress(ArfError):
        decode(data)


# --- decoders ----------------------------------------------------------------------------------
def zip_all(data: bytes) -> None:
    with ZipReader(data, limits=LIMITS) as r:
        r.verify_layout()
        for n in r.names():
            r.read(n)


def gltf_all(data: bytes) -> None:
    gl = load_gltf(data, limits=LIMITS)
    for m in range(len(gl.json.get("meshes") or [])):
        gl.mesh_primitives(m)
        gl.morph_target_names(m)
    for a in range(gl.accessor_count):
        gl.accessor(a)
    gl.images()


def stream_all(data: bytes) -> None:
    for decode in (lambda d: decode_stream(d, limits=LIMITS), lambda d: decode_track(d, limits=LIMITS)):
        with contextlib.suppress(ArfError):
            decode(data)
    parser = LiveParser(limits=LIMITS)
    for k in range(0, len(data), 7):
        parser.feed(data[k : k + 7])


def json_all(data: bytes) -> None:
    strictjson.loads(data, limits=LIMITS)


def document_all(data: bytes) -> None:
    for mode in ("strict", "lenient"):
        with contextlib.suppress(ArfError):
            parse_document(data, mode=mode, limits=LIMITS)  # type: ignore[arg-type]


def tensor_all(data: bytes) -> None:
    with contextlib.suppress(ArfError):
        decode_tensor(data, limits=LIMITS, lenient=True)
    decode_sparse_weights(data, limits=LIMITS)


# --- seeds -------------------------------------------------------------------------------------
def _sample_entry(small_sample: Path, name: str) -> bytes:
    with ZipReader(small_sample) as r:
        return r.read(name)


def _stream_seed() -> bytes:
    from arfsec.stream import encode_stream

    return encode_stream([CONFIG, blend(1), joint(2), landmark(3), texture(4), blend(5, conf=True)])


# ARF_FUZZ_EXAMPLES=5000 for a longer hunt (1,500 per decoder found nothing after the fixes of issue 10).
# The fast profile (make test-fast) runs a sixth of the 150, like every property (tests/_hypothesis.py).
SETTINGS = settings(max_examples=int(os.environ.get("ARF_FUZZ_EXAMPLES", examples(150))), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def test_zip_reader_fuzz(small_sample: Path) -> None:
    seed = small_sample.read_bytes()[-4096:]  # tail: the central directory and EOCD
    head = small_sample.read_bytes()

    @SETTINGS
    @given(st.data())
    def run(data: st.DataObject) -> None:
        # Mutate near the end (central directory) or anywhere in a small package.
        tail = data.draw(mutated(seed))
        only_typed(zip_all, head[: len(head) - len(seed)] + tail)

    run()


@SETTINGS
@given(mutated(_stream_seed()))
def test_aau_stream_fuzz(data: bytes) -> None:
    only_typed(stream_all, data)


def _glb_seed() -> bytes:
    doc, bin_data = triangle()
    doc["meshes"][0]["primitives"][0]["targets"] = [{"POSITION": 0}]
    doc["meshes"][0]["extras"] = {"targetNames": ["a"]}
    doc["accessors"].append({"bufferView": 0, "componentType": 5121, "count": 4, "type": "VEC4", "normalized": True,
                             "sparse": {"count": 1, "indices": {"bufferView": 1, "componentType": 5123},
                                        "values": {"bufferView": 0}}})
    doc["skins"] = [{"joints": [0]}]
    return glb(doc, bin_data)


@SETTINGS
@given(mutated(_glb_seed()))
def test_gltf_fuzz(data: bytes) -> None:
    only_typed(gltf_all, data)


def test_gltf_fuzz_on_a_real_mesh(small_sample: Path) -> None:
    seed = _sample_entry(small_sample, "meshes/body_low.glb")

    @SETTINGS
    @given(mutated(seed[:2048]))
    def run(head: bytes) -> None:
        only_typed(gltf_all, head + seed[2048:])

    run()


@SETTINGS
@given(mutated(json.dumps({"a": [1, 2.5, "x\\u00e9", {"b": None, "c": True}], "d": "\\ud83d\\ude00"}).encode()))
def test_json_fuzz(data: bytes) -> None:
    only_typed(json_all, data)


@SETTINGS
@given(mutated(json.dumps(document()).encode()))
def test_document_fuzz(data: bytes) -> None:
    only_typed(document_all, data)


@SETTINGS
@given(st.sampled_from([encode_tensor(np.arange(12, dtype=np.float32).reshape(3, 4)),
                        encode_tensor(np.arange(6, dtype=np.uint16)),
                        encode_sparse_weights(3, 2, np.array([0, 3, 5]), np.ones(3, np.float32))]).flatmap(mutated))
def test_tensor_fuzz(data: bytes) -> None:
    only_typed(tensor_all, data)


def test_png_fuzz(small_sample: Path) -> None:
    seed = _sample_entry(small_sample, "textures/skin_base.png")

    @SETTINGS
    @given(mutated(seed[:1024]))
    def run(head: bytes) -> None:
        only_typed(png_info, head + seed[1024:])

    run()


@pytest.mark.parametrize("name", ["meshes/body_low.glb", "arf.json"])
def test_seeds_decode(small_sample: Path, name: str) -> None:
    # The seeds are valid, so a fuzz run starts from inputs that reach the deep checks.
    data = _sample_entry(small_sample, name)
    (gltf_all if name.endswith(".glb") else document_all)(data)
