"""Evaluate a policy: facts in, a decision with its rule and reason out. No I/O.

Deny-overrides: the first matching `deny` rule decides; otherwise the first matching
`allow`; otherwise the policy's default deny. Comparisons against a missing fact are
false, so a rule never fires on information nobody supplied.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from arfsec._internal import strictjson
from arfsec.errors import MalformedError
from arfsec.policy.rules import ACTIONS, Policy, Predicate, Rule

__all__ = ["Decision", "default_policy", "evaluate", "load_policy", "parse_policy"]

_MISSING = object()


@dataclass(frozen=True)
class Decision:
    allowed: bool
    action: str
    rule: str  # id of the deciding rule, or "default-deny"
    reason: str
    #: Every rule that matched, in order, for explanations.
    matched: list[str] = field(default_factory=list)

    def __bool__(self) -> bool:
        return self.allowed

    def to_dict(self) -> dict[str, Any]:
        return {"allowed": self.allowed, "action": self.action, "rule": self.rule, "reason": self.reason,
                "matched": list(self.matched)}


def _lookup(facts: dict[str, Any], path: str) -> Any:
    cur: Any = facts
    for part in path.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return _MISSING
        cur = cur[part]
    return cur


def _holds(p: Predicate, facts: dict[str, Any]) -> bool:
    value = _lookup(facts, p.fact)
    if p.op == "exists":
        return value is not _MISSING and value is not None
    if p.op == "missing":
        return value is _MISSING or value is None
    if value is _MISSING or value is None:
        return False
    if p.op == "true":
        return value is True
    if p.op == "false":
        return value is False
    operand = _lookup(facts, p.ref) if p.ref is not None else p.value
    if operand is _MISSING or operand is None:
        return False
    try:
        match p.op:
            case "eq":
                return _same(value, operand)
            case "ne":
                return not _same(value, operand)
            case "in":
                return _member(value, operand)
            case "not_in":
                return not _member(value, operand)
            case "contains":
                return _member(operand, value)
            case "not_contains":
                return not _member(operand, value)
            case "intersects":
                return isinstance(value, list) and isinstance(operand, list) and any(
                    _member(v, operand) for v in value)
            case "gt":
                return bool(value > operand)
            case "gte":
                return bool(value >= operand)
            case "lt":
                return bool(value < operand)
            case _:  # "lte"; the Op literal leaves nothing else
                return bool(value <= operand)
    except TypeError:
        return False  # mismatched types never satisfy a rule


def _kind(v: Any) -> type:
    # Python has 1 == 1.0 == True and nothing else equal across types; a policy keeps numbers
    # together but never a boolean with a number, nor a number with its string.
    return bool if isinstance(v, bool) else float if isinstance(v, int | float) else type(v)


def _same(a: Any, b: Any) -> bool:
    """Equality with types: the integer 42 is not the id "42", True is not 1."""
    return _kind(a) is _kind(b) and bool(a == b)


def _member(item: Any, container: Any) -> bool:
    if isinstance(container, str):
        return isinstance(item, str) and item in container  # a substring, as before
    if isinstance(container, list | tuple | set | frozenset):
        return any(_same(item, c) for c in container)
    return False


def _matches(rule: Rule, facts: dict[str, Any], action: str) -> bool:
    return (rule.covers(action) and all(_holds(p, facts) for p in rule.when)
            and not any(_holds(p, facts) for p in rule.unless))


def evaluate(policy: Policy, facts: dict[str, Any], action: str) -> Decision:
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; known: {', '.join(ACTIONS)}")
    matched = [r for r in policy.rules if _matches(r, facts, action)]
    ids = [r.id for r in matched]
    for r in matched:
        if r.effect == "deny":
            return Decision(False, action, r.id, r.reason, ids)
    for r in matched:
        if r.effect == "allow":
            return Decision(True, action, r.id, r.reason, ids)
    return Decision(False, action, "default-deny", policy.default_reason, ids)


def parse_policy(data: bytes, *, fmt: str, where: str = "policy") -> Policy:
    """A policy from JSON (strict I-JSON) or TOML bytes; `MalformedError` names the problem."""
    try:
        obj = tomllib.loads(data.decode("utf-8")) if fmt == "toml" else strictjson.loads(data)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise MalformedError(f"{where}: not valid TOML ({e})") from None
    try:
        return Policy.model_validate(obj)
    except ValidationError as e:
        first = e.errors(include_url=False)[0]
        loc = ".".join(str(x) for x in first["loc"])
        raise MalformedError(f"{where}: {loc}: {first['msg']}") from None


def load_policy(path: str | Path) -> Policy:
    p = Path(path)
    fmt = "toml" if p.suffix.lower() == ".toml" else "json"
    return parse_policy(p.read_bytes(), fmt=fmt, where=str(p))


def default_policy() -> Policy:
    """The policy a registry uses unless told otherwise (`arfsec/policy/default.toml`)."""
    data = resources.files("arfsec.policy").joinpath("default.toml").read_bytes()
    return parse_policy(data, fmt="toml", where="default policy")
