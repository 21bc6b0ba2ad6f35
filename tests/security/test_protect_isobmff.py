"""Protected items in the ISOBMFF form (issue 17 item 4, the item half): the same AEAD records as
in the zip form. Protect, unprotect, tracks add and the other rewriters read an ISOBMFF package
through its zip form and write it back in the ISOBMFF form, in the layout it had (plain or
fragmented); the keys open it exactly as they open the zip form."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from arfsec import Avatar, IsobmffReader, Package, convert_package
from arfsec.container import ZipReader
from arfsec.security import protect_package, unprotect_package
from arfsec.security.contentkeys import KeyRing
from arfsec.tracks import add_track
from tests.security.helpers import VERIFIER


@pytest.fixture(params=["plain", "fragmented"])
def mp4(request: pytest.FixtureRequest, animated_sample: Path, tmp_path: Path) -> Path:
    out = tmp_path / "avatar.mp4"
    convert_package(animated_sample, out, fragmented=request.param == "fragmented")
    return out


def _layout(path: Path) -> bool:
    with IsobmffReader(path) as r:
        return r.fragmented


def test_protect_and_unprotect_keep_the_isobmff_form_and_its_layout(mp4: Path, animated_sample: Path,
                                                                   tmp_path: Path) -> None:
    fragmented = _layout(mp4)
    paid = tmp_path / "paid.mp4"
    result = protect_package(mp4, paid, "lod:high_quality", recipients=[VERIFIER.public_key])
    assert result.items and _layout(paid) == fragmented
    with Package.open(paid) as pkg:
        assert isinstance(pkg.reader, IsobmffReader)
        protected = {d.uri for d in pkg.document.data if d.protection is not None}
        ring = KeyRing.from_document(pkg.document, VERIFIER)
    assert protected == {p.uri for p in result.items}
    with ZipReader(animated_sample) as clear, IsobmffReader(paid) as r:
        assert all(r.read(u) != clear.read(u) for u in protected)  # the items are ciphertext
    got = Avatar.load(paid, lod="high_quality", keys=ring)
    want = Avatar.load(animated_sample, lod="high_quality")
    assert [m.positions.tobytes() for m in got.meshes] == [m.positions.tobytes() for m in want.meshes]
    clear_mp4 = tmp_path / "clear.mp4"
    unprotect_package(paid, clear_mp4, ring)
    assert _layout(clear_mp4) == fragmented
    back = tmp_path / "back.arf"
    convert_package(clear_mp4, back)
    assert back.read_bytes() == animated_sample.read_bytes()  # nothing lost on the way
    assert sorted(p.name for p in tmp_path.iterdir()) == ["avatar.mp4", "back.arf", "clear.mp4", "paid.mp4"]


def test_a_track_added_to_the_isobmff_form_becomes_a_track(mp4: Path, animated_sample: Path) -> None:
    with ZipReader(animated_sample) as r:
        stream = r.read("animations/face.aau")
    add_track(mp4, "again", stream, sequences=[("grin", 0, 30)])
    with IsobmffReader(mp4) as r:
        t = r.track("animations/again.aau")
        assert r.read("animations/again.aau") == stream and t.sequences["grin"][1] > 0
    copy = mp4.with_name("copy.mp4")
    shutil.copyfile(mp4, copy)
    assert _layout(copy) == _layout(mp4)
