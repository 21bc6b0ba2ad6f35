"""Pull a package from a registry: the signed index first, then bytes, then signatures.

Whole pull, in order (each step refuses with its own error, nothing is written before all pass):

1. **Version.** Given, or the newest non-yanked one the API lists (PEP 592: a yanked version
   is used only when asked for by exact version).
2. **TUF.** `TrustedIndex.target`: refresh the trusted metadata (rollback, freeze,
   mix-and-match, fast-forward, key compromise below threshold: SECURITY.md 10 F) and get
   the target's length, sha256 and arfsec custom field.
3. **Bytes.** Downloaded (the API's download, which may redirect to storage; resumed with
   Range after a dropped connection) into a temporary file beside the output, stopping at
   the target's length, then checked against its length and sha256 (10 F1). A refused
   download is deleted: nothing is cached.
4. **Signatures.** `verify_package` with a trust policy of the signers the TUF custom field
   names that are registered and not revoked (public keys fetched from the registry and
   accepted only when their key id, computed here, is the listed one; other signatures are
   not counted) and the registry's countersign key (likewise checked against
   `registryKeyid`): a registered publisher key and the registry must both have signed.
   The manifest's name and version must be the ones asked for.
5. **Self-contained** (SECURITY.md 10 F8, extraneous dependencies): arfsec resolves no
   dependencies. The only way an ARF document names bytes outside its package is a data item
   whose `uri` is a URL (`https://...`, a component on another server or in this registry);
   nothing in arfsec fetches one (`Package.read_item` reads entries only), and a pull refuses a
   package whose signed `arf.json` holds one (`RepositoryRefused`, reason
   `ExternalReference`) before it is written, whether or not the URL names a package the
   signed index lists or a role delegated for its path: the reference is never followed, and
   no package that would need it is handed over. The registry refuses to publish one already
   (strict validation: an external uri is a deviation).
6. **Rename** into place (atomic).

Partial pull (`lod=`): steps 1 and 2, then HTTP Range reads of the target file (the
consistent-snapshot URL) through `HttpRangeFile`: the end records and central directory,
the envelope and `arf.json`, verified by `VerifiedPackage` (signatures, canonical envelope, entry
set, avatar binding, trust as in step 4); the envelope's sha256 must be the TUF-signed
`envelope.sha256` (the whole-file hash cannot be checked on part of a file). Then the LOD's
entries (the document's LOD and the TUF-signed list) are read, each checked against the signed
manifest as it is read, and written by `extract_partial` as a partial package that `arf
verify` reports as partial and `Avatar.load` / `arf animate --trust` open; step 5 runs on the
verified `arf.json` before any LOD entry is fetched.
"""

from __future__ import annotations

import hmac
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, cast

from arfsec.client.registry import Progress, RegistryClient
from arfsec.client.trusted_index import ArfTarget, TrustedIndex, tuf_errors
from arfsec.errors import (
    KeyPinMismatch,
    RegistryError,
    RepositoryRefused,
    UntrustedSigner,
    UsageError,
    VerificationError,
)
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["PullResult", "latest_version", "pull_package", "signer_policy"]


@dataclass
class PullResult:
    name: str
    version: str
    path: Path
    sha256: str | None
    size: int
    partial: bool
    entries: list[str] = field(default_factory=list)
    signers: list[str] = field(default_factory=list)
    bytes_transferred: int = 0
    requests: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "version": self.version, "path": str(self.path), "sha256": self.sha256,
                "size": self.size, "partial": self.partial, "entries": self.entries, "signers": self.signers,
                "bytesTransferred": self.bytes_transferred}


def latest_version(package: dict[str, Any]) -> str:
    """The newest non-yanked version of an API package object (by publication time)."""
    versions = [v for v in package.get("versions", []) if isinstance(v, dict) and not v.get("yanked")]
    if not versions:
        raise UsageError(f"{package.get('name', 'the package')} has no version that is not yanked: ask for one "
                         "by exact version (NAME@VERSION)")
    best = max(versions, key=lambda v: (str(v.get("publishedAt", "")), str(v.get("version", ""))))
    return str(best["version"])


def signer_policy(api: RegistryClient, target: ArfTarget) -> Any:
    """The trust policy of step 4: the listed signers' keys and the registry's, ids checked."""
    from arfsec.security.keys import load_public_key
    from arfsec.security.trust import TrustPolicy

    keys = []
    for keyid in target.signers:
        if keyid == target.registry_keyid:
            continue
        try:
            obj = api.key(keyid)
        except RegistryError as e:
            if e.status == 404:  # a signature by a key no account registered: never trusted
                continue
            raise
        key = load_public_key(str(obj.get("publicKeyPem", "")).encode()[: 1 << 16])
        if not hmac.compare_digest(key.keyid, keyid):
            raise KeyPinMismatch(f"the registry served key {key.keyid} for signer {keyid}", keyid=keyid)
        if obj.get("revoked") is True:
            continue
        keys.append(key)
    if not keys:
        raise UntrustedSigner("no signer the signed index lists is a registered, unrevoked key")
    threshold = 1
    if target.registry_keyid is not None:
        info = api.registry_info().get("countersignKey", {})
        key = load_public_key(str(info.get("publicKeyPem", "")).encode()[: 1 << 16])
        if not hmac.compare_digest(key.keyid, target.registry_keyid):
            raise KeyPinMismatch(f"the registry's countersign key is {key.keyid}, the signed index says "
                                 f"{target.registry_keyid}", keyid=target.registry_keyid)
        if key.keyid not in {k.keyid for k in keys}:
            keys.append(key)
            threshold = 2
    return TrustPolicy(keys, threshold)


def _check_trust(result_signers: list[str], target: ArfTarget) -> None:
    if target.registry_keyid is not None and target.registry_keyid not in result_signers:
        raise UntrustedSigner("the registry's countersignature is missing or does not verify",
                              keyid=target.registry_keyid)
    if not any(k in result_signers for k in target.signers if k != target.registry_keyid):
        raise UntrustedSigner("no publisher key the signed index lists signed the package")


def pull_package(api: RegistryClient, index: TrustedIndex, name: str, version: str | None, out: Path | None, *,
                 lod: str | None = None, asset: str | None = None, limits: Limits = DEFAULT_LIMITS,
                 progress: Progress | None = None) -> PullResult:
    """Steps of the module docstring; returns where the verified package was written."""
    if asset is not None and lod is None:
        raise UsageError("--asset selects the asset of a partial pull; give --lod too")
    if version is None:
        version = latest_version(api.package(name))
    target = _signed_target(api, index, name, version)
    short = name.split("/", 1)[1]
    dest = Path(out) if out is not None else Path(f"{short}-{version}{'-' + lod if lod else ''}.arf")
    if dest.is_dir():
        dest = dest / f"{short}-{version}.arf"
    if not dest.absolute().parent.is_dir():
        raise UsageError(f"cannot write {dest}: its directory does not exist")
    if lod is not None:
        return _pull_partial(api, index, target, dest, lod, asset, limits)
    return _pull_whole(api, target, dest, limits, progress)


def _signed_target(api: RegistryClient, index: TrustedIndex, name: str, version: str) -> ArfTarget:
    """The public target path first; a private package's target is in its own delegated role,
    at the path its version object names (only an account that can see it gets either)."""
    try:
        return index.target(name, version)
    except UsageError:
        if not api.has_token:
            raise
    path = str(api.version(name, version).get("targetPath", ""))
    if not path.startswith("_p/p-") or ".." in path or len(path) > 300:
        raise UsageError(f"{name}@{version} is not in the registry's signed index", package=f"{name}@{version}")
    return index.target(name, version, path)


def _pull_whole(api: RegistryClient, target: ArfTarget, dest: Path, limits: Limits,
                progress: Progress | None) -> PullResult:
    from arfsec.security.verify import check_package

    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.part")
    try:
        with tmp.open("wb") as f:
            received = api.download(target.name, target.version, f, max_bytes=target.length, progress=progress)
            f.flush()
            os.fsync(f.fileno())
        with tuf_errors(target.path), tmp.open("rb") as f:
            target.info.verify_length_and_hashes(f)
        policy = signer_policy(api, target)
        result = check_package(tmp, policy=policy, limits=limits)
        result.raise_for_status()
        _check_trust(result.trusted_signers, target)
        _check_names(result.manifest, target)
        from arfsec.package import Package

        with Package.open(tmp, limits=limits) as pkg:
            _check_self_contained(pkg.document, target)
        tmp.replace(dest)
    finally:
        tmp.unlink(missing_ok=True)
    return PullResult(target.name, target.version, dest, target.sha256, target.length, False,
                      signers=result.trusted_signers, bytes_transferred=received, requests=1)


def _check_names(manifest: Any, target: ArfTarget) -> None:
    if manifest is None or manifest.name != target.name or manifest.version != target.version:
        got = f"{getattr(manifest, 'name', None)}@{getattr(manifest, 'version', None)}"
        raise VerificationError(f"the package is signed as {got}, not {target.name}@{target.version}")


def _check_self_contained(document: Any, target: ArfTarget) -> None:
    """Step 5 of the module docstring: a data item naming bytes outside the package is refused."""
    for i, item in enumerate(document.data):
        uri = str(item.uri)
        scheme, sep, _rest = uri.partition(":")
        if sep and scheme.isascii() and scheme.isalpha() and (uri[len(scheme):].startswith("://")):
            raise RepositoryRefused(
                f"{target.name}@{target.version} references {uri[:120]!r} outside the package ($.data[{i}].uri); "
                "arfsec resolves no dependencies and never fetches such a reference", reason="ExternalReference",
                field=f"$.data[{i}].uri", uri=uri[:200])


def _lod_entries(target: ArfTarget, lod: str, asset: str | None) -> tuple[str, list[str]]:
    keys = list(target.lods)
    if asset is not None:
        chosen = [k for k in keys if k == f"{asset}/{lod}"]
    else:
        chosen = [k for k in keys if k.endswith(f"/{lod}")]
    if len(chosen) != 1:
        listed = ", ".join(sorted(keys)) or "none"
        what = "several assets have" if len(chosen) > 1 else "no asset has"
        raise UsageError(f"{what} a LOD {lod!r} in {target.name}@{target.version} (asset/LOD: {listed})"
                         + ("; choose one with --asset" if len(chosen) > 1 else ""), field="lod")
    return chosen[0], [str(e) for e in target.lods[chosen[0]]["entries"]]


def _pull_partial(api: RegistryClient, index: TrustedIndex, target: ArfTarget, dest: Path, lod: str,
                  asset: str | None, limits: Limits) -> PullResult:

    asset_lod, lod_names = _lod_entries(target, lod, asset)
    policy = signer_policy(api, target)
    url = index.target_url(target)
    client = None
    headers = api.credential_headers(url) if target.path.startswith("_p/") else {}
    if headers:  # a private target: served to the account only, on the registry's own origin
        import httpx

        client = httpx.Client(timeout=limits.tuf_fetch_timeout, follow_redirects=False, trust_env=False,
                              headers=headers)
    try:
        return _read_partial(api, target, dest, lod, asset, limits, policy, asset_lod, lod_names, url, client)
    finally:
        if client is not None:
            client.close()


def _read_partial(api: RegistryClient, target: ArfTarget, dest: Path, lod: str, asset: str | None, limits: Limits,
                  policy: Any, asset_lod: str, lod_names: list[str], url: str, client: Any) -> PullResult:
    from arfsec.client.range_file import HttpRangeFile
    from arfsec.security.partial import extract_partial
    from arfsec.security.verified import VerifiedPackage

    with HttpRangeFile(url, timeout=limits.tuf_fetch_timeout, client=client) as remote:
        if remote.size != target.length:
            raise RepositoryRefused(f"{url} is {remote.size} bytes; the signed index says {target.length}",
                                    reason="LengthOrHashMismatchError")
        # Reads the end records, the central directory, the envelope and arf.json, and verifies
        # them (signatures, canonical envelope, entry set, avatar binding, trust); every entry
        # read later is checked against the signed manifest as it is read.
        vp = VerifiedPackage.open(cast(BinaryIO, remote), policy=policy, limits=limits, require_trusted=False)
        try:
            # The TUF-signed anchor first: another envelope is another package, whoever signed it.
            if not hmac.compare_digest(vp.envelope_sha256, target.envelope_sha256):
                raise RepositoryRefused("the package's signature envelope is not the one the signed index lists",
                                        reason="EnvelopeHashMismatch", entry=target.envelope_name)
            if not vp.trusted:
                have = len(vp.trust.trusted_signers)
                raise UntrustedSigner(f"{have} of the required {policy.threshold} signatures are by the signers "
                                      "the index lists", trusted=have, threshold=policy.threshold)
            _check_trust(list(vp.trust.trusted_signers), target)
            _check_names(vp.manifest, target)
            _check_self_contained(vp.document, target)
            # The document's LOD (what Avatar.load reads) and the TUF-signed list, both signed.
            result = extract_partial(vp, dest, policy=policy, lod=lod, asset=asset_lod[: -len(lod) - 1],
                                     names=lod_names, limits=limits)
        finally:
            vp.close()
        transferred, requests = remote.bytes_fetched, remote.requests
    return PullResult(target.name, target.version, dest, None, result.bytes_written, True,
                      entries=sorted(n for n in result.entries if n != target.envelope_name),
                      signers=list(result.trusted_signers), bytes_transferred=transferred, requests=requests)
