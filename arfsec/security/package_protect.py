"""Protect and unprotect data items of a package; read protected items with the keys you hold.

ISO/IEC 21320-1 forbids zip encryption, so protection is per data item, inside ordinary
STORED entries (ARF.md section 5): the entry's bytes are replaced by the
`arfsec-aes256gcm-stream-v1` form of `protect.py`, the item names its configuration in
`data[].protection`, `data[].byteLength` becomes the protected length, and
`structure.protectionConfigurations[]` gains `{id, scheme, kid, keyUri?, wrappedKeys?}`.
Everything else is copied as stored, so a reader without keys still reads the document,
every clear item and every LOD that does not need a protected one.

`protect_package`, in order:

1. open the source with the hardened reader and `verify_layout()`; parse `arf.json` the way
   every consumer does; `metadata.id` (bound into every record's AAD and every wrap's HPKE
   `info`) must be a non-empty string;
2. resolve the selector (`select_items`) and refuse what cannot be protected safely: an
   external uri, an item sharing its entry (`offset`, or two items on one uri), an item
   already protected;
3. draw one random content key and kid per item, or one for all of them (`group=True`),
   and wrap each key to every recipient (`contentkeys.wrap_key`);
4. write a new container through `atomic_write`: the new `arf.json`; each selected entry
   encrypted from `ZipReader.open(entry)` into an anonymous temporary file (bounded memory:
   one record at a time; the CRC-32 of the source is checked as it streams) and then stored;
   every other entry copied as stored after its CRC-32 is checked. `META-INF/arfsec/` is
   dropped: a signature over the old bytes is void, so sign again (protect, then sign: the
   signature then covers the encrypted bytes, SECURITY.md 0 rule 4). The source must be the
   same file at the end as at the start, or nothing is written.

On any error the original is untouched and no temporary file is left behind. The content
keys are returned in `ProtectResult.keys` (a `KeyRing`, whose `repr` shows kids only) for the
caller to deposit with a key service (`keyUri`) or to keep in a grant file.

Reading: `open_protected_item(pkg, item, keyring)` decrypts one item whole;
`ProtectedItemReader` gives random access over a STORED entry with `ZipReader.read_range`,
reading and decrypting only the records that cover the requested bytes. Unlike a clear
range read (which has no CRC-32 to check), every byte it returns is authenticated.

Example:

    result = protect_package("avatar.arf", "paid.arf", "lod:high_quality",
                             recipients=[buyer_x25519_public])
    ring = KeyRing.from_document(Package.open("paid.arf").document, buyer_x25519_private)
    avatar = Avatar.load("paid.arf", lod="high_quality", keys=ring)
"""

from __future__ import annotations

import functools
import hmac
import logging
import os
import re
import tempfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, cast

from arfsec._internal import strictjson
from arfsec.container import EntryInfo, PackageRewrite, ZipReader, ZipWriter
from arfsec.container.rewrite import EntryWriter
from arfsec.errors import ProtectedItemMalformed, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.model import DOCUMENT_ENTRY, DataItem, Document, DocumentIndex, Lod, LodSelection, parse_document
from arfsec.model.index import IdMap
from arfsec.package import Package
from arfsec.security._package_io import read_document
from arfsec.security.contentkeys import ContentKey, KeyRing, NotLicensed, wrap_key
from arfsec.security.keys import PublicKey
from arfsec.security.protect import (
    DEFAULT_SEGMENT,
    HEADER_SIZE,
    SCHEME,
    TAG_SIZE,
    SegmentHeader,
    decrypt_range,
    decrypt_stream,
    encrypt_stream,
    parse_header,
    protected_size,
)

__all__ = [
    "COMPONENT_KINDS",
    "ProtectResult",
    "ProtectedItem",
    "ProtectedItemReader",
    "UnprotectResult",
    "open_protected_item",
    "protect_package",
    "select_items",
    "unprotect_package",
]

logger = logging.getLogger(__name__)

#: Selector prefixes naming components by id (`mesh:0`), each mapped to the LOD member that lists them.
COMPONENT_KINDS = {
    "mesh": "meshes", "skin": "skins", "skeleton": "skeletons", "blendshapeSet": "blendshapeSets",
    "landmarkSet": "landmarkSets", "textureSet": "textureSets",
}
_COPY_CHUNK = 1 << 20


# --- selectors -------------------------------------------------------------------------------


def _glob_regex(pattern: str) -> re.Pattern[str]:
    """Shell-style glob over uris: `*` and `?` stay inside one path segment, `**` crosses them."""
    out, i = [], 0
    while i < len(pattern):
        c = pattern[i]
        if pattern.startswith("**", i):
            out.append(".*")
            i += 2
            continue
        if c == "*":
            out.append("[^/]*")
        elif c == "?":
            out.append("[^/]")
        elif c == "[":
            j = pattern.find("]", i + 2 if pattern[i + 1 : i + 2] in ("!", "]") else i + 1)
            if j < 0:
                out.append(re.escape(c))
            else:
                body = pattern[i + 1 : j]
                body = "^" + body[1:] if body.startswith("!") else body
                out.append(f"[{body.replace(chr(92), chr(92) * 2)}]")
                i = j
        else:
            out.append(re.escape(c))
        i += 1
    return re.compile("".join(out) + r"\Z")


def _component_items(ix: DocumentIndex, kind: str, cid: int) -> list[DataItem]:
    """The data items of one component, resolved exactly as the loader resolves them."""
    collections: dict[str, IdMap[Any]] = {
        "mesh": ix.meshes, "skin": ix.skins, "skeleton": ix.skeletons, "blendshapeSet": ix.blendshape_sets,
        "landmarkSet": ix.landmark_sets, "textureSet": ix.texture_sets}
    collection = collections[kind]
    if cid not in collection:
        have = ", ".join(str(i) for i in collection.items) or "none"
        raise UsageError(f"selector {kind}:{cid}: no {kind} with id {cid} (ids: {have})")
    asset = ix.doc.structure.assets[0]
    probe = Lod(name=f"{kind}:{cid}", **{COMPONENT_KINDS[kind]: [cid]})
    items = ix.lod_data_items(LodSelection(asset, probe, 0, 0))
    if kind == "textureSet":
        # A texture set's `material` usually points into the mesh's own GLB: protecting the
        # textures must not close the geometry as a side effect (name the mesh for that).
        geometry = {id(d) for m in ix.doc.components.meshes or [] for d in _component_items(ix, "mesh", m.id)}
        items = [d for d in items if id(d) not in geometry]
    return items


def _lod_exclusive_items(ix: DocumentIndex, name: str) -> list[DataItem]:
    """Items of every LOD named `name` that no other LOD of the same asset uses."""
    found = False
    out: list[DataItem] = []
    for asset in ix.doc.structure.assets:
        for li, lod in enumerate(asset.lods):
            if lod.name != name:
                continue
            found = True
            mine = ix.lod_data_items(ix.select(asset.id, li))
            others = {id(d) for lj in range(len(asset.lods)) if lj != li
                      for d in ix.lod_data_items(ix.select(asset.id, lj))}
            out.extend(d for d in mine if id(d) not in others)
    if not found:
        names = sorted({lod.name for a in ix.doc.structure.assets for lod in a.lods})
        raise UsageError(f"selector lod:{name}: no LOD of that name (LODs: {', '.join(names)})")
    if not out:
        raise UsageError(f"selector lod:{name}: every item of that LOD is also used by another LOD of its "
                         "asset; protecting them would close the other LOD too (name the items instead)")
    return out


def select_items(document: Document, selector: str | Sequence[str]) -> list[DataItem]:
    """The data items a selector names, in document order, each once.

    A selector is one or more comma-separated terms (or a sequence of them); the result is
    their union. Each term is:

    - a data item id: `12`;
    - a component: `mesh:0`, `skin:0`, `skeleton:0`, `blendshapeSet:0`, `landmarkSet:0`,
      `textureSet:0` (by component id): every data item that component references, resolved
      as the loader resolves it (a mesh's GLB and extra data, a skin's weights, a skeleton's
      inverse bind matrices, a set's shapes, landmark tensors, a texture set's images and its
      material item unless that is a mesh's geometry);
    - a LOD: `lod:high_quality`: the items of that LOD that no *other* LOD of the same asset
      uses, so a shared skeleton and a public low LOD stay readable;
    - otherwise a glob over data uris: `meshes/*.glb` (`*`, `?` and `[...]` stay inside one
      path segment, `**` crosses segments).

    Raises:
        UsageError: an empty selector, or a term that names nothing (deny by default: a typo
            must not protect nothing, or the wrong thing, silently).
    """
    terms = [t.strip() for part in ([selector] if isinstance(selector, str) else selector) for t in part.split(",")]
    terms = [t for t in terms if t]
    if not terms:
        raise UsageError("empty selector: name items by id, uri glob, component (mesh:0) or LOD (lod:NAME)")
    ix = DocumentIndex(document)
    chosen: set[int] = set()
    for term in terms:
        kind, sep, rest = term.partition(":")
        if term.isdigit():
            item = ix.data_item(int(term))
            if item is None:
                raise UsageError(f"selector {term}: no data item with id {term}")
            hits = [item]
        elif sep and kind == "lod":
            hits = _lod_exclusive_items(ix, rest)
        elif sep and kind in COMPONENT_KINDS:
            if not rest.isdigit():
                raise UsageError(f"selector {term}: {kind}: takes a component id, e.g. {kind}:0")
            hits = _component_items(ix, kind, int(rest))
            if not hits:
                raise UsageError(f"selector {term}: that {kind} references no data item")
        else:
            rx = _glob_regex(term)
            hits = [d for d in document.data if rx.match(d.uri)]
            if not hits:
                raise UsageError(f"selector {term}: matches no data uri")
        chosen.update(id(d) for d in hits)
    return [d for d in document.data if id(d) in chosen]


# --- results -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ProtectedItem:
    id: int
    uri: str
    configuration: int
    kid: str
    size: int
    protected_size: int

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "uri": self.uri, "configuration": self.configuration, "kid": self.kid,
                "size": self.size, "protected_size": self.protected_size}


@dataclass(frozen=True)
class ProtectResult:
    """What `protect_package` did. `keys` holds the content keys: never print or log them."""

    path: Path
    avatar_id: str
    items: list[ProtectedItem]
    recipients: list[str]
    key_uri: str | None
    group: bool
    seg_size: int
    #: The package was signed; that signature covered the clear bytes and was removed. Sign again.
    removed_signature: bool
    keys: KeyRing = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        configs = sorted({i.configuration: i.kid for i in self.items}.items())
        return {"path": str(self.path), "avatarId": self.avatar_id, "items": [i.to_dict() for i in self.items],
                "configurations": [{"id": c, "kid": k} for c, k in configs], "recipients": self.recipients,
                "keyUri": self.key_uri, "group": self.group, "seg_size": self.seg_size,
                "removed_signature": self.removed_signature}


@dataclass(frozen=True)
class UnprotectResult:
    path: Path
    items: list[int]
    #: Items left protected because no key was held for them (`partial=True` only).
    kept: list[int]
    removed_signature: bool

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "items": self.items, "kept": self.kept,
                "removed_signature": self.removed_signature}


# --- protecting ----------------------------------------------------------------------------------


def _check_key_uri(key_uri: str | None) -> None:
    """A licence endpoint is `https://host/...`: a key request over http or file leaks or misroutes."""
    if key_uri is None:
        return
    from urllib.parse import urlsplit

    parts = urlsplit(key_uri)
    # plain http only to this machine (a registry on loopback, as `make demo` runs one)
    loopback = parts.scheme == "http" and parts.hostname in ("127.0.0.1", "localhost", "::1")
    if (parts.scheme != "https" and not loopback) or not parts.hostname or parts.username or parts.password \
            or len(key_uri) > 2048:
        raise UsageError(f"keyUri must be an https:// URL (http only to loopback) with a host and no credentials, "
                         f"not {key_uri[:80]!r}")


def _recipients(recipients: Sequence[PublicKey]) -> list[PublicKey]:
    out: dict[str, PublicKey] = {}
    for r in recipients:
        if not isinstance(r, PublicKey):
            raise TypeError("recipients are PublicKey objects (load_public_key, Keystore.public_key)")
        if r.type != "x25519":
            raise UsageError(f"recipient {r.keyid[:16]}... is a {r.type} key; content keys are wrapped to X25519 keys "
                             "(arf keys generate NAME --type x25519)")
        out.setdefault(r.keyid, r)
    return list(out.values())


def _avatar_id(doc: Document) -> str:
    avatar_id = doc.metadata.id
    if not isinstance(avatar_id, str) or not avatar_id or "\x00" in avatar_id:
        raise UsageError("metadata.id must be a non-empty string without NUL: every record is bound to it")
    return avatar_id


def _check_protectable(doc: Document, items: list[DataItem], reader: ZipReader) -> None:
    by_uri: dict[str, list[int]] = {}
    for d in doc.data:
        by_uri.setdefault(d.uri, []).append(d.id)
    for item in items:
        what = f"data item {item.id} ({item.uri})"
        if item.protection is not None:
            raise UsageError(f"{what} is already protected by configuration {item.protection}")
        if item.uri not in reader:
            raise UsageError(f"{what}: the package holds no entry {item.uri!r} (external items cannot be protected)")
        if item.offset is not None or len(by_uri[item.uri]) > 1:
            raise UsageError(f"{what} shares its entry with other items ({', '.join(map(str, by_uri[item.uri]))}); "
                             "protection replaces a whole entry, so such items cannot be protected")
        if reader.info(item.uri).is_dir:
            raise UsageError(f"{what} names a directory entry")


def _check_output(dst: Path) -> None:
    if not dst.absolute().parent.is_dir():
        raise UsageError(f"cannot write {dst}: directory {dst.absolute().parent} does not exist")
    if dst.is_dir():
        raise UsageError(f"cannot write {dst}: it is a directory")


def protect_package(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str] | None,
    selector: str | Sequence[str],
    *,
    recipients: Sequence[PublicKey] = (),
    key_uri: str | None = None,
    group: bool = False,
    seg_size: int = DEFAULT_SEGMENT,
    limits: Limits = DEFAULT_LIMITS,
) -> ProtectResult:
    """Encrypt the items `selector` names (see `select_items`) and write the package to `out`.

    Args:
        out: the protected package; None re-writes `src` in place (atomically).
        recipients: X25519 public keys that get the content keys wrapped (`wrappedKeys`).
        key_uri: the licence endpoint (`https://...`) that releases the keys online.
        group: one content key and configuration for all selected items, instead of one each
            (fewer keys to license; but one licence then opens all of them).
        seg_size: plaintext bytes per record, 4096 .. 16 MiB.

    Raises:
        UsageError: no recipient and no key_uri (nobody could ever decrypt), a selector term
            naming nothing, an item that cannot be protected, a non-X25519 recipient.
        MalformedError: the package is broken or hostile (nothing is written).
    """
    if not recipients and key_uri is None:
        raise UsageError("give at least one --recipient (X25519) or a --key-uri: otherwise nobody can ever decrypt")
    _check_key_uri(key_uri)
    keys_to = _recipients(recipients)
    if not 4096 <= seg_size <= 16 << 20:
        raise UsageError(f"segment size must be 4096 .. {16 << 20} bytes, not {seg_size}")
    source = Path(src)
    dst = Path(out) if out is not None else source
    _check_output(dst)
    with PackageRewrite(source, limits=limits) as rw:
        reader = rw.reader
        # Step 1: container and document, read as every consumer reads them.
        reader.verify_layout()
        raw = read_document(reader, limits)
        names = reader.names()
        parsed = parse_document(raw, mode="lenient", entry_names=set(names), limits=limits)
        doc = parsed.document
        avatar_id = _avatar_id(doc)
        # Step 2: what to protect.
        items = select_items(doc, selector)
        _check_protectable(doc, items, reader)
        # Step 3: keys and configurations.
        obj = strictjson.loads(raw, limits=limits)
        if not isinstance(obj["structure"].get("protectionConfigurations"), list):  # absent or null
            obj["structure"]["protectionConfigurations"] = []
        configs_obj = obj["structure"]["protectionConfigurations"]
        next_id = max((c.id for c in doc.structure.protectionConfigurations or []), default=-1) + 1
        ring = KeyRing()
        plan: dict[str, tuple[DataItem, ContentKey, int]] = {}
        key: ContentKey | None = None
        for item in items:
            if key is None or not group:
                key = ContentKey.generate()
                ring.add(key)
                config: dict[str, Any] = {"id": next_id, "scheme": SCHEME, "kid": key.kid}
                if key_uri is not None:
                    config["keyUri"] = key_uri
                if keys_to:
                    config["wrappedKeys"] = [wrap_key(key, r, avatar_id) for r in keys_to]
                configs_obj.append(config)
                next_id += 1
            plan[item.uri] = (item, key, next_id - 1)
        position = {id(d): i for i, d in enumerate(doc.data)}
        done: list[ProtectedItem] = []
        for item, key, cid in plan.values():
            size = reader.info(item.uri).size
            psize = protected_size(size, seg_size)
            entry = obj["data"][position[id(item)]]
            entry["protection"] = cid
            entry["byteLength"] = psize
            done.append(ProtectedItem(item.id, item.uri, cid, key.kid, size, psize))
        new_doc = strictjson.dumps_canonical_form(obj)
        parse_document(new_doc, mode="lenient", entry_names=set(names), limits=limits)  # still valid ARF
        # Step 4: write.
        new_entries: dict[str, bytes | EntryWriter] = {DOCUMENT_ENTRY: new_doc}
        for n, (_item, key, _cid) in plan.items():
            new_entries[n] = functools.partial(_encrypting, reader=reader, key=key, avatar_id=avatar_id,
                                               seg_size=seg_size, tmp_dir=dst.parent)
        # The signature covered the clear bytes: it goes (the caller signs the protected package).
        outcome = rw.write(dst, replace_entries=new_entries, security="drop")
        drop = outcome.dropped_security
    logger.info("protected %d item(s) of %s into %s under %d kid(s)", len(done), source, dst, len(ring))
    return ProtectResult(dst, avatar_id, done, [r.keyid for r in keys_to], key_uri, group, seg_size,
                         bool(drop), ring)


class _CrcWriter:
    """Counts and CRC-32s what passes through, so the stored entry needs no second pass."""

    def __init__(self, f: BinaryIO) -> None:
        self.f = f
        self.crc = 0
        self.size = 0

    def write(self, data: bytes) -> int:
        self.crc = zlib.crc32(data, self.crc)
        self.size += len(data)
        return self.f.write(data)


def _add_encrypted(writer: ZipWriter, reader: ZipReader, name: str, key: ContentKey, avatar_id: str,
                   seg_size: int, tmp_dir: Path) -> None:
    """Encrypt one entry into an anonymous temporary file, then store it (bounded memory).

    The source's CRC-32 is checked as it streams (`ZipReader.open`); the ciphertext's is
    computed as it is written, so the temporary file is read once, to copy it.
    """
    size = reader.info(name).size
    # TemporaryFile has no name on disk (O_TMPFILE, or unlinked at once): nothing is left behind.
    with tempfile.TemporaryFile(dir=tmp_dir) as tmp, reader.open(name) as plain:
        sink = _CrcWriter(tmp)
        encrypt_stream(plain, size, cast(BinaryIO, sink), key.secret(), avatar_id=avatar_id, uri=name,
                       kid=key.kid_bytes, seg_size=seg_size)
        tmp.seek(0)
        stored = EntryInfo(name, 0, sink.size, sink.size, sink.crc, 0, 0, False)  # STORED: random access
        writer.add_raw(stored, iter(lambda: tmp.read(_COPY_CHUNK), b""))


# --- reading -------------------------------------------------------------------------------------


def _configuration(pkg: Package, item: DataItem) -> Any:
    if item.protection is None:
        raise UsageError(f"data item {item.id} ({item.uri}) is not protected")
    config = pkg.index.protections.get(item.protection)
    if config is None:
        raise ProtectedItemMalformed(f"data item {item.id} ({item.uri}) names protection configuration "
                                     f"{item.protection}, which does not exist")
    if config.scheme != SCHEME:
        raise ProtectedItemMalformed(f"data item {item.id} ({item.uri}): protection scheme {config.scheme[:64]!r} "
                                     f"is not {SCHEME}")
    return config


class ProtectedItemReader:
    """Random access to one protected item, with its content key.

    `read(a, b)` returns plaintext bytes [a, b) after reading and authenticating only the
    records that cover them (one read of the 28-byte header, one of the records). For a
    STORED entry the bytes come from `ZipReader.read_range`, so nothing else of the package
    is touched; a DEFLATE entry (not what arfsec writes) has no random access and is read
    whole, CRC-32 checked, once. The item's structure (magic, segment size, exact size) is
    checked on construction, before any decryption.

    Counters: `records_decrypted` and `bytes_fetched` (protected bytes asked of the package).
    """

    def __init__(self, pkg: Package, item: DataItem, key: ContentKey) -> None:
        config = _configuration(pkg, item)
        if not hmac.compare_digest(key.kid.encode(), str(config.kid).encode()):
            raise UsageError(f"the key given is for kid {key.kid}, data item {item.id} is protected under {config.kid}")
        avatar_id = pkg.document.metadata.id
        if not isinstance(avatar_id, str):
            raise ProtectedItemMalformed("metadata.id is not a string: protected items cannot be bound to it")
        self.item = item
        self.kid = config.kid
        self._key = key
        self._avatar_id = avatar_id
        reader = pkg.reader
        info = reader.info(item.uri)
        base = item.offset or 0
        total = item.byteLength if item.byteLength is not None else info.size - base
        if base + total > info.size or total < 0:
            raise ProtectedItemMalformed(f"data item {item.id} ({item.uri}) declares bytes {base}..{base + total} of a "
                                         f"{info.size}-byte entry")
        self.total_size = total
        self.records_decrypted = 0
        self.bytes_fetched = 0
        # Fetched bytes are views valid until the next fetch: `decrypt_stream` and
        # `decrypt_range` use each batch before asking for the next, so one buffer serves all.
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

    @classmethod
    def open(cls, pkg: Package, item: DataItem | int, keyring: KeyRing) -> ProtectedItemReader:
        """The reader for `item`, with its key from `keyring` (`NotLicensed` if none is held)."""
        found = _item(pkg, item)
        config = _configuration(pkg, found)
        return cls(pkg, found, keyring.require(config.kid, item=found.id, uri=found.uri))

    @property
    def length(self) -> int:
        """Plaintext length in bytes."""
        return self.header.length

    def read(self, start: int = 0, end: int | None = None) -> bytes:
        """Plaintext bytes [start, end) (default: to the end). Raises `DecryptionError` if any
        covering record fails to authenticate, `ProtectedItemMalformed` for a short read."""
        end = self.length if end is None else end
        out = decrypt_range(self._fetch, self.total_size, self._key.secret(), start, end, avatar_id=self._avatar_id,
                            uri=self.item.uri, kid=self._key.kid_bytes)
        if end > start:
            seg = self.header.seg_size
            self.records_decrypted += (end - 1) // seg - start // seg + 1
        return out

    def read_all(self, out: bytearray | memoryview | None = None) -> memoryview:
        """The whole item, decrypted into `out` (reuse one buffer across items); zeroed on failure."""
        view = decrypt_stream(self._fetch, self.total_size, self._key.secret(), avatar_id=self._avatar_id,
                              uri=self.item.uri, kid=self._key.kid_bytes, out=out)
        self.records_decrypted += self.header.records
        return view


def _item(pkg: Package, item: DataItem | int) -> DataItem:
    if isinstance(item, int):
        found = pkg.index.data_item(item)
        if found is None:
            raise UsageError(f"no data item with id {item}")
        return found
    return item


def open_protected_item(pkg: Package, item: DataItem | int, keyring: KeyRing) -> bytes:
    """The decrypted bytes of one protected item.

    Raises:
        NotLicensed: `keyring` holds no key for the item's kid (names the kid and the item).
        DecryptionError: a record does not authenticate: wrong key, tampered, reordered,
            swapped, renamed or moved from another avatar (one error for all of them).
        ProtectedItemMalformed: the protected bytes are not shaped as the scheme says
            (truncated, extended, bad header), found before any decryption.
        UsageError: the item is not protected.
    """
    reader = ProtectedItemReader.open(pkg, item, keyring)
    buf = bytearray(reader.length)
    reader.read_all(buf)
    try:
        return bytes(buf)
    finally:
        buf[:] = bytes(len(buf))  # one plaintext copy fewer left in freed memory


# --- unprotecting --------------------------------------------------------------------------------


def unprotect_package(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str],
    keyring: KeyRing,
    *,
    partial: bool = False,
    limits: Limits = DEFAULT_LIMITS,
) -> UnprotectResult:
    """Decrypt every protected item with the keys in `keyring` and write a clear package.

    The inverse of `protect_package`: entries get their plaintext back, `protection` and
    `byteLength` leave the items, and configurations nobody references any more are removed
    (with the member itself when none is left). Each item is decrypted record by record into
    an anonymous temporary file, so memory stays bounded; a record that fails to
    authenticate aborts the whole write, so no partly decrypted package is ever produced.

    Args:
        partial: keep items whose key is not held protected instead of refusing.

    Raises:
        NotLicensed: a protected item whose kid `keyring` does not hold (unless `partial`).
        DecryptionError, ProtectedItemMalformed: as `open_protected_item`.
        UsageError: nothing in the package is protected, or nothing could be decrypted.
    """
    source, dst = Path(src), Path(out)
    _check_output(dst)
    with PackageRewrite(source, limits=limits) as rw:
        reader = rw.reader
        reader.verify_layout()
        raw = read_document(reader, limits)
        names = reader.names()
        doc = parse_document(raw, mode="lenient", entry_names=set(names), limits=limits).document
        pkg = Package(reader, doc, raw, [], "lenient")
        protected = [d for d in doc.data if d.protection is not None]
        if not protected:
            raise UsageError(f"{source} has no protected items")
        plan: dict[str, ProtectedItemReader] = {}
        kept: list[int] = []
        for item in protected:
            config = _configuration(pkg, item)
            key = keyring.get(config.kid)
            if key is None:
                if partial:
                    kept.append(item.id)
                    continue
                keyring.require(config.kid, item=item.id, uri=item.uri)
            if item.offset is not None or item.uri not in reader:
                raise UsageError(f"data item {item.id} ({item.uri}) does not own its entry; cannot unprotect it")
            assert key is not None
            plan[item.uri] = ProtectedItemReader(pkg, item, key)
        if not plan:
            raise NotLicensed(f"no key is held for any protected item of {source}",
                              kid=str(_configuration(pkg, protected[0]).kid), item=protected[0].id,
                              uri=protected[0].uri)
        obj = strictjson.loads(raw, limits=limits)
        position = {id(d): i for i, d in enumerate(doc.data)}
        for r in plan.values():
            entry = obj["data"][position[id(r.item)]]
            entry.pop("protection", None)
            entry.pop("byteLength", None)
        still = {d.protection for d in protected if d.id in kept}
        configs = [c for c in obj["structure"].get("protectionConfigurations") or [] if c.get("id") in still]
        if configs:
            obj["structure"]["protectionConfigurations"] = configs
        else:
            obj["structure"].pop("protectionConfigurations", None)
        new_doc = strictjson.dumps_canonical_form(obj)
        parse_document(new_doc, mode="lenient", entry_names=set(names), limits=limits)
        decrypted: dict[str, bytes | EntryWriter] = {DOCUMENT_ENTRY: new_doc}
        for n, r in plan.items():
            decrypted[n] = functools.partial(_decrypting, r=r, tmp_dir=dst.parent)
        drop = rw.write(dst, replace_entries=decrypted, security="drop").dropped_security
    logger.info("unprotected %d item(s) of %s into %s", len(plan), source, dst)
    return UnprotectResult(dst, sorted(r.item.id for r in plan.values()), sorted(kept), bool(drop))


def _decrypting(writer: ZipWriter, name: str, *, r: ProtectedItemReader, tmp_dir: Path) -> None:
    _add_decrypted(writer, name, r, tmp_dir)


def _encrypting(writer: ZipWriter, name: str, *, reader: ZipReader, key: ContentKey, avatar_id: str, seg_size: int,
                tmp_dir: Path) -> None:
    _add_encrypted(writer, reader, name, key, avatar_id, seg_size, tmp_dir)


def _add_decrypted(writer: ZipWriter, name: str, r: ProtectedItemReader, tmp_dir: Path) -> None:
    """Decrypt one item a batch of records at a time into an anonymous file, then store it."""
    seg = r.header.seg_size
    step = max(1, _COPY_CHUNK // (seg + TAG_SIZE)) * seg
    with tempfile.TemporaryFile(dir=tmp_dir) as tmp:
        for start in range(0, r.length, step):
            tmp.write(r.read(start, min(r.length, start + step)))
        if r.length == 0:
            r.read_all()  # an empty item still has one record to authenticate
        tmp.seek(0)
        writer.add(name, tmp)
