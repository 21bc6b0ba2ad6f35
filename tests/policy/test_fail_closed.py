"""Issue 10: policy facts fail closed: ratings, subjects and ids, each as the attack."""

from __future__ import annotations

from typing import Any

import pytest

from arfsec.model import Metadata
from arfsec.policy import AccessSettings, Claims, build_facts, decide, default_policy
from arfsec.policy.ratings import min_age

POLICY = default_policy()
PUBLIC = AccessSettings(mode="public", owner="alice")
TEEN = Claims(subject="tess", verified_age=15)  # a verified 15-year-old


def rated(rating: Any, avatar_id: str | int = "av-1") -> Metadata:
    return Metadata.model_validate({"name": "a", "id": avatar_id, "age": 30, "gender": "f",
                                    "contentRating": rating})


ADULT_SPELLINGS: list[Any] = [
    "Adult", "ADULT", " adult ", "MATURE", "Mature", "R18", "r-18", "R18+", "R-18G", "18", "18+", 18, 18.0,
    ["adult"], ["G", "R18"], "NSFW", "explicit", "PEGI 18", "pegi-18", "AO", "Adults Only", "CERO Z",
    "NC-17", "USK 18",
]


@pytest.mark.parametrize("rating", ADULT_SPELLINGS, ids=repr)
def test_every_adult_rating_spelling_keeps_a_15_year_old_out(rating: Any) -> None:
    m = rated(rating)
    assert build_facts(m, PUBLIC, TEEN)["avatar"]["adult_content"] is True
    d = decide(POLICY, m, PUBLIC, TEEN, "download")
    assert (d.allowed, d.rule) == (False, "adult-content-needs-verified-adult")
    assert decide(POLICY, m, PUBLIC, Claims(subject="adam", verified_age=30), "download")


@pytest.mark.parametrize("rating", ["weird", "", [], True, {"system": "x"}, 99, -1, 12.5, ["G", None],
                                    ["G"] * 65], ids=repr)
def test_unknown_ratings_read_as_the_restrictive_value(rating: Any) -> None:
    assert min_age(rating) == 18
    d = decide(POLICY, rated(rating), PUBLIC, TEEN, "download")
    assert not d.allowed


@pytest.mark.parametrize(("rating", "age"), [
    ("PEGI 16", 16), ("pegi16", 16), ("R15", 15), ("r-15", 15), ("T", 13), ("Teen", 13), ("M", 17),
    ("PG-13", 13), ("CERO C", 15), ("cero-b", 12), ("E10+", 10), ("16+", 16), ("age 12", 12), (12, 12),
])
def test_rating_systems_give_their_minimum_age(rating: Any, age: int) -> None:
    assert min_age(rating) == age
    m = rated(rating)
    below = decide(POLICY, m, PUBLIC, Claims(subject="kid", verified_age=age - 1), "download")
    assert (below.allowed, below.rule) == (False, "rating-needs-verified-age")
    assert not decide(POLICY, m, PUBLIC, Claims(subject="anon"), "download")  # no verified age
    assert decide(POLICY, m, PUBLIC, Claims(subject="kid", verified_age=age), "download")


@pytest.mark.parametrize("rating", ["Everyone", "all ages", "G", "E", "PEGI 3", "CERO A", 0, "SFW"], ids=repr)
def test_all_ages_ratings_and_no_rating_ask_for_nothing(rating: Any) -> None:
    assert min_age(rating) <= 3
    assert decide(POLICY, rated(rating), PUBLIC, TEEN, "download")
    assert min_age(None) == 0


@pytest.mark.parametrize("subject", ["", "   ", "\t", "\x00", "a\nb"], ids=repr)
def test_empty_or_control_subject_is_not_authenticated(subject: str) -> None:
    m = rated("Everyone")
    owned_by_blank = AccessSettings(mode="private", owner=subject, allow=[subject])
    claims = Claims(subject=subject)
    facts = build_facts(m, owned_by_blank, claims)["requester"]
    assert (facts["authenticated"], facts["is_owner"], facts["allowed"]) == (False, False, False)
    d = decide(POLICY, m, owned_by_blank, claims, "download")
    assert (d.allowed, d.rule) == (False, "private-avatar")


def test_non_string_subject_is_refused_by_the_claims_model() -> None:
    with pytest.raises(ValueError):
        Claims.model_validate({"subject": 7})
    with pytest.raises(ValueError):
        Claims.model_validate({"licenses": [42]})


def test_integer_avatar_id_does_not_match_a_licence_for_its_string() -> None:
    gated = AccessSettings(mode="gated", owner="alice")
    holder = Claims(subject="lee", verified_age=30, licenses=["42"])
    as_int = rated("Everyone", avatar_id=42)
    facts = build_facts(as_int, gated, holder)
    assert facts["avatar"]["id"] == 42 and facts["requester"]["licensed"] is False
    d = decide(POLICY, as_int, gated, holder, "download")
    assert (d.allowed, d.rule) == (False, "gated-avatar")
    assert decide(POLICY, rated("Everyone", avatar_id="42"), gated, holder, "download")


def test_policy_comparisons_keep_types() -> None:
    from arfsec.policy import evaluate, parse_policy

    policy = parse_policy(b'''{"version": 1, "name": "t", "default_reason": "no", "rules": [
        {"id": "by-id", "effect": "allow", "actions": ["download"], "reason": "listed",
         "when": [{"fact": "avatar.id", "op": "in", "value": ["42", "43"]}]},
        {"id": "flag", "effect": "allow", "actions": ["animate"], "reason": "one",
         "when": [{"fact": "avatar.age", "op": "eq", "value": true}]}]}''', fmt="json")
    for action, m in (("download", rated("G", avatar_id=42)), ("animate", rated("G").model_copy(update={"age": 1}))):
        assert not evaluate(policy, build_facts(m, PUBLIC, Claims(subject="x")), action).allowed
    assert evaluate(policy, build_facts(rated("G", avatar_id="42"), PUBLIC, Claims(subject="x")), "download").allowed
