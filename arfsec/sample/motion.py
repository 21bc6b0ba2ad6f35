"""Generated animation tracks for the sample avatar: a smile (face) and a wave and a dance (body).

Face units index ARKit parameters (the stream's CONFIG names the ARKit URN, which the
sample maps one to one onto its shapes); body units index the skeleton's joints directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arfsec.animate.frameworks import ARKIT_BLENDSHAPES, ARKIT_URN
from arfsec.animate.transforms import compose_trs
from arfsec.sample.skeleton import JointSpec
from arfsec.stream import BlendshapeUnit, ConfigUnit, JointUnit, Unit, encode_stream

__all__ = ["FPS", "SampleTrack", "Sequence", "body_track", "face_track"]

FPS = 30


@dataclass(frozen=True)
class Sequence:
    name: str
    start: int  # ticks, inclusive
    end: int  # ticks, inclusive


@dataclass(frozen=True)
class SampleTrack:
    name: str
    data: bytes
    sequences: tuple[Sequence, ...]


def _quat(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    return np.concatenate([a * np.sin(angle / 2), [np.cos(angle / 2)]])


def face_track(shape_count: int, seconds: float = 2.0) -> SampleTrack:
    """A smile with a blink: smile and cheek squint ease in and out, both eyes blink once."""
    names = ARKIT_BLENDSHAPES[:shape_count]
    want = ["mouthSmileLeft", "mouthSmileRight", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft",
            "eyeBlinkRight", "jawOpen"]
    idx = [names.index(n) for n in want if n in names]
    # A reduced set (`--blendshapes 5`) may lack the smile's shapes: ease all of them instead.
    smile_curve_only = not idx
    if smile_curve_only:
        idx = list(range(len(names)))
    units: list[Unit] = [ConfigUnit(0, ARKIT_URN, float(FPS))]
    frames = int(seconds * FPS)
    for f in range(frames + 1):
        t = f / frames
        smile = np.sin(np.pi * t) ** 2
        blink = float(np.exp(-(((t - 0.6) / 0.04) ** 2)))
        values = {"mouthSmileLeft": smile, "mouthSmileRight": smile, "cheekSquintLeft": 0.6 * smile,
                  "cheekSquintRight": 0.6 * smile, "eyeBlinkLeft": blink, "eyeBlinkRight": blink,
                  "jawOpen": 0.25 * smile}
        w = [smile if smile_curve_only else values[names[i]] for i in idx]
        units.append(BlendshapeUnit(f, 0, idx, np.asarray(w, dtype=np.float32)))
    return SampleTrack("face", encode_stream(units), (Sequence("smile", 0, frames),))


def body_track(joints: list[JointSpec], body_urn: str, seconds: tuple[float, float] = (2.0, 4.0)) -> SampleTrack:
    """A right-hand wave, then a dance: hips sway, spine twists, arms swing."""
    names = [j.name for j in joints]
    offsets = {j.name: j.offset for j in joints}

    def local(name: str, axis: tuple[float, float, float], angle: float) -> np.ndarray | None:
        if name not in offsets:  # a reduced skeleton (`--joints`) may lack the joint
            return None
        return compose_trs(offsets[name], _quat(axis, angle)).astype(np.float32).reshape(16)

    units: list[Unit] = [ConfigUnit(0, body_urn, float(FPS))]
    emitted: list[int] = []
    wave_frames = int(seconds[0] * FPS)
    dance_frames = int(seconds[1] * FPS)
    for f in range(wave_frames + dance_frames + 1):
        pose: dict[str, np.ndarray | None] = {}
        if f <= wave_frames:
            t = f / wave_frames
            lift = min(1.0, 3 * t) * (1.0 if t < 0.85 else max(0.0, (1 - t) / 0.15))
            pose["rightUpperArm"] = local("rightUpperArm", (0, 0, 1), -1.2 * lift)
            pose["rightLowerArm"] = local("rightLowerArm", (0, 0, 1), -0.6 * lift + 0.5 * lift * np.sin(6 * np.pi * t))
        else:
            t = (f - wave_frames) / FPS
            beat = np.sin(2 * np.pi * t)
            pose["hips"] = compose_trs(np.asarray(offsets["hips"]) + np.array([0.04 * beat, 0.02 * abs(beat), 0.0]),
                                       _quat((0, 1, 0), 0.2 * beat)).astype(np.float32).reshape(16)
            pose["spine"] = local("spine", (0, 1, 0), -0.25 * beat)
            pose["leftUpperArm"] = local("leftUpperArm", (0, 0, 1), -0.9 + 0.5 * beat)
            pose["rightUpperArm"] = local("rightUpperArm", (0, 0, 1), 0.9 + 0.5 * beat)
            pose["leftLowerArm"] = local("leftLowerArm", (0, 1, 0), 0.6 + 0.3 * beat)
            pose["rightLowerArm"] = local("rightLowerArm", (0, 1, 0), -0.6 + 0.3 * beat)
            pose["head"] = local("head", (0, 0, 1), 0.15 * beat)
        present = [(names.index(n), m) for n, m in pose.items() if m is not None]
        if present:
            idx = [i for i, _ in present]
            units.append(JointUnit(f, 0, idx, np.stack([m for _, m in present])))
            emitted.append(f)
    # A reduced skeleton may have no arms to wave with: name only the sequences that have samples.
    seqs = []
    for name, lo, hi in (("wave", 0, wave_frames), ("dance", wave_frames + 1, wave_frames + dance_frames)):
        inside = [f for f in emitted if lo <= f <= hi]
        if inside:
            seqs.append(Sequence(name, inside[0], inside[-1]))
    return SampleTrack("body", encode_stream(units), tuple(seqs))
