"""SECURITY.md 10 F1-F16: client update attacks, against a repository built with python-tuf's
metadata API and served over real HTTP on 127.0.0.1 (tests/client/registry_sim.py).

Every refusal asserts the typed arfsec error, python-tuf's check behind it, and that the
client's trusted metadata did not move (every file under the TUF directory, byte for byte).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import itertools
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from securesystemslib.signer import CryptoSigner
from tuf.api.metadata import MetaFile

from arfsec.client.pull import pull_package
from arfsec.client.registry import RegistryClient, parse_package_ref
from arfsec.client.trusted_index import TrustedIndex
from arfsec.errors import FetchTimeout, NotLoggedIn, RepositoryRefused, ResponseTooLarge, UsageError
from arfsec.limits import DEFAULT_LIMITS, Limits
from tests.client.registry_sim import Published, Repo, Server, snapshot_dir


class Env:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.repo = Repo()
        self.pub = Published(tmp, self.repo)
        self.server = Server(self.repo)
        self.tuf = tmp / "client" / "tuf"
        self.meta_url = f"{self.server.url}/tuf/metadata/"
        self.targets_url = f"{self.server.url}/tuf/targets/"
        ix = TrustedIndex.bootstrap(self.tuf, self.repo.root_bytes(), self.meta_url, self.targets_url)
        ix.target(self.pub.name, self.pub.version)  # the bins are trusted too from here on
        ix.fetcher.close()

    def index(self, limits: Limits = DEFAULT_LIMITS) -> TrustedIndex:
        return TrustedIndex(self.tuf, self.meta_url, self.targets_url, limits=limits)

    def refresh(self, limits: Limits = DEFAULT_LIMITS) -> None:
        ix = self.index(limits)
        try:
            ix.refresh()
        finally:
            ix.fetcher.close()

    def assert_refused(self, reason: str | None, *, limits: Limits = DEFAULT_LIMITS,
                error: type[Exception] = RepositoryRefused, earlier: tuple[str, ...] = ()) -> Exception:
        """Refresh must fail with `error` (and python-tuf's `reason`); nothing trusted moves.

        `earlier` names roles the workflow verified and stored *before* the refused one
        (TUF's order is root, timestamp, snapshot, targets): a genuine new timestamp is kept
        when the snapshot it names is refused. Every other file is compared byte for byte.
        """
        before = snapshot_dir(self.tuf)
        with pytest.raises(error) as info:
            self.refresh(limits)
        if reason is not None:
            assert getattr(info.value, "reason", None) == reason, info.value
        after = snapshot_dir(self.tuf)

        def kept(files: dict[str, bytes]) -> dict[str, bytes]:
            return {k: v for k, v in files.items()
                    if not any(k == f"{r}.json" or (r == "root" and k.startswith("root_history/")) for r in earlier)}

        assert kept(after) == kept(before)
        return info.value

    def local_version(self, role: str) -> int:
        import json

        return int(json.loads((self.tuf / f"{role}.json").read_bytes())["signed"]["version"])


@pytest.fixture
def env(tmp_path: Path):
    e = Env(tmp_path)
    yield e
    e.server.close()


def _past() -> dt.datetime:
    return (dt.datetime.now(dt.UTC) - dt.timedelta(days=1)).replace(microsecond=0)


def _rotate_root(repo: Repo, role: str, new: list[CryptoSigner], threshold: int = 1, *,
                 sign_old: bool = True, sign_new: bool = True) -> None:
    """Root N+1 with `new` keys for `role`, signed by the old and/or the new root keys."""
    root = repo.root.signed
    old = list(repo.signers[role])
    for s in old:
        root.revoke_key(s.public_key.keyid, role)
    for s in new:
        root.add_key(s.public_key, role)
    root.roles[role].threshold = threshold
    root.version += 1
    by_old, by_new = (old if sign_old else []), (new if sign_new else [])
    signers = by_old + by_new if role == "root" else repo.signers["root"]
    repo.root.signatures.clear()
    for s in signers:
        repo.root.sign(s, append=True)
    repo.files[f"/tuf/metadata/{root.version}.root.json"] = repo.root.to_bytes()
    repo.signers[role] = new


# --- F1: arbitrary or longer target bytes -----------------------------------------------------


def _pull(env: Env, out: Path, **kw):  # type: ignore[no-untyped-def]
    ix = env.index()
    try:
        with RegistryClient(env.server.url) as api:
            return pull_package(api, ix, env.pub.name, env.pub.version, out, **kw)
    finally:
        ix.fetcher.close()


def test_f1_target_bytes_not_matching_the_hash_are_refused_and_not_kept(env: Env) -> None:
    path = f"/api/v1/packages/{env.pub.name}/{env.pub.version}/download"
    bad = bytearray(env.pub.data)
    bad[len(bad) // 2] ^= 1
    env.repo.files[path] = bytes(bad)
    out = env.tmp / "out"
    out.mkdir()
    before = snapshot_dir(env.tuf)
    with pytest.raises(RepositoryRefused) as info:
        _pull(env, out / "a.arf")
    assert info.value.reason == "LengthOrHashMismatchError"
    assert list(out.iterdir()) == []  # neither the file nor a .part remains
    assert snapshot_dir(env.tuf) == before


def test_f1_target_longer_than_listed_stops_at_the_length(env: Env) -> None:
    path = f"/api/v1/packages/{env.pub.name}/{env.pub.version}/download"
    env.repo.files[path] = env.pub.data + b"\0" * 100_000
    out = env.tmp / "out"
    out.mkdir()
    with pytest.raises(ResponseTooLarge) as info:
        _pull(env, out / "a.arf")
    assert info.value.limit == len(env.pub.data)
    assert list(out.iterdir()) == []


def _other(env: Env, sub: str) -> Published:
    """The same avatar signed by other keys (an attacker's package under alice's name)."""
    return Published(env.tmp, Repo(), name=env.pub.name, version=env.pub.version, variant=sub)


def test_f1_partial_pull_refuses_an_envelope_the_index_does_not_list(env: Env) -> None:
    other = _other(env, "o")
    assert len(other.data) == len(env.pub.data)  # same entries, same-sized signatures
    url = next(k for k in env.repo.files if k.startswith("/tuf/targets/"))
    env.repo.files[url] = other.data
    before = snapshot_dir(env.tuf)
    with pytest.raises(RepositoryRefused) as info:
        _pull(env, env.tmp / "p.arf", lod="low_quality")
    assert info.value.reason == "EnvelopeHashMismatch"
    assert not (env.tmp / "p.arf").exists()
    assert snapshot_dir(env.tuf) == before


# --- F2, F3: rollback -----------------------------------------------------------------------------


def test_f2_timestamp_rollback(env: Env) -> None:
    old = env.repo.files["/tuf/metadata/timestamp.json"]
    env.repo.publish()
    env.refresh()
    env.repo.files["/tuf/metadata/timestamp.json"] = old
    env.assert_refused("BadVersionNumberError")


def test_f2_snapshot_rollback(env: Env) -> None:
    env.repo.publish()
    env.refresh()
    ts = env.repo.timestamp.signed
    ts.snapshot_meta = MetaFile(ts.snapshot_meta.version - 1)
    ts.version += 1
    env.repo.files["/tuf/metadata/timestamp.json"] = env.repo.sign(env.repo.timestamp, "timestamp")
    env.assert_refused("BadVersionNumberError")


def test_f2_targets_rollback(env: Env) -> None:
    env.repo.publish()
    env.refresh()
    env.repo.targets.signed.version -= 2  # the next publish serves an older targets version
    env.repo.publish()
    env.assert_refused("BadVersionNumberError", earlier=("timestamp",))


@pytest.mark.slow
def test_f3_rollback_is_refused_even_when_the_local_timestamp_has_expired(env: Env) -> None:
    old = env.repo.files["/tuf/metadata/timestamp.json"]
    env.repo.timestamp.signed.expires = (dt.datetime.now(dt.UTC) + dt.timedelta(seconds=2)).replace(microsecond=0)
    env.repo.publish()
    env.refresh()
    time.sleep(2.2)  # the trusted timestamp is now expired
    env.repo.files["/tuf/metadata/timestamp.json"] = old  # older version, still valid for a day
    env.assert_refused("BadVersionNumberError")


# --- F4: freeze -----------------------------------------------------------------------------------


@pytest.mark.parametrize("role", ["timestamp", "snapshot", "targets"])
def test_f4_expired_metadata_is_refused(env: Env, role: str) -> None:
    getattr(env.repo, role).signed.expires = _past()
    env.repo.publish()
    earlier = {"timestamp": (), "snapshot": ("timestamp",), "targets": ("timestamp", "snapshot")}[role]
    env.assert_refused("ExpiredMetadataError", earlier=earlier)


def test_f4_expired_final_root_is_refused(env: Env) -> None:
    env.repo.root.signed.expires = _past()
    env.repo.root.signed.version += 1
    env.repo.publish_root()
    # Root 2 is correctly signed, so python-tuf stores it; the expiry of the *final* root then
    # stops the update before timestamp, snapshot or targets are looked at.
    env.assert_refused("ExpiredMetadataError", earlier=("root",))


def test_f4_expired_intermediate_root_is_fine(env: Env) -> None:
    env.repo.root.signed.expires = _past()
    env.repo.root.signed.version += 1
    env.repo.publish_root()
    env.repo.root.signed.expires = (dt.datetime.now(dt.UTC) + dt.timedelta(days=30)).replace(microsecond=0)
    env.repo.root.signed.version += 1
    env.repo.publish_root()
    env.refresh()
    assert env.local_version("root") == 3


# --- F5, F6: endless data, slow retrieval ---------------------------------------------------------


def test_f5_metadata_over_its_cap_is_cut_off(env: Env) -> None:
    def endless(h):  # type: ignore[no-untyped-def]
        h.send_response(200)
        h.send_header("Transfer-Encoding", "chunked")
        h.end_headers()
        block = b" " * 4096
        try:
            for _ in range(64):  # 256 KiB of "timestamp" against a 16 KiB cap
                h.wfile.write(b"%x\r\n%s\r\n" % (len(block), block))
            h.wfile.write(b"0\r\n\r\n")
        except (BrokenPipeError, ConnectionResetError):
            pass

    env.repo.hooks["/tuf/metadata/timestamp.json"] = endless
    env.assert_refused("DownloadLengthMismatchError")


def test_f5_a_declared_length_over_the_cap_is_refused_before_the_body(env: Env) -> None:
    def big(h):  # type: ignore[no-untyped-def]
        h.send_response(200)
        h.send_header("Content-Length", str(10 << 20))
        h.end_headers()
        h.wfile.write(b"{")

    env.repo.hooks["/tuf/metadata/timestamp.json"] = big
    env.assert_refused("DownloadLengthMismatchError")
    assert env.index().fetcher.bytes_received == 0


def test_f6_a_dripping_server_times_out_within_the_deadline(env: Env) -> None:
    data = env.repo.files["/tuf/metadata/timestamp.json"]

    def drip(h):  # type: ignore[no-untyped-def]
        h.send_response(200)
        h.send_header("Content-Length", str(len(data)))
        h.end_headers()
        try:
            for b in data:
                h.wfile.write(bytes([b]))
                h.wfile.flush()
                time.sleep(0.2)
        except (BrokenPipeError, ConnectionResetError):
            pass

    env.repo.hooks["/tuf/metadata/timestamp.json"] = drip
    limits = DEFAULT_LIMITS.with_(tuf_fetch_timeout=5.0, tuf_fetch_deadline=1.0)
    start = time.monotonic()
    env.assert_refused(None, limits=limits, error=FetchTimeout)
    assert time.monotonic() - start < 10  # bounded by the deadline, not by the file's length


# --- F7: mix-and-match ----------------------------------------------------------------------------


def test_f7_snapshot_not_matching_the_timestamp_hash(env: Env) -> None:
    env.repo.publish()
    v = env.repo.snapshot.signed.version
    env.repo.snapshot.signed.expires += dt.timedelta(seconds=1)  # same version, other bytes
    env.repo.files[f"/tuf/metadata/{v}.snapshot.json"] = env.repo.sign(env.repo.snapshot, "snapshot")
    env.assert_refused("LengthOrHashMismatchError", earlier=("timestamp",))


def test_f7_targets_version_not_the_one_snapshot_lists(env: Env) -> None:
    v = env.repo.targets.signed.version
    env.repo.targets.signed.version = v + 5
    data = env.repo.sign(env.repo.targets, "targets")
    env.repo.targets.signed.version = v
    env.repo.publish()  # snapshot lists targets v+1 ...
    env.repo.files[f"/tuf/metadata/{v + 1}.targets.json"] = data  # ... the file says v+5
    env.assert_refused("BadVersionNumberError", earlier=("timestamp", "snapshot"))


def test_f7_a_bin_vanishing_from_the_snapshot(env: Env) -> None:
    env.refresh()
    env.repo.publish()
    snap = env.repo.snapshot.signed
    del snap.meta["bins-0.json"]
    snap.version += 1
    data = env.repo.sign(env.repo.snapshot, "snapshot")
    env.repo.files[f"/tuf/metadata/{snap.version}.snapshot.json"] = data
    import hashlib

    env.repo.timestamp.signed.snapshot_meta = MetaFile(snap.version, len(data),
                                                       {"sha256": hashlib.sha256(data).hexdigest()})
    env.repo.timestamp.signed.version += 1
    env.repo.files["/tuf/metadata/timestamp.json"] = env.repo.sign(env.repo.timestamp, "timestamp")
    env.assert_refused("RepositoryError", earlier=("timestamp",))


# --- F8, F12: targets only where the delegation allows them ---------------------------------------


def _misplace(env: Env, path: str) -> None:
    """List `path` in a bin that is not the one its hash delegates to."""
    right = env.repo.succinct.get_role_for_target(path)
    wrong = next(n for n in env.repo.bins if n != right)
    from tuf.api.metadata import TargetFile

    env.repo.bins[wrong].signed.targets[path] = TargetFile.from_data(path, b"evil", ["sha256"])
    env.repo._changed.add(wrong)
    env.repo.publish()


def test_f8_a_package_not_in_the_signed_index_is_not_found(env: Env) -> None:
    ix = env.index()
    with pytest.raises(UsageError, match="not in the registry's signed index"):
        ix.target("alice/component", "1.0.0")


# F8 with a reference inside the avatar: the only way an ARF document names bytes outside its
# package is a data item whose uri is a URL. arfsec resolves no dependencies: the pull refuses such
# a package before writing it, and nothing ever requests what it names (arfsec/client/pull.py, 5).

COMPONENT = "alice/component"


def _with_reference(env: Env, name: str, uri: str) -> str:
    """Publish `name`@1.0.0: the sample avatar whose signed arf.json also names `uri` as a data
    item, signed by alice and countersigned, listed in the right bin. Returns the uri."""
    import json

    from arfsec.container import ZipReader
    from arfsec.security.dsse import ENVELOPE_PATH
    from arfsec.security.sign import sign_package
    from tests.client.registry_sim import arf_custom
    from tests.security.helpers import write_entries

    with ZipReader(env.pub.path) as r:
        entries = {n: r.read(n) for n in r.names() if n != ENVELOPE_PATH}
    doc = json.loads(entries["arf.json"])
    doc["data"].append({"id": max(d["id"] for d in doc["data"]) + 1, "name": "component body",
                        "type": "model/gltf-binary", "uri": uri})
    entries["arf.json"] = json.dumps(doc).encode()
    path = write_entries(env.tmp / "with-reference.arf", entries)
    sign_package(path, env.pub.alice, name=name, version="1.0.0")
    sign_package(path, env.pub.registry)
    env.repo.add_package(name, "1.0.0", path.read_bytes(),
                         arf_custom(path, name, "1.0.0", [env.pub.alice.keyid], env.pub.registry.keyid))
    env.repo.publish()
    return uri


def _pull_named(env: Env, name: str, out: Path, **kw):  # type: ignore[no-untyped-def]
    ix = env.index()
    try:
        with RegistryClient(env.server.url) as api:
            return pull_package(api, ix, name, "1.0.0", out, **kw)
    finally:
        ix.fetcher.close()


def _assert_reference_refused(env: Env, name: str, component_path: str, **kw: object) -> None:
    out = env.tmp / "out"
    out.mkdir(exist_ok=True)
    _pull_named(env, env.pub.name, out / "warm.arf")  # the client is up to date before the attack
    before = snapshot_dir(env.tuf)
    env.repo.requests.clear()
    with pytest.raises(RepositoryRefused) as info:
        _pull_named(env, name, out / "a.arf", **kw)
    assert info.value.reason == "ExternalReference"
    assert info.value.context["field"].startswith("$.data[")
    asked = [p for p, _ in env.repo.requests]
    assert not any(COMPONENT in p or component_path in p for p in asked), asked  # never followed
    assert sorted(p.name for p in out.iterdir()) == ["warm.arf"]  # nothing written, no .part
    assert snapshot_dir(env.tuf) == before


@pytest.mark.parametrize("kw", [{}, {"lod": "low_quality"}], ids=["whole", "partial"])
def test_f8_an_avatar_referencing_a_component_not_in_targets_is_refused(env: Env, kw: dict[str, str]) -> None:
    path = f"{COMPONENT}/1.0.0.arf"
    ix = env.index()
    with pytest.raises(UsageError, match="not in the registry's signed index"):
        ix.target(COMPONENT, "1.0.0")  # the component really is not in targets
    ix.fetcher.close()
    _with_reference(env, "alice/with-dependency", f"{env.server.url}/tuf/targets/{path}")
    _assert_reference_refused(env, "alice/with-dependency", path, **kw)


def test_f8_an_avatar_referencing_a_component_in_an_undelegated_bin_is_refused(env: Env) -> None:
    path = f"{COMPONENT}/1.0.0.arf"
    _misplace(env, path)  # listed, but by a bin the delegation does not give this path
    _with_reference(env, "alice/with-dependency",
                    f"{env.server.url}/api/v1/packages/{COMPONENT}/1.0.0/download")
    _assert_reference_refused(env, "alice/with-dependency", path)


def test_f8_a_reference_is_never_followed_when_the_package_is_read(env: Env) -> None:
    """Opened directly (not pulled), such a package reads entries only: the URL is an entry name
    it does not hold, and no request leaves the machine."""
    from arfsec import Avatar, Package
    from arfsec.errors import EntryNotFound

    uri = _with_reference(env, "alice/with-dependency", f"{env.server.url}/api/v1/packages/{COMPONENT}/1.0.0/download")
    env.repo.requests.clear()
    path = env.tmp / "with-reference.arf"
    with Package.open(path) as pkg:
        item = next(d for d in pkg.document.data if d.uri == uri)
        with pytest.raises(EntryNotFound):
            pkg.read_item(item)
    Avatar.load(path)  # the avatar itself loads: it never needed the reference
    assert env.repo.requests == []


def test_f12_a_target_listed_by_a_bin_not_delegated_for_its_path_is_not_found(env: Env) -> None:
    _misplace(env, "bob/avatar/1.0.0.arf")
    ix = env.index()
    with pytest.raises(UsageError, match="not in the registry's signed index"):
        ix.target("bob/avatar", "1.0.0")


# --- F9: fast-forward and recovery ------------------------------------------------------------------


def test_f9_fast_forward_timestamp_then_recovery_by_key_rotation(env: Env) -> None:
    env.repo.timestamp.signed.version = 99_998
    env.repo.publish()  # a thief of the timestamp key serves version 99999
    env.refresh()
    assert env.local_version("timestamp") == 99_999
    env.repo.timestamp.signed.version = 1
    env.repo.publish()  # honest version 2: looks like a rollback to the client
    env.assert_refused("BadVersionNumberError")
    _rotate_root(env.repo, "timestamp", [CryptoSigner.generate_ed25519()])
    env.repo.timestamp.signed.version = 0
    env.repo.publish()
    env.refresh()
    assert env.local_version("timestamp") == 1


# --- F10, F11: root keys and the root chain -------------------------------------------------------


def test_f10_one_of_three_root_keys_cannot_sign_a_new_root(env: Env) -> None:
    three = [CryptoSigner.generate_ed25519() for _ in range(3)]
    _rotate_root(env.repo, "root", three, threshold=2)
    env.refresh()
    assert env.local_version("root") == 2
    env.repo.root.signed.version += 1
    env.repo.root.signed.roles["targets"].threshold = 1
    env.repo.root.signatures.clear()
    env.repo.root.sign(three[0])
    env.repo.files["/tuf/metadata/3.root.json"] = env.repo.root.to_bytes()
    env.assert_refused("UnsignedMetadataError")


@pytest.mark.parametrize(("keys", "threshold", "sign_old", "sign_new", "ok"), [
    (1, 1, True, True, True),     # 1-of-1 rotation
    (1, 1, False, True, False),   # not signed by the old key
    (1, 1, True, False, False),   # not signed by the new key
    (3, 2, True, True, True),     # up to 2-of-3, all new keys sign
])
def test_f11_root_rotations(env: Env, keys: int, threshold: int, sign_old: bool, sign_new: bool, ok: bool) -> None:
    new = [CryptoSigner.generate_ed25519() for _ in range(keys)]
    _rotate_root(env.repo, "root", new, threshold, sign_old=sign_old, sign_new=sign_new)
    if ok:
        env.refresh()
        assert env.local_version("root") == 2
    else:
        env.assert_refused("UnsignedMetadataError")


# python-tuf's root rotation table (tests/test_updater_key_rotations.py, `root_rotation_cases`):
# each row is the root chain a repository publishes, version 1 first, as (key indices of the root
# role, threshold, key indices that sign). A fresh client trusts version 1 and refreshes once;
# the last version is accepted, or refused (UnsignedMetadataError) leaving the one before it.
_ROTATIONS: dict[str, tuple[list[tuple[list[int], int, list[int]]], bool]] = {
    "1-of-1 key rotation": ([([1], 1, [1]), ([2], 1, [2, 1]), ([2], 1, [2])], True),
    "1-of-1 key rotation, unused signatures": ([([1], 1, [3, 1, 4]), ([2], 1, [3, 2, 1, 4]), ([2], 1, [3, 2, 4])],
                                               True),
    "1-of-1 key rotation fails: not signed with the old key": ([([1], 1, [1]), ([2], 1, [2, 3, 4])], False),
    "1-of-1 key rotation fails: not signed with the new key": ([([1], 1, [1]), ([2], 1, [1, 3, 4])], False),
    "3-of-5, signed with different key combinations": ([([0, 1, 2, 3, 4], 3, [0, 2, 4]),
                                                        ([0, 1, 2, 3, 4], 3, [0, 4, 1]),
                                                        ([0, 1, 2, 3, 4], 3, [0, 1, 3]),
                                                        ([0, 1, 2, 3, 4], 3, [0, 1, 3])], True),
    "3-of-5, one key rotated": ([([0, 1, 2, 3, 4], 3, [0, 2, 4]), ([0, 1, 3, 4, 5], 3, [0, 4, 1])], True),
    "3-of-5, one key rotated fails: not signed with 3 new keys": ([([0, 1, 2, 3, 4], 3, [0, 2, 4]),
                                                                   ([0, 1, 3, 4, 5], 3, [0, 2, 4])], False),
    "3-of-5, one key rotated fails: not signed with 3 old keys": ([([0, 1, 2, 3, 4], 3, [0, 2, 4]),
                                                                   ([0, 1, 3, 4, 5], 3, [0, 4, 5])], False),
    "3-of-5, one key rotated, with an intermediate step": ([([0, 1, 2, 3, 4], 3, [0, 2, 4]),
                                                            ([0, 1, 3, 4, 5], 3, [0, 2, 4, 5]),
                                                            ([0, 1, 3, 4, 5], 3, [0, 4, 5])], True),
    "3-of-5, all keys rotated, with an intermediate step": ([([0, 1, 2, 3, 4], 3, [0, 2, 4]),
                                                             ([5, 6, 7, 8, 9], 3, [0, 2, 4, 5, 6, 7]),
                                                             ([5, 6, 7, 8, 9], 3, [5, 6, 7])], True),
    "3-of-5, all keys rotated fails: not signed by the old keys": ([([0, 1, 2, 3, 4], 3, [0, 2, 4]),
                                                                    ([5, 6, 7, 8, 9], 3, [5, 6, 7])], False),
    "1-of-3 threshold raised to 2-of-3": ([([1, 2, 3], 1, [1]), ([1, 2, 3], 2, [1, 2])], True),
    "1-of-3 threshold raised to 2-of-3 fails: new threshold not reached": ([([1, 2, 3], 1, [1]),
                                                                            ([1, 2, 3], 2, [2])], False),
    "2-of-3 threshold lowered to 1-of-3": ([([1, 2, 3], 2, [1, 2]), ([1, 2, 3], 1, [1, 2]), ([1, 2, 3], 1, [1])],
                                           True),
    "2-of-3 threshold lowered to 1-of-3 fails: old threshold not reached": ([([1, 2, 3], 2, [1, 2]),
                                                                             ([1, 2, 3], 1, [1])], False),
    "1-of-2 threshold raised to 2-of-2": ([([1], 1, [1]), ([1, 2], 2, [1, 2])], True),
}
_POOL = [CryptoSigner.generate_ed25519() for _ in range(10)]


def _root_version(repo: Repo, version: int, keys: list[int], threshold: int, sigs: list[int]) -> None:
    """Root `version` with the root role held by `keys` at `threshold`, signed by `sigs`."""
    root = repo.root.signed
    for keyid in list(root.roles["root"].keyids):
        root.revoke_key(keyid, "root")
    for k in keys:
        root.add_key(_POOL[k].public_key, "root")
    root.roles["root"].threshold = threshold
    root.version = version
    repo.root.signatures.clear()
    for k in sigs:
        repo.root.sign(_POOL[k], append=True)
    repo.files[f"/tuf/metadata/{version}.root.json"] = repo.root.to_bytes()
    repo.signers["root"] = [_POOL[k] for k in keys]


@pytest.mark.parametrize("case", list(_ROTATIONS))
def test_f11_root_rotation_table(env: Env, case: str) -> None:
    chain, accepted = _ROTATIONS[case]
    for stale in [k for k in env.repo.files if k.endswith(".root.json")]:
        del env.repo.files[stale]
    _root_version(env.repo, 1, *chain[0])
    _fresh_client(env)  # trusts the table's version 1
    for version, row in enumerate(chain[1:], start=2):
        _root_version(env.repo, version, *row)
    if accepted:
        env.refresh()
        assert env.local_version("root") == len(chain)
    else:
        env.assert_refused("UnsignedMetadataError")
        assert env.local_version("root") == len(chain) - 1


def test_f11_threshold_up_with_too_few_new_signatures(env: Env) -> None:
    new = [CryptoSigner.generate_ed25519() for _ in range(3)]
    _rotate_root(env.repo, "root", new, 2, sign_new=False)
    env.repo.root.sign(new[0], append=True)  # 1 of the 2 the new root asks for
    env.repo.files["/tuf/metadata/2.root.json"] = env.repo.root.to_bytes()
    env.assert_refused("UnsignedMetadataError")


def test_f11_same_version_root_is_refused(env: Env) -> None:
    env.repo.files["/tuf/metadata/2.root.json"] = env.repo.root_bytes(1)
    env.assert_refused("BadVersionNumberError")


def test_f11_skipped_version_root_is_refused(env: Env) -> None:
    env.repo.root.signed.version = 3
    env.repo.files["/tuf/metadata/2.root.json"] = env.repo.sign(env.repo.root, "root")
    env.assert_refused("BadVersionNumberError")


def test_f11_root_rotations_stop_at_the_cap(env: Env) -> None:
    for _ in range(5):
        env.repo.root.signed.version += 1
        env.repo.publish_root()
    env.repo.requests.clear()
    env.refresh(DEFAULT_LIMITS.with_(tuf_max_root_rotations=3))
    assert env.local_version("root") == 4  # 1 + 3, the rest waits for the next refresh
    asked = [int(p.rsplit("/", 1)[1].split(".")[0]) for p, _ in env.repo.requests if p.endswith(".root.json")]
    assert asked == [2, 3, 4]  # python-tuf's test_max_root_rotations: nothing past the cap is fetched
    env.refresh()
    assert env.local_version("root") == 6


# --- F13: names are never paths ------------------------------------------------------------------


@pytest.mark.parametrize("ref", ["../../etc", "alice/../bob", "alice/..", "Alice/avatar", "alice/avätar",
                                 "alice/a%2Fb", "alice/avatar/extra", "alice/avatar@../1", "/avatar"])
def test_f13_hostile_names_are_refused_before_any_request(env: Env, ref: str) -> None:
    env.repo.requests.clear()
    with pytest.raises(UsageError):
        name, version = parse_package_ref(ref)
        env.index().target(name, version or "1.0.0")
    assert env.repo.requests == []


# --- F14: a client killed while persisting ---------------------------------------------------------


_KILLER = """
import os, signal, sys
from pathlib import Path
from arfsec._internal import atomic
real = Path.replace
def dying_replace(self, target):
    if str(target).endswith("timestamp.json"):
        os.kill(os.getpid(), signal.SIGKILL)
    return real(self, target)
Path.replace = dying_replace
from arfsec.client.trusted_index import TrustedIndex
TrustedIndex(Path(sys.argv[1]), sys.argv[2], sys.argv[3]).refresh()
"""


def test_f14_killed_during_persistence_leaves_old_files_and_the_next_run_succeeds(env: Env) -> None:
    env.repo.publish()
    before = snapshot_dir(env.tuf)
    proc = subprocess.run([sys.executable, "-c", _KILLER, str(env.tuf), env.meta_url, env.targets_url],
                          capture_output=True, timeout=60, check=False)
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    after = {k: v for k, v in snapshot_dir(env.tuf).items() if not k.split("/")[-1].startswith(".")}
    assert after["timestamp.json"] == before["timestamp.json"]  # old, whole
    assert after["root.json"] == before["root.json"]
    env.refresh()
    assert env.local_version("timestamp") == env.repo.timestamp.signed.version


_KILL_PULL = """
import os, signal, sys
from pathlib import Path
real = Path.replace
def dying_replace(self, target):
    if str(target).endswith("out.arf"):
        os.kill(os.getpid(), signal.SIGKILL)
    return real(self, target)
Path.replace = dying_replace
from arfsec.client.pull import pull_package
from arfsec.client.registry import RegistryClient
from arfsec.client.trusted_index import TrustedIndex
ix = TrustedIndex(Path(sys.argv[1]), sys.argv[2], sys.argv[3])
pull_package(RegistryClient(sys.argv[4]), ix, "alice/avatar", "1.0.0", Path(sys.argv[5]))
"""


def test_f14_killed_before_the_package_is_renamed_leaves_no_package_and_the_next_pull_succeeds(env: Env) -> None:
    out = env.tmp / "pulls" / "out.arf"
    out.parent.mkdir()
    proc = subprocess.run([sys.executable, "-c", _KILL_PULL, str(env.tuf), env.meta_url, env.targets_url,
                           env.server.url, str(out)], capture_output=True, timeout=120, check=False)
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    assert not out.exists()  # never a torn or unverified package under the name asked for
    res = _pull(env, out)
    assert out.read_bytes() == env.pub.data and res.sha256 == hashlib.sha256(env.pub.data).hexdigest()


# --- F15: no stale cache ----------------------------------------------------------------------------


def test_f15_a_newer_target_at_the_same_path_replaces_what_was_pulled(env: Env) -> None:
    first = _pull(env, env.tmp / "a.arf")
    assert first.path.read_bytes() == env.pub.data
    newer = _other(env, "n")
    env.repo.api_keys.update({newer.alice.keyid: {"keyid": newer.alice.keyid, "user": "alice",
                                                  "publicKeyPem": newer.alice.public_key.to_pem().decode()}})
    env.repo.countersign.update(keyid=newer.registry.keyid,
                                publicKeyPem=newer.registry.public_key.to_pem().decode())
    env.repo.files[f"/api/v1/packages/{env.pub.name}/{env.pub.version}/download"] = newer.data
    env.repo.add_target(f"{env.pub.name}/{env.pub.version}.arf", newer.data, newer.custom)
    env.repo.publish()
    second = _pull(env, env.tmp / "a.arf")
    assert second.sha256 != first.sha256
    assert (env.tmp / "a.arf").read_bytes() == newer.data


# --- F16: no trust on first use -----------------------------------------------------------------------


def test_f16_missing_trusted_root_is_not_fetched_from_the_network(env: Env, tmp_path: Path) -> None:
    env.repo.requests.clear()
    with pytest.raises(NotLoggedIn):
        TrustedIndex(tmp_path / "nothing", env.meta_url, env.targets_url)
    assert env.repo.requests == []


def test_f16_unsigned_initial_root_is_refused(env: Env, tmp_path: Path) -> None:
    env.repo.root.signatures.clear()
    unsigned = env.repo.root.to_bytes()
    with pytest.raises(RepositoryRefused) as info:
        TrustedIndex.bootstrap(tmp_path / "t2", unsigned, env.meta_url, env.targets_url)
    assert info.value.reason == "UnsignedMetadataError"
    assert not (tmp_path / "t2").exists()


def test_f16_a_tampered_local_root_is_refused(env: Env) -> None:
    root = env.tuf / "root_history" / "1.root.json"
    data = bytearray(root.read_bytes())
    data[data.index(b'"version"') + 11] ^= 1  # 1 -> 0
    os.chmod(root, 0o644)
    root.write_bytes(bytes(data))
    before = snapshot_dir(env.tuf)
    with pytest.raises(RepositoryRefused):
        env.index()
    assert snapshot_dir(env.tuf) == before


# --- F12, F13 with path delegations: cycles, chains past the cap, names with path characters ----


def _fresh_client(env: Env) -> None:
    """A client that logs in after the repository switched layout (the first client's snapshot
    listed the bins, and a snapshot dropping them is rightly refused: F7)."""
    env.tuf = env.tmp / "client2" / "tuf"
    TrustedIndex.bootstrap(env.tuf, env.repo.root_bytes(), env.meta_url, env.targets_url).fetcher.close()


def _lookup(env: Env, path: str) -> object:
    ix = env.index()
    try:
        ix.refresh()
        return ix._updater.get_targetinfo(path)
    finally:
        ix.fetcher.close()


def test_f12_a_delegation_cycle_terminates(env: Env) -> None:
    from tests.client.registry_sim import use_path_delegations

    use_path_delegations(env.repo, {"targets": ["a"], "a": ["b"], "b": ["a"]})
    _fresh_client(env)
    assert _lookup(env, "alice/avatar/9.9.9.arf") is None  # visited set: no endless walk


def test_f12_more_than_max_delegations_stops_the_search(env: Env) -> None:
    from tests.client.registry_sim import list_in_role, use_path_delegations

    chain = [f"r{i}" for i in range(40)]
    graph = {"targets": [chain[0]], **{a: [b] for a, b in itertools.pairwise(chain)}}
    use_path_delegations(env.repo, graph)
    list_in_role(env.repo, chain[5], "alice/near/1.0.0.arf", b"near")
    list_in_role(env.repo, chain[-1], "alice/far/1.0.0.arf", b"far")
    _fresh_client(env)
    assert _lookup(env, "alice/near/1.0.0.arf") is not None
    assert _lookup(env, "alice/far/1.0.0.arf") is None  # 40 roles deep, python-tuf visits at most 32


def test_f13_role_names_with_path_characters_are_percent_encoded(env: Env) -> None:
    from tests.client.registry_sim import list_in_role, use_path_delegations

    use_path_delegations(env.repo, {"targets": ["../evil", "ö"]})
    # the repository serves them under their encoded names, as a client asks for them
    for raw, enc in (("../evil", "..%2Fevil"), ("ö", "%C3%B6")):
        for k in [k for k in env.repo.files if k.endswith(f".{raw}.json")]:
            env.repo.files[k.replace(f".{raw}.json", f".{enc}.json")] = env.repo.files.pop(k)
    list_in_role(env.repo, "ö", "alice/x/1.0.0.arf", b"x")
    for raw, enc in (("../evil", "..%2Fevil"), ("ö", "%C3%B6")):
        for k in [k for k in env.repo.files if k.endswith(f".{raw}.json")]:
            env.repo.files[k.replace(f".{raw}.json", f".{enc}.json")] = env.repo.files.pop(k)
    _fresh_client(env)
    env.repo.requests.clear()
    assert _lookup(env, "alice/x/1.0.0.arf") is not None
    asked = [p for p, _ in env.repo.requests]
    assert any(p.endswith("..%2Fevil.json") for p in asked) and any(p.endswith("%C3%B6.json") for p in asked)
    assert (env.tuf / "..%2Fevil.json").is_file() and (env.tuf / "%C3%B6.json").is_file()
    assert not (env.tmp / "client" / "evil.json").exists() and not (env.tmp / "evil.json").exists()
