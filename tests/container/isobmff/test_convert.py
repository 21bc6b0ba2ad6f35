"""zip -> ISOBMFF -> zip on real packages: the sample (with animation tracks) and every shared
asset imported; the ISOBMFF form opens through Package, Avatar, `arf inspect|validate`."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from arfsec import Avatar, IsobmffReader, Package, UsageError, convert_package
from arfsec.cli import app
from arfsec.container import ZipReader
from arfsec.container.isobmff.detect import open_container
from arfsec.errors import ContainerError, IsobmffError
from arfsec.sample.build import SampleOptions, generate_sample
from arfsec.validate import validate_package
from tests.conftest import CountingFile, shared_path


@pytest.fixture(scope="module")
def animated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("conv") / "avatar.arf"
    generate_sample(path, SampleOptions(vertices=3000, seed=5, animation=True))
    return path


def _entries(path: Path) -> dict[str, bytes]:
    with open_container(path) as r:
        return {e.name: r.read(e.name) for e in r.entries if not e.is_dir}


def _round_trip(src: Path, tmp: Path) -> tuple[Path, Path]:
    mp4, back = tmp / "a.mp4", tmp / "back.arf"
    assert convert_package(src, mp4).target == "isobmff"
    assert convert_package(mp4, back).target == "zip"
    return mp4, back


def test_sample_round_trip_is_byte_identical(animated: Path, tmp_path: Path) -> None:
    mp4, back = _round_trip(animated, tmp_path)
    assert back.read_bytes() == animated.read_bytes()  # canonical layout in, the same file out
    before, middle = _entries(animated), _entries(mp4)
    assert middle == before and any(n.startswith("animations/") for n in middle)
    with IsobmffReader(mp4) as r:
        r.verify_layout()
        assert r.names()[0] == "arf.json"


def _shared_models() -> list[Path]:
    gltf = shared_path("data", "gltf")
    vrm = shared_path("data", "vrm")
    return sorted(gltf.glob("*/*.gltf")) + sorted(vrm.glob("*.vrm"))


def test_every_shared_asset_round_trips(tmp_path: Path) -> None:
    from arfsec.exchange import import_file

    models = _shared_models()
    assert models
    for src in models:
        work = tmp_path / src.stem
        work.mkdir()
        arf = work / "in.arf"
        import_file(src, arf)
        mp4, back = _round_trip(arf, work)
        assert back.read_bytes() == arf.read_bytes(), src.name
        assert _entries(mp4) == _entries(arf), src.name
        assert validate_package(mp4, mode="strict").ok, src.name


def test_package_and_avatar_open_either_container(animated: Path, tmp_path: Path) -> None:
    mp4, _ = _round_trip(animated, tmp_path)
    with Package.open(animated) as z, Package.open(mp4) as m:
        assert isinstance(z.reader, ZipReader) and isinstance(m.reader, IsobmffReader)
        assert m.document_bytes == z.document_bytes
        for item in z.document.data:
            assert m.read_item(item) == z.read_item(item)
    a, b = Avatar.load(animated), Avatar.load(mp4)
    assert a.avatar_id == b.avatar_id and a.entries_read == b.entries_read
    assert len(a.meshes) == len(b.meshes) > 0
    for ma, mb in zip(a.meshes, b.meshes, strict=True):
        assert ma.positions.tobytes() == mb.positions.tobytes()


def test_partial_access_reads_one_lod_through_a_range_file(animated: Path, tmp_path: Path) -> None:
    mp4, _ = _round_trip(animated, tmp_path)
    data = mp4.read_bytes()
    f = CountingFile(data)
    with Package.open(f) as pkg:
        opened = f.bytes_read
        assert isinstance(pkg.reader, IsobmffReader)
        _, meta_size = pkg.reader.meta_range
        assert opened <= 2 * 1024 + meta_size  # ftyp, top-level headers, meta (document inside)
        items = pkg.index.lod_data_items(pkg.index.select(lod=1))  # the smaller LOD
        wanted = sum(pkg.reader.info(i.uri).size for i in items)
        before = f.bytes_read
        for item in items:
            pkg.read_item(item)
        assert f.bytes_read - before == wanted < len(data) // 2


def test_cli_convert_inspect_and_validate_on_isobmff(animated: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    mp4, back = tmp_path / "c.mp4", tmp_path / "c.arf"
    r = runner.invoke(app, ["convert", str(animated), "-o", str(mp4), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["target"] == "isobmff"
    r = runner.invoke(app, ["inspect", str(mp4), "--json"])
    assert r.exit_code == 0 and json.loads(r.output)["ok"]
    r = runner.invoke(app, ["validate", str(mp4), "--strict"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["convert", str(mp4), "-o", str(back)])
    assert r.exit_code == 0 and back.read_bytes() == animated.read_bytes()
    # cat and unpack read the ISOBMFF form's items as the zip form's entries
    r = runner.invoke(app, ["cat", str(mp4), "arf.json"])
    with ZipReader(animated) as z:
        assert r.exit_code == 0 and r.stdout_bytes == z.read("arf.json")
        r = runner.invoke(app, ["unpack", str(mp4), "-o", str(tmp_path / "out")])
        assert r.exit_code == 0, r.output
        assert {n: (tmp_path / "out" / n).read_bytes() for n in z.names() if not n.endswith("/")} == \
               {n: z.read(n) for n in z.names() if not n.endswith("/")}


def test_cli_convert_refuses_a_hostile_file_and_writes_nothing(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00\x00\x00\x10ftyparf1\x00\x00\x00\x00" + b"\x00\x00\x10\x00meta")
    out = tmp_path / "out.arf"
    r = CliRunner().invoke(app, ["convert", str(bad), "-o", str(out)])
    assert r.exit_code == 1 and not out.exists()
    assert "meta" in r.output and "byte offset" in r.output
    with pytest.raises(IsobmffError):
        convert_package(bad, out)
    assert not out.exists() and not list(tmp_path.glob(".out*"))


def test_converting_to_the_same_container_is_a_usage_error(animated: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError):
        convert_package(animated, tmp_path / "x.arf", to="zip")


def test_detection_is_by_magic_not_by_name(animated: Path, tmp_path: Path) -> None:
    mp4, _ = _round_trip(animated, tmp_path)
    disguised = tmp_path / "really-isobmff.arf"
    disguised.write_bytes(mp4.read_bytes())
    with Package.open(disguised) as pkg:
        assert isinstance(pkg.reader, IsobmffReader)
    with Package.open(io.BytesIO(animated.read_bytes())) as pkg:
        assert isinstance(pkg.reader, ZipReader)
    with pytest.raises(ContainerError):
        Package.open(b"neither zip nor isobmff")


@pytest.mark.slow
def test_animate_plays_a_sequence_of_the_isobmff_form_as_of_the_zip(animated: Path, tmp_path: Path) -> None:
    mp4, _ = _round_trip(animated, tmp_path)
    runner = CliRunner()
    outs = []
    for src in (animated, mp4):
        out = tmp_path / f"{src.suffix[1:]}.npz"
        r = runner.invoke(app, ["animate", str(src), "body", "--sequence", "wave", "-o", str(out), "--json"])
        assert r.exit_code == 0, r.output
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
