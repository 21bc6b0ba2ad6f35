"""Reading the signed parts of a package, bounded: shared by signing and verification."""

from __future__ import annotations

from typing import TYPE_CHECKING

from arfsec.container import ZipReader
from arfsec.errors import LimitExceeded, NotSigned
from arfsec.limits import Limits
from arfsec.security._hashing import Digest
from arfsec.security.dsse import ENVELOPE_PATH
from arfsec.security.manifest import DOCUMENT_PATH

if TYPE_CHECKING:
    from arfsec.model import ParsedDocument

__all__ = ["digest_bytes", "document_id", "read_document", "read_envelope", "read_for_rewrite", "signed_avatar_id"]


def read_envelope(reader: ZipReader, limits: Limits) -> bytes:
    if ENVELOPE_PATH not in reader:
        raise NotSigned(f"the package has no signature ({ENVELOPE_PATH})")
    size = reader.info(ENVELOPE_PATH).size
    if size > limits.max_envelope_size:  # refused before a byte is inflated
        raise LimitExceeded("max_envelope_size", size, limits.max_envelope_size, ENVELOPE_PATH)
    return reader.read(ENVELOPE_PATH)


def read_document(reader: ZipReader, limits: Limits) -> bytes:
    size = reader.info(DOCUMENT_PATH).size
    if size > limits.max_json_size:
        raise LimitExceeded("max_json_size", size, limits.max_json_size, DOCUMENT_PATH)
    return reader.read(DOCUMENT_PATH)


def read_for_rewrite(reader: ZipReader, limits: Limits) -> tuple[bytes, list[str], ParsedDocument]:
    """The container checked and the document parsed as every consumer reads them (lenient):
    what protect and unprotect start from, so a package they rewrite is one anybody could load."""
    from arfsec.model import parse_document

    reader.verify_layout()
    raw = read_document(reader, limits)
    names = reader.names()
    return raw, names, parse_document(raw, mode="lenient", entry_names=set(names), limits=limits)


def signed_avatar_id(raw: bytes, limits: Limits) -> object:
    """The `metadata.id` verification binds the signature to (S3, step 9).

    Read through the strict I-JSON parser that every consumer reads the document with first
    (so no duplicate-key or number-rounding differential), but not through the document
    model: authenticity does not depend on validity (`arf validate` and every load check
    that), and verification keeps pydantic out of its trusted base and its start-up time
    (PERF.md target 8). A missing or non-object `metadata` gives None, which never matches.
    """
    from arfsec._internal.strictjson import loads

    doc = loads(raw, limits=limits)
    metadata = doc.get("metadata") if isinstance(doc, dict) else None
    return metadata.get("id") if isinstance(metadata, dict) else None


def document_id(raw: bytes, names: list[str], limits: Limits) -> object:
    """The document's metadata.id, read the way every consumer reads the document: signing
    refuses a document nobody could load."""
    from arfsec.model import parse_document

    return parse_document(raw, mode="lenient", entry_names=set(names), limits=limits).document.metadata.id


def digest_bytes(data: bytes) -> Digest:
    import hashlib

    return Digest(len(data), hashlib.sha256(data).digest())
