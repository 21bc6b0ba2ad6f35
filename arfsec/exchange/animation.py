"""glTF animations <-> stored AAU tracks (ARF.md sections 4, 7 and 8).

glTF animates node TRS components and morph weights with keyframe curves; an AAU track is a
sequence of complete samples: a JOINT unit replaces a joint's whole local matrix, a BLENDSHAPE
unit sets shape weights, and nothing interpolates between samples (a player holds the last
one). So importing *evaluates* the curves:

- at the union of the animation's key times (default: exact at every key, whatever the
  interpolation), or at a fixed rate (`rate=`, for CUBICSPLINE curves or a player that wants
  regular frames);
- LINEAR rotations are slerped along the shortest arc, STEP holds the previous key, CUBICSPLINE
  evaluates the Hermite spline (glTF 2.0 appendix C), rotations renormalised;
- each animated joint's local matrix is `T . R . S` of its rest TRS with the animated components
  replaced, written row-major (ARF.md section 1). Every animated joint is in every frame, so
  "joints absent from a sample keep their last pose" never changes what glTF would show.

The timescale is the smallest common frame rate the key times sit on (24, 25, 30, ... Hz, so a
24 fps export gets tick = frame), else 1000 (milliseconds). Sample times are `tick /
timescale`, and the curves are evaluated at exactly those times, so an AAU sample equals the
glTF pose at its own timestamp.

Exporting goes the other way: per joint, the local matrices of the samples that list it are
decomposed into TRS channels (LINEAR, quaternions made sign-continuous), and the blendshape
state after each timestamp becomes a `weights` channel on every node showing the set.

Every count is checked before anything is sized from it: frames against `max_aau_units`,
frames x entries against `max_tensor_elements`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from arfsec.animate.transforms import compose_trs
from arfsec.codec.glb_writer import AnimationData, ChannelData, SamplerData
from arfsec.codec.gltf import GltfAsset
from arfsec.errors import GltfError, LimitExceeded
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.stream import BlendshapeUnit, ConfigUnit, JointUnit, Unit, encode_stream, layout

__all__ = [
    "BLENDSHAPE_URN",
    "BODY_URN",
    "AnimationBindings",
    "JointTarget",
    "MorphTarget",
    "Sampler",
    "Track",
    "decompose",
    "gltf_animations_to_tracks",
    "matrix_to_quat",
    "read_sampler",
    "track_to_animation",
]

F64 = npt.NDArray[np.float64]
Warn = Callable[[str], None]

#: Profile of tracks that animate joints (the body framework blender2arf and the sample use).
BODY_URN = "urn:mpeg:avatar:animation:body:2024"
#: Profile of morph-only tracks: indices address the BlendshapeSet's own shapes (no mapping).
BLENDSHAPE_URN = "urn:arfsec:framework:arf:blendshapes"
#: Frame rates a track's timescale is chosen from (smallest that every key time sits on).
FRAME_RATES: tuple[int, ...] = (24, 25, 30, 48, 50, 60, 90, 100, 120)
FALLBACK_TIMESCALE = 1000
_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}
_FLOAT_OR_NORMALIZED = {5126, 5120, 5121, 5122, 5123}


# --- matrices and quaternions -------------------------------------------------------------------


def matrix_to_quat(r: npt.NDArray[np.floating]) -> F64:
    """Unit quaternions [..., 4] ([x, y, z, w], w >= 0) of rotation matrices [..., 3, 3].

    Shepperd's method, vectorised: each matrix uses the largest of the four squared components
    as the divisor, so no branch divides by a small number.
    """
    m = np.asarray(r, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    cand = np.stack([1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22], -1)
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-300)) * 2
    q = np.zeros((*m.shape[:-2], 4))
    d10, d01 = m[..., 1, 0], m[..., 0, 1]
    d20, d02 = m[..., 2, 0], m[..., 0, 2]
    d21, d12 = m[..., 2, 1], m[..., 1, 2]
    table = {
        0: (0.25 * s, (d01 + d10) / s, (d02 + d20) / s, (d21 - d12) / s),
        1: ((d01 + d10) / s, 0.25 * s, (d12 + d21) / s, (d02 - d20) / s),
        2: ((d02 + d20) / s, (d12 + d21) / s, 0.25 * s, (d10 - d01) / s),
        3: ((d21 - d12) / s, (d02 - d20) / s, (d10 - d01) / s, 0.25 * s),
    }
    for case, comps in table.items():
        sel = k == case
        for c in range(4):
            q[..., c] = np.where(sel, comps[c], q[..., c])
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def decompose(matrices: npt.NDArray[np.floating]) -> tuple[F64, F64, F64, F64]:
    """TRS of affine matrices [N, 4, 4] (row-major): translation, rotation, scale, and the
    largest absolute recomposition error per matrix (non-zero for shear, which TRS cannot hold).

    A negative determinant goes into the x scale, as glTF allows.
    """
    m = np.asarray(matrices, dtype=np.float64).reshape(-1, 4, 4)
    t = m[:, :3, 3].copy()
    a = m[:, :3, :3]
    s = np.linalg.norm(a, axis=1)  # column norms
    det = np.linalg.det(a)
    s[:, 0] *= np.where(det < 0, -1.0, 1.0)
    safe = np.where(s == 0, 1.0, s)
    q = matrix_to_quat(a / safe[:, None, :])
    err = np.abs(compose_trs(t, q, s) - m).reshape(len(m), -1).max(axis=1) if len(m) else np.zeros(0)
    return t, q, s, err


def _slerp(a: F64, b: F64, u: F64) -> F64:
    """Shortest-arc spherical interpolation of unit quaternions, row by row."""
    d = np.sum(a * b, axis=1)
    b = np.where(d[:, None] < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-6  # nearly equal: linear blend, then normalise
    safe = np.where(near, 1.0, sin)
    wa = np.where(near, 1 - u, np.sin((1 - u) * theta) / safe)
    wb = np.where(near, u, np.sin(u * theta) / safe)
    q = wa[:, None] * a + wb[:, None] * b
    out: F64 = q / np.linalg.norm(q, axis=1, keepdims=True)
    return out


# --- glTF samplers ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Sampler:
    """One decoded glTF animation sampler: key times [n] and values [n, c] ([n, 3, c] for
    CUBICSPLINE: in-tangent, value, out-tangent)."""

    times: F64
    values: F64
    interpolation: str
    rotation: bool = False

    def evaluate(self, t: npt.ArrayLike) -> F64:
        """Values at times `t` [F] -> [F, c]; before the first key the first value, after the
        last key the last value (glTF clamps)."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        times, n = self.times, len(self.times)
        cubic = self.interpolation == "CUBICSPLINE"
        keys = self.values[:, 1] if cubic else self.values
        if n == 1:
            return np.repeat(keys[:1], len(t), axis=0)
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, n - 2)
        t0, t1 = times[i], times[i + 1]
        dt = t1 - t0
        u = np.clip((t - t0) / dt, 0.0, 1.0)
        if self.interpolation == "STEP":
            out = keys[np.clip(np.searchsorted(times, t, side="right") - 1, 0, n - 1)]
        elif cubic:
            u2, u3 = u * u, u * u * u
            v0, v1 = self.values[i, 1], self.values[i + 1, 1]
            b0, a1 = self.values[i, 2], self.values[i + 1, 0]
            out = ((2 * u3 - 3 * u2 + 1)[:, None] * v0 + (dt * (u3 - 2 * u2 + u))[:, None] * b0
                   + (-2 * u3 + 3 * u2)[:, None] * v1 + (dt * (u3 - u2))[:, None] * a1)
            if self.rotation:
                norm = np.linalg.norm(out, axis=1, keepdims=True)
                out = out / np.where(norm == 0, 1.0, norm)
        elif self.rotation:
            out = _slerp(keys[i], keys[i + 1], u)
        else:
            out = keys[i] * (1 - u)[:, None] + keys[i + 1] * u[:, None]
        # Outside the key range the curve is clamped to its end values.
        out = np.where((t <= times[0])[:, None], keys[0], out)
        return np.where((t >= times[-1])[:, None], keys[-1], out)


def read_sampler(asset: GltfAsset, anim: int, index: int, path: str, width: int) -> Sampler:
    """Decode and check sampler `index` of animation `anim` for a channel of `path`.

    `width` is the number of values per key (3, 4, or the morph target count for weights).

    Raises:
        GltfError: wrong accessor types, counts that do not match, non-finite, negative or
            non-increasing key times, non-finite values, a zero rotation.
    """
    where = f"animations[{anim}].samplers[{index}]"
    sampler = asset.json["animations"][anim]["samplers"][index]
    interp = sampler.get("interpolation", "LINEAR")
    if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
        raise GltfError(f"{where}.interpolation {interp!r} is not LINEAR, STEP or CUBICSPLINE",
                        path=f"{where}.interpolation")
    inp = asset.accessor_info(sampler["input"])
    if inp.component_type != 5126 or inp.normalized:
        raise GltfError(f"{where}.input must be a float SCALAR accessor", path=f"{where}.input")
    times = asset.accessor(sampler["input"]).astype(np.float64)
    if not np.isfinite(times).all():
        raise GltfError(f"{where}.input holds NaN or infinite times", path=f"{where}.input")
    if times[0] < 0 or (len(times) > 1 and not bool(np.all(np.diff(times) > 0))):
        raise GltfError(f"{where}.input: key times must be >= 0 and strictly increasing",
                        path=f"{where}.input")
    out = asset.accessor_info(sampler["output"])
    expect_type = "SCALAR" if path == "weights" else f"VEC{width}"
    if out.type != expect_type or out.component_type not in _FLOAT_OR_NORMALIZED or (
            out.component_type != 5126 and not out.normalized):
        raise GltfError(f"{where}.output must be a float (or normalized integer) {expect_type} "
                        f"accessor for {path}", path=f"{where}.output")
    per_key = 3 if interp == "CUBICSPLINE" else 1
    per_acc = per_key * (width if path == "weights" else 1)
    if out.count != len(times) * per_acc:
        raise GltfError(f"{where}.output has {out.count} elements; {len(times)} keys of {path} "
                        f"({interp}) need {len(times) * per_acc}", path=f"{where}.output")
    values = asset.accessor(sampler["output"]).astype(np.float64).reshape(len(times), per_key, width)
    if not np.isfinite(values).all():
        raise GltfError(f"{where}.output holds NaN or infinite values", path=f"{where}.output")
    rotation = path == "rotation"
    if rotation:
        keys = values[:, 1 if per_key == 3 else 0]
        norm = np.linalg.norm(keys, axis=1)
        if (norm < 1e-8).any():
            raise GltfError(f"{where}.output holds a zero quaternion", path=f"{where}.output")
        values = values.copy()
        values[:, 1 if per_key == 3 else 0] = keys / norm[:, None]
    return Sampler(times, values if per_key == 3 else values[:, 0], interp, rotation)


def _between_error(sampler: Sampler, t: F64, vector: bool = True) -> float:
    """Largest deviation of the lerp (slerp for rotations, as degrees) of consecutive samples
    at `t` from the curve, half-way between them (where a smooth curve strays furthest)."""
    if len(t) < 2:
        return 0.0
    at = sampler.evaluate(t)
    mid = sampler.evaluate((t[:-1] + t[1:]) / 2)
    if sampler.rotation:
        q = _slerp(at[:-1], at[1:], np.full(len(t) - 1, 0.5))
        d = np.clip(np.abs(np.sum(q * mid, axis=1)), 0.0, 1.0)
        return float(np.degrees(2 * np.arccos(d)).max())
    lin = (at[:-1] + at[1:]) / 2
    diff = np.abs(lin - mid)
    return float((np.linalg.norm(diff, axis=1) if vector else diff).max())


# --- glTF -> AAU --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class JointTarget:
    """A glTF node animated as joint `joint` (position in `Skeleton.joints`) of a skeleton."""

    skeleton: int
    joint: int


@dataclass(frozen=True, slots=True)
class MorphTarget:
    """A glTF mesh node whose morph weights drive blendshape set `set_id` (`count` shapes)."""

    set_id: int
    count: int


@dataclass
class AnimationBindings:
    """Where each glTF node's animation goes in the ARF package (built by the importer)."""

    joints: dict[int, list[JointTarget]] = field(default_factory=dict)
    morphs: dict[int, list[MorphTarget]] = field(default_factory=dict)
    #: Rest TRS of every joint node (translation [3], rotation [4], scale [3]).
    rest: dict[int, tuple[F64, F64, F64]] = field(default_factory=dict)
    #: Nodes whose animation has nowhere to go, with the reason (mesh nodes, ...).
    unbound: dict[int, str] = field(default_factory=dict)


@dataclass
class Track:
    """One converted animation: an encoded AAU stream and what it holds."""

    name: str
    data: bytes
    profile: str
    timescale: float
    start: int  # first tick
    end: int  # last tick
    frames: int
    joints: int  # animated (skeleton, joint) pairs
    shapes: int  # animated blendshape weights
    source: int  # glTF animation index
    #: Resampling rate (frames per second) besides the key times; None: key times only.
    rate: float | None = None
    keys: int = 0  # distinct key times of the glTF animation
    #: Largest deviation, half-way between two consecutive samples, of their interpolation
    #: (lerp / slerp) from the glTF curves: translation and scale in model units, rotation in
    #: degrees, weights in weight units. What a player interpolating the samples can be off by.
    between: dict[str, float] = field(default_factory=dict)


def _timescale(times: F64) -> int:
    for fps in FRAME_RATES:
        x = times * fps
        if np.all(np.abs(x - np.round(x)) < 1e-3):
            return fps
    return FALLBACK_TIMESCALE


def _resample_timescale(times: F64, rate: float) -> float:
    """Ticks per second holding both the `rate` grid and every key: the smallest standard rate
    that is a whole multiple of `rate` with every key on it, else the largest such rate (keys
    then round to its ticks), else `rate` itself (a rate no standard rate is a multiple of)."""
    cands = [fps for fps in sorted({rate, *FRAME_RATES, 240, 600, FALLBACK_TIMESCALE})
             if fps >= rate and abs(fps / rate - round(fps / rate)) < 1e-9]
    for fps in cands:
        x = times * fps
        if np.all(np.abs(x - np.round(x)) < 1e-3):
            return float(fps)
    return float(cands[-1]) if cands else float(rate)


def _frame_ticks(times: F64, rate: float | None, limits: Limits, where: str) -> tuple[npt.NDArray[np.int64], float]:
    """Sample ticks and timescale: every key time, plus (with `rate`) every `1 / rate` seconds
    between the first and the last key."""
    t0, t1 = float(times.min()), float(times.max())
    if rate is not None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError("rate must be a positive number of frames per second")
        scale = _resample_timescale(times, rate)
        first, last = math.ceil(t0 * rate - 1e-9), math.floor(t1 * rate + 1e-9)
        if last - first + 1 > limits.max_aau_units:
            raise LimitExceeded("max_aau_units", last - first + 1, limits.max_aau_units, where)
        step = scale / rate
        grid = np.round(np.arange(first, last + 1, dtype=np.float64) * step).astype(np.int64)
    else:
        scale = float(_timescale(times))
        grid = np.zeros(0, dtype=np.int64)
    if t1 * scale > layout.MAX_TIMESTAMP:
        raise GltfError(f"{where}: time {t1} s does not fit a 32-bit tick at {scale:g} Hz")
    ticks = np.unique(np.concatenate([grid, np.round(times * scale).astype(np.int64)]))
    if len(ticks) > limits.max_aau_units:
        raise LimitExceeded("max_aau_units", len(ticks), limits.max_aau_units, where)
    return ticks, scale


def _check_size(frames: int, entries: int, per_entry: int, limits: Limits, where: str) -> None:
    total = frames * entries * per_entry
    if total > limits.max_tensor_elements:
        raise LimitExceeded("max_tensor_elements", total, limits.max_tensor_elements, where)


def gltf_animations_to_tracks(
    asset: GltfAsset,
    bindings: AnimationBindings,
    names: Sequence[str],
    *,
    rate: float | None = None,
    limits: Limits = DEFAULT_LIMITS,
    warn: Warn | None = None,
) -> list[Track]:
    """One AAU track per glTF animation that animates something the package has.

    Args:
        names: one track name per glTF animation (unique, entry-safe: the importer picks them).
        rate: resample at this many frames per second instead of at the key times.

    Raises:
        GltfError: a sampler is malformed (see `read_sampler`), or a time does not fit a tick.
        LimitExceeded: too many frames, or frames x entries too large.
    """
    say: Warn = warn or (lambda _m: None)
    tracks: list[Track] = []
    for a, anim in enumerate(asset.json.get("animations") or []):
        where = f"animations[{a}]"
        label = anim.get("name") if isinstance(anim.get("name"), str) else where
        # (skeleton, joint) -> {path: sampler}; set id -> (count, sampler)
        joint_curves: dict[tuple[int, int], dict[str, Sampler]] = {}
        joint_node: dict[tuple[int, int], int] = {}
        morph_curves: dict[int, tuple[int, Sampler]] = {}
        cache: dict[tuple[int, str, int], Sampler] = {}
        for c, ch in enumerate(anim.get("channels") or []):
            target = ch["target"]
            node, path = target.get("node"), target.get("path")
            cpath = f"{where}.channels[{c}]"
            if node is None:
                say(f"{cpath}: no target node (an extension target?); skipped")
                continue
            if path in _WIDTH:
                goals = bindings.joints.get(node)
                if not goals:
                    reason = bindings.unbound.get(node, "it is not a joint of any imported skin")
                    say(f"{label}: {cpath} animates the {path} of node {node}, but {reason}; skipped")
                    continue
                width = _WIDTH[path]
            elif path == "weights":
                morph_goals = bindings.morphs.get(node)
                if not morph_goals:
                    say(f"{label}: {cpath} animates morph weights of node {node}, which shows no "
                        "imported blendshape set; skipped")
                    continue
                width = morph_goals[0].count
            else:
                say(f"{label}: {cpath} has target path {path!r}, which arfsec does not convert; skipped")
                continue
            key = (ch["sampler"], path, width)
            if key not in cache:
                cache[key] = read_sampler(asset, a, ch["sampler"], path, width)
            sampler = cache[key]
            if path == "weights":
                for mt in bindings.morphs[node]:
                    if mt.set_id in morph_curves:
                        say(f"{label}: {cpath}: blendshape set {mt.set_id} is animated twice; the first "
                            "channel wins")
                        continue
                    morph_curves[mt.set_id] = (mt.count, sampler)
            else:
                for jt in bindings.joints[node]:
                    curves = joint_curves.setdefault((jt.skeleton, jt.joint), {})
                    joint_node[(jt.skeleton, jt.joint)] = node
                    if path in curves:
                        say(f"{label}: {cpath}: node {node} {path} is animated twice; the first wins")
                        continue
                    curves[path] = sampler
        if not joint_curves and not morph_curves:
            if anim.get("channels"):
                say(f"{label}: nothing it animates was imported; no track")
            continue
        samplers = [s for curves in joint_curves.values() for s in curves.values()]
        samplers += [s for _, s in morph_curves.values()]
        all_times = np.concatenate([s.times for s in samplers])
        ticks, timescale = _frame_ticks(all_times, rate, limits, where)
        if rate is None and any(s.interpolation == "CUBICSPLINE" for s in samplers):
            say(f"{label}: CUBICSPLINE curves are sampled at their keys only; pass a rate to "
                "resample them")
        frames = len(ticks)
        t = ticks.astype(np.float64) / timescale
        n_keys = len(np.unique(all_times))
        between: dict[str, float] = {}
        for curves in joint_curves.values():
            for path, smp in curves.items():
                between[path] = max(between.get(path, 0.0), _between_error(smp, t))
        for _, smp in morph_curves.values():
            between["weights"] = max(between.get("weights", 0.0), _between_error(smp, t, vector=False))
        _check_size(frames, len(joint_curves), 16, limits, where)
        _check_size(frames, sum(k for k, _ in morph_curves.values()), 1, limits, where)
        # Per skeleton: sorted joint indices and their local matrices [F, n, 16].
        joint_mats: dict[int, tuple[list[int], npt.NDArray[np.float32]]] = {}
        for sid in sorted({s for s, _ in joint_curves}):
            joints = sorted(j for s, j in joint_curves if s == sid)
            if len(joints) > layout.MAX_COUNT:
                raise LimitExceeded("joints per AAU unit", len(joints), layout.MAX_COUNT, where)
            mats = np.empty((frames, len(joints), 16), dtype=np.float32)
            for k, j in enumerate(joints):
                node = joint_node[(sid, j)]
                rt, rr, rs = bindings.rest[node]
                curves = joint_curves[(sid, j)]
                tr = curves["translation"].evaluate(t) if "translation" in curves else rt[None]
                ro = curves["rotation"].evaluate(t) if "rotation" in curves else rr[None]
                sc = curves["scale"].evaluate(t) if "scale" in curves else rs[None]
                local = compose_trs(np.broadcast_to(tr, (frames, 3)), np.broadcast_to(ro, (frames, 4)),
                                    np.broadcast_to(sc, (frames, 3)))
                mats[:, k] = local.reshape(frames, 16)
            joint_mats[sid] = (joints, mats)
        morph_weights = {sid: np.ascontiguousarray(s.evaluate(t), dtype=np.float32)
                         for sid, (_, s) in sorted(morph_curves.items())}
        for sid in [*joint_mats, *morph_weights]:
            if sid > layout.MAX_SET_ID:  # an AAU addresses sets with 16 bits
                raise LimitExceeded("AAU set id", sid, layout.MAX_SET_ID, where)
        for w in morph_weights.values():
            if w.shape[1] > layout.MAX_COUNT:
                raise LimitExceeded("blendshapes per AAU unit", w.shape[1], layout.MAX_COUNT, where)
        profile = BODY_URN if joint_mats else BLENDSHAPE_URN
        units: list[Unit] = [ConfigUnit(0, profile, timescale)]
        for f, tick in enumerate(ticks.tolist()):
            for sid, (joints, mats) in joint_mats.items():
                units.append(JointUnit(tick, sid, joints, mats[f]))
            for sid, w in morph_weights.items():
                units.append(BlendshapeUnit(tick, sid, np.arange(w.shape[1]), w[f]))
        tracks.append(Track(
            name=names[a], data=encode_stream(units), profile=profile, timescale=timescale,
            start=int(ticks[0]), end=int(ticks[-1]), frames=frames, joints=len(joint_curves),
            shapes=sum(w.shape[1] for w in morph_weights.values()), source=a, rate=rate, keys=n_keys,
            between=between,
        ))
        if rate is not None and frames > n_keys:
            stated = ", ".join(f"{k} {v:.3g}{' degrees' if k == 'rotation' else ''}"
                               for k, v in sorted(between.items()))
            say(f"{label}: resampled at {rate:g} Hz and at its {n_keys} key times ({frames} frames, timescale "
                f"{timescale:g}); each sample is the glTF pose at its time; half-way between two samples their "
                f"interpolation is within {stated or 'nothing'} of the glTF curves")
    return tracks


# --- AAU -> glTF --------------------------------------------------------------------------------


def _continuous(q: F64) -> F64:
    """Flip quaternion signs so consecutive keys lie on the same hemisphere (shortest slerp)."""
    if len(q) < 2:
        return q
    flips = np.sign(np.sum(q[1:] * q[:-1], axis=1))
    flips[flips == 0] = 1
    signs = np.concatenate([[1.0], np.cumprod(flips)])
    out: F64 = q * signs[:, None]
    return out


def _held(ticks: Sequence[int], values: npt.NDArray[np.floating], frames: npt.NDArray[np.int64],
          rest: npt.NDArray[np.floating] | None) -> tuple[list[int], npt.NDArray[np.float64]]:
    """Keys that make a LINEAR glTF curve show what a player holds at every frame of the track.

    A channel's samples may skip frames (a joint absent from a sample keeps its last pose, ARF.md
    section 8) or start late (it is at rest until its first sample): a glTF curve would
    interpolate across the gap, or clamp to its first key. So a copy of the held value is keyed
    at the last frame before the next sample, and the rest value at the track's first frame.
    """
    vals = np.asarray(values, dtype=np.float64)
    t = np.asarray(ticks, dtype=np.int64)
    # The frame just before each sample, and whether it lies after the previous sample.
    before = frames[np.maximum(np.searchsorted(frames, t) - 1, 0)]
    out_t: list[int] = []
    rows: list[npt.NDArray[np.float64]] = []
    if rest is not None and t[0] > frames[0]:
        out_t.append(int(frames[0]))
        rows.append(np.asarray(rest, dtype=np.float64))
        if before[0] > frames[0]:
            out_t.append(int(before[0]))
            rows.append(np.asarray(rest, dtype=np.float64))
    for k in range(len(t)):
        if k and before[k] > t[k - 1]:
            out_t.append(int(before[k]))
            rows.append(vals[k - 1])
        out_t.append(int(t[k]))
        rows.append(vals[k])
    return out_t, np.stack(rows)


def _strict_times(ticks: Sequence[int], timescale: float) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.intp]]:
    """float32 key times and the sample rows to keep, so times strictly increase as float32."""
    times = (np.asarray(ticks, dtype=np.float64) / timescale).astype(np.float32)
    keep = np.ones(len(times), dtype=bool)
    keep[:-1] = times[1:] > times[:-1]  # of equal float32 times keep the last sample
    return times[keep], np.flatnonzero(keep)


def track_to_animation(
    units: Iterable[Unit],
    *,
    name: str,
    joint_nodes: Mapping[int, Sequence[int]],
    morph_nodes: Mapping[int, Sequence[int]],
    shape_counts: Mapping[int, int],
    weight_maps: Mapping[int, npt.NDArray[np.float32]] | None = None,
    rest_local: Mapping[int, npt.NDArray[np.floating]] | None = None,
    warn: Warn | None = None,
) -> AnimationData | None:
    """A glTF animation from a decoded track; None when it animates nothing exported.

    Args:
        joint_nodes: skeleton id -> glTF node index of each joint (in `Skeleton.joints` order).
        morph_nodes: blendshape set id -> glTF nodes whose mesh shows the set.
        shape_counts: blendshape set id -> number of shapes.
        weight_maps: set id -> matrix A [shapes, parameters] when the track's profile is a
            framework with a mapping (`arf_weights = A @ framework_weights`, as the Animator).
        rest_local: skeleton id -> rest local matrices [J, 4, 4], the pose of a joint before its
            first sample (without it the curve starts at the first sample).

    Each channel is keyed so that a LINEAR glTF player shows, at every frame of the track, the
    pose an ARF player holds then (see `_held`).
    """
    say: Warn = warn or (lambda _m: None)
    timescale: float | None = None
    joint_samples: dict[tuple[int, int], tuple[list[int], list[npt.NDArray[np.float32]]]] = {}
    states: dict[int, npt.NDArray[np.float32]] = {}
    morph_ticks: dict[int, list[int]] = {}
    morph_rows: dict[int, list[npt.NDArray[np.float32]]] = {}
    pending: set[int] = set()
    current: int | None = None
    frame_ticks: list[int] = []
    skipped: set[tuple[str, int]] = set()

    def flush() -> None:
        for sid in sorted(pending):
            state = states[sid]
            a = (weight_maps or {}).get(sid)
            morph_ticks.setdefault(sid, []).append(current if current is not None else 0)
            morph_rows.setdefault(sid, []).append(a @ state if a is not None else state.copy())
        pending.clear()

    for unit in units:
        if isinstance(unit, ConfigUnit):
            timescale = unit.timescale if timescale is None else timescale
            continue
        if not isinstance(unit, JointUnit | BlendshapeUnit):
            continue
        if unit.timestamp != current:
            flush()
            current = unit.timestamp
            frame_ticks.append(unit.timestamp)
        if isinstance(unit, JointUnit):
            nodes = joint_nodes.get(unit.set_id)
            if nodes is None:
                if ("joint", unit.set_id) not in skipped:
                    say(f"{name}: joint samples for skeleton {unit.set_id}, which is not exported; skipped")
                    skipped.add(("joint", unit.set_id))
                continue
            for idx, mat in zip(unit.indices.tolist(), unit.matrices, strict=True):
                if idx >= len(nodes):
                    continue
                ticks, mats = joint_samples.setdefault((unit.set_id, idx), ([], []))
                if ticks and ticks[-1] == unit.timestamp:
                    mats[-1] = mat
                else:
                    ticks.append(unit.timestamp)
                    mats.append(mat)
        else:
            count = shape_counts.get(unit.set_id)
            if count is None or unit.set_id not in morph_nodes:
                if ("blendshape", unit.set_id) not in skipped:
                    say(f"{name}: weights for blendshape set {unit.set_id}, which is not exported; skipped")
                    skipped.add(("blendshape", unit.set_id))
                continue
            a = (weight_maps or {}).get(unit.set_id)
            size = a.shape[1] if a is not None else count
            state = states.setdefault(unit.set_id, np.zeros(size, dtype=np.float32))
            ok = unit.indices < size
            state[unit.indices[ok]] = unit.weights[ok]
            pending.add(unit.set_id)
    flush()
    if timescale is None or not frame_ticks:
        return None
    frames = np.asarray(frame_ticks, dtype=np.int64)
    samplers: list[SamplerData] = []
    channels: list[ChannelData] = []
    used: set[tuple[int, str]] = set()
    for (sid, idx), (ticks, mats) in sorted(joint_samples.items()):
        node = joint_nodes[sid][idx]
        if (node, "rotation") in used:
            say(f"{name}: node {node} is a joint of two skeletons; the first skeleton's samples win")
            continue
        rest = rest_local.get(sid) if rest_local is not None else None
        held_ticks, held = _held(ticks, np.stack(mats).reshape(-1, 16), frames,
                                 rest[idx].reshape(16) if rest is not None and idx < len(rest) else None)
        times, keep = _strict_times(held_ticks, timescale)
        t, q, s, err = decompose(held[keep].reshape(-1, 4, 4))
        if err.size and float(err.max()) > 1e-4:
            say(f"{name}: joint {idx} of skeleton {sid} has sheared matrices; TRS approximates them "
                f"(error {float(err.max()):.2g})")
        for path, values in (("translation", t), ("rotation", _continuous(q)), ("scale", s)):
            samplers.append(SamplerData(times, values))
            channels.append(ChannelData(len(samplers) - 1, node, path))
            used.add((node, path))
    for sid in sorted(morph_ticks):
        stacked = np.stack(morph_rows[sid])
        held_ticks, held = _held(morph_ticks[sid], stacked, frames, np.zeros(stacked.shape[1]))
        times, keep = _strict_times(held_ticks, timescale)
        rows = held[keep]
        for node in morph_nodes[sid]:
            if (node, "weights") in used:
                continue
            samplers.append(SamplerData(times, rows.reshape(-1)))
            channels.append(ChannelData(len(samplers) - 1, node, "weights"))
            used.add((node, "weights"))
    if not channels:
        return None
    return AnimationData(samplers=samplers, channels=channels, name=name)
