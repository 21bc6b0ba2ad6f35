"""Issue 10: a glTF asset's decoded total is bounded, not only each accessor."""

from __future__ import annotations

import json

import numpy as np
import pytest

from arfsec.codec import load_gltf
from arfsec.errors import LimitExceeded
from arfsec.limits import DEFAULT_LIMITS, Limits, MiB
from tests.bounds import refused_cheaply
from tests.codec.gltf_factory import add_accessor, add_view, glb, triangle

MAX_COUNT = DEFAULT_LIMITS.max_gltf_accessor_count


def zero_filled_bomb() -> bytes:
    """Two accessors without bufferView, each just under max_gltf_accessor_bytes: 1.6 GiB."""
    count = MAX_COUNT  # 67M VEC3 float32 = 805 MB each, under the 1 GiB per-accessor cap
    doc = {
        "asset": {"version": "2.0"},
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "mode": 0}]}],
        "accessors": [{"componentType": 5126, "count": count, "type": "VEC3"}] * 2,
    }
    return glb(doc, raw_json=json.dumps(doc, separators=(",", ":")).encode())


def test_264_byte_glb_asking_for_1_6_gib_is_refused_before_allocating() -> None:
    data = zero_filled_bomb()
    assert len(data) < 300
    err = refused_cheaply(LimitExceeded, lambda: load_gltf(data, where="meshes/bomb.glb"))
    assert err.limit == "max_gltf_expansion"
    assert "meshes/bomb.glb" in str(err) and str(2 * MAX_COUNT * 12) in str(err)


def test_one_accessor_shared_by_many_primitives_counts_each_decode() -> None:
    # 40 primitives decoding the same 1 MiB-backed accessor: real bytes, each decode a new array.
    doc, bin_data = triangle()
    n = 1 << 16
    view, bin_data = add_view(doc, bin_data, np.zeros((n, 4), "<f4").tobytes())
    acc = add_accessor(doc, bufferView=view, componentType=5126, count=n, type="VEC4")
    pos_view, bin_data = add_view(doc, bin_data, np.zeros((n, 3), "<f4").tobytes())
    pos = add_accessor(doc, bufferView=pos_view, componentType=5126, count=n, type="VEC3")
    doc["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos, "COLOR_0": acc}, "mode": 0}] * 40}]
    data = glb(doc, bin_data)
    limits = Limits(expansion_exempt_below=1 * MiB, max_gltf_expansion=16.0)
    err = refused_cheaply(LimitExceeded, lambda: load_gltf(data, limits=limits))
    assert err.limit == "max_gltf_expansion"
    # The same asset inside the ratio loads, and its plan says what decoding costs.
    asset = load_gltf(data)
    assert asset.planned_bytes == 40 * n * (16 + 12) + 36 + 6
    asset.mesh_primitives(0)
    assert asset.decoded_bytes == 40 * n * 12  # COLOR_0 is planned for, decoded only on request


def test_decoding_the_same_accessor_again_and_again_meets_the_ceiling() -> None:
    doc, bin_data = triangle()
    n = 1 << 16
    view, bin_data = add_view(doc, bin_data, np.zeros((n, 4), "<f4").tobytes())
    acc = add_accessor(doc, bufferView=view, componentType=5126, count=n, type="VEC4")
    data = glb(doc, bin_data)
    asset = load_gltf(data, limits=Limits(expansion_exempt_below=4 * MiB))
    with pytest.raises(LimitExceeded) as e:
        for _ in range(1000):
            asset.accessor(acc)
    assert e.value.limit == "max_gltf_expansion"
    assert asset.decoded_bytes <= DEFAULT_LIMITS.max_gltf_expansion * len(data)


def test_absolute_ceiling_is_named_when_the_ratio_allows_more() -> None:
    limits = Limits(max_gltf_decoded_bytes=1 * MiB, max_gltf_expansion=1e9)
    with pytest.raises(LimitExceeded) as e:
        load_gltf(zero_filled_bomb(), limits=limits)
    assert e.value.limit == "max_gltf_decoded_bytes"
