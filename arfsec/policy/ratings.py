"""Content ratings, read as the minimum age they ask for; what cannot be read asks for 18.

`metadata.contentRating` is free text in practice (and sometimes a number or a list), so one
spelling list would fail open: "Adult", "MATURE", "R18", `18` and `["adult"]` all read as
"not adult" before this module. A rating is normalised (case, spaces, dashes and `+` folded)
and looked up in the systems avatars use:

- numeric ages: `18`, `"16+"`, `"age 12"`; age words: adult, mature, explicit, nsfw, 18+ (18);
  all ages, everyone, general, safe, sfw (0);
- Japanese R15/R18 (VRChat, BOOTH, pixiv) and CERO A/B/C/D/Z (0/12/15/17/18);
- PEGI 3/7/12/16/18; ESRB-like EC/E/E10+/T/M/AO (0/0/10/13/17/18), MPA G/PG/PG-13/R/NC-17
  (0/0/13/17/18); USK 0/6/12/16/18 and other "system number" pairs.

A list asks for the highest age of its members. Anything else (an unknown word, an empty
string or list, a boolean, an object, a number outside 0..21) reads as 18: an unreadable
rating is the restrictive one. Only an absent rating asks for nothing.
"""

from __future__ import annotations

import re
from typing import Any

from arfsec.limits import DEFAULT_LIMITS

__all__ = ["ADULT_AGE", "min_age"]

ADULT_AGE = 18
_MAX_LIST = DEFAULT_LIMITS.max_rating_list  # a longer list reads as unreadable

_WORDS: dict[str, int] = {
    **dict.fromkeys(["adult", "adults", "adultsonly", "adultonly", "mature", "explicit", "nsfw", "xxx", "x",
                     "r18", "r18g", "18+", "ao", "nc17", "ceroz", "z", "restricted", "r18+"], 18),
    **dict.fromkeys(["allages", "all", "everyone", "general", "safe", "sfw", "g", "pg", "e", "ec", "a",
                     "ceroa", "none", "unrated0"], 0),
    "r15": 15, "r15+": 15, "ceroc": 15, "c": 15,
    "cerob": 12, "b": 12, "cerod": 17, "d": 17,
    "t": 13, "teen": 13, "pg13": 13, "e10": 10, "e10+": 10, "m": 17, "r": 17,
}
# "pegi 16", "usk-12", "age 18", "16+", "18": a known system (or none) and a number.
_SYSTEM_NUMBER = re.compile(r"(?:pegi|usk|acb|age|ages|rated|rating|cero|esrb|r)?(\d{1,2})\+?")


def _fold(text: str) -> str:
    return re.sub(r"[\s\-_.:/]+", "", text.strip().lower())


def _age_of_number(n: int) -> int:
    return n if 0 <= n <= 21 else ADULT_AGE


def _age_of_text(text: str) -> int:
    key = _fold(text)
    if not key:
        return ADULT_AGE
    if key in _WORDS:
        return _WORDS[key]
    m = _SYSTEM_NUMBER.fullmatch(key)
    if m is not None:
        return _age_of_number(int(m.group(1)))
    return ADULT_AGE


def min_age(rating: Any) -> int:
    """The minimum age `rating` asks for; 0 when absent (None), 18 when unreadable."""
    if rating is None:
        return 0
    if isinstance(rating, bool):
        return ADULT_AGE
    if isinstance(rating, int):
        return _age_of_number(rating)
    if isinstance(rating, float):
        return _age_of_number(int(rating)) if rating.is_integer() else ADULT_AGE
    if isinstance(rating, str):
        return _age_of_text(rating)
    if isinstance(rating, list):
        if not rating or len(rating) > _MAX_LIST:
            return ADULT_AGE
        return max(ADULT_AGE if r is None else min_age(r) for r in rating)
    return ADULT_AGE
