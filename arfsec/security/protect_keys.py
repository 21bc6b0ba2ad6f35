"""Content keys and configurations for `protect_package`: who can decrypt, and how.

In order: the key URI must be an `https://` URL with a host and no credentials (a key
request over http or to a file leaks or misroutes); every recipient must be an X25519
`PublicKey` (duplicates by key id collapse); then one random content key and kid per item,
or one for all of them (`group=True`), each wrapped to every recipient (HPKE, bound to the
avatar id and the kid: `contentkeys.wrap_key`) and recorded as a new
`structure.protectionConfigurations[]` member numbered after the existing ones: one per key
and scheme (a grouped key protecting a mesh and a stream has two configurations, one kid).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any
from urllib.parse import urlsplit

from arfsec.errors import UsageError
from arfsec.model import DataItem, Document
from arfsec.security.contentkeys import ContentKey, KeyRing, wrap_key
from arfsec.security.keys import PublicKey
from arfsec.security.protect import SCHEME

__all__ = ["KeyPlan", "check_key_uri", "check_recipients", "plan_keys"]

#: uri -> (item, its content key, its configuration id)
KeyPlan = dict[str, tuple[DataItem, ContentKey, int]]


def check_key_uri(key_uri: str | None) -> None:
    """A licence endpoint is `https://host/...`: a key request over http or file leaks or misroutes."""
    if key_uri is None:
        return
    parts = urlsplit(key_uri)
    # plain http only to this machine (a registry on loopback, as `make demo` runs one)
    loopback = parts.scheme == "http" and parts.hostname in ("127.0.0.1", "localhost", "::1")
    if (parts.scheme != "https" and not loopback) or not parts.hostname or parts.username or parts.password \
            or len(key_uri) > 2048:
        raise UsageError(f"keyUri must be an https:// URL (http only to loopback) with a host and no credentials, "
                         f"not {key_uri[:80]!r}")


def check_recipients(recipients: Sequence[PublicKey]) -> list[PublicKey]:
    """The X25519 recipients, each once, in the order given."""
    out: dict[str, PublicKey] = {}
    for r in recipients:
        if not isinstance(r, PublicKey):
            raise TypeError("recipients are PublicKey objects (load_public_key, Keystore.public_key)")
        if r.type != "x25519":
            raise UsageError(f"recipient {r.keyid[:16]}... is a {r.type} key; content keys are wrapped to X25519 keys "
                             "(arf keys generate NAME --type x25519)")
        out.setdefault(r.keyid, r)
    return list(out.values())


def plan_keys(doc: Document, obj: dict[str, Any], items: Sequence[DataItem], *, recipients: Sequence[PublicKey],
              key_uri: str | None, group: bool, avatar_id: str,
              scheme_of: Callable[[DataItem], str] = lambda _item: SCHEME) -> tuple[KeyRing, KeyPlan]:
    """Draw the keys, append their configurations to `obj` (the document as JSON), and say
    which key and configuration each item gets (`scheme_of` names each item's scheme)."""
    if not isinstance(obj["structure"].get("protectionConfigurations"), list):  # absent or null
        obj["structure"]["protectionConfigurations"] = []
    configs_obj = obj["structure"]["protectionConfigurations"]
    next_id = max((c.id for c in doc.structure.protectionConfigurations or []), default=-1) + 1
    ring = KeyRing()
    plan: KeyPlan = {}
    key: ContentKey | None = None
    configs: dict[tuple[str, str], int] = {}  # (kid, scheme) -> configuration id
    for item in items:
        if key is None or not group:
            key = ContentKey.generate()
            ring.add(key)
        scheme = scheme_of(item)
        if (key.kid, scheme) not in configs:
            config: dict[str, Any] = {"id": next_id, "scheme": scheme, "kid": key.kid}
            if key_uri is not None:
                config["keyUri"] = key_uri
            if recipients:
                config["wrappedKeys"] = [wrap_key(key, r, avatar_id) for r in recipients]
            configs_obj.append(config)
            configs[(key.kid, scheme)] = next_id
            next_id += 1
        plan[item.uri] = (item, key, configs[(key.kid, scheme)])
    return ring, plan
