"""Track names, locations and the constants every tracks module shares."""


from __future__ import annotations

import re

from arfsec.errors import UsageError
from arfsec.limits import DEFAULT_LIMITS
from arfsec.stream import layout

TRACK_DIR = "animations/"
TRACK_SUFFIX = ".aau"
#: libarf's fixed, undeclared track paths (ARF.md section 9).
LIBARF_TRACKS = ("animations/face.bin", "animations/joints.bin", "animations/landmarks.bin")
#: The `preamble.supportedAnimations` group that lists a profile, by the kind of sample it drives.
PROFILE_GROUPS = {
    "blendshape": "faceAnimations",
    "joint": "bodyAnimations",
    "landmark": "landmarkAnimations",
    "texture": "textureAnimations",
}
#: Entry count used for a set whose size cannot be read: the set exists, its indices go unchecked.
UNKNOWN_COUNT = layout.MAX_COUNT
#: Warnings reported per stream by `check_stored_streams`; the rest are counted in one line.
WARNINGS_PER_STREAM = 20

# A file stem that is safe on every filesystem: no separators, dots, spaces or device names.
_STEM = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,63}")
_DEVICE_NAMES = {"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)), *(f"lpt{i}" for i in range(10))}
_INDEX_KEYS = ("name", "uri", "start", "end")
_MAX_SEQUENCE_NAME = DEFAULT_LIMITS.max_sequence_name



# --- names ------------------------------------------------------------------------------------
def check_track_name(name: str) -> str:
    """Refuse a track name that is not a safe file stem (it becomes `animations/<name>.aau`).

    Raises:
        UsageError: the name has separators, dots, spaces, is a device name or is too long.
    """
    if not _STEM.fullmatch(name) or name.lower() in _DEVICE_NAMES:
        raise UsageError(f"track name {name!r} is not a safe file stem: use 1-64 letters, digits, '_' or '-', "
                         "starting with a letter, digit or '_'")
    return name


def track_uri(name: str) -> str:
    """The entry a track of this name is stored at (ARF.md section 4)."""
    return f"{TRACK_DIR}{check_track_name(name)}{TRACK_SUFFIX}"


def _is_track_entry(name: str) -> bool:
    """An entry directly under `animations/` that holds a stream (`.aau`, or libarf's `.bin`)."""
    if not name.startswith(TRACK_DIR):
        return False
    rest = name[len(TRACK_DIR):]
    return "/" not in rest and rest.endswith((TRACK_SUFFIX, ".bin")) and len(rest) > 4
