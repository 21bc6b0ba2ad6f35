"""A humanoid skeleton in T-pose: +Y up, facing +Z, metres (ARF.md section 1).

Joint names follow the VRM 1.0 humanoid bone names, which most retargeting tools know;
`mapping` paths follow the 23090-14 avatar path taxonomy (`/full_body/...`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["HUMANOID", "JointSpec", "humanoid_joints"]


@dataclass(frozen=True)
class JointSpec:
    name: str
    parent: str | None
    offset: tuple[float, float, float]  # translation from the parent joint, rest pose
    path: str  # semantic mapping path
    radius: float = 0.0  # radius of the body segment from this joint to its first child


def _side(side: str, x: float) -> float:
    return x if side == "left" else -x


def _build() -> list[JointSpec]:
    j: list[JointSpec] = [
        JointSpec("hips", None, (0.0, 0.95, 0.0), "/full_body/lower_body/pelvis", 0.15),
        JointSpec("spine", "hips", (0.0, 0.10, 0.0), "/full_body/upper_body/spine", 0.14),
        JointSpec("chest", "spine", (0.0, 0.12, 0.0), "/full_body/upper_body/chest", 0.15),
        JointSpec("upperChest", "chest", (0.0, 0.12, 0.0), "/full_body/upper_body/upper_chest", 0.15),
        JointSpec("neck", "upperChest", (0.0, 0.13, 0.0), "/full_body/upper_body/neck", 0.05),
        JointSpec("head", "neck", (0.0, 0.08, 0.0), "/full_body/upper_body/head", 0.11),
        JointSpec("jaw", "head", (0.0, 0.03, 0.03), "/full_body/upper_body/head/jaw"),
        JointSpec("leftEye", "head", (0.032, 0.10, 0.085), "/full_body/upper_body/head/eye_left"),
        JointSpec("rightEye", "head", (-0.032, 0.10, 0.085), "/full_body/upper_body/head/eye_right"),
    ]
    for side in ("left", "right"):
        s = side.capitalize()
        arm = f"/full_body/upper_body/arm_{side}"
        j += [
            JointSpec(f"{side}Shoulder", "upperChest", (_side(side, 0.03), 0.10, 0.0), f"{arm}/shoulder", 0.05),
            JointSpec(f"{side}UpperArm", f"{side}Shoulder", (_side(side, 0.12), 0.0, 0.0), f"{arm}/upper_arm", 0.045),
            JointSpec(f"{side}LowerArm", f"{side}UpperArm", (_side(side, 0.26), 0.0, 0.0), f"{arm}/lower_arm", 0.035),
            JointSpec(f"{side}Hand", f"{side}LowerArm", (_side(side, 0.25), 0.0, 0.0), f"{arm}/hand_{side}", 0.03),
        ]
        fingers = (
            ("Thumb", (0.02, -0.01, 0.03), ("Metacarpal", "Proximal", "Distal", "Tip"), 0.011),
            ("Index", (0.08, 0.0, 0.03), ("Proximal", "Intermediate", "Distal", "Tip"), 0.009),
            ("Middle", (0.085, 0.0, 0.01), ("Proximal", "Intermediate", "Distal", "Tip"), 0.009),
            ("Ring", (0.08, 0.0, -0.01), ("Proximal", "Intermediate", "Distal", "Tip"), 0.0085),
            ("Little", (0.07, 0.0, -0.03), ("Proximal", "Intermediate", "Distal", "Tip"), 0.008),
        )
        for finger, base, parts, radius in fingers:
            parent = f"{side}Hand"
            for k, part in enumerate(parts):
                off = (_side(side, base[0]), base[1], base[2]) if k == 0 else (_side(side, 0.032 - 0.004 * k), 0.0, 0.0)
                name = f"{side}{finger}{part}"
                leaf = part == "Tip"
                j.append(JointSpec(name, parent, off, f"{arm}/hand_{side}/{finger.lower()}/{part.lower()}",
                                   0.0 if leaf else radius))
                parent = name
        leg = f"/full_body/lower_body/leg_{side}"
        j += [
            JointSpec(f"{side}UpperLeg", "hips", (_side(side, 0.09), -0.05, 0.0), f"{leg}/upper_leg", 0.07),
            JointSpec(f"{side}LowerLeg", f"{side}UpperLeg", (0.0, -0.42, 0.0), f"{leg}/lower_leg", 0.05),
            JointSpec(f"{side}Foot", f"{side}LowerLeg", (0.0, -0.42, 0.0), f"{leg}/foot", 0.04),
            JointSpec(f"{side}Toes", f"{side}Foot", (0.0, -0.05, 0.13), f"{leg}/toes", 0.0),
        ]
        del s
    return j


#: 65 joints, parents before children.
HUMANOID: tuple[JointSpec, ...] = tuple(_build())


def humanoid_joints(count: int) -> list[JointSpec]:
    """`count` joints: a prefix of the humanoid (parents first), or extra face joints.

    Face rigs are flat (each joint a child of the head), which keeps a 100-joint skeleton
    at the humanoid's depth of about a dozen levels.
    """
    if count < 1:
        raise ValueError("a skeleton needs at least one joint")
    # Keep a closed prefix: the order above lists torso, head, then limbs; cut whole chains.
    joints = list(HUMANOID[:count])
    names = {x.name for x in joints}
    joints = [x for x in joints if x.parent is None or x.parent in names]
    k = 0
    while len(joints) < count:
        angle = 2 * np.pi * k / 36
        off = (0.08 * float(np.sin(angle)), 0.1 + 0.04 * float(np.cos(angle)), 0.09)
        joints.append(JointSpec(f"face{k}", "head", off, f"/full_body/upper_body/head/face/{k}", 0.0))
        k += 1
    return joints


def rest_globals(joints: list[JointSpec]) -> npt.NDArray[np.float64]:
    """Global rest positions [J, 3] (the T-pose has no rotations)."""
    index = {x.name: i for i, x in enumerate(joints)}
    pos = np.zeros((len(joints), 3))
    for i, x in enumerate(joints):
        base = pos[index[x.parent]] if x.parent is not None else 0.0
        pos[i] = base + np.asarray(x.offset)
    return pos
