"""The facts a policy decides on: avatar, licence, access settings, requester claims.

Facts are plain nested data so a policy file can name them (`license.commercialUsage`,
`requester.adult`). Two rules keep decisions safe:
- a missing licence field reads as VRM's most restrictive value (VRM 1.0 meta defaults);
- a missing requester fact reads as the less privileged one (`adult` is false unless an age
  was verified; `authenticated` is false without a subject, and an empty, blank or
  non-string subject is none). Rules are written on these derived booleans, because a
  comparison with a missing fact is false (see `engine`);
- an unreadable content rating reads as 18+ (`ratings`), and ids keep their type.
Claims come from whoever authenticated the requester (the registry's token check, or a
local file); the avatar side comes from the document, never from the requester.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from arfsec.model import Metadata
from arfsec.policy.ratings import ADULT_AGE, min_age

__all__ = ["LICENSE_DEFAULTS", "USES", "AccessSettings", "Claims", "build_facts"]

#: VRM 1.0 meta: every default is the most restrictive choice (ECOSYSTEM.md section 1.1).
LICENSE_DEFAULTS: dict[str, Any] = {
    "avatarPermission": "onlyAuthor",
    "commercialUsage": "personalNonProfit",
    "allowExcessivelyViolentUsage": False,
    "allowExcessivelySexualUsage": False,
    "allowPoliticalOrReligiousUsage": False,
    "allowAntisocialOrHateUsage": False,
    "creditNotation": "required",
    "allowRedistribution": False,
    "modification": "prohibited",
}

#: Intended uses a requester may declare; each maps onto one licence permission.
USES = ("personal", "commercial", "corporate", "violent", "sexual", "political", "antisocial")


class Claims(BaseModel):
    """Who asks, as established by authentication. Unknown members are refused."""

    model_config = ConfigDict(extra="forbid", strict=True)

    subject: str | None = None
    roles: list[str] = Field(default_factory=list)
    verified_age: int | None = Field(default=None, ge=0, le=150)
    #: Avatar ids (metadata.id) the requester holds a licence for.
    licenses: list[str] = Field(default_factory=list)
    intended_use: list[Literal["personal", "commercial", "corporate", "violent", "sexual", "political",
                               "antisocial"]] = Field(default_factory=list)


class AccessSettings(BaseModel):
    """How the package is published: public, private (owner and allow list), gated (allow list)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    mode: Literal["public", "private", "gated"] = "private"
    owner: str | None = None
    allow: list[str] = Field(default_factory=list)


def _subject(value: Any) -> str | None:
    """A subject that can identify someone: a non-empty string without control characters.

    Anything else (an empty or blank string, a number, a string of controls) is no subject, so
    `authenticated`, `is_owner` and `allowed` stay false: fail closed.
    """
    if not isinstance(value, str) or not value.strip() or any(ord(c) < 32 or ord(c) == 127 for c in value):
        return None
    return value


def build_facts(metadata: Metadata, access: AccessSettings, claims: Claims) -> dict[str, Any]:
    lic = dict(LICENSE_DEFAULTS)
    if metadata.license is not None:
        lic.update({k: v for k, v in metadata.license.model_dump(exclude_none=True).items() if k in LICENSE_DEFAULTS})
    age = metadata.age
    # Ids keep their type: an integer id is not the string of its digits, and licences are
    # held for string ids only, so `42` never matches a licence for "42".
    avatar_id = metadata.id
    subject = _subject(claims.subject)
    owner = _subject(access.owner)
    rated = min_age(metadata.unknown_members().get("contentRating"))
    verified = claims.verified_age
    return {
        "avatar": {
            "id": avatar_id,
            "name": metadata.name,
            "age": age,
            "owner": owner,
            # Unknown age (-1, libarf) is treated like a minor's: the restrictive reading.
            "minor": age < 0 or age < 18,
            # The minimum age the content rating asks for (unreadable ratings ask for 18).
            "min_age": rated,
            "adult_content": bool(lic["allowExcessivelySexualUsage"] or lic["allowExcessivelyViolentUsage"]
                                  or rated >= ADULT_AGE),
        },
        "license": lic,
        "access": {"mode": access.mode, "allow": list(access.allow)},
        "requester": {
            "subject": subject,
            "roles": list(claims.roles),
            "verified_age": claims.verified_age,
            "licenses": list(claims.licenses),
            "intended_use": list(claims.intended_use),
            "authenticated": subject is not None,
            "adult": isinstance(verified, int) and verified >= ADULT_AGE,
            # Old enough for the rating: a verified age at least the rating's, or no rating.
            "old_enough": rated == 0 or (isinstance(verified, int) and verified >= rated),
            "is_owner": subject is not None and owner is not None and subject == owner,
            "licensed": isinstance(avatar_id, str) and any(
                isinstance(held, str) and held == avatar_id for held in claims.licenses),
            "allowed": subject is not None and any(isinstance(a, str) and a == subject for a in access.allow),
        },
    }
