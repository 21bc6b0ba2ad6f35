"""Accounts for the access-control tests: an admin-created user with its first token and a
signing key registered to it, and uploads that choose a visibility."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx

from arfsec.security import PrivateKey
from tests.registry import helpers

if TYPE_CHECKING:
    from tests.registry.conftest import Server


@dataclass
class Person:
    server: Server
    name: str
    token: str
    key: PrivateKey

    @classmethod
    def create(cls, server: Server, prefix: str, *, verified_age: int | None = None) -> Person:
        name = f"{prefix}{os.urandom(4).hex()}"
        body: dict[str, Any] = {"name": name}
        if verified_age is not None:
            body["verifiedAge"] = verified_age
        with server.client() as c:
            r = c.post("/api/v1/users", json=body)
            assert r.status_code == 201, r.text
        token = r.json()["token"]
        key = PrivateKey.generate("ed25519")
        with server.client(token) as c:
            r = c.post("/api/v1/keys", json={"name": "main", "publicKeyPem": key.public_key.to_pem().decode()})
            assert r.status_code == 201, r.text
        return cls(server, name, token, key)

    def client(self) -> httpx.Client:
        return self.server.client(self.token)

    def package(self, sample: Path, tmp: Path, short: str, version: str = "1.0.0") -> tuple[str, bytes]:
        name = f"{self.name}/{short}"
        out = tmp / f"{self.name}-{short}-{version}-{os.urandom(3).hex()}.arf"
        return name, helpers.signed_copy(sample, out, self.key, name, version).read_bytes()

    def publish(self, data: bytes, name: str, version: str = "1.0.0", visibility: str | None = None,
                token: str | None = None) -> httpx.Response:
        with self.server.client(token or self.token) as c:
            return upload(c, data, name, version, visibility=visibility)


def upload(client: httpx.Client, data: bytes, name: str, version: str, *, visibility: str | None = None,
           ) -> httpx.Response:
    r = client.post("/api/v1/uploads", json={"name": name, "version": version, "size": len(data)})
    if r.status_code != 202:
        return r
    location = r.json()["location"]
    r = client.patch(location, content=data, headers={"Content-Range": f"bytes 0-{len(data) - 1}/{len(data)}"})
    if r.status_code != 202:
        return r
    params = {"digest": f"sha256:{helpers.sha256(data)}"}
    if visibility is not None:
        params["visibility"] = visibility
    return client.put(location, params=params)


def error(r: httpx.Response) -> dict[str, Any]:
    body = r.json()
    assert set(body) == {"errors"} and len(body["errors"]) == 1, body
    item: dict[str, Any] = body["errors"][0]
    return item
