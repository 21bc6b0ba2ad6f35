"""Deformed frames to disk as they arrive, in memory that does not grow with the frame count.

Why: N frames of a V-vertex mesh are N x V x 12 bytes; `arf animate` once stacked them all
before writing, so a 200 KB stream of 10,000 frames cost 1.4 GiB (issue 10). A writer here holds
at most `Limits.max_animate_held_bytes` of frames (whole frames, in writes of about 4 MiB) plus
40 bytes of numbers per frame (tick, time, bounds), and writes to a temporary file next to its
output that replaces the output only when everything is written (nothing half-written on any
error).

```python
from arfsec.framesink import open_frame_writer
with open_frame_writer("out.npz", animator.mesh.positions, animator.mesh.faces) as sink:
    animator.play_into(stream_bytes, sink)
```

- `.npz` (`NpzFrameWriter`): what `numpy.savez(positions=[N, V, 3] float32, times=[N] seconds,
  ticks=[N] int64, faces=[T, 3])` writes, as a STORED zip. `positions.npy` is written into the
  archive as frames arrive, behind an `.npy` header whose frame count is patched at the end:
  numpy pads that header so the first axis can grow in place, so its length never changes. The
  entry's CRC-32 combines the header's and the frames' CRCs, so no byte is read back.
- `.glb` (`GlbFrameWriter`): the rest mesh with one morph target (a displacement) per frame, the
  frame times in `extras.arfsec.frameTimes` (format decision 30), byte for byte what
  `codec.glb_writer.write_glb` makes of the same arrays. glTF puts the JSON chunk, which lists
  every target with its bounds, before the binary chunk, so frames go to an unnamed spill file
  in the output's directory and are copied behind the JSON at the end, a chunk at a time: the
  frame data is written twice, never held.

Checks, in order. At construction: rest positions `[V, 3]`, one frame fits
`max_animate_held_bytes` (`LimitExceeded`); for `.glb`, a finite rest mesh and triangle
indices inside it. Per frame: its positions are `[V, 3]` of the rest mesh (`UsageError`);
for `.glb`, every displacement is finite (`MalformedError` naming the tick: glTF has no NaN)
and the file stays within `max_glb_size`, what our own reader accepts (`LimitExceeded`,
checked again with the JSON at the end).
"""

from __future__ import annotations

import io
import json
import os
import struct
import tempfile
from array import array
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Protocol

import numpy as np
import numpy.typing as npt

from arfsec._internal.atomic import atomic_write
from arfsec._internal.crc import crc32
from arfsec.errors import LimitExceeded, MalformedError, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = [
    "FrameLike",
    "FrameSink",
    "FrameWriter",
    "GlbFrameWriter",
    "NpzFrameWriter",
    "crc32_combine",
    "open_frame_writer",
]

F32 = npt.NDArray[np.float32]


class FrameLike(Protocol):
    """What a writer reads of a frame (`arfsec.animator.Frame` is one)."""

    @property
    def timestamp(self) -> int: ...

    @property
    def time(self) -> float: ...

    @property
    def positions(self) -> F32: ...


class FrameSink(Protocol):
    """Anything frames can be played into (`Animator.play_into`): it copies what it keeps,
    since a frame's positions are a view of a buffer the next frame overwrites."""

    def write(self, frame: FrameLike) -> None: ...


_WRITE_BYTES = 4 << 20  # frames go to disk in writes of about this size (fewer, larger syscalls)


class _Aborted(Exception):
    """Thrown into the output's atomic write to discard it when a writer is aborted."""


class FrameWriter:
    """The common part: the frame buffer, the per-frame numbers, the read-back, the commit.

    Use as a context manager: a normal exit finishes and renames the output into place, an
    exception discards it. `finish()` may be called first (then `read(i)` gives frame `i`
    back, e.g. for previews) and `abort()` discards explicitly.
    """

    suffix = ""

    def __init__(self, path: str | os.PathLike[str], rest: npt.ArrayLike, faces: npt.ArrayLike, *,
                 limits: Limits = DEFAULT_LIMITS) -> None:
        self.path = Path(path)
        self.rest: F32 = np.ascontiguousarray(rest, dtype="<f4")
        if self.rest.ndim != 2 or self.rest.shape[1] != 3 or self.rest.shape[0] == 0:
            raise UsageError(f"rest positions must be [V, 3] with V >= 1, not {list(self.rest.shape)}")
        self.faces = np.asarray(faces)
        self.vertices = int(self.rest.shape[0])
        self.frame_bytes = self.vertices * 12
        budget = limits.max_animate_held_bytes
        if self.frame_bytes > budget:
            raise LimitExceeded("max_animate_held_bytes", self.frame_bytes, budget,
                                f"one frame of {self.vertices} vertices")
        #: Frames held before they are written: writes of about `_WRITE_BYTES`, within the budget.
        self.chunk_frames = max(1, min(budget, _WRITE_BYTES) // self.frame_bytes)
        self._chunk = np.empty((self.chunk_frames, self.vertices, 3), dtype="<f4")
        self._held = 0
        self.count = 0
        self._ticks = array("q")
        self._times = array("d")
        self._finished = False
        self._done = False

    # -- input ------------------------------------------------------------------------------------

    def write(self, frame: FrameLike) -> None:
        if self._finished or self._done:
            raise UsageError("frames written after finish() or abort()")
        pos = frame.positions
        if pos.shape != self.rest.shape:
            raise UsageError(f"frame at tick {frame.timestamp} has shape {list(pos.shape)}, "
                             f"the mesh {list(self.rest.shape)}")
        self._check(frame.timestamp, pos)
        self._chunk[self._held] = pos
        self._held += 1
        self.count += 1
        self._ticks.append(int(frame.timestamp))
        self._times.append(float(frame.time))
        if self._held == len(self._chunk):
            self._flush()

    def _check(self, tick: int, positions: F32) -> None:
        """Per-frame checks and numbers of a format (before the frame is held)."""

    def _flush(self) -> None:
        if self._held:
            self._spill().write(self._chunk[: self._held].data.cast("B"))
            self._after_flush(self._chunk[: self._held])
            self._held = 0

    def _after_flush(self, frames: F32) -> None:
        """What a format computes over frames on their way out."""

    def _spill(self) -> BinaryIO:
        raise NotImplementedError

    def _spill_offset(self) -> int:
        """Where frame 0 starts in the spill (read back with `os.pread`)."""
        raise NotImplementedError

    # -- output -----------------------------------------------------------------------------------

    @property
    def ticks(self) -> npt.NDArray[np.int64]:
        """Each frame's timestamp (a copy: a view would pin the growing buffer)."""
        return np.array(self._ticks, dtype=np.int64)

    @property
    def times(self) -> npt.NDArray[np.float64]:
        """Each frame's time in seconds (a copy)."""
        return np.array(self._times, dtype=np.float64)

    def finish(self) -> None:
        """Write everything but do not rename yet (idempotent)."""
        if self._finished:
            return
        self._flush()
        self._spill().flush()
        self._finished = True
        self._finish()

    def _finish(self) -> None:
        raise NotImplementedError

    def read(self, index: int) -> F32:
        """Frame `index` as written (a new array), from disk."""
        if not 0 <= index < self.count:
            raise IndexError(f"frame {index} of {self.count}")
        self._flush()
        spill = self._spill()
        spill.flush()
        data = os.pread(spill.fileno(), self.frame_bytes, self._spill_offset() + index * self.frame_bytes)
        return np.frombuffer(data, dtype="<f4").reshape(self.vertices, 3).copy()

    def close(self) -> None:
        """Finish and rename the output into place."""
        if self._done:
            return
        try:
            self.finish()
        except BaseException as e:
            self._discard(e)
            raise
        self._done = True
        self._commit()

    def abort(self) -> None:
        """Discard the output (the previous file at `path`, if any, stays)."""
        if not self._done:
            self._done = True
            self._discard(_Aborted())

    def _commit(self) -> None:
        raise NotImplementedError

    def _discard(self, exc: BaseException) -> None:
        raise NotImplementedError

    def __enter__(self) -> FrameWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is None:
            self.close()
        elif not self._done:
            self._done = True
            self._discard(exc)


class _AtomicOutput:
    """`atomic_write` opened now and committed or discarded later."""

    def __init__(self, path: Path) -> None:
        self._cm = atomic_write(path, mode=0o644)
        self.file: BinaryIO = self._cm.__enter__()

    def commit(self) -> None:
        self._cm.__exit__(None, None, None)

    def discard(self, exc: BaseException) -> None:
        self._cm.__exit__(type(exc), exc, exc.__traceback__)


# --- .npz ------------------------------------------------------------------------------------------

_LOCAL = struct.Struct("<IHHHHHIIIHH")
_CENTRAL = struct.Struct("<IHHHHHHIIIHHHHHII")
_EOCD = struct.Struct("<IHHHHIIH")
_EOCD64 = struct.Struct("<IQHHIIQQQQ")
_LOCATOR = struct.Struct("<IIQI")
_U32 = 0xFFFFFFFF
_ZIP64_EXTRA = 0x0001
_DOS_DATE = (0 << 9) | (1 << 5) | 1  # 1980-01-01, as our container writer
_VERSION, _VERSION_ZIP64 = 20, 45
# At or above this a size or offset needs ZIP64; module-level so a test can lower it.
_ZIP64_LIMIT = _U32
_POSITIONS = b"positions.npy"


def _npy_header(dtype: str, shape: tuple[int, ...]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _npy(arr: npt.NDArray[np.generic]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


class NpzFrameWriter(FrameWriter):
    """`.npz` of positions, times, ticks and faces (the names `numpy.savez` would give them)."""

    suffix = ".npz"

    def __init__(self, path: str | os.PathLike[str], rest: npt.ArrayLike, faces: npt.ArrayLike, *,
                 limits: Limits = DEFAULT_LIMITS) -> None:
        super().__init__(path, rest, faces, limits=limits)
        self._out = _AtomicOutput(self.path)
        self._header = _npy_header("<f4", (0, self.vertices, 3))
        # Local header with a ZIP64 extra reserved (sizes unknown until the end), then the .npy header.
        self._local = _LOCAL.size + len(_POSITIONS) + 20
        self._out.file.write(b"\0" * self._local + self._header)
        self._crc = 0  # of the frame bytes, combined with the header's at the end
        self._entries: list[tuple[bytes, int, int, int]] = []  # name, crc, size, offset

    def _spill(self) -> BinaryIO:
        return self._out.file

    def _spill_offset(self) -> int:
        return self._local + len(self._header)

    def _after_flush(self, frames: F32) -> None:
        self._crc = crc32(frames.data.cast("B"), self._crc)

    def _finish(self) -> None:
        f = self._out.file
        header = _npy_header("<f4", (self.count, self.vertices, 3))
        if len(header) != len(self._header):  # numpy's growth padding covers 21 digits
            raise UsageError(f"{self.count} frames do not fit the .npy header")
        data_size = len(header) + self.count * self.frame_bytes
        crc = crc32_combine(crc32(header), self._crc, self.count * self.frame_bytes)
        end = self._local + data_size
        f.seek(0)
        extra = struct.pack("<HHQQ", _ZIP64_EXTRA, 16, data_size, data_size)
        f.write(_LOCAL.pack(0x04034B50, _VERSION_ZIP64, 0, 0, 0, _DOS_DATE, crc, _U32, _U32,
                            len(_POSITIONS), len(extra)) + _POSITIONS + extra + header)
        f.seek(end)
        self._entries.append((_POSITIONS, crc, data_size, 0))
        offset = end
        for name, arr in ((b"times.npy", self.times), (b"ticks.npy", self.ticks), (b"faces.npy", self.faces)):
            data = _npy(arr)
            local = _LOCAL.pack(0x04034B50, _VERSION, 0, 0, 0, _DOS_DATE, crc32(data), len(data), len(data),
                                len(name), 0)
            f.write(local + name + data)
            self._entries.append((name, crc32(data), len(data), offset))
            offset += len(local) + len(name) + len(data)
        f.write(_central_directory(self._entries, offset))
        f.flush()

    def _commit(self) -> None:
        self._out.commit()

    def _discard(self, exc: BaseException) -> None:
        self._out.discard(exc)


def _central_directory(entries: list[tuple[bytes, int, int, int]], cd_offset: int) -> bytes:
    records = []
    for name, crc, size, offset in entries:
        values = []
        if size >= _ZIP64_LIMIT:
            values += [size, size]  # uncompressed, then compressed (STORED: the same)
        if offset >= _ZIP64_LIMIT:
            values.append(offset)
        extra = b""
        if values:
            extra = struct.pack("<HH", _ZIP64_EXTRA, 8 * len(values)) + b"".join(struct.pack("<Q", v) for v in values)
        version = _VERSION_ZIP64 if values else _VERSION
        s = _U32 if size >= _ZIP64_LIMIT else size
        o = _U32 if offset >= _ZIP64_LIMIT else offset
        records.append(_CENTRAL.pack(0x02014B50, (3 << 8) | version, version, 0, 0, 0, _DOS_DATE, crc, s, s,
                                     len(name), len(extra), 0, 0, 0, 0o100644 << 16, o) + name + extra)
    cd = b"".join(records)
    count = len(entries)
    tail = b""
    if cd_offset >= _ZIP64_LIMIT:
        tail = _EOCD64.pack(0x06064B50, _EOCD64.size - 12, (3 << 8) | _VERSION_ZIP64, _VERSION_ZIP64, 0, 0,
                            count, count, len(cd), cd_offset)
        tail += _LOCATOR.pack(0x07064B50, 0, cd_offset + len(cd), 1)
    tail += _EOCD.pack(0x06054B50, 0, 0, count, count, len(cd), min(cd_offset, _U32), 0)
    return cd + tail


# --- .glb ------------------------------------------------------------------------------------------

_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_JSON_PER_FRAME = 160  # at least this much JSON per frame (accessor, view, target, name, time)


def _dumps(value: object) -> str:
    # As codec.glb_writer: compact separators, no NaN.
    return json.dumps(value, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


class GlbFrameWriter(FrameWriter):
    """`.glb`: the rest mesh, one morph target per frame, frame times in the root extras."""

    suffix = ".glb"

    def __init__(self, path: str | os.PathLike[str], rest: npt.ArrayLike, faces: npt.ArrayLike, *,
                 limits: Limits = DEFAULT_LIMITS) -> None:
        super().__init__(path, rest, faces, limits=limits)
        if not np.isfinite(self.rest).all():
            raise MalformedError("the rest mesh holds NaN or infinite positions")
        idx = np.asarray(self.faces).reshape(-1).astype(np.int64)
        if idx.size == 0 or idx.size % 3 or int(idx.min()) < 0 or int(idx.max()) >= self.vertices:
            raise UsageError(f"faces must be triangles over 0..{self.vertices - 1}")
        self._indices = idx.astype("<u2" if self.vertices < 65536 else "<u4")
        self._bounds = array("f")  # per frame: min x, y, z, max x, y, z of the displacement
        self._delta = np.empty_like(self.rest)
        self._spillfile: BinaryIO = tempfile.TemporaryFile(dir=self.path.absolute().parent)  # noqa: SIM115
        self._out: _AtomicOutput | None = None
        self._max_size = limits.max_glb_size
        # GLB and chunk headers, the rest mesh, the indices and the JSON that does not grow per frame.
        self._fixed = 28 + self.frame_bytes + self._indices.nbytes + 3 + 256

    def _spill(self) -> BinaryIO:
        return self._spillfile

    def _spill_offset(self) -> int:
        return 0

    def _check(self, tick: int, positions: F32) -> None:
        d = np.subtract(positions, self.rest, out=self._delta)
        lo, hi = d.min(axis=0), d.max(axis=0)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise MalformedError(f"frame at tick {tick} has NaN or infinite positions", tick=tick)
        self._bounds.extend(lo.tolist() + hi.tolist())
        size = self._fixed + (self.count + 1) * (self.frame_bytes + _JSON_PER_FRAME)
        if size > self._max_size:
            raise LimitExceeded("max_glb_size", size, self._max_size, f"frame at tick {tick}")

    def _json(self, bin_length: int) -> Iterator[str]:
        """The JSON chunk `write_glb` makes for this mesh, in pieces (key order as it writes them)."""
        n, v = self.count, self.vertices
        base_lo, base_hi = self.rest.min(axis=0), self.rest.max(axis=0)
        idx_type = 5123 if self._indices.dtype == np.dtype("<u2") else 5125
        idx_offset = v * 12
        idx_length = self._indices.nbytes
        first_target = idx_offset + idx_length + (-idx_length % 4)
        yield ('{"asset":{"version":"2.0","generator":"arfsec"},"scene":0,"scenes":[{"nodes":[0]}],'
               '"nodes":[{"mesh":0,"name":"frames"}],'
               '"meshes":[{"primitives":[{"attributes":{"POSITION":0},"indices":1,"targets":[')
        yield from _joined(f'{{"POSITION":{2 + i}}}' for i in range(n))
        yield ']}],"name":"frames","extras":{"targetNames":['
        yield from _joined(_dumps(f"frame{i}") for i in range(n))
        yield ']}}],"accessors":['
        yield (f'{{"bufferView":0,"componentType":5126,"count":{v},"type":"VEC3",'
               f'"min":{_dumps([float(x) for x in base_lo])},"max":{_dumps([float(x) for x in base_hi])}}},'
               f'{{"bufferView":1,"componentType":{idx_type},"count":{self._indices.size},"type":"SCALAR"}}')
        b = self._bounds
        for i in range(n):
            lo, hi = b[6 * i : 6 * i + 3].tolist(), b[6 * i + 3 : 6 * i + 6].tolist()
            yield (f',{{"bufferView":{2 + i},"componentType":5126,"count":{v},"type":"VEC3",'
                   f'"min":{_dumps(lo)},"max":{_dumps(hi)}}}')
        yield (f'],"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{v * 12},"target":{_ARRAY_BUFFER}}},'
               f'{{"buffer":0,"byteOffset":{idx_offset},"byteLength":{idx_length},'
               f'"target":{_ELEMENT_ARRAY_BUFFER}}}')
        for i in range(n):
            yield (f',{{"buffer":0,"byteOffset":{first_target + i * v * 12},"byteLength":{v * 12},'
                   f'"target":{_ARRAY_BUFFER}}}')
        yield f'],"buffers":[{{"byteLength":{bin_length}}}],"extras":{{"arfsec":{{"frameTimes":['
        times32 = self.times.astype(np.float32)
        yield from _joined(_dumps(float(t)) for t in times32)
        yield "]}}}"

    def _finish(self) -> None:
        v, n = self.vertices, self.count
        idx_length = self._indices.nbytes
        head = self.rest.tobytes() + self._indices.tobytes() + b"\0" * (-idx_length % 4)
        bin_length = len(head) + n * v * 12
        self._out = out = _AtomicOutput(self.path)
        f = out.file
        f.write(b"\0" * 20)  # GLB header and JSON chunk header, patched below
        json_length = 0
        pending: list[bytes] = []
        size = 0
        for piece in self._json(bin_length):
            data = piece.encode("utf-8")
            pending.append(data)
            size += len(data)
            if size >= 1 << 16:
                f.write(b"".join(pending))
                json_length += size
                pending, size = [], 0
        f.write(b"".join(pending))
        json_length += size
        f.write(b" " * (-json_length % 4))
        json_length += -json_length % 4
        f.write(struct.pack("<II", bin_length + (-bin_length % 4), 0x004E4942) + head)
        spill = self._spillfile
        spill.seek(0)
        buf = self._chunk  # no more frames come in: the frame buffer carries the copy
        per = len(buf)
        left = n
        while left:
            k = min(per, left)
            view = buf[:k].data.cast("B")
            if spill.readinto(view) != len(view):  # type: ignore[attr-defined]
                raise UsageError("the frame spill file was cut short while animate was writing it")
            np.subtract(buf[:k], self.rest, out=buf[:k])
            f.write(view)
            left -= k
        f.write(b"\0" * (-bin_length % 4))
        total = 12 + 8 + json_length + 8 + bin_length + (-bin_length % 4)
        if total > self._max_size:
            raise LimitExceeded("max_glb_size", total, self._max_size, str(self.path))
        f.seek(0)
        f.write(struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<II", json_length, 0x4E4F534A))
        f.flush()

    def _commit(self) -> None:
        assert self._out is not None
        self._spillfile.close()
        self._out.commit()

    def _discard(self, exc: BaseException) -> None:
        self._spillfile.close()
        if self._out is not None:
            self._out.discard(exc)


def _joined(pieces: Iterator[str]) -> Iterator[str]:
    """Comma-separated, in batches (the JSON of 10,000 frames is written, not held)."""
    batch: list[str] = []
    first = True
    for p in pieces:
        batch.append(p)
        if len(batch) == 1024:
            yield ("" if first else ",") + ",".join(batch)
            first, batch = False, []
    if batch:
        yield ("" if first else ",") + ",".join(batch)


# --- choosing and helpers --------------------------------------------------------------------------

_WRITERS: dict[str, type[FrameWriter]] = {".npz": NpzFrameWriter, ".glb": GlbFrameWriter}


def open_frame_writer(path: str | os.PathLike[str], rest: npt.ArrayLike, faces: npt.ArrayLike, *,
                      limits: Limits = DEFAULT_LIMITS) -> FrameWriter:
    """The writer for `path`'s suffix (`.npz` or `.glb`)."""
    suffix = Path(path).suffix.lower()
    writer = _WRITERS.get(suffix)
    if writer is None:
        raise UsageError(f"frames go to .npz or .glb, not {suffix or 'a name without suffix'!r}")
    return writer(path, rest, faces, limits=limits)


def _gf2_times(mat: list[int], vec: int) -> int:
    s, i = 0, 0
    while vec:
        if vec & 1:
            s ^= mat[i]
        vec >>= 1
        i += 1
    return s


def _gf2_square(mat: list[int]) -> list[int]:
    return [_gf2_times(mat, mat[n]) for n in range(32)]


def _crc32_combine_py(crc1: int, crc2: int, len2: int) -> int:
    """zlib's crc32_combine: the CRC of A + B from CRC(A), CRC(B) and len(B), in O(log len(B))."""
    if len2 <= 0:
        return crc1
    odd = [0xEDB88320] + [1 << n for n in range(31)]  # the operator for one zero bit
    even = _gf2_square(odd)  # two zero bits
    odd = _gf2_square(even)  # four
    while True:
        even = _gf2_square(odd)
        if len2 & 1:
            crc1 = _gf2_times(even, crc1)
        len2 >>= 1
        if not len2:
            break
        odd = _gf2_square(even)
        if len2 & 1:
            crc1 = _gf2_times(odd, crc1)
        len2 >>= 1
        if not len2:
            break
    return crc1 ^ crc2


try:
    from isal.isal_zlib import crc32_combine as _isal_combine

    def crc32_combine(crc1: int, crc2: int, len2: int) -> int:
        """CRC-32 of A + B from CRC(A), CRC(B) and len(B) (ISA-L's, or zlib's algorithm in Python)."""
        return int(_isal_combine(crc1, crc2, len2))
except ImportError:  # pragma: no cover (isal is a dependency)
    crc32_combine = _crc32_combine_py

