"""The DSSE envelope at `META-INF/arfsec/signature.dsse.json` (ARF.md section 6).

DSSE signs `PAE(payloadType, payload)`, a length-prefixed encoding of the type and the exact
payload bytes, so a signature binds both and no JSON is re-serialised to check it (SECURITY.md
section 0, rule 3). This module parses and writes envelopes; it decides nothing about trust.

Each signature is `{keyid, sig}` and may carry a DSSE signature extension holding the signer's
public key as a JWK: `"extension": {"kind": KEY_HINT_KIND, "ext": {...jwk...}}`. The hint is
unauthenticated: it lets anyone check that the signature is *valid* (the key id must be the
hint's own SHA-256, and the hint exactly the key's JWK with `kid` the key id), never that it
is *trusted*, which only a key the verifier already holds can make it. When the verifier
holds the key, the hint is not used at all.

Example:

    env = parse_envelope(raw_bytes)
    message = pae(env.payload_type, env.payload)   # what each signature covers
"""

from __future__ import annotations

import base64
import binascii
import json
import re
from dataclasses import dataclass
from typing import Any

from arfsec._internal import strictjson
from arfsec.container.writer import SIGNATURE_ENTRY
from arfsec.errors import ArfError, DuplicateSignature, EnvelopeMalformed, LimitExceeded, UnknownAlgorithm
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.keys import PublicKey

__all__ = [
    "ENVELOPE_PATH",
    "KEY_HINT_KIND",
    "PAYLOAD_TYPE",
    "Envelope",
    "Signature",
    "pae",
    "parse_envelope",
]

ENVELOPE_PATH = SIGNATURE_ENTRY
PAYLOAD_TYPE = "application/vnd.arfsec.manifest+json"
KEY_HINT_KIND = "application/vnd.arfsec.publickey+jwk"
_KEYID = re.compile(r"[0-9a-f]{64}")
_MAX_SIG_BYTES = DEFAULT_LIMITS.max_signature_bytes


def pae(payload_type: str, payload: bytes) -> bytes:
    """DSSE v1 pre-authentication encoding: `DSSEv1 SP len(type) SP type SP len(body) SP body`."""
    t = payload_type.encode("utf-8")
    return b"DSSEv1 %d %s %d %s" % (len(t), t, len(payload), payload)


def _b64_std_decode(text: object, what: str) -> bytes:
    """Strict standard base64 with padding (DSSE), one spelling only."""
    if not isinstance(text, str) or not text.isascii():
        raise EnvelopeMalformed("not a base64 string", field=what)
    try:
        data = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise EnvelopeMalformed("invalid standard base64", field=what) from None
    if base64.b64encode(data).decode("ascii") != text:
        raise EnvelopeMalformed("non-canonical base64", field=what)
    return data


@dataclass(frozen=True)
class Signature:
    keyid: str
    sig: bytes
    #: The signer's public key as carried in the envelope: unauthenticated, see module docstring.
    key_hint: PublicKey | None = None

    def to_obj(self) -> dict[str, Any]:
        obj: dict[str, Any] = {"keyid": self.keyid, "sig": base64.b64encode(self.sig).decode("ascii")}
        if self.key_hint is not None:
            obj["extension"] = {"kind": KEY_HINT_KIND, "ext": self.key_hint.to_jwk()}
        return obj


@dataclass(frozen=True)
class Envelope:
    payload_type: str
    #: The payload bytes exactly as received (signatures cover these, never a re-encoding).
    payload: bytes
    signatures: tuple[Signature, ...]

    def to_json(self) -> bytes:
        """The canonical envelope bytes (stable member order, ASCII, no whitespace): the only
        spelling verification accepts (`verify_core`)."""
        obj = {
            "payload": base64.b64encode(self.payload).decode("ascii"),
            "payloadType": self.payload_type,
            "signatures": [s.to_obj() for s in self.signatures],
        }
        return json.dumps(obj, separators=(",", ":"), ensure_ascii=True).encode("ascii")

    def with_signature(self, signature: Signature) -> Envelope:
        return Envelope(self.payload_type, self.payload, (*self.signatures, signature))


def parse_envelope(raw: bytes, *, limits: Limits = DEFAULT_LIMITS) -> Envelope:
    """Parse an envelope strictly and within `limits`.

    Raises:
        LimitExceeded: envelope, payload or signature count over the limits.
        JsonError: not strict I-JSON (duplicate members, NaN, ...).
        EnvelopeMalformed: a member missing, of the wrong type or badly encoded; a key hint
            whose SHA-256 is not the signature's key id.
        DuplicateSignature: one key id listed twice (python-tuf refuses this at parse time,
            so no threshold can ever count one key twice).
    """
    if len(raw) > limits.max_envelope_size:
        raise LimitExceeded("max_envelope_size", len(raw), limits.max_envelope_size, ENVELOPE_PATH)
    obj = strictjson.loads(raw, limits=limits)
    if not isinstance(obj, dict):
        raise EnvelopeMalformed("the envelope must be a JSON object")
    payload_type = obj.get("payloadType")
    if not isinstance(payload_type, str):
        raise EnvelopeMalformed("missing or non-string member", field="payloadType")
    payload = _b64_std_decode(obj.get("payload"), "payload")
    if len(payload) > limits.max_manifest_size:
        raise LimitExceeded("max_manifest_size", len(payload), limits.max_manifest_size, ENVELOPE_PATH)
    sigs = obj.get("signatures")
    if not isinstance(sigs, list) or not sigs:
        raise EnvelopeMalformed("must be a non-empty list", field="signatures")
    if len(sigs) > limits.max_signatures:
        raise LimitExceeded("max_signatures", len(sigs), limits.max_signatures, ENVELOPE_PATH)
    out: list[Signature] = []
    seen: set[str] = set()
    for i, s in enumerate(sigs):
        where = f"signatures[{i}]"
        if not isinstance(s, dict):
            raise EnvelopeMalformed("must be an object", field=where)
        keyid = s.get("keyid")
        if not isinstance(keyid, str) or not _KEYID.fullmatch(keyid):
            raise EnvelopeMalformed("keyid must be 64 lower-case hex digits (SHA-256 of the public key)",
                                    field=f"{where}.keyid")
        if keyid in seen:
            raise DuplicateSignature(f"key {keyid} signs the envelope more than once", keyid=keyid)
        seen.add(keyid)
        sig_text = s.get("sig")
        if isinstance(sig_text, str) and len(sig_text) > _MAX_SIG_BYTES * 2:
            raise EnvelopeMalformed("signature is far too long", field=f"{where}.sig")
        sig = _b64_std_decode(sig_text, f"{where}.sig")
        out.append(Signature(keyid, sig, _key_hint(s.get("extension"), keyid, where)))
    return Envelope(payload_type, payload, tuple(out))


def _key_hint(ext: object, keyid: str, where: str) -> PublicKey | None:
    if ext is None:
        return None
    if not isinstance(ext, dict) or ext.get("kind") != KEY_HINT_KIND or not isinstance(ext.get("ext"), dict):
        # DSSE: consumers ignore extensions they do not know.
        return None
    try:
        hint = PublicKey.from_jwk(ext["ext"])
    except UnknownAlgorithm:
        # An unusable hint (alg none, an HMAC "oct" key) is refused outright: the algorithm
        # must come from a real public key, never from a label.
        raise
    except ArfError as e:
        raise EnvelopeMalformed(f"key hint is not a public key: {e.message}", field=f"{where}.extension") from None
    if hint.keyid != keyid:
        raise EnvelopeMalformed("key hint does not hash to the signature's keyid", field=f"{where}.extension")
    # The hint is exactly the key's own JWK, `kid` included: any other spelling (a changed
    # `kid`, an extra member) is another file with the same signature (SECURITY.md 10 A13).
    if ext["ext"] != hint.to_jwk():
        raise EnvelopeMalformed("key hint is not exactly the key's JWK (its kid must be the keyid, with no other "
                                "members)", field=f"{where}.extension.ext")
    return hint
