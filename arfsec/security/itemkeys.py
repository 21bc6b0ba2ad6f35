"""What protected-item reading needs from keys: the seam between key rings and decryption.

`contentkeys` (content keys, key rings, wrapping, grant files) and `protected_read` (the one
decrypt path) both import this module and not each other's internals: `KeyRing.open_item`
calls `protected_read`, and `protected_read` asks for keys only through `KeySource`, so the
two form no import cycle (`tests/security/test_module_graph.py` pins that). `Avatar.load`
takes any `ItemKeys`, so the loader imports the crypto layer only for protected items.

Nothing here imports `cryptography`, the document model or numpy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from arfsec.model import DataItem
    from arfsec.package import Package

__all__ = ["ItemKey", "ItemKeys", "KeySource"]


class ItemKey(Protocol):
    """One content key as the decryption step uses it (`contentkeys.ContentKey`)."""

    @property
    def kid(self) -> str: ...

    @property
    def kid_bytes(self) -> bytes: ...

    def secret(self) -> bytes: ...


class KeySource(Protocol):
    """Keys by kid (`contentkeys.KeyRing`): deny by default, `NotLicensed` when none is held."""

    def get(self, kid: str) -> ItemKey | None: ...

    def require(self, kid: str, *, item: int | None = None, uri: str | None = None) -> ItemKey: ...


class ItemKeys(Protocol):
    """What the loader needs from a key ring: the plaintext of one protected item.

    `contentkeys.KeyRing` implements it, raising `NotLicensed` when no key for the item's kid
    is held and `DecryptionError` when a record does not authenticate. It returns a new
    `bytearray` the caller owns: the records were decrypted straight into it.
    """

    def open_item(self, pkg: Package, item: DataItem) -> bytes | bytearray: ...
