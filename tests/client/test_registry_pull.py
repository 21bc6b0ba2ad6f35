"""Pull logic against a python-tuf-built repository over real HTTP (tests/client/registry_sim.py):
which version, which keys are trusted for the signatures, and what a partial pull reads."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from arfsec.client.pull import latest_version, pull_package
from arfsec.client.registry import RegistryClient
from arfsec.client.trusted_index import TrustedIndex
from arfsec.errors import KeyPinMismatch, UntrustedSigner, UsageError, VerificationError
from arfsec.security.keys import PrivateKey
from tests.client.registry_sim import Published, Repo, Server, arf_custom


class Env:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.repo = Repo()
        self.pub = Published(tmp, self.repo)
        self.server = Server(self.repo)
        self.tuf = tmp / "tuf"
        TrustedIndex.bootstrap(self.tuf, self.repo.root_bytes(), f"{self.server.url}/tuf/metadata/",
                               f"{self.server.url}/tuf/targets/").fetcher.close()

    def pull(self, version: str | None = "1.0.0", out: str = "out.arf", **kw):  # type: ignore[no-untyped-def]
        ix = TrustedIndex(self.tuf, f"{self.server.url}/tuf/metadata/", f"{self.server.url}/tuf/targets/")
        try:
            with RegistryClient(self.server.url) as api:
                return pull_package(api, ix, self.pub.name, version, self.tmp / out, **kw)
        finally:
            ix.fetcher.close()


@pytest.fixture
def env(tmp_path: Path):
    e = Env(tmp_path)
    yield e
    e.server.close()


def test_whole_pull_is_the_published_bytes_signed_by_publisher_and_registry(env: Env) -> None:
    res = env.pull()
    assert res.path.read_bytes() == env.pub.data
    assert res.sha256 == hashlib.sha256(env.pub.data).hexdigest() and not res.partial
    assert set(res.signers) == {env.pub.alice.keyid, env.pub.registry.keyid}


def test_partial_pull_reads_the_lod_not_the_package(env: Env) -> None:
    res = env.pull(lod="low_quality")
    lod = env.pub.custom["arfsec"]["lods"]["body/low_quality"]
    assert res.partial and set(res.entries) == {"arf.json", *lod["entries"]}
    assert res.bytes_transferred < len(env.pub.data) / 4
    from arfsec import Avatar
    from arfsec.container import ZipReader
    from arfsec.security import TrustPolicy, VerifiedPackage

    with ZipReader(res.path) as r, ZipReader(env.pub.path) as full:
        for name in res.entries:
            assert r.read(name) == full.read(name)
    # a verified partial package: it says what it lacks, and the pulled LOD loads from it
    policy = TrustPolicy([env.pub.alice.public_key])
    with VerifiedPackage.open(res.path, policy=policy) as vp:
        assert vp.partial and "meshes/body.glb" in vp.missing  # type: ignore[attr-defined]
        avatar = Avatar.load(vp, lod="low_quality")
    assert avatar.meshes and len(avatar.meshes[0].positions) > 0


def test_partial_pull_names_the_lods_it_has(env: Env) -> None:
    with pytest.raises(UsageError, match="body/high_quality"):
        env.pull(lod="medium")
    with pytest.raises(UsageError):
        env.pull(lod="low_quality", asset="face")


def test_without_a_version_the_newest_not_yanked_is_chosen() -> None:
    pkg = {"name": "a/b", "versions": [
        {"version": "1.0.0", "publishedAt": "2026-01-01T00:00:00Z", "yanked": False},
        {"version": "1.1.0", "publishedAt": "2026-02-01T00:00:00Z", "yanked": False},
        {"version": "2.0.0", "publishedAt": "2026-03-01T00:00:00Z", "yanked": True}]}
    assert latest_version(pkg) == "1.1.0"
    pkg["versions"] = [pkg["versions"][2]]
    with pytest.raises(UsageError, match="yanked"):
        latest_version(pkg)


def test_a_served_key_that_is_not_the_listed_signer_is_refused(env: Env) -> None:
    mallory = PrivateKey.generate("ed25519")
    env.repo.api_keys[env.pub.alice.keyid]["publicKeyPem"] = mallory.public_key.to_pem().decode()
    with pytest.raises(KeyPinMismatch):
        env.pull()
    assert not (env.tmp / "out.arf").exists()


def test_a_swapped_registry_countersign_key_is_refused(env: Env) -> None:
    env.repo.countersign["publicKeyPem"] = PrivateKey.generate("ed25519").public_key.to_pem().decode()
    with pytest.raises(KeyPinMismatch):
        env.pull()


def test_a_package_without_the_registry_countersignature_is_refused(env: Env) -> None:
    # The index lists a registry key that never signed this (validly TUF-listed) package.
    from arfsec.security.sign import sign_package

    p = env.tmp / "nocounter.arf"
    from arfsec.sample.build import SampleOptions, generate_sample

    generate_sample(p, SampleOptions(vertices=1000, seed=2))
    sign_package(p, env.pub.alice, name="alice/avatar", version="2.0.0")
    custom = arf_custom(p, "alice/avatar", "2.0.0", [env.pub.alice.keyid], env.pub.registry.keyid)
    env.repo.add_package("alice/avatar", "2.0.0", p.read_bytes(), custom)
    env.repo.publish()
    with pytest.raises(UntrustedSigner):
        env.pull("2.0.0")
    with pytest.raises(UntrustedSigner):
        env.pull("2.0.0", lod="low_quality")


def test_a_package_signed_as_another_name_is_refused(env: Env) -> None:
    env.repo.add_package("alice/other", "1.0.0", env.pub.data,
                         {"arfsec": {**env.pub.custom["arfsec"], "name": "alice/other"}})
    env.repo.publish()
    ix = TrustedIndex(env.tuf, f"{env.server.url}/tuf/metadata/", f"{env.server.url}/tuf/targets/")
    with RegistryClient(env.server.url) as api, pytest.raises(VerificationError, match="signed as alice/avatar"):
        pull_package(api, ix, "alice/other", "1.0.0", env.tmp / "o.arf")
    ix.fetcher.close()


def test_a_signature_by_an_unregistered_key_is_not_counted_and_not_fatal(env: Env) -> None:
    custom = {"arfsec": {**env.pub.custom["arfsec"], "signers": [env.pub.alice.keyid, "ab" * 32]}}
    env.repo.add_target(f"{env.pub.name}/{env.pub.version}.arf", env.pub.data, custom)
    env.repo.publish()
    res = env.pull()
    assert "ab" * 32 not in res.signers and env.pub.alice.keyid in res.signers


def test_only_unregistered_signers_is_untrusted(env: Env) -> None:
    del env.repo.api_keys[env.pub.alice.keyid]
    with pytest.raises(UntrustedSigner, match="registered"):
        env.pull()
