"""Network access for packages: HTTP Range reads of a remote package, and the registry client
(API, TUF-signed index, logins, pulls). httpx and python-tuf live here, loaded on first use.

Example:

    from arfsec.client import Session, pull_package

    with Session.open(None, lambda: passphrase) as s:          # the last `arf login`
        result = pull_package(s.api, s.index, "alice/avatar", "1.0.0", Path("avatar.arf"))
"""

from typing import TYPE_CHECKING

from arfsec._internal.lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "HttpRangeFile": "arfsec.client.range_file",
    "RegistryClient": "arfsec.client.registry",
    "parse_package_ref": "arfsec.client.registry",
    "validate_name": "arfsec.client.registry",
    "TrustedIndex": "arfsec.client.trusted_index",
    "HttpxFetcher": "arfsec.client.tuf_fetcher",
    "Login": "arfsec.client.credentials",
    "LoginStore": "arfsec.client.credentials",
    "PullResult": "arfsec.client.pull",
    "pull_package": "arfsec.client.pull",
    "REGISTRY_ENV": "arfsec.client.session",
    "Session": "arfsec.client.session",
    "login": "arfsec.client.session",
    "fetch_grant": "arfsec.client.keyrelease",
    "registry_recipient": "arfsec.client.keyrelease",
}

__all__ = [
    "REGISTRY_ENV",
    "HttpRangeFile",
    "HttpxFetcher",
    "Login",
    "LoginStore",
    "PullResult",
    "RegistryClient",
    "Session",
    "TrustedIndex",
    "fetch_grant",
    "login",
    "parse_package_ref",
    "pull_package",
    "registry_recipient",
    "validate_name",
]

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)

if TYPE_CHECKING:
    from arfsec.client.credentials import Login, LoginStore
    from arfsec.client.keyrelease import fetch_grant, registry_recipient
    from arfsec.client.pull import PullResult, pull_package
    from arfsec.client.range_file import HttpRangeFile
    from arfsec.client.registry import RegistryClient, parse_package_ref, validate_name
    from arfsec.client.session import REGISTRY_ENV, Session, login
    from arfsec.client.trusted_index import TrustedIndex
    from arfsec.client.tuf_fetcher import HttpxFetcher
