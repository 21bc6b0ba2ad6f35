"""Mutated documents and items inside a well-formed zip: only typed errors, never a crash.

The container fuzz (tests/container/test_fuzz.py) breaks the zip itself; here the zip is
valid and what it holds is hostile, which is what reaches the model, codecs and loader.
"""

from __future__ import annotations

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arfsec.avatar import Avatar
from arfsec.container import ZipReader, write_package
from arfsec.errors import ArfError
from arfsec.package import Package
from arfsec.validate import validate_package
from tests._hypothesis import examples


def _entries(path):
    with ZipReader(path) as r:
        return {n: r.read(n) for n in r.names()}


def _json_mutations():
    scalars = st.one_of(st.none(), st.booleans(), st.integers(-3, 10**6), st.floats(allow_nan=False, width=32),
                        st.text(max_size=8), st.lists(st.integers(-2, 70), max_size=4))
    return st.lists(st.tuples(st.integers(0, 10**6), scalars), min_size=1, max_size=4)


def _mutate(obj, picks):
    """Replace values at pseudo-random paths of a JSON tree."""
    for seed, value in picks:
        cur = obj
        path = []
        for _ in range(8):
            if isinstance(cur, dict) and cur:
                key = sorted(cur)[seed % len(cur)]
            elif isinstance(cur, list) and cur:
                key = seed % len(cur)
            else:
                break
            path.append((cur, key))
            cur = cur[key]
            seed //= 7
        if path:
            parent, key = path[-1]
            parent[key] = value
    return obj


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(picks=_json_mutations())
def test_mutated_documents_give_typed_errors_only(small_sample, tmp_path_factory, picks):
    entries = _entries(small_sample)
    doc = _mutate(json.loads(entries["arf.json"]), picks)
    entries["arf.json"] = json.dumps(doc).encode()
    path = tmp_path_factory.mktemp("fuzz") / "m.arf"
    write_package(path, entries)
    report = validate_package(path)  # never raises: everything is a problem in the report
    try:
        with Package.open(path) as pkg:
            for asset in pkg.document.structure.assets:
                for lod in range(len(asset.lods)):
                    Avatar.load(pkg, asset=asset.id, lod=lod)
        loaded = True
    except ArfError:
        loaded = False
    # The validator and the loader must agree: what validates, loads.
    assert loaded or not report.ok, report


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(entry=st.sampled_from(["meshes/body_low.glb", "data/body_low_weights.bin", "data/skeleton_ibm.bin"]),
       at=st.integers(0, 10**6), value=st.integers(0, 255), cut=st.booleans())
def test_mutated_items_give_typed_errors_only(small_sample, tmp_path_factory, entry, at, value, cut):
    entries = _entries(small_sample)
    data = bytearray(entries[entry])
    if cut:
        data = data[: at % max(1, len(data))]
    else:
        data[at % len(data)] = value
    entries[entry] = bytes(data)
    path = tmp_path_factory.mktemp("fuzz") / "i.arf"
    write_package(path, entries)
    report = validate_package(path)
    try:
        Avatar.load(path, lod="low_quality")
        loaded = True
    except ArfError:
        loaded = False
    assert loaded or not report.ok, report
