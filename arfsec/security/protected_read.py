"""Reading protected items with the keys you hold: the one decrypt path of every consumer.

`open_protected_item`, `KeyRing.open_item` (what `Avatar.load(keys=...)` calls),
`unprotect_package` and random access all go through `ProtectedItemReader`, whose record
loop is `protect._Records`: the protected bytes are fetched a batch of whole records at a
time into one reused buffer (`ZipReader.read_range_into`), and each record is decrypted
straight into its destination, which is

- a caller-owned buffer (`read_all(out)`, `open_protected_item(..., out=buf)`: reuse one
  across items), or one new `bytearray` the caller then owns (no copy, no second buffer);
- one reused batch buffer handed to a writer (`write_to`: `unprotect` streams it into the
  new container entry, written once), wiped in place at the end;
- the covering records only (`read(start, end)`: random access).

Before any decryption, in order: the item is protected, its configuration exists and names
one of the two schemes, the key's kid matches the configuration's (constant time), `metadata.id`
is a string, the declared span lies inside the entry, and the header and exact size are valid.

Items of the `arfsec-cenc-v1` scheme (protected AAU streams whose samples are CENC samples,
`cenc.py`) go through `CencItemReader`, which offers the same calls: the item is read whole
(streams are small, and its one tag covers all of it), its framing checked, then its tag,
then it is decrypted into the destination. `item_reader` picks the class for an item.

Keys come through `itemkeys.KeySource` (a `KeyRing`), so this module does not import
`contentkeys`, which imports it.
"""

from __future__ import annotations

import hmac
from collections.abc import Callable
from typing import Any

from arfsec.errors import ProtectedItemMalformed, UsageError
from arfsec.model import DataItem
from arfsec.package import Package
from arfsec.security import cenc
from arfsec.security.itemkeys import ItemKey, KeySource
from arfsec.security.protect import (
    HEADER_SIZE,
    SCHEME,
    SegmentHeader,
    decrypt_range,
    decrypt_stream,
    decrypt_to,
    parse_header,
    wipe,
)

__all__ = ["CencItemReader", "ItemReader", "ProtectedItemReader", "item_of", "item_reader", "open_item_reader",
           "open_protected_item", "protection_configuration"]

#: The schemes a protected item may name.
SCHEMES = (SCHEME, cenc.SCHEME)


def protection_configuration(pkg: Package, item: DataItem) -> Any:
    """The item's protection configuration, checked to exist and to name one of `SCHEMES`."""
    if item.protection is None:
        raise UsageError(f"data item {item.id} ({item.uri}) is not protected")
    config = pkg.index.protections.get(item.protection)
    if config is None:
        raise ProtectedItemMalformed(f"data item {item.id} ({item.uri}) names protection configuration "
                                     f"{item.protection}, which does not exist")
    if config.scheme not in SCHEMES:
        raise ProtectedItemMalformed(f"data item {item.id} ({item.uri}): protection scheme {config.scheme[:64]!r} "
                                     f"is not {' or '.join(SCHEMES)}")
    return config


def _bound(pkg: Package, item: DataItem, key: ItemKey, scheme: str) -> tuple[Any, str]:
    """The configuration (naming `scheme`, its kid the key's: constant time) and the avatar id."""
    config = protection_configuration(pkg, item)
    if config.scheme != scheme:
        raise ProtectedItemMalformed(f"data item {item.id} ({item.uri}) is protected with {config.scheme}, not "
                                     f"{scheme} (item_reader picks the reader)")
    if not hmac.compare_digest(key.kid.encode(), str(config.kid).encode()):
        raise UsageError(f"the key given is for kid {key.kid}, data item {item.id} is protected under {config.kid}")
    avatar_id = pkg.document.metadata.id
    if not isinstance(avatar_id, str):
        raise ProtectedItemMalformed("metadata.id is not a string: protected items cannot be bound to it")
    return config, avatar_id


def _span(pkg: Package, item: DataItem) -> tuple[int, int]:
    """(offset in the entry, length) of the item's protected bytes, inside the entry."""
    info = pkg.reader.info(item.uri)
    base = item.offset or 0
    total = item.byteLength if item.byteLength is not None else info.size - base
    if base + total > info.size or total < 0:
        raise ProtectedItemMalformed(f"data item {item.id} ({item.uri}) declares bytes {base}..{base + total} of a "
                                     f"{info.size}-byte entry")
    return base, total


def item_of(pkg: Package, item: DataItem | int) -> DataItem:
    """`item` itself, or the data item with that id (`UsageError` if there is none)."""
    if isinstance(item, int):
        found = pkg.index.data_item(item)
        if found is None:
            raise UsageError(f"no data item with id {item}")
        return found
    return item


class ProtectedItemReader:
    """Random access to one protected item, with its content key.

    `read(a, b)` returns plaintext bytes [a, b) after reading and authenticating only the
    records that cover them (one read of the 28-byte header, one of the records). For a
    STORED entry the bytes come from `ZipReader.read_range_into`, so nothing else of the
    package is touched; a DEFLATE entry (not what arfsec writes) has no random access and is
    read whole, CRC-32 checked, once. The item's structure (magic, segment size, exact size)
    is checked on construction, before any decryption.

    Counters: `records_decrypted` and `bytes_fetched` (protected bytes asked of the package).
    """

    def __init__(self, pkg: Package, item: DataItem, key: ItemKey) -> None:
        config, avatar_id = _bound(pkg, item, key, SCHEME)
        self.item = item
        self.kid = config.kid
        self._key = key
        self._avatar_id = avatar_id
        reader = pkg.reader
        info = reader.info(item.uri)
        base, total = _span(pkg, item)
        self.total_size = total
        self.records_decrypted = 0
        self.bytes_fetched = 0
        # Fetched bytes are views valid until the next fetch: the record loop uses each batch
        # before asking for the next, so one buffer serves all.
        scratch = bytearray()
        if info.is_stored:
            def fetch(offset: int, size: int) -> memoryview:
                nonlocal scratch
                if offset < 0 or offset + size > total:
                    raise ProtectedItemMalformed(f"{item.uri}: read past the end of the protected item")
                self.bytes_fetched += size
                if len(scratch) < size:
                    scratch = bytearray(size)
                view = memoryview(scratch)[:size]
                reader.read_range_into(item.uri, base + offset, view)
                return view
        else:
            whole = memoryview(reader.read(item.uri))[base : base + total]

            def fetch(offset: int, size: int) -> memoryview:
                self.bytes_fetched += size
                return whole[offset : offset + size]
        self._fetch = fetch
        self.header: SegmentHeader = parse_header(fetch(0, HEADER_SIZE), total)

    @property
    def length(self) -> int:
        """Plaintext length in bytes."""
        return self.header.length

    @classmethod
    def open(cls, pkg: Package, item: DataItem | int, keyring: KeySource) -> ProtectedItemReader:
        """The reader for `item`, with its key from `keyring` (`NotLicensed` if none is held)."""
        found = item_of(pkg, item)
        config = protection_configuration(pkg, found)
        return cls(pkg, found, keyring.require(config.kid, item=found.id, uri=found.uri))

    def _context(self) -> dict[str, Any]:
        return {"avatar_id": self._avatar_id, "uri": self.item.uri, "kid": self._key.kid_bytes}

    def read(self, start: int = 0, end: int | None = None) -> bytes:
        """Plaintext bytes [start, end) (default: to the end). Raises `DecryptionError` if any
        covering record fails to authenticate, `ProtectedItemMalformed` for a short read."""
        end = self.length if end is None else end
        out = decrypt_range(self._fetch, self.total_size, self._key.secret(), start, end, **self._context())
        if end > start:
            seg = self.header.seg_size
            self.records_decrypted += (end - 1) // seg - start // seg + 1
        return out

    def read_all(self, out: bytearray | memoryview | None = None) -> memoryview:
        """The whole item, decrypted into `out` (reuse one buffer across items); wiped on failure."""
        view = decrypt_stream(self._fetch, self.total_size, self._key.secret(), out=out, **self._context())
        self.records_decrypted += self.header.records
        return view

    def write_to(self, write: Callable[[memoryview], object]) -> int:
        """Decrypt the whole item a batch of records at a time, handing each batch to `write`.

        The batch buffer is reused and wiped at the end; `write` must consume each batch
        before it returns. A record that fails later raises after earlier batches were
        written: write into something that is discarded on error (an atomic write is).
        """
        length = decrypt_to(self._fetch, self.total_size, self._key.secret(), write, **self._context())
        self.records_decrypted += self.header.records
        return length


class CencItemReader:
    """`ProtectedItemReader`'s calls for an `arfsec-cenc-v1` stream (`cenc.py`).

    The item's bytes are read once, whole, and its framing checked on construction (before
    any key is used); every call then checks the tag before it decrypts, so no byte of a
    changed item is ever returned. `records_decrypted` counts samples.
    """

    def __init__(self, pkg: Package, item: DataItem, key: ItemKey) -> None:
        config, avatar_id = _bound(pkg, item, key, cenc.SCHEME)
        self.item = item
        self.kid = config.kid
        self._key = key
        self._avatar_id = avatar_id
        _, total = _span(pkg, item)
        self._data = pkg.read_item(item)  # the span `_span` checked
        self.total_size = total
        self.bytes_fetched = total
        self.records_decrypted = 0
        self._layout = cenc.cenc_layout(self._data)

    @property
    def length(self) -> int:
        return self._layout.tag_at

    def read_all(self, out: bytearray | memoryview | None = None) -> memoryview:
        view = cenc.decrypt_cenc(self._data, self._key.secret(), avatar_id=self._avatar_id, uri=self.item.uri,
                                 kid=self._key.kid_bytes, out=out, layout=self._layout)
        self.records_decrypted += len(self._layout.samples)
        return view

    def read(self, start: int = 0, end: int | None = None) -> bytes:
        buf = bytearray(self.length)
        try:
            return bytes(self.read_all(buf)[start:self.length if end is None else end])
        finally:
            wipe(buf)

    def write_to(self, write: Callable[[memoryview], object]) -> int:
        buf = bytearray(self.length)
        try:
            write(self.read_all(buf))
        finally:
            wipe(buf)
        return self.length


#: Either reader: the calls every consumer makes of a protected item.
ItemReader = ProtectedItemReader | CencItemReader


def item_reader(pkg: Package, item: DataItem, key: ItemKey) -> ItemReader:
    """The reader for `item` under the scheme its configuration names."""
    if protection_configuration(pkg, item).scheme == cenc.SCHEME:
        return CencItemReader(pkg, item, key)
    return ProtectedItemReader(pkg, item, key)


def open_item_reader(pkg: Package, item: DataItem | int, keyring: KeySource) -> ItemReader:
    """`item_reader` with the item's key from `keyring` (`NotLicensed` if none is held)."""
    found = item_of(pkg, item)
    config = protection_configuration(pkg, found)
    return item_reader(pkg, found, keyring.require(config.kid, item=found.id, uri=found.uri))


def open_protected_item(pkg: Package, item: DataItem | int, keyring: KeySource, *,
                        out: bytearray | memoryview | None = None) -> bytearray | memoryview:
    """The decrypted bytes of one protected item, in a buffer the caller owns.

    Without `out`, a new `bytearray` of the item's length (the records are decrypted straight
    into it: one buffer, no copy). With `out` (at least that long; reuse one across items),
    a view of its first `length` bytes. Either way the caller owns the plaintext and should
    wipe it when done (`arfsec.security.protect.wipe`); on failure it is already wiped.

    Raises:
        NotLicensed: `keyring` holds no key for the item's kid (names the kid and the item).
        DecryptionError: a record does not authenticate: wrong key, tampered, reordered,
            swapped, renamed or moved from another avatar (one error for all of them).
        ProtectedItemMalformed: the protected bytes are not shaped as the scheme says
            (truncated, extended, bad header), found before any decryption.
        UsageError: the item is not protected.
    """
    reader = open_item_reader(pkg, item, keyring)
    if out is not None:
        return reader.read_all(out)
    buf = bytearray(reader.length)
    reader.read_all(buf)
    return buf
