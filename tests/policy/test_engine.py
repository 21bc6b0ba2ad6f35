import json

import pytest
from pydantic import ValidationError

from arfsec.errors import MalformedError, PolicyDenied
from arfsec.model import License, Metadata
from arfsec.policy import (
    LICENSE_DEFAULTS,
    AccessSettings,
    Claims,
    PolicyGate,
    build_facts,
    decide,
    default_policy,
    evaluate,
    parse_policy,
)

POLICY = default_policy()
PUBLIC = AccessSettings(mode="public", owner="alice")
ADULT = Claims(subject="adam", verified_age=30)


def meta(age=30, **license_):
    return Metadata(name="a", id="av-1", age=age, gender="f", license=License(**license_) if license_ else None)


def test_missing_licence_fields_read_as_most_restrictive():
    facts = build_facts(meta(), PUBLIC, ADULT)
    assert facts["license"] == LICENSE_DEFAULTS
    # onlyAuthor by default: nobody but the owner may perform as the avatar.
    assert not decide(POLICY, meta(), PUBLIC, ADULT, "animate")
    assert decide(POLICY, meta(), PUBLIC, Claims(subject="alice"), "animate")


@pytest.mark.parametrize(("use", "license_", "rule"), [
    ("commercial", {"commercialUsage": "personalNonProfit"}, "license-non-commercial"),
    ("corporate", {"commercialUsage": "personalProfit"}, "license-not-corporate"),
    ("violent", {}, "license-no-violent-use"),
    ("sexual", {}, "license-no-sexual-use"),
    ("political", {}, "license-no-political-use"),
    ("antisocial", {}, "license-no-antisocial-use"),
])
def test_intended_use_must_be_licensed(use, license_, rule):
    m = meta(avatarPermission="everyone", **license_)
    d = decide(POLICY, m, PUBLIC, Claims(subject="adam", verified_age=30, intended_use=[use]), "animate")
    assert (d.allowed, d.rule) == (False, rule)
    # The owner is not bound by their own licence.
    assert decide(POLICY, m, PUBLIC, Claims(subject="alice", intended_use=[use]), "animate")


def test_licence_that_allows_the_use_passes():
    m = meta(avatarPermission="everyone", commercialUsage="corporation")
    assert decide(POLICY, m, PUBLIC, Claims(subject="c", intended_use=["corporate"]), "animate")


def test_minor_or_unknown_age_avatar_is_never_for_sexual_use():
    for age in (15, -1):
        m = meta(age=age, avatarPermission="everyone", allowExcessivelySexualUsage=True)
        d = decide(POLICY, m, PUBLIC, Claims(subject="alice", intended_use=["sexual"]), "animate")
        assert (d.allowed, d.rule) == (False, "minor-avatar-sexual-use")  # not even the owner


def test_adult_content_rating_member():
    m = Metadata.model_validate({"name": "a", "id": "x", "age": 30, "gender": "f", "contentRating": "18+",
                                 "license": {"avatarPermission": "everyone"}})
    assert not decide(POLICY, m, PUBLIC, Claims(subject="mia", verified_age=16), "download")
    assert decide(POLICY, m, PUBLIC, Claims(subject="adam", verified_age=18), "download")


def test_claims_refuse_unknown_members_so_clients_cannot_add_facts():
    with pytest.raises(ValidationError):
        Claims.model_validate({"subject": "x", "age": 30})
    with pytest.raises(ValidationError):
        Claims.model_validate({"verified_age": "30"})


def test_every_decision_names_its_rule_and_matches():
    d = decide(POLICY, meta(avatarPermission="everyone"), PUBLIC, ADULT, "download")
    assert d.rule == "public-download" and "public-download" in d.matched
    assert d.to_dict()["allowed"] is True and bool(d) is True


def test_policy_files_are_validated():
    good = {"rules": [{"id": "r", "effect": "allow", "actions": ["download"], "reason": "ok"}]}
    p = parse_policy(json.dumps(good).encode(), fmt="json")
    facts = build_facts(meta(), PUBLIC, ADULT)
    assert evaluate(p, facts, "download").rule == "r"
    assert evaluate(p, facts, "animate").rule == "default-deny"
    bad = [
        {"rules": [{"id": "r", "effect": "allow", "actions": ["fly"], "reason": "x"}]},
        {"rules": [{"id": "r", "effect": "maybe", "actions": ["download"], "reason": "x"}]},
        {"rules": [{"id": "r", "effect": "allow", "actions": ["download"], "reason": "x"},
                   {"id": "r", "effect": "deny", "actions": ["download"], "reason": "y"}]},
        {"rules": [{"id": "r", "effect": "allow", "actions": ["download"], "reason": "x",
                    "when": [{"fact": "a", "op": "eq"}]}]},
        {"rules": [], "extra": 1},
    ]
    for obj in bad:
        with pytest.raises(MalformedError):
            parse_policy(json.dumps(obj).encode(), fmt="json")
    with pytest.raises(MalformedError, match="duplicate key"):
        parse_policy(b'{"rules": [], "rules": []}', fmt="json")
    with pytest.raises(MalformedError, match="TOML"):
        parse_policy(b"rules = [", fmt="toml")
    with pytest.raises(ValueError, match="unknown action"):
        evaluate(p, facts, "fly")


def test_comparisons_with_missing_facts_never_match():
    p = parse_policy(json.dumps({"rules": [
        {"id": "young", "effect": "deny", "actions": ["*"], "reason": "x",
         "when": [{"fact": "requester.verified_age", "op": "lt", "value": 18}]},
        {"id": "all", "effect": "allow", "actions": ["*"], "reason": "y"}]}).encode(), fmt="json")
    facts = build_facts(meta(), PUBLIC, Claims())
    assert evaluate(p, facts, "download").rule == "all"  # no age: the lt rule cannot fire...
    # ...which is why the default policy writes deny rules on derived booleans instead.
    assert facts["requester"]["adult"] is False


def test_policy_gate_stops_the_animator(small_sample):
    from arfsec.animator import Animator
    from arfsec.avatar import Avatar

    avatar = Avatar.load(small_sample)  # the sample's licence lets everyone perform
    Animator(avatar, gate=PolicyGate(POLICY, PUBLIC, Claims()))
    gate = PolicyGate(POLICY, PUBLIC, Claims(subject="bob", verified_age=30, intended_use=["corporate"]))
    with pytest.raises(PolicyDenied) as e:
        Animator(avatar, gate=gate)
    assert e.value.rule == "license-non-commercial" and e.value.exit_code == 5
    assert gate.last is not None and not gate.last.allowed
