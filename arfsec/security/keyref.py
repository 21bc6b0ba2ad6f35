"""Names are not files: how a command-line key argument is read (issue 10 item 2).

A bare word is a keystore name and nothing else. Resolving it as a file first let a package
shipped next to a PEM called `alice` verify as "trusted by alice" for anyone who ran
`arf verify --trust alice` in that directory. So, in this order:

1. a key URI (`did:key:`, `file:`, `https:`, `http:`): resolved and pinned (`KeyResolver`);
2. a value holding a path separator (`/`, or the platform's own) is a path to a PEM/JWK file;
3. anything else is the name of a key in the keystore (`KeyNotFound` when there is none),
   even when a file of that name exists in the working directory.

A file without a separator in its name is given as `./alice.pem` or with the option's
`--...-file` twin (`--trust-file`), which takes only paths.

Example:

    key, uri = public_key_ref("alice")             # keystore key "alice"
    key, uri = public_key_ref("./alice.pem")       # the file
"""

from __future__ import annotations

import os
from pathlib import Path

from arfsec.errors import PathError, PathIsDirectory, PathNotFound
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.keys import PublicKey, load_public_key

__all__ = ["URI_PREFIXES", "is_path", "public_key_file", "public_key_ref"]

URI_PREFIXES = ("did:key:", "file:", "https:", "http:")


def is_path(value: str) -> bool:
    """True when `value` names a file: it holds a path separator."""
    return "/" in value or os.sep in value or (os.altsep is not None and os.altsep in value)


def public_key_file(path: str | os.PathLike[str], *, limits: Limits = DEFAULT_LIMITS) -> PublicKey:
    """A PEM or JWK public key file, read bounded (`PathError`, a `UsageError`, when it cannot be read)."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            data = f.read(limits.max_key_size + 1)
    except FileNotFoundError:
        raise PathNotFound(f"{p} does not exist: check the path", path=str(p)) from None
    except IsADirectoryError:
        raise PathIsDirectory(f"{p} is a directory, not a key file", path=str(p)) from None
    except OSError as e:
        raise PathError(f"cannot read {p}: {e.strerror}", path=str(p)) from None
    return load_public_key(data, limits=limits)


def public_key_ref(value: str, *, limits: Limits = DEFAULT_LIMITS) -> tuple[PublicKey, str | None]:
    """The key `value` names (module docstring), and the URI it was named by (else None)."""
    if value.startswith(URI_PREFIXES):
        from arfsec.security.keyuri import KeyResolver

        return KeyResolver().resolve(value).key, value
    if is_path(value):
        return public_key_file(value, limits=limits), None
    from arfsec.security.keystore import Keystore

    return Keystore().public_key(value), None
