"""Animation frameworks: parameter tables and the linear maps onto an avatar's own names.

A stream whose CONFIG profile is a framework URN sends *framework parameter* indices
(ARF.md section 7). The avatar's `components.mappings` entry for that URN says which ARF
blendshape (or joint) each parameter drives, with a weight; `weight_map` turns that into
a matrix A so that `arf_weights = A @ framework_weights`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "ARKIT_BLENDSHAPES",
    "ARKIT_URN",
    "FB_FACE2_EXPRESSIONS",
    "FB_FACE2_TO_ARKIT",
    "FB_FACE2_URN",
    "FRAMEWORKS",
    "Framework",
    "weight_map",
]

#: No URN is registered for ARKit's blendshapes; ours says so by its namespace.
ARKIT_URN = "urn:arfsec:framework:arkit:blendshapes:52"
#: The URN blender2arf uses for OpenXR XR_FB_face_tracking2.
FB_FACE2_URN = "urn:khronos:openxr:facial-animation:fb-tracking2"

#: ARKit's 52 ARFaceAnchor blendshape locations, in ARKit's documented (alphabetical) order.
ARKIT_BLENDSHAPES: tuple[str, ...] = (
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight",
    "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft",
    "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight",
    "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft", "jawOpen", "jawRight", "mouthClose",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight", "mouthFunnel",
    "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight",
    "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower",
    "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthUpperUpLeft", "mouthUpperUpRight", "noseSneerLeft", "noseSneerRight", "tongueOut",
)

_FB_STEMS = (
    "BROW_LOWERER_L", "BROW_LOWERER_R", "CHEEK_PUFF_L", "CHEEK_PUFF_R", "CHEEK_RAISER_L", "CHEEK_RAISER_R",
    "CHEEK_SUCK_L", "CHEEK_SUCK_R", "CHIN_RAISER_B", "CHIN_RAISER_T", "DIMPLER_L", "DIMPLER_R",
    "EYES_CLOSED_L", "EYES_CLOSED_R", "EYES_LOOK_DOWN_L", "EYES_LOOK_DOWN_R", "EYES_LOOK_LEFT_L",
    "EYES_LOOK_LEFT_R", "EYES_LOOK_RIGHT_L", "EYES_LOOK_RIGHT_R", "EYES_LOOK_UP_L", "EYES_LOOK_UP_R",
    "INNER_BROW_RAISER_L", "INNER_BROW_RAISER_R", "JAW_DROP", "JAW_SIDEWAYS_LEFT", "JAW_SIDEWAYS_RIGHT",
    "JAW_THRUST", "LID_TIGHTENER_L", "LID_TIGHTENER_R", "LIP_CORNER_DEPRESSOR_L", "LIP_CORNER_DEPRESSOR_R",
    "LIP_CORNER_PULLER_L", "LIP_CORNER_PULLER_R", "LIP_FUNNELER_LB", "LIP_FUNNELER_LT", "LIP_FUNNELER_RB",
    "LIP_FUNNELER_RT", "LIP_PRESSOR_L", "LIP_PRESSOR_R", "LIP_PUCKER_L", "LIP_PUCKER_R", "LIP_STRETCHER_L",
    "LIP_STRETCHER_R", "LIP_SUCK_LB", "LIP_SUCK_LT", "LIP_SUCK_RB", "LIP_SUCK_RT", "LIP_TIGHTENER_L",
    "LIP_TIGHTENER_R", "LIPS_TOWARD", "LOWER_LIP_DEPRESSOR_L", "LOWER_LIP_DEPRESSOR_R", "MOUTH_LEFT",
    "MOUTH_RIGHT", "NOSE_WRINKLER_L", "NOSE_WRINKLER_R", "OUTER_BROW_RAISER_L", "OUTER_BROW_RAISER_R",
    "UPPER_LID_RAISER_L", "UPPER_LID_RAISER_R", "UPPER_LIP_RAISER_L", "UPPER_LIP_RAISER_R",
    "TONGUE_TIP_INTERDENTAL", "TONGUE_TIP_ALVEOLAR", "TONGUE_FRONT_DORSAL_PALATE", "TONGUE_MID_DORSAL_PALATE",
    "TONGUE_BACK_DORSAL_VELAR", "TONGUE_OUT", "TONGUE_RETREAT",
)
#: OpenXR XrFaceExpression2FB, in enum order (XR_FACE_EXPRESSION2_COUNT_FB = 70).
FB_FACE2_EXPRESSIONS: tuple[str, ...] = tuple(f"XR_FACE_EXPRESSION2_{s}_FB" for s in _FB_STEMS)


def _fb(stem: str) -> str:
    return f"XR_FACE_EXPRESSION2_{stem}_FB"


def _sided(fb: str, arkit: str) -> list[tuple[str, str, float]]:
    return [(_fb(f"{fb}_L"), f"{arkit}Left", 1.0), (_fb(f"{fb}_R"), f"{arkit}Right", 1.0)]


#: (FB expression, ARKit blendshape, weight): FACS-based correspondences. Expressions
#: without an ARKit counterpart (cheek suck, lip tightener, most tongue shapes) drive nothing.
FB_FACE2_TO_ARKIT: tuple[tuple[str, str, float], ...] = tuple(
    _sided("BROW_LOWERER", "browDown") + _sided("CHEEK_RAISER", "cheekSquint") + _sided("DIMPLER", "mouthDimple")
    + _sided("EYES_CLOSED", "eyeBlink") + _sided("EYES_LOOK_DOWN", "eyeLookDown")
    + _sided("EYES_LOOK_UP", "eyeLookUp") + _sided("LID_TIGHTENER", "eyeSquint")
    + _sided("LIP_CORNER_DEPRESSOR", "mouthFrown") + _sided("LIP_CORNER_PULLER", "mouthSmile")
    + _sided("LIP_PRESSOR", "mouthPress") + _sided("LIP_STRETCHER", "mouthStretch")
    + _sided("LOWER_LIP_DEPRESSOR", "mouthLowerDown") + _sided("NOSE_WRINKLER", "noseSneer")
    + _sided("OUTER_BROW_RAISER", "browOuterUp") + _sided("UPPER_LID_RAISER", "eyeWide")
    + _sided("UPPER_LIP_RAISER", "mouthUpperUp")
    + [
        (_fb("CHEEK_PUFF_L"), "cheekPuff", 0.5), (_fb("CHEEK_PUFF_R"), "cheekPuff", 0.5),
        (_fb("CHIN_RAISER_B"), "mouthShrugLower", 1.0), (_fb("CHIN_RAISER_T"), "mouthShrugUpper", 1.0),
        # Looking left is outward for the left eye and inward for the right eye.
        (_fb("EYES_LOOK_LEFT_L"), "eyeLookOutLeft", 1.0), (_fb("EYES_LOOK_LEFT_R"), "eyeLookInRight", 1.0),
        (_fb("EYES_LOOK_RIGHT_L"), "eyeLookInLeft", 1.0), (_fb("EYES_LOOK_RIGHT_R"), "eyeLookOutRight", 1.0),
        (_fb("INNER_BROW_RAISER_L"), "browInnerUp", 0.5), (_fb("INNER_BROW_RAISER_R"), "browInnerUp", 0.5),
        (_fb("JAW_DROP"), "jawOpen", 1.0), (_fb("JAW_SIDEWAYS_LEFT"), "jawLeft", 1.0),
        (_fb("JAW_SIDEWAYS_RIGHT"), "jawRight", 1.0), (_fb("JAW_THRUST"), "jawForward", 1.0),
        (_fb("LIP_FUNNELER_LB"), "mouthFunnel", 0.25), (_fb("LIP_FUNNELER_LT"), "mouthFunnel", 0.25),
        (_fb("LIP_FUNNELER_RB"), "mouthFunnel", 0.25), (_fb("LIP_FUNNELER_RT"), "mouthFunnel", 0.25),
        (_fb("LIP_PUCKER_L"), "mouthPucker", 0.5), (_fb("LIP_PUCKER_R"), "mouthPucker", 0.5),
        (_fb("LIP_SUCK_LB"), "mouthRollLower", 0.5), (_fb("LIP_SUCK_RB"), "mouthRollLower", 0.5),
        (_fb("LIP_SUCK_LT"), "mouthRollUpper", 0.5), (_fb("LIP_SUCK_RT"), "mouthRollUpper", 0.5),
        (_fb("LIPS_TOWARD"), "mouthClose", 1.0), (_fb("MOUTH_LEFT"), "mouthLeft", 1.0),
        (_fb("MOUTH_RIGHT"), "mouthRight", 1.0), (_fb("TONGUE_OUT"), "tongueOut", 1.0),
    ]
)


@dataclass(frozen=True)
class Framework:
    urn: str
    parameters: tuple[str, ...]
    kind: str  # "blendshape" or "bone"


FRAMEWORKS: dict[str, Framework] = {
    ARKIT_URN: Framework(ARKIT_URN, ARKIT_BLENDSHAPES, "blendshape"),
    FB_FACE2_URN: Framework(FB_FACE2_URN, FB_FACE2_EXPRESSIONS, "blendshape"),
}


def weight_map(
    arf_names: Sequence[str],
    parameters: Sequence[str],
    entries: Sequence[tuple[str, str, float]],
) -> tuple[npt.NDArray[np.float32], list[str]]:
    """A [len(arf_names), len(parameters)] matrix from (arf source, parameter, weight) entries.

    Returns the matrix and the entries that named an unknown source or parameter, so the
    caller can report them instead of dropping them silently.
    """
    a = np.zeros((len(arf_names), len(parameters)), dtype=np.float32)
    arf_index = {n: i for i, n in enumerate(arf_names)}
    par_index = {n: i for i, n in enumerate(parameters)}
    unknown: list[str] = []
    for source, target, weight in entries:
        i, j = arf_index.get(source), par_index.get(target)
        if i is None or j is None:
            unknown.append(f"{source} <- {target}")
            continue
        a[i, j] += weight
    return a, unknown
