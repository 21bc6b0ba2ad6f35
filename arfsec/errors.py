"""One error tree for arfsec, split by who is at fault.

Callers catch `ArfError` once; the CLI maps each family to an exit code. Every error says
*where* the problem is (JSON path, entry name, byte offset or limit name) so that a user
can find it without a debugger.

Exit codes (the one table; README "Exit codes" repeats it). Every class carries its code as
`exit_code`, inherited from its family, so a new error gets the right code by where it sits:

| code | meaning                                                   | families                          |
|------|-----------------------------------------------------------|-----------------------------------|
| 0    | done                                                      |                                   |
| 1    | invalid or malformed input                                | MalformedError, LimitExceeded,    |
|      |                                                           | KeyResolutionError, TransportError|
| 2    | usage: wrong invocation, or a path named that cannot be   | UsageError, PathError             |
|      | used (missing, a directory, no permission, disk full)     |                                   |
| 3    | valid but untrusted; no match                             | UntrustedSigner                   |
| 4    | integrity failure of a signed package (any byte change,   | VerificationError,                |
|      | CRC included), or a decryption failure                    | DecryptionError                   |
| 5    | denied by policy; no licence                              | PolicyDenied, NotLicensed         |
| 6    | credentials: no or wrong passphrase, unknown key, a token | CredentialsError (KeystoreError,  |
|      | the registry refuses                                      | BadToken)                         |
| 7    | busy or interrupted: another writer, a journal to recover | PackageBusy, InterruptedWrite     |
| 130  | interrupted by Ctrl-C; nothing was changed                | (KeyboardInterrupt, in the CLI)   |

`KeyExists` is a keystore error but a usage mistake (exit 2). The CLI maps a malformed
container to 4 when the package claims a signature (`arf verify`): a flipped bit in a signed
package is an integrity failure whatever structure it lands in.

```
ArfError                         root; .diagnostics() gives advice for humans
├── MalformedError               the input is broken or hostile (exit 1)
│   ├── JsonError                  strict JSON: duplicate key, NaN, number range (.position)
│   ├── DocumentInvalid            ARF document rules (.problems: list of Problem)
│   ├── ContainerError             zip structure (.entry, .offset)
│   │   ├── UnsafePath               absolute, `..`, backslash, drive, control characters
│   │   ├── NameCollision            duplicate names, case-fold or NFC collisions
│   │   ├── OverlappingEntries       two entries share bytes (zip bomb construction)
│   │   ├── HeaderMismatch           local header disagrees with the central directory
│   │   ├── StrayBytes               bytes before the first header, between entries, after EOCD
│   │   ├── UnsupportedEntry         method, encryption flag, symlink or device entry
│   │   ├── CorruptEntry             CRC or size mismatch while reading
│   │   ├── EntryNotFound            a name the container does not hold
│   │   ├── ContainerNotCanonical    signed package whose zip headers are not the writer's
│   │   ├── InterruptedWrite         an in-place write left a rollback journal (`arf recover`; exit 7)
│   │   └── IsobmffError             ISOBMFF structure (.box: box path such as "meta/iloc", .offset)
│   │       ├── BoxOutOfBounds         a box size smaller than its header, or past its parent or the file
│   │       ├── DuplicateBox           a second copy of a box allowed once (ftyp, meta, hdlr, iloc, ...)
│   │       ├── UnsupportedBox         brand, handler, version or construction method arfsec does not read
│   │       ├── ExtentOutOfBounds      an iloc extent outside the mdat/idat payloads or the file
│   │       └── OverlappingExtents     two item extents share bytes (loops, bombs)
│   ├── TensorError                dense/sparse tensor payloads
│   ├── GltfError                  glTF / GLB structure and accessors
│   ├── StreamError                AAU animation stream (.offset)
│   ├── EnvelopeMalformed          signature envelope not shaped as ARF.md section 6 says (.field)
│   ├── KeyFormatError             a PEM, JWK, did:key or raw key that cannot be read
│   └── ProtectedItemMalformed     protected item bytes not shaped as ARF.md section 5 says
├── LimitExceeded                a configured bound was hit (.limit, .value, .maximum; exit 1)
│                                also a MalformedError: outside input asked for too much
├── VerificationError            a well-formed package that fails verification (exit 4)
│   ├── NotSigned                  no signature envelope in the package
│   ├── UnknownPayloadType         envelope payloadType is not the arfsec manifest type
│   ├── UnknownAlgorithm           key type or JWK alg that cannot sign (none, HMAC, X25519, ...)
│   ├── SignatureInvalid           a signature does not verify, or none could be (.keyid)
│   ├── DuplicateSignature         one key signs the envelope twice (.keyid)
│   ├── ManifestNotCanonical       payload bytes are not their own RFC 8785 form (or not I-JSON)
│   ├── EnvelopeNotCanonical       envelope bytes are not their canonical serialisation (.offset)
│   ├── ManifestInvalid            wrong `_type`, missing or unknown members, bad values (.field)
│   ├── AvatarMismatch             manifest avatarId is not the document's metadata.id
│   ├── EntrySetMismatch           container entries differ from the manifest's (.entry)
│   │   ├── MissingEntry             listed in the manifest, absent from the container
│   │   ├── UnexpectedEntry          in the container, not listed (also inside META-INF/arfsec/)
│   │   └── DuplicateEntry           listed twice in the manifest
│   ├── SizeMismatch               entry size differs from the manifest (.entry)
│   ├── HashMismatch               entry sha256 differs from the manifest (.entry)
│   ├── FeatureBindingMismatch     authenticationFeatures envelope names another avatar or field
│   ├── TamperedPackage            a signed package that no longer reads (a CRC or zip header changed)
│   ├── UntrustedSigner            valid, but fewer than the threshold of trusted keys signed (exit 3)
│   └── RepositoryRefused          TUF metadata or a target file refused by the update workflow (.reason)
├── DecryptionError              any HPKE/AEAD failure, collapsed into one error (exit 4)
├── KeyResolutionError           a key URI cannot give exactly one acceptable key (exit 1)
│   ├── UnsupportedKeyUri          scheme other than file:, https:, did:key: (http: included)
│   └── KeyPinMismatch             the key at a URI changed since it was pinned
├── TransportError               fetching a key over https failed (exit 1)
│   ├── FetchTimeout               connect/read timeout or overall deadline passed
│   ├── FetchFailed                HTTP status other than 200, or a connection error (.status)
│   ├── ResponseTooLarge           body over the size cap (.limit)
│   └── RegistryError              a registry answered an OCI error (.oci_code, .status, .detail)
├── CredentialsError             no usable credentials (exit 6)
│   ├── BadToken                   a registry refused the token (401; also a RegistryError)
│   ├── PassphraseRequired         no passphrase source and no terminal to ask at
│   ├── WeakPassphrase             a new passphrase shorter than the minimum
│   └── KeystoreError              the local keystore cannot do what was asked
│       ├── KeyNotFound              no key of that name
│       ├── KeyExists                a key of that name already exists (exit 2)
│       └── BadPassphrase            wrong passphrase, or a corrupt or tampered key file
├── PolicyDenied                 the policy refused the action (.rule, .reason; exit 5)
├── NotLicensed                  no content key is held for a protected item (.kid; exit 5)
├── TrustStoreError              the trust store cannot be used as it is (unsafe file modes; exit 2)
└── UsageError                   the caller asked for something impossible (exit 2)
    ├── PackageBusy                  another process is writing the package (its lock is held; exit 7)
    │   └── PackageChanged             the package changed while it was being rewritten (exit 7)
    ├── NotLoggedIn                  no login (token and trusted TUF root) for that registry
    └── PathError                    a named path cannot be used (.path; says what to do)
        ├── PathNotFound               no such file, or its folder does not exist
        ├── PathIsDirectory            a directory where a file is needed (or the reverse)
        ├── PathNotPermitted           permission denied or a read-only file system
        └── NoSpace                    the disk (or quota) is full
```

API misuse (wrong argument types) raises the built-in `TypeError`/`ValueError`.

Verification errors carry no secret material: `DecryptionError` says which field failed and
nothing about why (wrong key, wrong context and tampering look the same, as with Fernet's
`InvalidToken`), so error types and messages cannot become a decryption oracle.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any


class ExitCode(IntEnum):
    """The CLI's exit statuses; one meaning each (the table above)."""

    OK = 0
    MALFORMED = 1
    USAGE = 2
    UNTRUSTED = 3
    INTEGRITY = 4
    DENIED = 5
    CREDENTIALS = 6
    BUSY = 7
    INTERRUPTED = 130


#: What each exit status means, as the README and `arf --help` say it.
EXIT_CODES: dict[int, str] = {
    ExitCode.OK: "done",
    ExitCode.MALFORMED: "invalid or malformed input",
    ExitCode.USAGE: "usage: wrong invocation, or a named path that cannot be used",
    ExitCode.UNTRUSTED: "valid but untrusted, or no match",
    ExitCode.INTEGRITY: "integrity failure of a signed package (any byte changed), or decryption failed",
    ExitCode.DENIED: "denied by policy, or no licence held",
    ExitCode.CREDENTIALS: "credentials: no or wrong passphrase, unknown key",
    ExitCode.BUSY: "busy or interrupted: another writer holds the package, or a journal needs `arf recover`",
    ExitCode.INTERRUPTED: "interrupted (Ctrl-C); nothing was changed",
}

__all__ = [
    "EXIT_CODES",
    "ArfError",
    "AvatarMismatch",
    "BadPassphrase",
    "BadToken",
    "BoxOutOfBounds",
    "ContainerError",
    "ContainerNotCanonical",
    "CorruptEntry",
    "CredentialsError",
    "DecryptionError",
    "DocumentInvalid",
    "DuplicateBox",
    "DuplicateEntry",
    "DuplicateSignature",
    "EntryNotFound",
    "EntrySetMismatch",
    "EnvelopeMalformed",
    "EnvelopeNotCanonical",
    "ExitCode",
    "ExtentOutOfBounds",
    "FeatureBindingMismatch",
    "FetchFailed",
    "FetchTimeout",
    "GltfError",
    "HashMismatch",
    "HeaderMismatch",
    "InterruptedWrite",
    "IsobmffError",
    "JsonError",
    "KeyExists",
    "KeyFormatError",
    "KeyNotFound",
    "KeyPinMismatch",
    "KeyResolutionError",
    "KeystoreError",
    "LimitExceeded",
    "MalformedError",
    "ManifestInvalid",
    "ManifestNotCanonical",
    "MissingEntry",
    "NameCollision",
    "NoSpace",
    "NotLicensed",
    "NotLoggedIn",
    "NotSigned",
    "OverlappingEntries",
    "OverlappingExtents",
    "PackageBusy",
    "PackageChanged",
    "PassphraseRequired",
    "PathError",
    "PathIsDirectory",
    "PathNotFound",
    "PathNotPermitted",
    "PolicyDenied",
    "Problem",
    "ProtectedItemMalformed",
    "RegistryError",
    "RepositoryRefused",
    "ResponseTooLarge",
    "SceneError",
    "SignatureInvalid",
    "SizeMismatch",
    "StrayBytes",
    "StreamError",
    "TamperedPackage",
    "TensorError",
    "TransportError",
    "TrustStoreError",
    "UnexpectedEntry",
    "UnknownAlgorithm",
    "UnknownPayloadType",
    "UnsafePath",
    "UnsupportedBox",
    "UnsupportedEntry",
    "UnsupportedKeyUri",
    "UntrustedSigner",
    "UsageError",
    "VerificationError",
    "WeakPassphrase",
]


class ArfError(Exception):
    """Root of every error arfsec raises on purpose."""

    #: Stable machine-readable code, used in `--json` output.
    code = "arf_error"
    #: CLI exit status for this family.
    exit_code = 1

    def __init__(self, message: str, **context: Any) -> None:
        super().__init__(message)
        self.message = message
        self.context = {k: v for k, v in context.items() if v is not None}

    def diagnostics(self) -> str:
        """A human-oriented explanation; subclasses add advice."""
        return self.message

    def to_dict(self) -> dict[str, Any]:
        return {"error": self.code, "message": self.message, **self.context}

    def __str__(self) -> str:
        return self.message


class MalformedError(ArfError):
    """Input that is broken or hostile: refuse it, never repair it silently."""

    code = "malformed"


class UsageError(ArfError):
    """The request itself cannot be carried out (missing file, bad option combination)."""

    code = "usage"
    exit_code = 2


class PackageBusy(UsageError):
    """Another arfsec process holds the package's write lock (signing, protecting or otherwise
    rewriting it): try again when it has finished, rather than race it."""

    code = "package_busy"
    exit_code = 7


class PackageChanged(PackageBusy):
    """The file changed (another program wrote it) between being read and being replaced: the
    rewrite is abandoned rather than overwrite what the other writer did."""

    code = "package_changed"


class PathError(UsageError):
    """A path given by the caller cannot be used; the message names it and says what to do.

    The CLI checks the paths it is given before any work starts, and turns every `OSError`
    that still escapes into one of these, so a user never sees a traceback for a typo.
    """

    code = "path"

    def __init__(self, message: str, *, path: str | None = None, **context: Any) -> None:
        super().__init__(message, path=path, **context)
        self.path = path


class PathNotFound(PathError):
    code = "path_not_found"


class PathIsDirectory(PathError):
    code = "path_is_directory"


class PathNotPermitted(PathError):
    code = "path_not_permitted"


class NoSpace(PathError):
    code = "no_space"


class NotLoggedIn(UsageError):
    """No token or no trusted TUF root is stored for the registry: `arf login` first. Never
    answered by trusting whatever root the network offers (SECURITY.md 10 F16)."""

    code = "not_logged_in"


class LimitExceeded(MalformedError):
    """A configured bound was hit before the work was done."""

    code = "limit_exceeded"

    def __init__(
        self, limit: str, value: int | float, maximum: int | float, where: str | None = None
    ) -> None:
        at = f" at {where}" if where else ""
        super().__init__(
            f"limit {limit} exceeded{at}: {value} > {maximum}",
            limit=limit,
            value=value,
            maximum=maximum,
            where=where,
        )
        self.limit = limit
        self.value = value
        self.maximum = maximum

    def diagnostics(self) -> str:
        return f"{self.message}. Raise the limit in arfsec.Limits only for input you trust."


class JsonError(MalformedError):
    """Strict JSON parsing failed; `position` is a 0-based character offset."""

    code = "json"

    def __init__(self, message: str, position: int, line: int, column: int) -> None:
        super().__init__(
            f"{message} at line {line} column {column} (char {position})",
            position=position,
            line=line,
            column=column,
        )
        self.position = position
        self.line = line
        self.column = column


@dataclass(frozen=True)
class Problem:
    """One finding of document validation, located by its JSON path."""

    path: str
    message: str
    severity: str = "error"  # "error" or "warning"
    code: str = "invalid"

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"

    def to_dict(self) -> dict[str, str]:
        return {
            "path": self.path,
            "message": self.message,
            "severity": self.severity,
            "code": self.code,
        }


class DocumentInvalid(MalformedError):
    """The ARF document breaks one or more rules; every problem is listed."""

    code = "document_invalid"

    def __init__(self, problems: list[Problem], warnings: list[Problem] | None = None) -> None:
        first = problems[0] if problems else Problem("$", "invalid document")
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        super().__init__(f"invalid ARF document: {first}{more}")
        self.problems = problems
        self.warnings = warnings or []

    def to_dict(self) -> dict[str, Any]:
        return {
            "error": self.code,
            "message": self.message,
            "problems": [p.to_dict() for p in self.problems],
        }


class ContainerError(MalformedError):
    """The zip container is malformed or hostile."""

    code = "container"

    def __init__(self, message: str, *, entry: str | None = None, offset: int | None = None):
        where = []
        if entry is not None:
            where.append(f"entry {entry!r}")
        if offset is not None:
            where.append(f"byte offset {offset}")
        suffix = f" ({', '.join(where)})" if where else ""
        super().__init__(f"{message}{suffix}", entry=entry, offset=offset)
        self.entry = entry
        self.offset = offset


class UnsafePath(ContainerError):
    code = "unsafe_path"


class NameCollision(ContainerError):
    code = "name_collision"


class OverlappingEntries(ContainerError):
    code = "overlapping_entries"


class HeaderMismatch(ContainerError):
    code = "header_mismatch"


class StrayBytes(ContainerError):
    code = "stray_bytes"


class UnsupportedEntry(ContainerError):
    code = "unsupported_entry"


class CorruptEntry(ContainerError):
    code = "corrupt_entry"


class EntryNotFound(ContainerError):
    code = "entry_not_found"


class IsobmffError(ContainerError):
    """The ISOBMFF container is malformed or hostile; `box` is the path of the box at fault
    (`meta/iloc`), `offset` the byte offset of its header or of the field at fault."""

    code = "isobmff"

    def __init__(self, message: str, *, box: str | None = None, entry: str | None = None,
                 offset: int | None = None) -> None:
        super().__init__(f"{message} in box {box!r}" if box else message, entry=entry, offset=offset)
        self.box = box
        if box is not None:
            self.context["box"] = box


class BoxOutOfBounds(IsobmffError):
    code = "box_out_of_bounds"


class DuplicateBox(IsobmffError):
    code = "duplicate_box"


class UnsupportedBox(IsobmffError):
    code = "unsupported_box"


class ExtentOutOfBounds(IsobmffError):
    code = "extent_out_of_bounds"


class OverlappingExtents(IsobmffError):
    code = "overlapping_extents"


class TensorError(MalformedError):
    """A dense or sparse tensor payload does not match its header."""

    code = "tensor"


class GltfError(MalformedError):
    """A glTF/GLB document or one of its accessors is malformed."""

    code = "gltf"


class SceneError(MalformedError):
    """A glTF scene's `MPEG_node_avatar` (the avatar node, its mappings or its reference to the
    package) is missing, ambiguous or unsafe (`arfsec.exchange.scene`)."""

    code = "scene"


class StreamError(MalformedError):
    """An AAU animation stream is malformed; `offset` is the byte offset of the problem."""

    code = "stream"

    def __init__(self, message: str, *, offset: int, unit: int | None = None) -> None:
        where = f" (unit {unit})" if unit is not None else ""
        super().__init__(f"{message} at byte offset {offset}{where}", offset=offset, unit=unit)
        self.offset = offset
        self.unit = unit


class ContainerNotCanonical(ContainerError):
    """A signed package must be exactly what `ZipWriter` writes: the signature covers entry
    contents, so header fields it does not cover (times, versions, attributes, extra fields)
    are pinned by this rule instead (SECURITY.md section 0, rule 1)."""

    code = "container_not_canonical"


class InterruptedWrite(ContainerError):
    """An in-place write of the package (signing) was interrupted, or is under way in another
    process: its rollback journal is still there, so the tail of the file may be half new.
    Nothing reads the package until `arf recover` has put the last complete state back."""

    code = "interrupted_write"
    exit_code = 7


class EnvelopeMalformed(MalformedError):
    """The DSSE envelope is not shaped as ARF.md section 6 says; `field` names the member."""

    code = "envelope_malformed"

    def __init__(self, message: str, *, field: str | None = None) -> None:
        where = f" ({field})" if field else ""
        super().__init__(f"{message}{where}", field=field)
        self.field = field


class KeyFormatError(MalformedError):
    """A public or private key (PEM, JWK, did:key, raw bytes) cannot be read as a supported key."""

    code = "key_format"


# --- verification (SECURITY.md section 10 A) ---------------------------------------------


class VerificationError(ArfError):
    """The package is well formed but does not verify: refuse it and trust none of it."""

    code = "verification_failed"
    exit_code = 4

    def __init__(self, message: str, **context: Any) -> None:
        super().__init__(message, **context)


class NotSigned(VerificationError):
    code = "not_signed"

    def diagnostics(self) -> str:
        return f"{self.message}. Sign it with `arf sign PKG --key NAME --name OWNER/AVATAR --version X`."


class UnknownPayloadType(VerificationError):
    code = "unknown_payload_type"


class UnknownAlgorithm(VerificationError):
    """The algorithm comes from the key we hold, never from the envelope; this key cannot sign."""

    code = "unknown_algorithm"

    def __init__(self, message: str, *, keyid: str | None = None) -> None:
        super().__init__(message, keyid=keyid)
        self.keyid = keyid


class SignatureInvalid(VerificationError):
    code = "signature_invalid"

    def __init__(self, message: str, *, keyid: str | None = None) -> None:
        super().__init__(message, keyid=keyid)
        self.keyid = keyid


class DuplicateSignature(VerificationError):
    """One key listed twice must never count twice towards a threshold (TUF spec 1.0.34)."""

    code = "duplicate_signature"

    def __init__(self, message: str, *, keyid: str) -> None:
        super().__init__(message, keyid=keyid)
        self.keyid = keyid


class ManifestNotCanonical(VerificationError):
    """One spelling per manifest: the signed bytes must equal their RFC 8785 form."""

    code = "manifest_not_canonical"


class EnvelopeNotCanonical(VerificationError):
    """One spelling per envelope: its bytes must equal the canonical serialisation (no
    whitespace, member order, unknown members or key hints other than the key's own JWK)."""

    code = "envelope_not_canonical"


class ManifestInvalid(VerificationError):
    code = "manifest_invalid"

    def __init__(self, message: str, *, field: str | None = None) -> None:
        where = f" ({field})" if field else ""
        super().__init__(f"{message}{where}", field=field)
        self.field = field


class AvatarMismatch(VerificationError):
    """The signature is for another avatar: a manifest swapped in from another package."""

    code = "avatar_mismatch"


class EntrySetMismatch(VerificationError):
    """The container's entries are not exactly the manifest's (no missing, no extra)."""

    code = "entry_set_mismatch"

    def __init__(self, message: str, *, entry: str, **context: Any) -> None:
        super().__init__(f"{message}: {entry!r}", entry=entry, **context)
        self.entry = entry


class MissingEntry(EntrySetMismatch):
    code = "missing_entry"


class UnexpectedEntry(EntrySetMismatch):
    code = "unexpected_entry"


class DuplicateEntry(EntrySetMismatch):
    code = "duplicate_entry"


class SizeMismatch(VerificationError):
    code = "size_mismatch"

    def __init__(self, message: str, *, entry: str, expected: int, actual: int) -> None:
        super().__init__(f"{message}: {entry!r} holds {actual} bytes, the manifest says {expected}",
                         entry=entry, expected=expected, actual=actual)
        self.entry = entry


class HashMismatch(VerificationError):
    code = "hash_mismatch"

    def __init__(self, message: str, *, entry: str) -> None:
        super().__init__(f"{message}: {entry!r}", entry=entry)
        self.entry = entry


class FeatureBindingMismatch(VerificationError):
    """An authenticationFeatures envelope bound to another avatar or field (cut and paste)."""

    code = "feature_binding_mismatch"


class TamperedPackage(VerificationError):
    """A package that names a signature but is no longer well formed (a CRC mismatch, a broken
    header): bytes of a signed package changed, so this is an integrity failure (exit 4), not
    merely malformed input. `cause` is the code of the container error underneath."""

    code = "tampered_package"


class UntrustedSigner(VerificationError):
    """Cryptographically valid, but not signed by enough keys the verifier trusts (C2PA "Valid"
    is not "Trusted")."""

    code = "untrusted_signer"
    exit_code = 3

    def diagnostics(self) -> str:
        return (f"{self.message}. Pass the signer's public key with --trust-file KEY.pem (or --trust "
                "./KEY.pem, a keystore name or a did:key:/https: URI), or put it in the trust store, once you "
                "know whose key it is.")


class RepositoryRefused(VerificationError):
    """The TUF update workflow refused the registry's metadata or a target file (rollback,
    freeze, mix-and-match, bad signatures, wrong length or hash): nothing it sent is used, and
    the client's trusted metadata stays as it was. `.reason` names python-tuf's check."""

    code = "repository_refused"

    def __init__(self, message: str, *, reason: str, **context: Any) -> None:
        super().__init__(message, reason=reason, **context)
        self.reason = reason


class DecryptionError(ArfError):
    """Decryption failed. Deliberately vague: wrong key, wrong context and tampering look alike."""

    code = "decryption_failed"
    exit_code = 4


# --- keys: resolution, transport, keystore -------------------------------------------------


class KeyResolutionError(ArfError):
    code = "key_resolution"

    def __init__(self, message: str, *, uri: str | None = None, **context: Any) -> None:
        super().__init__(message, uri=uri, **context)
        self.uri = uri


class UnsupportedKeyUri(KeyResolutionError):
    code = "unsupported_key_uri"


class KeyPinMismatch(KeyResolutionError):
    """The key served for a URI is not the one pinned on first use: refuse, never update silently."""

    code = "key_pin_mismatch"

    def diagnostics(self) -> str:
        return (f"{self.message}. If the owner really rotated the key, confirm the new key id out of band, "
                "then remove the old pin from the pin store.")


class TransportError(ArfError):
    """Fetching something over the network failed (no verdict on the content)."""

    code = "transport"


class FetchTimeout(TransportError):
    code = "fetch_timeout"


class FetchFailed(TransportError):
    code = "fetch_failed"

    def __init__(self, message: str, *, status: int | None = None, **context: Any) -> None:
        super().__init__(message, status=status, **context)
        self.status = status


class ResponseTooLarge(TransportError):
    code = "response_too_large"

    def __init__(self, message: str, *, limit: int) -> None:
        super().__init__(message, limit=limit)
        self.limit = limit


class RegistryError(TransportError):
    """A registry refused the request with an OCI-style error (`{"errors": [{"code", ...}]}`)."""

    code = "registry_error"

    def __init__(self, message: str, *, oci_code: str, status: int, detail: Any = None, **context: Any) -> None:
        super().__init__(message, oci_code=oci_code, status=status, detail=detail, **context)
        self.oci_code = oci_code
        self.status = status
        self.detail = detail

    def diagnostics(self) -> str:
        if self.oci_code == "UNAUTHORIZED":
            return f"{self.message}. Log in again with `arf login URL --token-stdin --root ROOT.json`."
        return self.message


class CredentialsError(ArfError):
    """The secret or key needed is missing or wrong (exit 6): no passphrase, a wrong one, an
    unknown key name. Never carries the secret itself."""

    code = "credentials"
    exit_code = 6


class BadToken(RegistryError, CredentialsError):
    """The registry refused the token (401 UNAUTHORIZED): wrong, expired or revoked. A
    credentials failure (exit 6) like a wrong passphrase, and still a `RegistryError` (with its
    `oci_code` and `status`) for callers that handle registry answers."""

    code = "bad_token"
    exit_code = 6

    def diagnostics(self) -> str:
        return (f"{self.message}. The token is wrong, expired or revoked: get a new one from the registry and "
                "log in again with `arf login URL --token-stdin --root ROOT.json`.")


class PassphraseRequired(CredentialsError):
    """No `--passphrase-file`, no `$ARFSEC_PASSPHRASE` and no terminal to ask at: fail at once
    (as `gpg --batch` and cosign do) instead of waiting on a prompt nobody sees."""

    code = "passphrase_required"


class WeakPassphrase(CredentialsError):
    code = "weak_passphrase"


class KeystoreError(CredentialsError):
    """The local keystore cannot do what was asked (the user's side, not the input's)."""

    code = "keystore"


class KeyNotFound(KeystoreError):
    code = "key_not_found"

    def diagnostics(self) -> str:
        return f"{self.message}. `arf keys list` shows the keys you have."


class KeyExists(KeystoreError):
    """A usage mistake rather than a credentials problem: choose another name (exit 2)."""

    code = "key_exists"
    exit_code = 2


class BadPassphrase(KeystoreError):
    code = "bad_passphrase"


class TrustStoreError(ArfError):
    """The trust store cannot be used as it is: a file others can write is not a trust anchor."""

    code = "trust_store"
    exit_code = 2


class PolicyDenied(ArfError):
    """The policy refused the action; `.rule` decided it and `.reason` says why (exit 5)."""

    code = "policy_denied"
    exit_code = 5

    def __init__(self, action: str, rule: str, reason: str) -> None:
        super().__init__(f"{action} denied by rule {rule!r}: {reason}", action=action, rule=rule, reason=reason)
        self.action = action
        self.rule = rule
        self.reason = reason


class ProtectedItemMalformed(MalformedError):
    """The protected bytes are not shaped as the scheme says (checked before decrypting).

    Structure (magic, segment size, exact total size, record count) is checked in the open,
    before any key is used, so it may be reported precisely; authentication failures stay
    the one vague `DecryptionError`.
    """

    code = "protected_item_malformed"


class NotLicensed(ArfError):
    """No key is held for this kid: the item stays closed (SECURITY.md 10 B13).

    Not an input fault and not a decryption failure: the requester simply has no entitlement
    for this kid. Exit 5, as for a policy refusal. `kid` is public (it is in `arf.json`).
    """

    code = "not_licensed"
    exit_code = 5

    def __init__(self, message: str, *, kid: str, item: int | None = None, uri: str | None = None) -> None:
        super().__init__(message, kid=kid, item=item, uri=uri)
        self.kid = kid
        self.item = item
        self.uri = uri

    def diagnostics(self) -> str:
        return (f"{self.message}. Load with the keys you hold (a grant file: `arf grant export`, or your "
                "X25519 key if the package wraps the content key to it), or obtain a licence for this kid.")
