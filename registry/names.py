"""Package names and versions as the registry accepts them (docs/registry.md, "Names").

`OWNER/NAME` with each part `[a-z0-9][a-z0-9._-]{0,63}` and no `..`; `VERSION`
`[0-9A-Za-z][0-9A-Za-z.+_-]{0,63}`. Lower-case ASCII only, so two names never differ by case
or by a confusable code point (SECURITY.md 10 D5), and no part can be a path step.
"""

from __future__ import annotations

import re

from registry.errors import RegistryError

__all__ = ["check_name", "check_part", "check_version", "split_name"]

_PART = re.compile(r"[a-z0-9][a-z0-9._-]{0,63}")
_VERSION = re.compile(r"[0-9A-Za-z][0-9A-Za-z.+_-]{0,63}")


def check_part(value: str, what: str) -> str:
    if not isinstance(value, str) or not _PART.fullmatch(value) or ".." in value:
        raise RegistryError("NAME_INVALID", f"{what} must match [a-z0-9][a-z0-9._-]{{0,63}} without '..'",
                            field=what, value=_shown(value))
    return value


def check_version(value: str) -> str:
    if not isinstance(value, str) or not _VERSION.fullmatch(value) or ".." in value:
        raise RegistryError("NAME_INVALID", "version must match [0-9A-Za-z][0-9A-Za-z.+_-]{0,63} without '..'",
                            field="version", value=_shown(value))
    return value


def split_name(full: str) -> tuple[str, str]:
    """`owner/name` -> (owner, name), each checked."""
    if not isinstance(full, str) or full.count("/") != 1:
        raise RegistryError("NAME_INVALID", "a package name is OWNER/NAME", field="name", value=_shown(full))
    owner, name = full.split("/")
    return check_part(owner, "owner"), check_part(name, "name")


def check_name(owner: str, name: str, version: str | None = None) -> None:
    check_part(owner, "owner")
    check_part(name, "name")
    if version is not None:
        check_version(version)


def _shown(value: object) -> str:
    """The refused value, shortened and escaped so an error never echoes unbounded input."""
    text = value if isinstance(value, str) else repr(value)
    return text[:80].encode("unicode_escape").decode("ascii")
