"""The public surface of arfsec.stream and its import boundary (STYLE.md section 7)."""

from __future__ import annotations

import ast
import doctest
import importlib
import subprocess
import sys
from pathlib import Path

import arfsec.stream
from arfsec.stream import layout

STREAM_DIR = Path(arfsec.stream.__file__).parent


def test_exported_members_are_pinned() -> None:
    assert sorted(arfsec.stream.__all__) == [
        "BlendshapeUnit",
        "ConfigUnit",
        "DecodeResult",
        "JointRun",
        "JointUnit",
        "KindTrack",
        "LandmarkRun",
        "LandmarkUnit",
        "LiveParser",
        "Run",
        "SampleUnit",
        "StreamConstraints",
        "StreamWarning",
        "TextureUnit",
        "Track",
        "Unit",
        "UnknownUnit",
        "WeightRun",
        "decode_stream",
        "decode_track",
        "decode_unit",
        "encode_stream",
        "encode_unit",
        "unit_from_json",
        "unit_offsets",
        "unit_to_json",
        "units_from_json",
        "units_to_json",
    ]
    for name in arfsec.stream.__all__:
        assert hasattr(arfsec.stream, name)


def test_stream_never_imports_model_or_container() -> None:
    for path in STREAM_DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert not name.startswith(("arfsec.model", "arfsec.container")), (path, name)
    code = (
        "import sys, arfsec.stream; "
        "bad = [m for m in sys.modules if m.startswith(('arfsec.model', 'arfsec.container'))]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_layout_matches_the_documented_bytes() -> None:
    # ARF-RESEARCH.md 4.2: "type 2 is encoded as 0x04"; 4.3 head is 9 bytes.
    assert layout.header_byte(layout.JOINT) == 0x04
    assert layout.HEADER_SIZE == 5 and layout.SAMPLE_HEAD_SIZE == 9
    assert layout.entry_size(layout.JOINT, layout.JOINT_VELOCITY) == 2 + 64 + 64
    assert layout.entry_size(layout.LANDMARK, 0xE0) == 2 + 12 + 4 + 4
    assert layout.entry_size(layout.TEXTURE, 0) == layout.entry_size(layout.BLENDSHAPE, 0) == 6
    assert layout.unit_dtype(layout.BLENDSHAPE, 0, 2).itemsize == 5 + 9 + 12


def test_docstring_examples_run() -> None:
    for name in ("units", "codec", "live", "batch", "jsonform", "layout"):
        module = importlib.import_module(f"arfsec.stream.{name}")
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.failed == 0, name
    assert doctest.testmod(arfsec.stream).failed == 0


def test_unit_offsets_are_where_each_unit_starts() -> None:
    from arfsec.stream import BlendshapeUnit, ConfigUnit, encode_stream, encode_unit, unit_offsets

    units = [ConfigUnit(0, "urn:arfsec:framework:arkit:blendshapes:52", 30.0),
             BlendshapeUnit(0, 0, [1, 2], [0.5, 0.25]), BlendshapeUnit(1, 0, [3], [1.0])]
    sizes = [len(encode_unit(u)) for u in units]
    assert unit_offsets(encode_stream(units)) == [0, sizes[0], sizes[0] + sizes[1]]
    assert unit_offsets(b"") == []
