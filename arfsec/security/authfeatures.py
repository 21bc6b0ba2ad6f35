"""Encrypted biometric templates (`preamble.authenticationFeatures`, ARF.md section 2) and the
user association check.

Face and voice feature vectors (float32) are sealed with HPKE base mode (RFC 9180:
DHKEM(X25519, HKDF-SHA256), HKDF-SHA256, AES-256-GCM) to the verifier's X25519 key. The HPKE
`info` binds the avatar id and the field name (`arfsec/authfeatures/v1 NUL avatarId NUL field`),
so a template cut from another avatar, or the face blob moved into the voice slot, does not
decrypt (SECURITY.md 10 B1 to B3). Each seal uses a fresh ephemeral key, so sealing the same
vector twice gives unrelated ciphertexts (B6: packages cannot be linked by ciphertext).

HPKE base mode says nothing about who sealed: the package signature, which covers `arf.json`
and so these envelopes, does. Setting features re-writes `arf.json`, so it removes an existing
signature: sign after setting. The check decrypts in memory only and overwrites every buffer
it owns afterwards (the library's own plaintext `bytes` too, best effort on CPython); nothing
is written to disk, logged, or put in an error message. Every decryption failure is the same
`DecryptionError` (wrong key, wrong context, tampering: no oracle).

Example:

    set_auth_features("avatar.arf", recipient=verifier_x25519.public_key,
                      public_key_uri=did_key_from_public(verifier_x25519.public_key), face=face_vec)
    result = check_user_association("avatar.arf", verifier_x25519, face=live_face)
    print(result.match, result.scores)
"""

from __future__ import annotations

import ctypes
import logging
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import numpy.typing as npt
from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives import hpke

from arfsec._internal import strictjson
from arfsec.container import ZipReader
from arfsec.errors import (
    DecryptionError,
    FeatureBindingMismatch,
    LimitExceeded,
    UnknownAlgorithm,
    UsageError,
)
from arfsec.limits import DEFAULT_LIMITS, Limits
from arfsec.security.dsse import ENVELOPE_PATH
from arfsec.security.keys import PrivateKey, PublicKey, b64url_decode, b64url_encode
from arfsec.security.manifest import DOCUMENT_PATH

__all__ = [
    "ALG",
    "DEFAULT_THRESHOLDS",
    "AssociationResult",
    "Modality",
    "SetFeaturesResult",
    "check_user_association",
    "feature_info",
    "open_features",
    "seal_features",
    "set_auth_features",
]

logger = logging.getLogger(__name__)

ALG = "HPKE-Base-X25519-SHA256-AES256GCM"
Modality = Literal["face", "voice"]
FIELDS: dict[Modality, str] = {"face": "faceFeatures", "voice": "voiceFeatures"}
# Cosine similarity needed for a match. It depends entirely on the embedding model: calibrate
# on your model's genuine/impostor score distributions; these are placeholders.
DEFAULT_THRESHOLDS: dict[str, float] = {"face": 0.80, "voice": 0.75}
_ENC_SIZE = 32  # X25519 encapsulated key
_TAG_SIZE = 16  # AES-256-GCM
_SUITE = hpke.Suite(hpke.KEM.X25519, hpke.KDF.HKDF_SHA256, hpke.AEAD.AES_256_GCM)


def feature_info(avatar_id: str, field_name: str) -> str:
    """The HPKE `info` for one field: binds the avatar and the field (RFC 9180 section 8.1)."""
    return f"arfsec/authfeatures/v1\x00{avatar_id}\x00{field_name}"


# --- sealing and opening one vector --------------------------------------------------------


def _as_vector(vector: npt.ArrayLike, what: str, limits: Limits) -> npt.NDArray[np.float32]:
    arr = np.asarray(vector)
    if arr.ndim != 1 or arr.size == 0:
        raise UsageError(f"{what} must be a non-empty 1-D vector, not shape {arr.shape}")
    if arr.size > limits.max_feature_elements:
        raise LimitExceeded("max_feature_elements", int(arr.size), limits.max_feature_elements, what)
    if not np.issubdtype(arr.dtype, np.floating) and not np.issubdtype(arr.dtype, np.integer):
        raise UsageError(f"{what} must be numeric, not {arr.dtype}")
    out = np.ascontiguousarray(arr, dtype="<f4")
    if not np.isfinite(out).all():
        raise UsageError(f"{what} holds NaN or infinite values")
    return out


def seal_features(vector: npt.ArrayLike, recipient: PublicKey, avatar_id: str, field_name: str, *,
                  limits: Limits = DEFAULT_LIMITS) -> dict[str, Any]:
    """One envelope `{alg, enc, ct, info, dtype, shape}` for `vector` (little-endian float32)."""
    if recipient.type != "x25519":
        raise UsageError(f"features are sealed to an X25519 key, not {recipient.type}")
    vec = _as_vector(vector, field_name, limits)
    plain = bytearray(vec.tobytes())
    try:
        sealed = _SUITE.encrypt(bytes(plain), cast(Any, recipient.crypto),
                                info=feature_info(avatar_id, field_name).encode("utf-8"))
    finally:
        plain[:] = bytes(len(plain))
        if vec is not vector:
            vec.fill(0)
    return {"alg": ALG, "enc": b64url_encode(sealed[:_ENC_SIZE]), "ct": b64url_encode(sealed[_ENC_SIZE:]),
            "info": feature_info(avatar_id, field_name), "dtype": "float32", "shape": [int(vec.size)]}


def open_features(envelope: Any, private_key: PrivateKey, avatar_id: str, field_name: str, *,
                  limits: Limits = DEFAULT_LIMITS) -> npt.NDArray[np.float32]:
    """Decrypt one template into a fresh array. The caller must `fill(0)` it after use.

    Raises:
        UnknownAlgorithm: `alg` or `dtype` is not ours (checked before any decryption).
        FeatureBindingMismatch: the envelope's `info` names another avatar or field.
        DecryptionError: anything else; deliberately the same for every cause.
    """
    env = envelope if isinstance(envelope, Mapping) else envelope.model_dump()
    if env.get("alg") != ALG:
        raise UnknownAlgorithm(f"{field_name}: algorithm {str(env.get('alg'))[:64]!r} is not {ALG}")
    if env.get("dtype") != "float32":
        raise UnknownAlgorithm(f"{field_name}: dtype {str(env.get('dtype'))[:32]!r} is not float32")
    expected_info = feature_info(avatar_id, field_name)
    if env.get("info") != expected_info:
        # Decryption below uses the expected info anyway; this names the mismatch first.
        raise FeatureBindingMismatch(f"{field_name} is bound to another avatar or field, not to "
                                     f"{avatar_id!r}/{field_name}")
    if private_key.type != "x25519":
        raise UsageError(f"features are opened with an X25519 key, not {private_key.type}")
    shape = env.get("shape")
    failure = DecryptionError(f"cannot decrypt {field_name}: wrong key, wrong context or altered ciphertext",
                              field=field_name)
    if (not isinstance(shape, list) or len(shape) != 1 or not isinstance(shape[0], int)
            or isinstance(shape[0], bool) or not 0 < shape[0] <= limits.max_feature_elements):
        raise failure
    try:
        enc = b64url_decode(env.get("enc", ""), what="enc")
        ct = b64url_decode(env.get("ct", ""), what="ct")
    except ValueError:
        raise failure from None
    if len(enc) != _ENC_SIZE or len(ct) != 4 * shape[0] + _TAG_SIZE:
        raise failure
    try:
        plain = _SUITE.decrypt(enc + ct, cast(Any, private_key.crypto), info=expected_info.encode("utf-8"))
    except (InvalidTag, ValueError):
        raise failure from None
    try:
        # Backed by a bytearray we own, so the caller's fill(0) really overwrites the plaintext.
        out: npt.NDArray[np.float32] = np.frombuffer(bytearray(plain), dtype="<f4")
    finally:
        _wipe_immutable(plain)
    return out


def _wipe_immutable(data: bytes) -> None:
    """Best-effort overwrite of a `bytes` object the library returned (CPython layout).

    `bytes` cannot be zeroed through Python; the decrypted template would otherwise stay in
    freed memory until reused. Only for a fresh, unshared object of our own (never interned:
    length >= 2 and not hashed as a dict key anywhere).
    """
    if type(data) is not bytes or len(data) < 2 or sys.implementation.name != "cpython":
        return
    ctypes.memset(id(data) + bytes.__basicsize__ - 1, 0, len(data))


# --- setting features in a package -------------------------------------------------------


@dataclass(frozen=True)
class SetFeaturesResult:
    path: Path
    fields: list[str]
    public_key_uri: str
    #: The package was signed; the signature was removed because arf.json changed. Sign again.
    removed_signature: bool
    #: Fields sealed to a previous key that were dropped because the recipient changed.
    dropped: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "fields": self.fields, "publicKeyUri": self.public_key_uri,
                "removed_signature": self.removed_signature, "dropped": self.dropped}


def set_auth_features(
    path: str | os.PathLike[str],
    *,
    recipient: PublicKey,
    public_key_uri: str,
    face: npt.ArrayLike | None = None,
    voice: npt.ArrayLike | None = None,
    output: str | os.PathLike[str] | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> SetFeaturesResult:
    """Seal `face` and/or `voice` to `recipient` and store them in `arf.json`, atomically.

    Every other member of the document is kept as it is; the container is re-written with the
    other entries copied as stored. An existing signature no longer covers the new
    `arf.json`, so it is removed (`removed_signature`): sign the package again afterwards.
    """
    from arfsec.container import PackageRewrite
    from arfsec.model import parse_document

    if face is None and voice is None:
        raise UsageError("give at least one of face or voice features")
    if recipient.type != "x25519":
        raise UsageError(f"the recipient must be an X25519 key, not {recipient.type}")
    src = Path(path)
    dst = Path(output) if output is not None else src
    if not src.exists():
        raise UsageError(f"{src} does not exist")
    with PackageRewrite(src, limits=limits) as rw:
        reader = rw.reader
        reader.verify_layout()
        raw = reader.read(DOCUMENT_PATH)
        parse_document(raw, mode="lenient", entry_names=set(reader.names()), limits=limits)
        obj = strictjson.loads(raw, limits=limits)
        avatar_id = obj["metadata"]["id"]
        if not isinstance(avatar_id, str) or not avatar_id:
            raise UsageError("metadata.id must be a non-empty string to bind features to it")
        preamble = obj["preamble"]
        old = preamble.get("authenticationFeatures") or {}
        features: dict[str, Any] = {"publicKeyUri": public_key_uri}
        dropped = []
        for modality, name in FIELDS.items():
            vector = face if modality == "face" else voice
            if vector is not None:
                features[name] = seal_features(vector, recipient, avatar_id, name, limits=limits)
            elif name in old:
                if old.get("publicKeyUri") == public_key_uri:
                    features[name] = old[name]
                else:
                    dropped.append(name)
        preamble["authenticationFeatures"] = features
        new_doc = strictjson.dumps_canonical_form(obj)
        parse_document(new_doc, mode="lenient", entry_names=set(reader.names()), limits=limits)
        signed = ENVELOPE_PATH in reader
        rw.write(dst, replace_entries={DOCUMENT_PATH: new_doc}, security="drop")  # arf.json changed
    set_fields = [name for name, v in ((FIELDS["face"], face), (FIELDS["voice"], voice)) if v is not None]
    logger.info("sealed %s in %s to %s", ", ".join(set_fields), dst, recipient.keyid)
    return SetFeaturesResult(dst, set_fields, public_key_uri, signed, dropped)


# --- the user association check ------------------------------------------------------------


@dataclass(frozen=True)
class AssociationResult:
    """Per-modality cosine similarity between live features and the decrypted templates."""

    match: bool
    scores: dict[str, float]
    thresholds: dict[str, float]
    matches: dict[str, bool]
    public_key_uri: str | None

    def to_dict(self) -> dict[str, Any]:
        return {"match": self.match, "scores": self.scores, "thresholds": self.thresholds,
                "matches": self.matches, "publicKeyUri": self.public_key_uri}


def _cosine(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na == 0.0 or nb == 0.0:
        return 0.0
    return float(np.dot(a, b) / (na * nb))


def _is_verified(source: object) -> bool:
    from arfsec.security.verified import VerifiedPackage

    return isinstance(source, VerifiedPackage)


def check_user_association(
    source: str | os.PathLike[str] | bytes | Any,
    private_key: PrivateKey,
    *,
    face: npt.ArrayLike | None = None,
    voice: npt.ArrayLike | None = None,
    thresholds: Mapping[str, float] | None = None,
    policy: Any = None,
    limits: Limits = DEFAULT_LIMITS,
) -> AssociationResult:
    """Is the person whose live features are given the avatar's owner?

    Decrypts each template for which a live vector is given, in memory, compares by cosine
    similarity and overwrites every buffer it made. `match` is True when every compared
    modality reaches its threshold. With `policy` (a `TrustPolicy`), or given a
    `VerifiedPackage`, the templates are read only through verification (the signed
    `arf.json` bytes) and nothing is decrypted unless the package is valid and trusted.

    Raises:
        UsageError: no live vector, a modality without a template, or a length mismatch.
        DecryptionError, FeatureBindingMismatch, UnknownAlgorithm: see `open_features`.
        VerificationError: with `policy`, the package does not verify.
    """
    from arfsec.model import parse_document

    if face is None and voice is None:
        raise UsageError("give at least one live feature vector (face or voice)")
    limit_map: dict[str, float] = {**DEFAULT_THRESHOLDS, **(thresholds or {})}
    if policy is not None or _is_verified(source):
        # One operation: the templates come from the very arf.json bytes the signature covers
        # (a path is opened once; never verified, then opened again by name).
        from arfsec.security.verified import VerifiedPackage

        if isinstance(source, VerifiedPackage):
            doc = source.document
        else:
            with VerifiedPackage.open(source, policy=policy, limits=limits) as vp:
                doc = vp.document
    else:
        with ZipReader(source, limits=limits) as reader:
            raw = reader.read(DOCUMENT_PATH)
            doc = parse_document(raw, mode="lenient", entry_names=set(reader.names()), limits=limits).document
    af = doc.preamble.authenticationFeatures
    avatar_id = doc.metadata.id
    if af is None:
        raise UsageError("the package has no authenticationFeatures")
    if not isinstance(avatar_id, str):
        raise UsageError("metadata.id is not a string; features cannot be bound to it")
    scores: dict[str, float] = {}
    matches: dict[str, bool] = {}
    for modality, name in FIELDS.items():
        live = face if modality == "face" else voice
        if live is None:
            continue
        envelope = getattr(af, name)
        if envelope is None:
            raise UsageError(f"the package has no {name} to compare the live {modality} vector with")
        live64 = _as_vector(live, f"live {modality}", limits).astype(np.float64)
        template = open_features(envelope, private_key, avatar_id, name, limits=limits)
        template64 = template.astype(np.float64)
        try:
            if template64.shape != live64.shape:
                raise UsageError(f"live {modality} vector has {live64.size} values, the template {template64.size}: "
                                 "different embedding models?")
            score = _cosine(template64, live64)
        finally:
            template.fill(0)
            template64.fill(0)
            live64.fill(0)
        scores[modality] = round(score, 6)
        matches[modality] = score >= limit_map[modality]
    return AssociationResult(all(matches.values()), scores, {m: limit_map[m] for m in scores}, matches,
                             af.publicKeyUri)
