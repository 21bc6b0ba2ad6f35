"""The avatar's licence (VRM 1.0 `meta` vocabulary) as short sentences with an icon each.

The values are read as the policy engine reads them (`arfsec.policy.build_facts`): a member
the document leaves out takes VRM's most restrictive value, and the sentence says that it was
not stated. The age rating is the engine's too (`metadata.contentRating` read as a minimum age;
an unreadable rating asks for 18). Order: who may use it, commercial use, redistribution,
modification, credit, age rating, then the four usage permissions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from arfsec.model import Metadata
from arfsec.policy import AccessSettings, Claims, build_facts

__all__ = ["LicenceLine", "licence_lines"]


@dataclass(frozen=True)
class LicenceLine:
    topic: str  # a CSS class and test hook: "who", "commercial", ...
    icon: str  # a short glyph shown in the icon box
    allowed: bool | None  # True: a permission, False: a restriction, None: information
    sentence: str
    stated: bool  # False: the document leaves it out and the restrictive default applies


_WHO: dict[str, tuple[bool | None, str]] = {"everyone": (True, "Anyone may use this avatar."),
        "onlySeparatelyLicensedPerson": (False, "Only people the author licenses separately may use this avatar."),
        "onlyAuthor": (False, "Only the author may use this avatar.")}
_COMMERCIAL = {"personalNonProfit": (False, "Personal, non-profit use only: no commercial use."),
               "personalProfit": (None, "Individuals may use it commercially; companies may not."),
               "corporation": (True, "Commercial use is allowed, by companies too.")}
_MODIFY = {"prohibited": (False, "You may not modify it."),
           "allowModification": (None, "You may modify it, but not redistribute what you modified."),
           "allowModificationRedistribution": (True, "You may modify it and redistribute the result.")}
_USES = [("allowExcessivelyViolentUsage", "violent", "!", "excessively violent"),
         ("allowExcessivelySexualUsage", "sexual", "!", "excessively sexual"),
         ("allowPoliticalOrReligiousUsage", "political", "!", "political or religious"),
         ("allowAntisocialOrHateUsage", "antisocial", "!", "antisocial or hateful")]


def licence_lines(metadata: Metadata) -> list[LicenceLine]:
    facts = build_facts(metadata, AccessSettings(mode="public"), Claims())
    lic: dict[str, Any] = facts["license"]
    stated = set(metadata.license.model_dump(exclude_none=True)) if metadata.license is not None else set()

    def line(topic: str, icon: str, member: str, table: dict[str, tuple[bool | None, str]]) -> LicenceLine:
        allowed, sentence = table[str(lic[member])]
        return LicenceLine(topic, icon, allowed, sentence, member in stated)

    out = [line("who", "\u263a", "avatarPermission", _WHO),
           line("commercial", "$", "commercialUsage", _COMMERCIAL)]
    redistribute = bool(lic["allowRedistribution"])
    out.append(LicenceLine("redistribution", "\u21c4", redistribute,
                           "You may redistribute it." if redistribute else "You may not redistribute it.",
                           "allowRedistribution" in stated))
    out.append(line("modification", "\u270e", "modification", _MODIFY))
    credit = lic["creditNotation"] == "required"
    out.append(LicenceLine("credit", "\u00a9", None if credit else True,
                           "Credit the author when you use it." if credit else "No credit is needed.",
                           "creditNotation" in stated))
    out.append(_rating(metadata, facts["avatar"]))
    for member, topic, icon, words in _USES:
        ok = bool(lic[member])
        out.append(LicenceLine(topic, icon, ok, f"{words.capitalize()} use is {'allowed' if ok else 'not allowed'}.",
                               member in stated))
    return out


def _rating(metadata: Metadata, avatar: dict[str, Any]) -> LicenceLine:
    rated = "contentRating" in metadata.unknown_members()  # absent: no rating, which asks for nothing
    min_age = int(avatar["min_age"])
    if not rated:
        sentence = "No age rating: suitable for every age."
    elif min_age == 0:
        sentence = "Rated for every age."
    else:
        sentence = f"Rated {min_age}+: viewers must be verified to be at least {min_age}."
    if avatar["minor"]:
        sentence += " The avatar itself may depict a minor: sexual use is refused to everyone."
    # an absent rating is a statement too (it asks for nothing), so no "not stated" note
    return LicenceLine("age", f"{min_age}+" if min_age else "all", None if min_age == 0 else False, sentence, True)
