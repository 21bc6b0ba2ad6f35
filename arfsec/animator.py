"""The verifier pipeline: checks first, then AAUs in, deformed frames out.

```python
from arfsec import Avatar
from arfsec.animator import Animator
animator = Animator(Avatar.load("avatar.arf"))
for frame in animator.play(open("smile.aau", "rb").read()):
    frame.positions          # [V, 3] float32, reused between frames: copy to keep
```

`Animator(package, lod=...)` loads the LOD itself; given a `VerifiedPackage` (arfsec.security),
every entry it loads is checked against the signed manifest as it is read.

`play` is a generator over a stream decoded a piece at a time, so its memory does not grow
with the number of frames; `play_into(stream, sink)` hands every frame to a sink, such as a
file writer from `arfsec.framesink` (what `arf animate` does).

The seam for policy is explicit: `Animator(avatar, gate=...)` calls `gate.check(avatar)`
before any state is built, and a gate that raises stops everything (deny by default is
the gate's job; no gate means the caller has already decided).

Per frame: blendshapes (dense or region kernel) -> skeleton pose (joints absent from a
sample keep their last pose) -> linear blend skinning -> landmarks -> textures. Every
buffer is allocated once.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from arfsec.animate.blend import BlendshapeKernel
from arfsec.animate.frameworks import FRAMEWORKS, weight_map
from arfsec.animate.pose import PoseSolver
from arfsec.animate.skin import Backend, SkinKernel
from arfsec.animate.surface import TextureBlender, landmark_positions
from arfsec.avatar import Avatar, MeshData
from arfsec.codec.png import decode_png
from arfsec.errors import ArfError, MalformedError, UsageError
from arfsec.package import Package
from arfsec.stream import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    LiveParser,
    StreamConstraints,
    TextureUnit,
    Unit,
    UnknownUnit,
    decode_unit,
)
from arfsec.stream.layout import HEADER, HEADER_SIZE

if TYPE_CHECKING:
    from arfsec.framesink import FrameSink

__all__ = ["Animator", "Frame", "Gate"]

F32 = npt.NDArray[np.float32]
_DECODE_PIECE = 1 << 15  # stream bytes parsed at a time: bounds the units decoded ahead of their frames


class Gate(Protocol):
    """Decides whether an avatar may be animated; raises to refuse (issue: policy engine)."""

    def check(self, avatar: Avatar) -> None: ...


@dataclass
class Frame:
    timestamp: int
    time: float  # seconds: timestamp / timescale
    positions: F32  # [V, 3], a view of a reused buffer
    landmarks: dict[int, F32] = field(default_factory=dict)  # set id -> [L, 3] on the deformed mesh
    observed_landmarks: dict[int, F32] = field(default_factory=dict)  # set id -> points from LANDMARK units
    texture_weights: dict[int, F32] = field(default_factory=dict)


class Animator:
    def __init__(
        self,
        avatar: Avatar | Package,
        *,
        mesh: str | int | None = None,
        gate: Gate | None = None,
        backend: Backend = "auto",
        textures: bool = False,
        asset: str | int | None = None,
        lod: str | int | None = None,
    ) -> None:
        if isinstance(avatar, Package):
            # A package handle (a `VerifiedPackage` when a trust policy is in force): the LOD
            # is loaded through it, so every byte deformed is a byte that was verified.
            avatar = Avatar.load(avatar, asset=asset, lod=lod)
        if gate is not None:
            gate.check(avatar)  # the policy seam: nothing is built for a refused consumer
        self.avatar = avatar
        self.mesh = self._pick_mesh(avatar, mesh)
        m = self.mesh
        V = m.vertex_count
        self.timescale: float | None = None
        self.profile: str | None = None
        self._blended = m.positions.copy()
        self._out = m.positions.copy()
        self._landmark_buf = {ls.id: np.zeros((len(ls.names), 3), np.float32) for ls in m.landmarks}
        self.observed: dict[int, F32] = {}

        bs = m.blendshapes
        self.blend = BlendshapeKernel(m.positions, bs.deltas) if bs is not None and bs.deltas.size else None
        self.shape_weights = np.zeros(len(bs.names) if bs else 0, dtype=np.float32)
        self._framework_weights: F32 | None = None
        self._map: F32 | None = None

        self.skeleton = avatar.skeletons.get(m.skeleton) if m.skeleton is not None else None
        if self.skeleton is not None and m.skin_joints is not None and m.skin_weights is not None:
            sk = self.skeleton
            self.pose: PoseSolver | None = PoseSolver(sk.parents, sk.rest_local, sk.pre, sk.inverse_bind)
            self.skin: SkinKernel | None = SkinKernel(m.skin_joints, m.skin_weights, sk.joint_count, backend=backend)
        else:
            self.pose, self.skin = None, None
        self.textures: dict[int, TextureBlender] = {}
        self.texture_weights = {t.id: np.zeros(len(t.target_names), np.float32) for t in m.textures}
        if textures:
            for t in m.textures:
                imgs = [decode_png(data) for mime, data in t.images if mime == "image/png"]
                if len(imgs) == len(t.images):
                    self.textures[t.id] = TextureBlender(imgs)
        del V

    @staticmethod
    def _pick_mesh(avatar: Avatar, mesh: str | int | None) -> MeshData:
        if not avatar.meshes:
            raise UsageError("the selected LOD has no mesh to animate")
        if mesh is not None:
            try:
                return avatar.mesh(mesh)
            except KeyError:
                raise UsageError(f"no mesh {mesh!r} in the selected LOD") from None
        return next((x for x in avatar.meshes if x.skin_weights is not None), avatar.meshes[0])

    # -- stream description --------------------------------------------------------------------

    def constraints(self, strict: bool = True) -> StreamConstraints:
        """The sets this mesh offers, with entry counts, for the stream decoder's checks."""
        m = self.mesh
        sets: dict[tuple[str, int], int] = {}
        if m.blendshapes is not None:
            count = len(m.blendshapes.names)
            if self._framework_weights is not None:
                count = len(self._framework_weights)
            sets[("blendshape", m.blendshapes.id)] = count
        if self.skeleton is not None:
            sets[("joint", self.skeleton.id)] = self.skeleton.joint_count
        for ls in m.landmarks:
            sets[("landmark", ls.id)] = len(ls.names)
        for t in m.textures:
            sets[("texture", t.id)] = len(t.target_names)
        return StreamConstraints(sets, strict=strict)

    def _configure(self, unit: ConfigUnit) -> None:
        if self.timescale is not None and (unit.profile, unit.timescale) != (self.profile, self.timescale):
            raise MalformedError(f"a later CONFIG changes the stream ({unit.profile!r} at {unit.timescale} "
                                 f"after {self.profile!r} at {self.timescale})")
        self.timescale, self.profile = unit.timescale, unit.profile
        self._map, self._framework_weights = None, None
        bs = self.mesh.blendshapes
        link = next((x for x in self.avatar.mappings if x.animationStandard == unit.profile), None)
        if link is None or bs is None:
            return
        fw = FRAMEWORKS.get(unit.profile)
        entries = [(e.source, e.target, 1.0 if e.weight is None else e.weight)
                   for e in link.mappings if e.mappingType == "blendshape"]
        # An unknown framework's parameters are its mapping targets in order of first use.
        params = fw.parameters if fw else tuple(dict.fromkeys(t for _, t, _ in entries))
        self._map, unknown = weight_map(bs.names, params, entries)
        if unknown:
            raise MalformedError(f"mapping {link.name!r} names what the avatar or framework lacks: "
                                 f"{', '.join(unknown[:5])}")
        self._framework_weights = np.zeros(len(params), dtype=np.float32)

    # -- state updates --------------------------------------------------------------------------

    def apply(self, unit: Unit) -> None:
        """Fold one unit into the current state; samples before CONFIG are refused."""
        if isinstance(unit, ConfigUnit):
            self._configure(unit)
            return
        if isinstance(unit, UnknownUnit):
            return
        if self.timescale is None:
            raise MalformedError(f"{unit.kind} sample before CONFIG")
        if isinstance(unit, BlendshapeUnit):
            self._blendshapes(unit)
        elif isinstance(unit, JointUnit):
            if self.pose is None or self.skeleton is None or unit.set_id != self.skeleton.id:
                raise MalformedError(f"joint sample for skeleton {unit.set_id}, which this mesh is not skinned to")
            self._check_indices(unit.indices, self.pose.joint_count, "joint", unit.set_id)
            matrices = unit.matrices
            if self.avatar.scale != 1.0:  # stream translations are in the package's units (row-major)
                matrices = matrices.reshape(len(unit.indices), 4, 4).copy()
                matrices[:, :3, 3] *= self.avatar.scale
            self.pose.set_local(unit.indices, matrices)
        elif isinstance(unit, LandmarkUnit):
            self.observed[unit.set_id] = unit.coords
        elif isinstance(unit, TextureUnit):
            w = self.texture_weights.get(unit.set_id)
            if w is None:
                raise MalformedError(f"texture sample for set {unit.set_id}, which this mesh does not have")
            self._check_indices(unit.indices, len(w), "texture", unit.set_id)
            w[unit.indices] = unit.weights
            if unit.set_id in self.textures:
                self.textures[unit.set_id].set_weights(unit.indices, unit.weights)

    @staticmethod
    def _check_indices(idx: npt.NDArray[np.uint16], count: int, kind: str, set_id: int) -> None:
        if idx.size and int(idx.max()) >= count:
            raise MalformedError(f"{kind} index {int(idx.max())} >= {count} entries of set {set_id}")

    def _blendshapes(self, unit: BlendshapeUnit) -> None:
        bs = self.mesh.blendshapes
        if bs is None or unit.set_id != bs.id:
            raise MalformedError(f"blendshape sample for set {unit.set_id}, which this mesh does not have")
        if self._framework_weights is not None and self._map is not None:
            n = len(self._framework_weights)
            if unit.count > n:
                raise MalformedError(f"{unit.count} entries exceed the {n} parameters of {self.profile}")
            self._check_indices(unit.indices, n, "blendshape", unit.set_id)
            self._framework_weights[unit.indices] = unit.weights
            np.dot(self._map, self._framework_weights, out=self.shape_weights)
        else:
            self._check_indices(unit.indices, len(self.shape_weights), "blendshape", unit.set_id)
            self.shape_weights[unit.indices] = unit.weights

    # -- output ---------------------------------------------------------------------------------

    def frame(self, timestamp: int = 0) -> Frame:
        """Deform the mesh for the current state."""
        m = self.mesh
        src = self.blend.apply(self.shape_weights, self._blended) if self.blend is not None else m.positions
        if self.pose is not None and self.skin is not None:
            skin = self.pose.solve()
            positions = self.skin.apply(skin, src, self._out)
        else:
            np.copyto(self._out, src)
            positions = self._out
        lms = {}
        for ls in m.landmarks:
            lms[ls.id] = landmark_positions(positions, vertices=ls.vertices, faces=ls.faces,
                                            barycentrics=ls.barycentrics, triangles=m.faces,
                                            out=self._landmark_buf[ls.id])
        time = timestamp / self.timescale if self.timescale else 0.0
        return Frame(timestamp, time, positions, lms, dict(self.observed), dict(self.texture_weights))

    def texture_image(self, set_id: int) -> npt.NDArray[np.uint8]:
        blender = self.textures.get(set_id)
        if blender is None:
            raise UsageError(f"texture set {set_id} is not loaded (Animator(..., textures=True))")
        return blender.image()

    def play(
        self, stream: bytes | Iterable[Unit], *, strict: bool = True, window: tuple[int, int] | None = None
    ) -> Iterator[Frame]:
        """One frame per distinct timestamp, after all units of that timestamp are applied.

        `window` (inclusive ticks, e.g. a named sequence) limits which frames are deformed;
        units before it are still applied, so the pose at its start is right.
        """

        def wanted(ts: int) -> bool:
            return window is None or window[0] <= ts <= window[1]

        if isinstance(stream, bytes | bytearray | memoryview):
            units: Iterable[Unit] = self._decode(bytes(stream), strict)
        else:
            units = stream
        pending: int | None = None
        for unit in units:
            if isinstance(unit, ConfigUnit | UnknownUnit):
                self.apply(unit)
                continue
            if pending is not None and unit.timestamp != pending and wanted(pending):
                yield self.frame(pending)
            self.apply(unit)
            pending = unit.timestamp
        if pending is not None and wanted(pending):
            yield self.frame(pending)

    def play_into(
        self, stream: bytes | Iterable[Unit], sink: FrameSink, *, strict: bool = True,
        window: tuple[int, int] | None = None,
    ) -> int:
        """`play` with every frame handed to `sink` (e.g. `arfsec.framesink.open_frame_writer`);
        returns the number of frames. Memory does not grow with the stream's length."""
        count = 0
        for frame in self.play(stream, strict=strict, window=window):
            sink.write(frame)
            count += 1
        return count

    def _decode(self, data: bytes, strict: bool) -> Iterator[Unit]:
        """Units one at a time: the live parser runs the reference decoder's checks (same errors,
        same offsets) on a piece at a time, so no list of every unit is built. A malformed unit
        raises when it is reached, after the frames before it."""
        # The first CONFIG decides whether indices are framework parameters, which changes
        # the entry counts the decoder checks: configure from it before decoding the rest.
        if len(data) >= HEADER_SIZE:
            _, length = HEADER.unpack_from(data, 0)
            try:
                first = decode_unit(data[: HEADER_SIZE + length])
            except ArfError:
                first = None  # the parser reports it with its offset
            if isinstance(first, ConfigUnit):
                self._configure(first)
        parser = LiveParser(self.constraints(strict), report_cap=0)
        view = memoryview(data)
        for start in range(0, len(data), _DECODE_PIECE):
            yield from parser.feed(view[start : start + _DECODE_PIECE])
        parser.close()
