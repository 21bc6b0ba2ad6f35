"""The registry's TUF-signed index, read with python-tuf's `Updater` (SECURITY.md 1.3).

Everything TUF checks, python-tuf checks: the root chain (threshold of old and new keys,
version exactly N+1, at most `max_root_rotations`), then timestamp, snapshot and targets
(signatures, versions never going down, snapshot and targets hashes and versions agreeing,
expiry against one start time), then the delegations to the hashed bins. This module adds:

1. **No trust on first use.** The only root ever bootstrapped is the one `arf login` was
   given (`--root FILE`, or `--root-sha256 HEX` matched in constant time against what the
   registry serves). Afterwards the trusted root is the newest one python-tuf persisted;
   a missing one is `NotLoggedIn`, a corrupt or unsigned one `RepositoryRefused` (10 F16).
2. **Durable persistence.** Metadata is written with arfsec's `atomic_write` (temp file,
   fsync, rename, directory fsync) instead of python-tuf's rename without fsync, so a
   crash or power cut leaves the old file or the new one (10 F14).
3. **Typed errors.** python-tuf's exceptions become `RepositoryRefused` (with `.reason`, the
   check's class name: `BadVersionNumberError`, `ExpiredMetadataError`, ...), `FetchTimeout`
   (slow retrieval), `FetchFailed` (HTTP status) or `TransportError`.
4. **The arfsec custom field** of a target (`custom.arfsec`: signers, registry key id,
   envelope name and sha256, LOD entries) is shape-checked before anything uses it.
5. **The key-release key** (`keyrelease`): the target `_registry/keyrelease.pem` whose custom
   field `arfsec.keyRelease` names the registry's X25519 key and endpoint; the PEM must hash to
   the target's signed length and sha256. Absent or malformed: `RepositoryRefused` (exit 4),
   reason `KeyReleaseNotSigned` / `CustomFieldInvalid` (docs/format-decisions.md A7).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tuf.api import exceptions
from tuf.api._payload import TargetFile  # what tuf.api.metadata re-exports
from tuf.ngclient.config import UpdaterConfig
from tuf.ngclient.updater import Updater

from arfsec._internal.atomic import atomic_write
from arfsec.client.tuf_fetcher import HttpxFetcher
from arfsec.errors import (
    FetchFailed,
    FetchTimeout,
    NotLoggedIn,
    RepositoryRefused,
    TransportError,
    UsageError,
)
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["KEYRELEASE_TARGET", "ArfTarget", "TrustedIndex", "target_path", "tuf_errors"]

_HEX64 = re.compile(r"[0-9a-f]{64}")
#: where the registry's key-release key is in its signed index (registry.tufrepo; decision A7)
KEYRELEASE_TARGET = "_registry/keyrelease.pem"


def target_path(name: str, version: str) -> str:
    """The TUF target path of a package version: `OWNER/NAME/VERSION.arf`."""
    return f"{name}/{version}.arf"


@dataclass(frozen=True)
class ArfTarget:
    """A target the signed index lists, with its checked arfsec custom field."""

    path: str
    length: int
    sha256: str
    name: str
    version: str
    signers: tuple[str, ...]
    registry_keyid: str | None
    envelope_name: str
    envelope_sha256: str
    lods: dict[str, dict[str, Any]]
    info: TargetFile


@contextmanager
def tuf_errors(what: str) -> Iterator[None]:
    """python-tuf's exceptions as arfsec errors (module docstring, point 3)."""
    try:
        yield
    except exceptions.RepositoryError as e:
        raise RepositoryRefused(f"{what}: the registry's signed index was refused ({type(e).__name__}: {e})",
                                reason=type(e).__name__) from None
    except exceptions.DownloadLengthMismatchError as e:
        raise RepositoryRefused(f"{what}: more bytes than the signed length or cap ({e})",
                                reason=type(e).__name__) from None
    except exceptions.SlowRetrievalError as e:
        raise FetchTimeout(f"{what}: too slow ({e})") from None
    except exceptions.DownloadHTTPError as e:
        raise FetchFailed(f"{what}: HTTP {e.status_code}", status=e.status_code) from None
    except exceptions.DownloadError as e:
        cause = e.__cause__ or e
        raise TransportError(f"{what}: {cause}") from None


class _DurableUpdater(Updater):
    def _persist_file(self, filename: str, data: bytes) -> None:
        # python-tuf renames without fsync; a trusted-metadata file must survive a power cut.
        with atomic_write(filename, mode=0o644) as f:
            f.write(data)


class TrustedIndex:
    """The trusted TUF state of one registry in `directory` (one `refresh` per instance)."""

    def __init__(self, directory: Path, metadata_url: str, targets_url: str, *, limits: Limits = DEFAULT_LIMITS,
                 fetcher: HttpxFetcher | None = None) -> None:
        self.directory = Path(directory)
        self.metadata_url = metadata_url
        self.targets_url = targets_url
        self.limits = limits
        self.fetcher = fetcher or HttpxFetcher(limits=limits)
        if not (self.directory / "root.json").exists():
            raise NotLoggedIn(f"no trusted TUF root in {self.directory}: run `arf login URL --root ROOT.json` "
                              "(the root is never taken from the network on first use)")
        with tuf_errors("trusted root"):
            try:
                self._updater = _DurableUpdater(str(self.directory), metadata_url, None, targets_url,
                                                fetcher=self.fetcher, config=_config(limits), bootstrap=None)
            except (OSError, ValueError) as e:
                raise RepositoryRefused(f"the trusted root in {self.directory} cannot be read ({e})",
                                        reason=type(e).__name__) from None
        self._refreshed = False

    @classmethod
    def bootstrap(cls, directory: Path, root: bytes, metadata_url: str, targets_url: str, *,
                  limits: Limits = DEFAULT_LIMITS, fetcher: HttpxFetcher | None = None) -> TrustedIndex:
        """Trust `root` for a registry and refresh once; on any failure `directory` is unchanged.

        The new state is built in a sibling temporary directory and renamed into place, so a
        failed login leaves the previous trusted metadata (if any) as it was.
        """
        directory = Path(directory)
        directory.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = Path(tempfile.mkdtemp(prefix=".tuf.", dir=directory.parent))
        try:
            with tuf_errors("initial root"):
                try:
                    updater = _DurableUpdater(str(tmp), metadata_url, None, targets_url,
                                              fetcher=fetcher or HttpxFetcher(limits=limits), config=_config(limits),
                                              bootstrap=root)
                except ValueError as e:
                    raise RepositoryRefused(f"the given root is not TUF root metadata ({e})",
                                            reason="ValueError") from None
                updater.refresh()
            old = directory.with_name(directory.name + ".old")
            if directory.exists():
                shutil.rmtree(old, ignore_errors=True)
                directory.rename(old)
            tmp.rename(directory)
            shutil.rmtree(old, ignore_errors=True)
            _fsync_dir(directory.parent)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return cls(directory, metadata_url, targets_url, limits=limits, fetcher=fetcher)

    def refresh(self) -> None:
        if not self._refreshed:
            with tuf_errors("refresh"):
                self._updater.refresh()
            self._refreshed = True

    def target(self, name: str, version: str, path: str | None = None) -> ArfTarget:
        """The signed target of `name@version` (refreshing first), or `UsageError` if unlisted.

        `path`: where the registry says a private package's target is (`_p/<role>/...`); the
        signed custom field must still name `name@version`, so a wrong path is refused."""
        self.refresh()
        path = path or target_path(name, version)
        with tuf_errors(path):
            info = self._updater.get_targetinfo(path)
        if info is None:
            # "signed index" in this message is what Session.read looks for (retry as the account)
            raise UsageError(f"{name}@{version} is not in the registry's signed index", package=f"{name}@{version}")
        return _arf_target(info, name, version)

    def keyrelease(self) -> dict[str, str]:
        """The key-release key as the signed index lists it: {keyid, publicKeyPem, endpoint}
        (module docstring, point 5). Nothing from outside the signed metadata is consulted."""
        self.refresh()
        with tuf_errors(KEYRELEASE_TARGET):
            info = self._updater.get_targetinfo(KEYRELEASE_TARGET)
        if info is None:
            raise RepositoryRefused("the registry's signed index lists no key-release key (target "
                                    f"{KEYRELEASE_TARGET}): an older registry, or one not to be trusted with keys",
                                    reason="KeyReleaseNotSigned")
        custom = info.custom
        arf = custom.get("arfsec") if isinstance(custom, dict) else None
        release = arf.get("keyRelease") if isinstance(arf, dict) else None
        fields = ("keyid", "publicKeyPem", "endpoint")
        if not isinstance(release, dict) or not all(isinstance(release.get(f), str) for f in fields):
            raise RepositoryRefused(f"target {KEYRELEASE_TARGET}: custom.arfsec.keyRelease must name "
                                    "keyid, publicKeyPem and endpoint", reason="CustomFieldInvalid")
        pem = release["publicKeyPem"].encode("utf-8")
        cap = self.limits.registry_key_release_pem
        digest = hashlib.sha256(pem[:cap]).hexdigest()
        if len(pem) > cap or len(pem) != info.length or \
                not hmac.compare_digest(digest, str(info.hashes.get("sha256", ""))):
            raise RepositoryRefused(f"target {KEYRELEASE_TARGET}: the key does not match the signed length and "
                                    "sha256", reason="CustomFieldInvalid")
        return {f: str(release[f]) for f in fields}

    def target_url(self, target: ArfTarget) -> str:
        """Where the target's bytes are (consistent snapshot: `DIR/SHA256.BASENAME`)."""
        dirname, sep, base = target.path.rpartition("/")
        return f"{self.targets_url.rstrip('/')}/{dirname}{sep}{target.sha256}.{base}"

    def trusted_root_bytes(self) -> bytes:
        return (self.directory / "root.json").read_bytes()


def _config(limits: Limits) -> UpdaterConfig:
    # python-tuf's default byte caps (SECURITY.md 1.5) are what the spec tests; keep them.
    return UpdaterConfig(max_root_rotations=limits.tuf_max_root_rotations, app_user_agent="arfsec")


def _arf_target(info: TargetFile, name: str, version: str) -> ArfTarget:
    where = f"target {info.path}: custom.arfsec"
    custom = info.custom
    arf = custom.get("arfsec") if isinstance(custom, dict) else None
    sha = info.hashes.get("sha256")
    try:
        if not isinstance(arf, dict):
            raise ValueError("missing")
        if arf.get("name") != name or arf.get("version") != version:
            raise ValueError(f"names {arf.get('name')!r}@{arf.get('version')!r}, not {name}@{version}")
        signers = arf.get("signers")
        if not isinstance(signers, list) or not signers or not all(isinstance(k, str) and _HEX64.fullmatch(k)
                                                                   for k in signers):
            raise ValueError("signers must be a non-empty list of key ids")
        reg = arf.get("registryKeyid")
        if reg is not None and not (isinstance(reg, str) and _HEX64.fullmatch(reg)):
            raise ValueError("registryKeyid must be a key id")
        env = arf.get("envelope")
        if not (isinstance(env, dict) and isinstance(env.get("name"), str) and isinstance(env.get("sha256"), str)
                and _HEX64.fullmatch(env["sha256"])):
            raise ValueError("envelope must be {name, sha256}")
        lods = arf.get("lods", {})
        if not isinstance(lods, dict) or not all(
                isinstance(v, dict) and isinstance(v.get("entries"), list)
                and all(isinstance(e, str) for e in v["entries"]) for v in lods.values()):
            raise ValueError("lods must map 'asset/lod' to {entries: [names], bytes}")
        if not isinstance(sha, str) or not _HEX64.fullmatch(sha):
            raise ValueError("the target has no sha256")
    except ValueError as e:
        raise RepositoryRefused(f"{where} is not usable ({e})", reason="CustomFieldInvalid") from None
    return ArfTarget(info.path, info.length, sha, name, version, tuple(signers), reg, env["name"], env["sha256"],
                     {str(k): dict(v) for k, v in lods.items()}, info)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
