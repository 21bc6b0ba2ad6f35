"""Declarative policies: rules of predicates over facts, deny by default.

A policy is data (JSON or TOML), so a registry operator can read and change it without
code. Rules are evaluated deny-overrides: a matching `deny` rule wins over any `allow`,
an `allow` is needed for anything to pass, and no matching rule means deny. Every
decision names the rule that decided it and says why in words.

```toml
default_reason = "no rule allows this"
[[rules]]
id = "owner-may-do-anything"
effect = "allow"
actions = ["*"]
reason = "the requester owns the avatar"
when = [{ fact = "requester.subject", op = "eq", ref = "avatar.owner" }]
```
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["ACTIONS", "Op", "Policy", "Predicate", "Rule"]

#: What a requester can ask for (the policy test table's columns).
ACTIONS = ("read-metadata", "download", "get-key", "animate", "redistribute", "modify")

Op = Literal["eq", "ne", "in", "not_in", "contains", "not_contains", "intersects", "gt", "gte", "lt", "lte",
             "exists", "missing", "true", "false"]
_NEEDS_OPERAND = {"eq", "ne", "in", "not_in", "contains", "not_contains", "intersects", "gt", "gte", "lt", "lte"}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Predicate(_Strict):
    """`fact op value`, or `fact op ref` where `ref` names another fact (owner == subject)."""

    fact: str
    op: Op
    value: Any = None
    ref: str | None = None

    @model_validator(mode="after")
    def _operand(self) -> Predicate:
        has_value = "value" in self.model_fields_set
        if self.op in _NEEDS_OPERAND and not has_value and self.ref is None:
            raise ValueError(f"op {self.op!r} needs a value or a ref")
        if has_value and self.ref is not None:
            raise ValueError("give value or ref, not both")
        return self


class Rule(_Strict):
    id: str = Field(min_length=1)
    effect: Literal["allow", "deny"]
    actions: list[str] = Field(min_length=1)
    reason: str = Field(min_length=1)
    #: All must hold for the rule to match.
    when: list[Predicate] = Field(default_factory=list)
    #: Any holding keeps the rule from matching (an exception to it).
    unless: list[Predicate] = Field(default_factory=list)

    @model_validator(mode="after")
    def _known_actions(self) -> Rule:
        for a in self.actions:
            if a != "*" and a not in ACTIONS:
                raise ValueError(f"unknown action {a!r}; known: {', '.join(ACTIONS)}")
        return self

    def covers(self, action: str) -> bool:
        return "*" in self.actions or action in self.actions


class Policy(_Strict):
    version: Literal[1] = 1
    name: str = "policy"
    default_reason: str = "no rule allows this action (deny by default)"
    rules: list[Rule]

    @model_validator(mode="after")
    def _unique_ids(self) -> Policy:
        seen: set[str] = set()
        for r in self.rules:
            if r.id in seen:
                raise ValueError(f"rule id {r.id!r} is used twice")
            seen.add(r.id)
        return self
