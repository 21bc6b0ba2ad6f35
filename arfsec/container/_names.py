"""Entry-name rules shared by the reader, the writer and the extractor.

A name is refused, never repaired: silently stripping `..` or a leading `/` (what `zipfile`'s
`extractall` does) means two tools can disagree about which file an entry is. The rules:

- valid UTF-8; without flag bit 11 only ASCII (otherwise the encoding is CP437-or-UTF-8 ambiguous);
- not empty, at most `Limits.max_name_length` bytes and `Limits.max_path_depth` components;
- no leading `/`, no empty, `.` or `..` component, trailing `/` only for directory entries;
- no backslash (a separator on Windows), no `:` (drive letters and NTFS alternate data streams),
  no C0/C1 control characters (NUL included), no bidirectional-override or line-separator
  characters (they make a name display as a different one, "Trojan Source" style);
- no two names equal after NFC normalisation and case folding, and no name that is both a file
  and the parent directory of another entry (they overwrite each other on extraction).
"""

from __future__ import annotations

import re
import unicodedata

from arfsec.errors import NameCollision, UnsafePath
from arfsec.limits import Limits

__all__ = ["NameIndex", "check_name", "collision_key", "decode_name"]

_FORBIDDEN = re.compile("[\x00-\x1f\x7f-\x9f\\\\:\u061c\u200e\u200f\u2028\u2029\u202a-\u202e\u2066-\u2069]")


# Components of letters, digits, "_", "-" and "." that do not start with "."; so no "." or
# ".." component, no empty one, nothing needing the slow checks below.
_PLAIN = re.compile(r"(?:[A-Za-z0-9_\-][A-Za-z0-9_.\-]*/)*[A-Za-z0-9_\-][A-Za-z0-9_.\-]*/?")


def decode_name(raw: bytes, utf8_flag: bool, *, offset: int | None = None) -> str:
    """Decode a stored name, refusing anything whose meaning depends on the reader."""
    if utf8_flag:
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise UnsafePath(
                "entry name is not valid UTF-8",
                entry=raw.decode("utf-8", "backslashreplace"),
                offset=offset,
            ) from None
    if raw.isascii():
        return raw.decode("ascii")
    raise UnsafePath(
        "non-ASCII entry name without the UTF-8 flag (bit 11): CP437 and UTF-8 readers would see different names",
        entry=raw.decode("utf-8", "backslashreplace"),
        offset=offset,
    )


def check_name(name: str, limits: Limits, *, offset: int | None = None) -> bool:
    """Raise `UnsafePath` unless `name` is a safe relative entry name.

    Returns whether it names a directory (a trailing `/`); callers must then make sure a
    directory entry holds no data.
    """
    if _PLAIN.fullmatch(name):  # fast path for ordinary ASCII paths, same verdict
        depth = name.count("/") + (name[-1] != "/")
        if len(name) <= limits.max_name_length and depth <= limits.max_path_depth:
            return name[-1] == "/"
    if not name:
        raise UnsafePath("empty entry name", entry=name, offset=offset)
    length = len(name) if name.isascii() else len(name.encode("utf-8"))
    if length > limits.max_name_length:
        raise UnsafePath(
            f"entry name is {length} bytes, over max_name_length={limits.max_name_length}",
            entry=name,
            offset=offset,
        )
    bad = _FORBIDDEN.search(name)
    if bad is not None:
        char = bad.group()
        if char == "\\":
            what = "a backslash (a path separator on Windows)"
        elif char == ":":
            what = "':' (a drive letter or NTFS stream on Windows)"
        else:
            what = f"the control or bidirectional character U+{ord(char):04X}"
        raise UnsafePath(f"entry name contains {what}", entry=name, offset=offset)
    if name[0] == "/":
        raise UnsafePath("absolute entry name", entry=name, offset=offset)
    is_dir = name[-1] == "/"
    parts = (name[:-1] if is_dir else name).split("/")
    if "" in parts:
        raise UnsafePath("entry name has an empty path component", entry=name, offset=offset)
    if "." in parts or ".." in parts:
        raise UnsafePath("entry name has a '.' or '..' component", entry=name, offset=offset)
    if len(parts) > limits.max_path_depth:
        raise UnsafePath(
            f"entry name has {len(parts)} components, over max_path_depth={limits.max_path_depth}",
            entry=name,
            offset=offset,
        )
    return is_dir


def collision_key(name: str) -> str:
    """The form under which two names land on the same file on macOS or Windows."""
    name = name.rstrip("/")
    if name.isascii():
        return name.lower()
    return unicodedata.normalize("NFC", unicodedata.normalize("NFC", name).casefold())


class NameIndex:
    """Accumulates names and raises `NameCollision` on the first clash.

    Keyed by `collision_key`, so `Tex.png`/`tex.png` and NFC/NFD forms of one name clash, and
    so does a file `a` next to an entry `a/b` (the file and the directory cannot both exist).
    """

    def __init__(self) -> None:
        self._entries: dict[str, tuple[str, bool]] = {}  # key -> (name, is_dir)
        self._parents: dict[str, str] = {}  # key of an implied directory -> a name below it

    def check(self, name: str, is_dir: bool, *, offset: int | None = None) -> tuple[str, list[str]]:
        """Raise `NameCollision` if `name` cannot join; else return its key and parent keys."""
        key = collision_key(name)
        other = self._entries.get(key)
        if other is not None:
            if other[0] == name:
                raise NameCollision("duplicate entry name", entry=name, offset=offset)
            raise NameCollision(
                f"entry name collides with {other[0]!r} after Unicode normalisation and case folding",
                entry=name,
                offset=offset,
            )
        if not is_dir and key in self._parents:
            raise NameCollision(
                f"entry is a file but {self._parents[key]!r} needs it to be a directory",
                entry=name,
                offset=offset,
            )
        parents: list[str] = []
        cut = key.rfind("/")
        if cut == -1 or key[:cut] in self._parents:
            # Registering a directory registers all its ancestors, each checked then: a
            # sibling of an earlier entry needs no walk up the tree.
            return key, parents
        cut = key.find("/")
        while cut != -1:
            parent = key[:cut]
            above = self._entries.get(parent)
            if above is not None and not above[1]:
                raise NameCollision(
                    f"entry needs {above[0]!r} to be a directory, but it is a file",
                    entry=name,
                    offset=offset,
                )
            parents.append(parent)
            cut = key.find("/", cut + 1)
        return key, parents

    def add(self, name: str, is_dir: bool, *, offset: int | None = None) -> None:
        """`check`, then register the name (nothing is registered if the check fails)."""
        key, parents = self.check(name, is_dir, offset=offset)
        for parent in parents:
            self._parents.setdefault(parent, name)
        self._entries[key] = (name, is_dir)
