"""`arf animate` streams its frames: bounded memory, the same outputs as holding every frame."""

import io
import tracemalloc
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from arfsec.animator import Animator, Frame
from arfsec.avatar import Avatar
from arfsec.codec.glb_writer import MeshData, PrimitiveData, write_glb
from arfsec.errors import LimitExceeded, MalformedError, StreamError, UsageError
from arfsec.framesink import GlbFrameWriter, NpzFrameWriter, _crc32_combine_py, crc32_combine, open_frame_writer
from arfsec.limits import DEFAULT_LIMITS, MiB
from arfsec.playback import AnimateRequest, open_animation, run_animation
from arfsec.sample.motion import body_track, face_track
from arfsec.sample.skeleton import humanoid_joints
from arfsec.stream import BlendshapeUnit, ConfigUnit, encode_stream

BODY_URN = "urn:mpeg:avatar:animation:body:2024"


def _shape_stream(frames: int) -> bytes:
    """`frames` ticks, one blendshape entry each (about 20 bytes a frame: the issue-10 bomb's shape)."""
    units = [ConfigUnit(0, "urn:unmapped", 30.0)]
    units += [BlendshapeUnit(t, 0, [t % 52], [0.5 + 0.5 * np.sin(t / 7)]) for t in range(frames)]
    return encode_stream(units)


def _old_outputs(package: Path, stream: bytes) -> tuple[dict[str, np.ndarray], bytes]:
    """What `arf animate` wrote when it held every frame: np.savez of the stack, and the GLB
    `write_glb` makes of the rest mesh with one displacement target per frame."""
    animator = Animator(Avatar.load(package), backend="numpy")
    frames, ticks, seconds = [], [], []
    for f in animator.play(stream):
        frames.append(f.positions.copy())
        ticks.append(f.timestamp)
        seconds.append(f.time)
    stack = np.stack(frames)
    mesh = animator.mesh
    buf = io.BytesIO()
    np.savez(buf, positions=stack, times=np.asarray(seconds), ticks=np.asarray(ticks, dtype=np.int64),
             faces=mesh.faces)
    with np.load(io.BytesIO(buf.getvalue())) as npz:
        arrays = {k: npz[k] for k in npz.files}
    prim = PrimitiveData(positions=mesh.positions, indices=mesh.faces.reshape(-1),
                         targets=[{"POSITION": d} for d in stack - mesh.positions[None]])
    glb = write_glb([MeshData(primitives=[prim], name="frames", target_names=[f"frame{i}" for i in range(len(stack))])],
                    extras={"arfsec": {"frameTimes": [float(t) for t in np.asarray(seconds, dtype=np.float32)]}})
    return arrays, glb


def _npz(path: Path) -> dict[str, np.ndarray]:
    with zipfile.ZipFile(path) as zf:
        assert zf.testzip() is None  # every CRC-32 right
    with np.load(path) as npz:
        return {k: npz[k] for k in npz.files}


def _assert_same_arrays(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert sorted(got) == sorted(want)
    for k in want:
        assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
        assert np.array_equal(got[k], want[k]), k


def _leftovers(directory: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name not in keep)


@pytest.fixture(scope="module")
def body(small_sample, tmp_path_factory):
    path = tmp_path_factory.mktemp("streams") / "body.aau"
    path.write_bytes(body_track(humanoid_joints(65), BODY_URN).data)
    return path


@pytest.mark.parametrize("held", [DEFAULT_LIMITS.max_animate_held_bytes, None])
def test_streamed_outputs_equal_the_held_ones(small_sample, body, tmp_path, held):
    # `held=None`: a budget of three frames, so frames are written in many chunks
    want_npz, want_glb = _old_outputs(small_sample, body.read_bytes())
    vertices = want_npz["positions"].shape[1]
    limits = DEFAULT_LIMITS.with_(max_animate_held_bytes=held or 3 * vertices * 12)
    for suffix in (".npz", ".glb"):
        out = tmp_path / f"frames{suffix}"
        summary = run_animation(AnimateRequest(small_sample, str(body), out, limits=limits, backend="numpy"))
        assert summary["frames"] == 181
        if suffix == ".npz":
            _assert_same_arrays(_npz(out), want_npz)
        else:
            assert out.read_bytes() == want_glb  # byte for byte
    assert _leftovers(tmp_path, {"frames.npz", "frames.glb"}) == []


def test_face_track_glb_and_the_iterator_form(small_sample, tmp_path):
    stream = tmp_path / "face.aau"
    stream.write_bytes(face_track(52).data)
    _, want_glb = _old_outputs(small_sample, stream.read_bytes())
    run_animation(AnimateRequest(small_sample, str(stream), tmp_path / "f.glb", backend="numpy"))
    assert (tmp_path / "f.glb").read_bytes() == want_glb
    play = open_animation(AnimateRequest(small_sample, str(stream), tmp_path / "unused.npz"))
    assert sum(1 for _ in play.frames()) == 61
    collected: list[Frame] = []

    class Keep:
        def write(self, frame):
            collected.append(Frame(frame.timestamp, frame.time, frame.positions.copy()))

    play = open_animation(AnimateRequest(small_sample, str(stream), tmp_path / "unused.npz"))
    assert play.play_into(Keep()) == 61 and collected[-1].timestamp == 60
    assert not (tmp_path / "unused.npz").exists()


def _peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".npz", ".glb"])
def test_peak_memory_does_not_grow_with_the_frame_count(tmp_path, suffix):
    from arfsec.sample.build import SampleOptions, generate_sample

    pkg = tmp_path / "small.arf"
    generate_sample(pkg, SampleOptions(vertices=1200, seed=5))
    peaks = {}
    for frames in (10, 100, 2000):  # 10: a warm-up (first imports, caches)
        stream = tmp_path / f"s{frames}.aau"
        stream.write_bytes(_shape_stream(frames))
        req = AnimateRequest(pkg, str(stream), tmp_path / f"o{frames}{suffix}", preview=tmp_path / "prev",
                             preview_frames=2, backend="numpy")
        peaks[frames] = _peak(lambda req=req: run_animation(req))
    frame_bytes = Avatar.load(pkg).meshes[0].vertex_count * 12
    # Holding the frames would add 1,900 x frame_bytes (45 MB here, twice with the stack) to the 100-frame peak.
    assert peaks[2000] < 1.25 * peaks[100], (peaks, frame_bytes)
    assert peaks[2000] - peaks[100] < 100 * frame_bytes, peaks
    summary = run_animation(AnimateRequest(pkg, str(tmp_path / "s2000.aau"), tmp_path / f"again{suffix}",
                                           backend="numpy"))
    assert summary["frames"] == 2000


@pytest.mark.slow
def test_the_10000_frame_stream_bomb_streams_in_bounded_memory(small_sample, tmp_path):
    # Issue 10: a 200 KB stream made `animate` hold 10,000 frames (1.4 GiB). Here holding them
    # would take 10,000 x V x 12 B (390 MiB for the 3,407 vertices of the sample); streaming keeps
    # the peak far below (8 MiB measured).
    data = _shape_stream(10_000)
    assert len(data) < 250_000
    stream = tmp_path / "bomb.aau"
    stream.write_bytes(data)
    out = tmp_path / "bomb.npz"
    vertices = Avatar.load(small_sample).meshes[0].vertex_count
    assert 10_000 * vertices * 12 > 256 * MiB
    peak = _peak(lambda: run_animation(AnimateRequest(small_sample, str(stream), out, backend="numpy")))
    assert peak < 256 * MiB
    assert peak < 32 * MiB, peak  # what streaming actually costs
    with zipfile.ZipFile(out) as zf, zf.open("positions.npy") as f:
        np.lib.format.read_magic(f)
        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
    assert shape == (10_000, vertices, 3) and dtype == np.float32
    assert out.stat().st_size > 10_000 * vertices * 12


def test_the_frame_budget_refuses_a_frame_larger_than_itself(small_sample, body, tmp_path):
    out = tmp_path / "frames.npz"
    out.write_bytes(b"previous")
    limits = DEFAULT_LIMITS.with_(max_animate_held_bytes=1000)
    with pytest.raises(LimitExceeded) as e:
        run_animation(AnimateRequest(small_sample, str(body), out, limits=limits))
    assert e.value.limit == "max_animate_held_bytes"
    assert out.read_bytes() == b"previous"
    assert _leftovers(tmp_path, {"frames.npz"}) == []
    rest = np.zeros((10, 3), np.float32)
    w = NpzFrameWriter(tmp_path / "x.npz", rest, [[0, 1, 2]], limits=DEFAULT_LIMITS.with_(max_animate_held_bytes=400))
    assert w.chunk_frames == 3  # whole frames within the budget
    w.abort()
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize("suffix", [".npz", ".glb"])
def test_a_stream_that_breaks_midway_leaves_nothing(small_sample, body, tmp_path, suffix):
    cut = tmp_path / "cut.aau"
    cut.write_bytes(body.read_bytes()[:-3])
    out = tmp_path / f"frames{suffix}"
    out.write_bytes(b"previous")
    frames_before: list[int] = []
    animator = Animator(Avatar.load(small_sample), backend="numpy")
    with pytest.raises(StreamError) as lazy:  # the animator yields the frames before the cut
        for f in animator.play(cut.read_bytes()):
            frames_before.append(f.timestamp)
    assert len(frames_before) > 100
    with pytest.raises(StreamError) as e:
        run_animation(AnimateRequest(small_sample, str(cut), out, backend="numpy"))
    assert e.value.context["offset"] == lazy.value.context["offset"]
    assert out.read_bytes() == b"previous"
    assert _leftovers(tmp_path, {"cut.aau", out.name}) == []


def test_glb_refuses_non_finite_frames_and_wrong_shapes(tmp_path):
    rest = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    out = tmp_path / "x.glb"
    with pytest.raises(MalformedError, match="tick 7"), open_frame_writer(out, rest, [[0, 1, 2]]) as w:
        w.write(Frame(6, 0.2, rest + 1))
        w.write(Frame(7, 0.23, np.full((3, 3), np.inf, np.float32)))
    with pytest.raises(UsageError, match="shape"), open_frame_writer(out, rest, [[0, 1, 2]]) as w:
        w.write(Frame(1, 0.0, np.zeros((4, 3), np.float32)))
    with pytest.raises(UsageError, match=r"\.txt"):
        open_frame_writer(tmp_path / "x.txt", rest, [[0, 1, 2]])
    # never a GLB our own reader refuses: past max_glb_size while streaming, or with the JSON at the end
    small = DEFAULT_LIMITS.with_(max_glb_size=1000)
    with pytest.raises(LimitExceeded, match=r"max_glb_size.*tick 3"), open_frame_writer(out, rest, [[0, 1, 2]],
                                                                                        limits=small) as w:
        for t in range(10):
            w.write(Frame(t, t / 30, rest))
    with pytest.raises(LimitExceeded, match="max_glb_size"), open_frame_writer(out, rest, [[0, 1, 2]],
                                                                                limits=small) as w:
        for t in range(3):
            w.write(Frame(t, t / 30, rest))
    assert _leftovers(tmp_path, set()) == []


@pytest.mark.parametrize("writer", [NpzFrameWriter, GlbFrameWriter])
def test_frames_read_back_before_the_rename(tmp_path, writer):
    rng = np.random.default_rng(1)
    rest = rng.random((50, 3), dtype=np.float32)
    frames = [rest + rng.random((50, 3), dtype=np.float32) for _ in range(7)]
    out = tmp_path / f"x{writer.suffix}"
    with writer(out, rest, [[0, 1, 2]], limits=DEFAULT_LIMITS.with_(max_animate_held_bytes=2 * 600)) as w:
        for i, f in enumerate(frames):
            w.write(Frame(i, i / 30, f))
            assert w.ticks.tolist() == list(range(i + 1))  # numbers read while frames still come
        w.finish()
        assert not out.exists()
        for i in (0, 3, 6):
            assert np.array_equal(w.read(i), frames[i])
        with pytest.raises(IndexError):
            w.read(7)
    assert out.exists()


def test_zip64_records_where_sizes_and_offsets_need_them(tmp_path, monkeypatch):
    import arfsec.framesink as fs

    monkeypatch.setattr(fs, "_ZIP64_LIMIT", 64)  # every entry and offset "needs" ZIP64 (as past 4 GiB)
    rest = np.arange(30, dtype=np.float32).reshape(10, 3)
    out = tmp_path / "z.npz"
    with open_frame_writer(out, rest, np.array([[0, 1, 2]], np.uint32)) as w:
        for i in range(5):
            w.write(Frame(i * 2, i / 15, rest * i))
    got = _npz(out)
    assert np.array_equal(got["positions"], np.stack([rest * i for i in range(5)]))
    assert got["ticks"].tolist() == [0, 2, 4, 6, 8]
    assert b"PK\x06\x06" in out.read_bytes()  # the ZIP64 end record


@pytest.mark.parametrize("combine", [crc32_combine, _crc32_combine_py])
def test_crc32_combine_matches_the_crc_of_the_concatenation(combine):
    rng = np.random.default_rng(2)
    for n1, n2 in [(0, 0), (1, 0), (0, 5), (128, 1), (77, 4099), (5, 1 << 16)]:
        a, b = rng.bytes(n1), rng.bytes(n2)
        assert combine(zlib.crc32(a), zlib.crc32(b), len(b)) == zlib.crc32(a + b)


def test_the_npz_header_leaves_room_for_any_frame_count():
    from arfsec.framesink import _npy_header

    # The frame count is patched into the header at the end, in place: its length must not change.
    assert len(_npy_header("<f4", (0, 20_000, 3))) == len(_npy_header("<f4", (10**20, 20_000, 3)))
