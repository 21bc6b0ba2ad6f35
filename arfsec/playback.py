"""Play a stream on an avatar and keep the result: the work behind `arf animate`.

The stream is an `.aau` file or a track stored in the package (a declared
`application/mpeg.arf.aau` item, or libarf's undeclared `animations/<name>.bin`). Frames
go to `.npz` (positions `[frames, V, 3]`, timestamps in seconds and ticks) or `.glb` (the
rest mesh with one morph target per frame, frame times in `extras.arfsec.frameTimes`),
streamed as they are deformed and renamed into place at the end (`arfsec.framesink`): peak
memory does not depend on the number of frames. `--preview` adds PNG renders of evenly
spaced frames (read back from the output), from each of `--view front|side|three-quarter`.

```python
from arfsec.playback import AnimateRequest, open_animation, run_animation
run_animation(AnimateRequest(Path("a.arf"), "body", Path("out.npz")))   # the CLI's job
for frame in open_animation(AnimateRequest(Path("a.arf"), "body", Path("-"))).frames():
    ...                                                                   # or frames one by one
```

Order: the policy (`animate`, then `get-key` for a protected LOD or track) before the LOD is
loaded or the track decrypted (a track protected with `arfsec-cenc-v1` plays with the keys that
open it, as a protected LOD loads with them);
views and the output's suffix before the first frame; the frame budget when the writer opens.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from arfsec._internal.atomic import atomic_write
from arfsec.animate.skin import Backend
from arfsec.animator import Animator, Frame
from arfsec.avatar import Avatar
from arfsec.errors import PolicyDenied, UsageError
from arfsec.framesink import FrameSink, FrameWriter, open_frame_writer
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import Metadata
from arfsec.package import STREAM_INDEX, Package
from arfsec.policy import AccessSettings, Claims, Decision, Policy, decide
from arfsec.preview import VIEWS, render_png
from arfsec.tracks import StoredStream, extract_track, read_index, stored_streams

__all__ = ["AnimateRequest", "Playback", "PolicyCheck", "open_animation", "read_stream", "run_animation"]


@dataclass(frozen=True)
class AnimateRequest:
    package: Path
    stream: str
    output: Path
    asset: str | None = None
    lod: str | None = None
    mesh: str | None = None
    sequence: str | None = None
    preview: Path | None = None
    preview_frames: int = 4
    strict: bool = True
    #: Content keys for protected items (`arfsec.security.contentkeys.KeyRing`).
    keys: Any = None
    policy: PolicyCheck | None = None
    #: A `TrustPolicy`: the package is opened only through verification, and every entry the
    #: animation reads (tracks, the LOD, protected items) is checked against the signed manifest.
    trust: Any = None
    #: Makes the key ring from the opened (with `trust`: verified) document, so the wrapped
    #: keys are read from the signed `arf.json`, not from a second, unverified open.
    key_source: Any = None
    #: Preview views (`arfsec.preview.VIEWS`): each picked frame is rendered from each.
    views: tuple[str, ...] = ("front",)
    #: `max_animate_held_bytes` bounds the frames held while they stream to `output`.
    limits: Limits = DEFAULT_LIMITS
    #: Skinning kernel (`arfsec.animate.skin`): numba's threads cost more than they gain on
    #: small meshes or busy machines.
    backend: Backend = "auto"


@dataclass(frozen=True)
class PolicyCheck:
    """Who asks and how the package is published: the policy decides before anything is opened."""

    policy: Policy
    access: AccessSettings
    claims: Claims

    def require(self, metadata: Metadata, action: str) -> Decision:
        decision = decide(self.policy, metadata, self.access, self.claims, action)
        if not decision.allowed:
            raise PolicyDenied(action, decision.rule, decision.reason)
        return decision


def read_stream(pkg: Package, stream: str, keys: Any = None) -> tuple[bytes, str]:
    """The stream's bytes and where they came from: a track stored in the package, else a file.

    Names are not files (issue 10): a track's name, entry or item name wins over a file of
    the same name, and a file is read only when `stream` holds a path separator
    (`./smile.aau`), so an `.aau` planted next to a package cannot replace its signed track.
    A protected track is decrypted with `keys` (an `ItemKeys`, e.g. a `KeyRing`); without
    them it is `NotLicensed`.
    """
    return _read(pkg, stream, _stored(pkg, stream), keys)


def _read(pkg: Package, stream: str, stored: StoredStream | None, keys: Any) -> tuple[bytes, str]:
    """`read_stream` once `stream` has been looked up among the package's tracks (`_stored`)."""
    import os

    if stored is not None:
        if stored.protected:
            assert stored.item is not None
            if keys is None:  # deny by default: an empty ring refuses with NotLicensed, naming the kid
                from arfsec.security.contentkeys import KeyRing

                keys = KeyRing()
            plain = keys.open_item(pkg, stored.item)
            data = bytes(plain)
            if isinstance(plain, bytearray):
                from arfsec.security.protect import wipe

                wipe(plain)  # the copy is playback's; the buffer is wiped
            return data, stored.entry
        return extract_track(pkg, stored.entry), stored.entry
    path = Path(stream)
    if ("/" in stream or os.sep in stream) and path.suffix in (".aau", ".bin") and path.is_file():
        return path.read_bytes(), str(path)
    raise UsageError(f"{stream!r} is neither a track of the package (`arf tracks list`) nor an .aau file given "
                     "by a path (a file in the working directory is ./NAME.aau)")


def _stored(pkg: Package, stream: str) -> StoredStream | None:
    """The package's track `stream` names, unless it is a path (`./smile.aau`: read_stream)."""
    import os

    if stream.startswith(("./", "../", "/")) or (os.sep != "/" and os.sep in stream):
        return None
    for s in stored_streams(pkg):
        if stream in (s.name, s.entry) or (s.item is not None and s.item.name == stream):
            return s
    return None


def _sequence_range(pkg: Package, uri: str, name: str) -> tuple[int, int]:
    for s in read_index(pkg):
        if s.name == name and s.uri == uri:
            return s.start, s.end
    raise UsageError(f"no sequence {name!r} for {uri} in {STREAM_INDEX}")


def _open(req: AnimateRequest) -> Package:
    if req.trust is None:
        return Package.open(req.package)
    # The security layer reads; playback only hands it the package (architecture level 5 over 4,
    # as for protected items).
    from arfsec.security.verified import VerifiedPackage

    return VerifiedPackage.open(req.package, policy=req.trust)


@dataclass
class Playback:
    """An animation ready to play: the policy has decided, the avatar is loaded, the stream read.

    `frames()` is the iterator form (each frame's positions are a view of a reused buffer: copy
    to keep); `play_into(sink)` the sink form, e.g. with `arfsec.framesink.open_frame_writer`.
    """

    animator: Animator
    stream: bytes
    source: str
    window: tuple[int, int] | None
    strict: bool
    decisions: list[dict[str, Any]]
    warnings: list[dict[str, Any]]

    def frames(self) -> Iterator[Frame]:
        return self.animator.play(self.stream, strict=self.strict, window=self.window)

    def play_into(self, sink: FrameSink) -> int:
        return self.animator.play_into(self.stream, sink, strict=self.strict, window=self.window)


def open_animation(req: AnimateRequest) -> Playback:
    """Everything before the first frame: open, ask the policy, load the LOD, read the stream."""
    decisions: list[dict[str, Any]] = []
    with _open(req) as pkg:
        stored = _stored(pkg, req.stream)
        lod: str | int | None = int(req.lod) if req.lod is not None and req.lod.isdigit() else req.lod
        asset: str | int | None = int(req.asset) if req.asset is not None and req.asset.isdigit() else req.asset
        if req.policy is not None:
            # The policy decides before any key is used or any frame deformed (deny by default).
            metadata = pkg.document.metadata
            decisions.append(req.policy.require(metadata, "animate").to_dict())
            sel = pkg.index.select(asset, lod)
            if any(i.protection is not None for i in pkg.index.lod_data_items(sel)) or (
                    stored is not None and stored.protected):
                decisions.append(req.policy.require(metadata, "get-key").to_dict())
        keys = req.key_source(pkg.document) if req.key_source is not None else req.keys
        data, source = _read(pkg, req.stream, stored, keys)
        window = _sequence_range(pkg, source, req.sequence) if req.sequence else None
        avatar = Avatar.load(pkg, asset=asset, lod=lod, keys=keys)
    animator = Animator(avatar, mesh=req.mesh, backend=_backend(req, avatar, data))
    return Playback(animator, data, source, window, req.strict, decisions,
                    [w.to_dict() for w in avatar.warnings])


def _backend(req: AnimateRequest, avatar: Avatar, data: bytes) -> Backend:
    """`auto` resolved by the work ahead: frames (counted from the unit headers, up to where the
    answer cannot change) x the animated mesh's vertices (`arfsec.animate.skin.choose_backend`)."""
    if req.backend != "auto":
        return req.backend
    from arfsec.animate.skin import AUTO_NUMBA_MIN_WORK, choose_backend
    from arfsec.stream.batch import frame_count

    vertices = Animator._pick_mesh(avatar, req.mesh).vertex_count
    frames = frame_count(data, at_most=AUTO_NUMBA_MIN_WORK // max(1, vertices) + 1)
    return choose_backend("auto", vertices=vertices, frames=frames)


def run_animation(req: AnimateRequest) -> dict[str, Any]:
    """`arf animate`: frames stream to `req.output` (and previews are rendered from what was
    written), so memory does not grow with the number of frames (`arfsec.framesink`)."""
    for view in req.views:
        if view not in VIEWS:
            raise UsageError(f"view {view!r} is not one of {', '.join(VIEWS)}", field="view")
    play = open_animation(req)
    mesh = play.animator.mesh
    motion = _Motion(mesh.positions) if req.preview else None
    started = time.perf_counter()
    with open_frame_writer(req.output, mesh.positions, mesh.faces, limits=req.limits) as writer:
        for frame in play.frames():
            writer.write(frame)
            if motion is not None:
                motion.write(frame)
        compute = time.perf_counter() - started
        if not writer.count:
            raise UsageError("the stream produced no frames" + (f" in sequence {req.sequence!r}" if play.window
                                                                 else ""))
        writer.finish()
        previews = _previews(req, writer, motion, mesh.faces) if motion is not None else []
    times = writer.times
    duration = float(times[-1] - times[0]) if len(times) > 1 else 0.0
    return {
        "output": str(req.output), "stream": play.source, "frames": writer.count, "vertices": writer.vertices,
        "duration": duration, "fps": writer.count / compute if compute > 0 else float("inf"),
        "previews": [str(p) for p in previews],
        "backend": play.animator.skin.backend if play.animator.skin is not None else None,
        "policy": play.decisions,
        "warnings": play.warnings,
    }


class _Motion:
    """Per-vertex range over every frame ([V, 3] min and max): the previews' framing, and which
    vertices move, without keeping the frames."""

    def __init__(self, rest: npt.NDArray[np.float32]) -> None:
        self.first: npt.NDArray[np.float32] | None = None
        self.lo = np.empty_like(rest)
        self.hi = np.empty_like(rest)

    def write(self, frame: Frame) -> None:
        if self.first is None:
            self.first = frame.positions.copy()
            np.copyto(self.lo, frame.positions)
            np.copyto(self.hi, frame.positions)
        else:
            np.minimum(self.lo, frame.positions, out=self.lo)
            np.maximum(self.hi, frame.positions, out=self.hi)


def _previews(req: AnimateRequest, writer: FrameWriter, motion: _Motion,
              faces: npt.NDArray[np.uint32]) -> list[Path]:
    """Renders of evenly spaced frames from every view asked for, plus close-ups when the motion
    is local (a face). The frames are read back from the output as written."""
    assert req.preview is not None and motion.first is not None
    req.preview.mkdir(parents=True, exist_ok=True)
    lo, hi = motion.lo.min(axis=0), motion.hi.max(axis=0)
    framings = [("", (lo, hi))]
    # max over frames of |frame - first|, from the per-vertex range
    spread = np.maximum(motion.hi - motion.first, motion.first - motion.lo)
    moving = np.any(spread > 1e-5, axis=1)
    if moving.any():
        mlo, mhi = motion.lo[moving].min(axis=0), motion.hi[moving].max(axis=0)
        if np.linalg.norm(mhi - mlo) < 0.5 * np.linalg.norm(hi - lo):
            pad = 0.25 * float(np.max(mhi - mlo)) + 0.01
            framings.append(("_closeup", (mlo - pad, mhi + pad)))
    n = writer.count
    picks = np.unique(np.linspace(0, n - 1, min(req.preview_frames, n)).round().astype(int))
    ticks = writer.ticks
    written = []
    for i in picks:
        positions = writer.read(int(i))
        for view in req.views:
            name = "" if view == "front" else f"_{view}"
            for suffix, bounds in framings:
                path = req.preview / f"frame_{int(ticks[i]):06d}{name}{suffix}.png"
                with atomic_write(path, mode=0o644) as f:
                    f.write(render_png(positions, faces, size=512, view=view, bounds=bounds))
                written.append(path)
    return written
