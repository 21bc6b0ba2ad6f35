"""Play a stream on an avatar and keep the result: the work behind `arf animate`.

The stream is an `.aau` file or a track stored in the package (a declared
`application/mpeg.arf.aau` item, or libarf's undeclared `animations/<name>.bin`). Frames
go to `.npz` (positions `[frames, V, 3]`, timestamps in seconds and ticks) or `.glb` (the
rest mesh with one morph target per frame and a STEP animation over them), written
atomically; `--preview` adds PNG renders of evenly spaced frames.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from arfsec._internal.atomic import atomic_write
from arfsec.animator import Animator
from arfsec.avatar import Avatar
from arfsec.errors import PolicyDenied, UsageError
from arfsec.model import Metadata
from arfsec.package import STREAM_INDEX, Package
from arfsec.policy import AccessSettings, Claims, Decision, Policy, decide
from arfsec.preview import render_png
from arfsec.tracks import extract_track, read_index, stored_streams

__all__ = ["AnimateRequest", "PolicyCheck", "read_stream", "run_animation"]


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


def read_stream(pkg: Package, stream: str) -> tuple[bytes, str]:
    """The stream's bytes and where they came from: a track stored in the package, else a file.

    Names are not files (issue 10): a track's name, entry or item name wins over a file of
    the same name, and a file is read only when `stream` holds a path separator
    (`./smile.aau`), so an `.aau` planted next to a package cannot replace its signed track.
    """
    import os

    explicit_path = stream.startswith(("./", "../", "/")) or (os.sep != "/" and os.sep in stream)
    if not explicit_path:
        for s in stored_streams(pkg):
            if stream in (s.name, s.entry) or (s.item is not None and s.item.name == stream):
                return extract_track(pkg, s.entry), s.entry
    path = Path(stream)
    if ("/" in stream or os.sep in stream) and path.suffix in (".aau", ".bin") and path.is_file():
        return path.read_bytes(), str(path)
    raise UsageError(f"{stream!r} is neither a track of the package (`arf tracks list`) nor an .aau file given "
                     "by a path (a file in the working directory is ./NAME.aau)")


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


def run_animation(req: AnimateRequest) -> dict[str, Any]:
    decisions: list[dict[str, Any]] = []
    with _open(req) as pkg:
        data, source = read_stream(pkg, req.stream)
        window = _sequence_range(pkg, source, req.sequence) if req.sequence else None
        lod: str | int | None = int(req.lod) if req.lod is not None and req.lod.isdigit() else req.lod
        asset: str | int | None = int(req.asset) if req.asset is not None and req.asset.isdigit() else req.asset
        if req.policy is not None:
            # The policy decides before any key is used or any frame deformed (deny by default).
            metadata = pkg.document.metadata
            decisions.append(req.policy.require(metadata, "animate").to_dict())
            sel = pkg.index.select(asset, lod)
            if any(i.protection is not None for i in pkg.index.lod_data_items(sel)):
                decisions.append(req.policy.require(metadata, "get-key").to_dict())
        keys = req.key_source(pkg.document) if req.key_source is not None else req.keys
        avatar = Avatar.load(pkg, asset=asset, lod=lod, keys=keys)
    animator = Animator(avatar, mesh=req.mesh)
    positions: list[npt.NDArray[np.float32]] = []
    ticks: list[int] = []
    seconds: list[float] = []
    started = time.perf_counter()
    for frame in animator.play(data, strict=req.strict, window=window):
        positions.append(frame.positions.copy())
        ticks.append(frame.timestamp)
        seconds.append(frame.time)
    compute = time.perf_counter() - started
    if not positions:
        raise UsageError("the stream produced no frames" + (f" in sequence {req.sequence!r}" if window else ""))
    stack = np.stack(positions)
    mesh = animator.mesh
    if req.output.suffix.lower() == ".npz":
        buf = io.BytesIO()
        np.savez(buf, positions=stack, times=np.asarray(seconds), ticks=np.asarray(ticks, dtype=np.int64),
                 faces=mesh.faces)
        payload = buf.getvalue()
    else:
        payload = _frames_glb(mesh.positions, mesh.faces, stack, np.asarray(seconds, dtype=np.float32))
    with atomic_write(req.output, mode=0o644) as f:
        f.write(payload)
    previews = _previews(req, stack, mesh.faces, ticks) if req.preview else []
    duration = seconds[-1] - seconds[0] if len(seconds) > 1 else 0.0
    return {
        "output": str(req.output), "stream": source, "frames": len(positions), "vertices": int(stack.shape[1]),
        "duration": duration, "fps": len(positions) / compute if compute > 0 else float("inf"),
        "previews": [str(p) for p in previews],
        "policy": decisions,
        "warnings": [w.to_dict() for w in avatar.warnings],
    }


def _previews(req: AnimateRequest, frames: npt.NDArray[np.float32], faces: npt.NDArray[np.uint32],
              ticks: list[int]) -> list[Path]:
    """Full-body renders of evenly spaced frames, plus close-ups when the motion is local (a face)."""
    assert req.preview is not None
    req.preview.mkdir(parents=True, exist_ok=True)
    lo, hi = frames.min(axis=(0, 1)), frames.max(axis=(0, 1))
    views = [("", (lo, hi))]
    moving = np.any(np.abs(frames - frames[:1]).max(axis=0) > 1e-5, axis=1)
    if moving.any():
        mlo, mhi = frames[:, moving].min(axis=(0, 1)), frames[:, moving].max(axis=(0, 1))
        if np.linalg.norm(mhi - mlo) < 0.5 * np.linalg.norm(hi - lo):
            pad = 0.25 * float(np.max(mhi - mlo)) + 0.01
            views.append(("_closeup", (mlo - pad, mhi + pad)))
    picks = np.unique(np.linspace(0, len(frames) - 1, min(req.preview_frames, len(frames))).round().astype(int))
    written = []
    for i in picks:
        for suffix, bounds in views:
            path = req.preview / f"frame_{ticks[i]:06d}{suffix}.png"
            with atomic_write(path, mode=0o644) as f:
                f.write(render_png(frames[i], faces, size=512, bounds=bounds))
            written.append(path)
    return written


def _frames_glb(base: npt.NDArray[np.float32], faces: npt.NDArray[np.uint32], frames: npt.NDArray[np.float32],
                times: npt.NDArray[np.float32]) -> bytes:
    """The rest mesh with one morph target per frame, animated with STEP weights."""
    from arfsec.codec.glb_writer import MeshData, PrimitiveData, write_glb

    deltas = frames - base[None]
    prim = PrimitiveData(positions=base, indices=faces.reshape(-1), targets=[{"POSITION": d} for d in deltas])
    mesh = MeshData(primitives=[prim], name="frames", target_names=[f"frame{i}" for i in range(len(frames))])
    return write_glb([mesh], extras={"arfsec": {"frameTimes": [float(t) for t in times]}})
