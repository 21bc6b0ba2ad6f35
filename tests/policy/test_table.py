"""The policy test table: requester x avatar x action -> expected decision and deciding rule.

Rows are data, one per combination (6 x 4 x 5 = 120); a change in the default policy that
changes any decision shows up here as a named row.
"""

from __future__ import annotations

import pytest

from arfsec.model import License, Metadata
from arfsec.policy import AccessSettings, Claims, decide, default_policy

AVATAR_ID = "2b0c8f0e-0d6e-4f76-9d7e-55c1e1a7f001"
OWNER = "alice"

REQUESTERS: dict[str, Claims] = {
    "anonymous": Claims(),
    "minor": Claims(subject="mia", verified_age=15),
    "adult": Claims(subject="adam", verified_age=30),
    "owner": Claims(subject=OWNER, verified_age=34),
    "licensee": Claims(subject="lena", verified_age=28, licenses=[AVATAR_ID]),
    "other": Claims(subject="olga"),  # authenticated, age not verified, no licence
}

OPEN = License(avatarPermission="everyone", commercialUsage="personalNonProfit", allowRedistribution=False,
               modification="prohibited")
RESTRICTED = License(avatarPermission="onlySeparatelyLicensedPerson", commercialUsage="personalNonProfit",
                     allowExcessivelySexualUsage=True)  # an 18+ avatar sold to licensees

AVATARS: dict[str, tuple[Metadata, AccessSettings]] = {
    "public": (Metadata(name="a", id=AVATAR_ID, age=30, gender="f", license=OPEN),
               AccessSettings(mode="public", owner=OWNER)),
    "private": (Metadata(name="a", id=AVATAR_ID, age=30, gender="f", license=OPEN),
                AccessSettings(mode="private", owner=OWNER)),
    "gated": (Metadata(name="a", id=AVATAR_ID, age=30, gender="f", license=OPEN),
              AccessSettings(mode="gated", owner=OWNER, allow=["adam"])),
    "restricted": (Metadata(name="a", id=AVATAR_ID, age=30, gender="f", license=RESTRICTED),
                   AccessSettings(mode="public", owner=OWNER)),
}

A, D = True, False
# (requester, avatar, action, allowed, deciding rule)
TABLE: list[tuple[str, str, str, bool, str]] = [
    # -- public, licence: everyone may perform, no redistribution
    ("anonymous", "public", "read-metadata", A, "metadata-is-readable"),
    ("anonymous", "public", "download", A, "public-download"),
    ("anonymous", "public", "get-key", D, "default-deny"),
    ("anonymous", "public", "animate", A, "animate-everyone"),
    ("anonymous", "public", "redistribute", D, "default-deny"),
    ("minor", "public", "read-metadata", A, "metadata-is-readable"),
    ("minor", "public", "download", A, "public-download"),
    ("minor", "public", "get-key", D, "default-deny"),
    ("minor", "public", "animate", A, "animate-everyone"),
    ("minor", "public", "redistribute", D, "default-deny"),
    ("adult", "public", "read-metadata", A, "metadata-is-readable"),
    ("adult", "public", "download", A, "public-download"),
    ("adult", "public", "get-key", D, "default-deny"),
    ("adult", "public", "animate", A, "animate-everyone"),
    ("adult", "public", "redistribute", D, "default-deny"),
    ("owner", "public", "read-metadata", A, "owner"),
    ("owner", "public", "download", A, "owner"),
    ("owner", "public", "get-key", A, "owner"),
    ("owner", "public", "animate", A, "owner"),
    ("owner", "public", "redistribute", A, "owner"),
    ("licensee", "public", "read-metadata", A, "metadata-is-readable"),
    ("licensee", "public", "download", A, "public-download"),
    ("licensee", "public", "get-key", A, "licensed-key"),
    ("licensee", "public", "animate", A, "animate-everyone"),
    ("licensee", "public", "redistribute", D, "default-deny"),
    ("other", "public", "read-metadata", A, "metadata-is-readable"),
    ("other", "public", "download", A, "public-download"),
    ("other", "public", "get-key", D, "default-deny"),
    ("other", "public", "animate", A, "animate-everyone"),
    ("other", "public", "redistribute", D, "default-deny"),
    # -- private: nobody but the owner (and the allow list, empty here) sees anything
    *[(r, "private", act, D, "private-avatar") for r in ("anonymous", "minor", "adult", "licensee", "other")
      for act in ("read-metadata", "download", "get-key", "animate", "redistribute")],
    *[("owner", "private", act, A, "owner") for act in ("read-metadata", "download", "get-key", "animate",
                                                        "redistribute")],
    # -- gated with an allow list holding "adam"; licensees pass too
    ("anonymous", "gated", "read-metadata", A, "metadata-is-readable"),
    ("anonymous", "gated", "download", D, "gated-avatar"),
    ("anonymous", "gated", "get-key", D, "gated-avatar"),
    ("anonymous", "gated", "animate", D, "gated-avatar"),
    ("anonymous", "gated", "redistribute", D, "gated-avatar"),
    ("minor", "gated", "read-metadata", A, "metadata-is-readable"),
    ("minor", "gated", "download", D, "gated-avatar"),
    ("minor", "gated", "get-key", D, "gated-avatar"),
    ("minor", "gated", "animate", D, "gated-avatar"),
    ("minor", "gated", "redistribute", D, "gated-avatar"),
    ("adult", "gated", "read-metadata", A, "metadata-is-readable"),
    ("adult", "gated", "download", A, "shared-download"),
    ("adult", "gated", "get-key", A, "shared-key"),
    ("adult", "gated", "animate", A, "animate-everyone"),
    ("adult", "gated", "redistribute", D, "default-deny"),
    ("owner", "gated", "read-metadata", A, "owner"),
    ("owner", "gated", "download", A, "owner"),
    ("owner", "gated", "get-key", A, "owner"),
    ("owner", "gated", "animate", A, "owner"),
    ("owner", "gated", "redistribute", A, "owner"),
    ("licensee", "gated", "read-metadata", A, "metadata-is-readable"),
    ("licensee", "gated", "download", A, "licensed-download"),
    ("licensee", "gated", "get-key", A, "licensed-key"),
    ("licensee", "gated", "animate", A, "animate-everyone"),
    ("licensee", "gated", "redistribute", D, "default-deny"),
    ("other", "gated", "read-metadata", A, "metadata-is-readable"),
    ("other", "gated", "download", D, "gated-avatar"),
    ("other", "gated", "get-key", D, "gated-avatar"),
    ("other", "gated", "animate", D, "gated-avatar"),
    ("other", "gated", "redistribute", D, "gated-avatar"),
    # -- restricted licence: 18+, performing needs a licence
    ("anonymous", "restricted", "read-metadata", A, "metadata-is-readable"),
    ("anonymous", "restricted", "download", D, "adult-content-needs-verified-adult"),
    ("anonymous", "restricted", "get-key", D, "adult-content-needs-verified-adult"),
    ("anonymous", "restricted", "animate", D, "adult-content-needs-verified-adult"),
    ("anonymous", "restricted", "redistribute", D, "adult-content-needs-verified-adult"),
    ("minor", "restricted", "read-metadata", A, "metadata-is-readable"),
    ("minor", "restricted", "download", D, "adult-content-needs-verified-adult"),
    ("minor", "restricted", "get-key", D, "adult-content-needs-verified-adult"),
    ("minor", "restricted", "animate", D, "adult-content-needs-verified-adult"),
    ("minor", "restricted", "redistribute", D, "adult-content-needs-verified-adult"),
    ("adult", "restricted", "read-metadata", A, "metadata-is-readable"),
    ("adult", "restricted", "download", A, "public-download"),
    ("adult", "restricted", "get-key", D, "default-deny"),
    ("adult", "restricted", "animate", D, "default-deny"),
    ("adult", "restricted", "redistribute", D, "default-deny"),
    ("owner", "restricted", "read-metadata", A, "owner"),
    ("owner", "restricted", "download", A, "owner"),
    ("owner", "restricted", "get-key", A, "owner"),
    ("owner", "restricted", "animate", A, "owner"),
    ("owner", "restricted", "redistribute", A, "owner"),
    ("licensee", "restricted", "read-metadata", A, "metadata-is-readable"),
    ("licensee", "restricted", "download", A, "public-download"),
    ("licensee", "restricted", "get-key", A, "licensed-key"),
    ("licensee", "restricted", "animate", A, "animate-licensed"),
    ("licensee", "restricted", "redistribute", D, "default-deny"),
    ("other", "restricted", "read-metadata", A, "metadata-is-readable"),
    ("other", "restricted", "download", D, "adult-content-needs-verified-adult"),
    ("other", "restricted", "get-key", D, "adult-content-needs-verified-adult"),
    ("other", "restricted", "animate", D, "adult-content-needs-verified-adult"),
    ("other", "restricted", "redistribute", D, "adult-content-needs-verified-adult"),
]

POLICY = default_policy()


def test_table_is_complete():
    keys = {(r, a, act) for r, a, act, _, _ in TABLE}
    assert len(keys) == len(TABLE) == 6 * 4 * 5


@pytest.mark.parametrize(("requester", "avatar", "action", "allowed", "rule"), TABLE,
                         ids=[f"{r}-{a}-{act}" for r, a, act, _, _ in TABLE])
def test_decision(requester, avatar, action, allowed, rule):
    metadata, access = AVATARS[avatar]
    d = decide(POLICY, metadata, access, REQUESTERS[requester], action)
    assert (d.allowed, d.rule) == (allowed, rule), d.reason
    assert d.reason  # every decision says why in words
