"""Policy engine: declarative rules over avatar metadata, licence, access and claims.

```python
from arfsec.policy import AccessSettings, Claims, default_policy, decide
decision = decide(default_policy(), document.metadata, AccessSettings(mode="public", owner="alice"),
                  Claims(subject="bob", verified_age=30), "animate")
decision.allowed, decision.rule, decision.reason
```

The same engine runs in the registry (download, key release) and locally (`Animator`
refuses to animate when the policy denies the consumer: `PolicyGate`). Facts in, a
decision out: no I/O, no clock.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from arfsec._internal import strictjson
from arfsec.errors import MalformedError, PolicyDenied, UsageError
from arfsec.model import Metadata
from arfsec.policy.engine import Decision, default_policy, evaluate, load_policy, parse_policy
from arfsec.policy.facts import LICENSE_DEFAULTS, USES, AccessSettings, Claims, build_facts
from arfsec.policy.rules import ACTIONS, Policy, Predicate, Rule

__all__ = [
    "ACTIONS",
    "LICENSE_DEFAULTS",
    "USES",
    "AccessSettings",
    "Claims",
    "Decision",
    "Policy",
    "PolicyGate",
    "Predicate",
    "Rule",
    "build_facts",
    "decide",
    "default_policy",
    "evaluate",
    "load_policy",
    "load_request",
    "parse_policy",
]


def load_request(
    claims: str | os.PathLike[str],
    access: str = "private",
    owner: str | None = None,
    allow: Sequence[str] = (),
    policy: str | os.PathLike[str] | None = None,
) -> tuple[Policy, AccessSettings, Claims]:
    """The policy (default: arfsec's), the access settings and the claims file of one request.

    Raises `UsageError` for a missing claims file and `MalformedError` naming the member
    that is wrong (claims refuse unknown members: a client cannot add facts).
    """
    path = Path(claims)
    if not path.is_file():
        raise UsageError(f"{path} not found")
    try:
        req = Claims.model_validate(strictjson.loads(path.read_bytes()))
        settings = AccessSettings.model_validate({"mode": access, "owner": owner, "allow": list(allow)})
    except ValidationError as e:
        first = e.errors(include_url=False)[0]
        raise MalformedError(f"{'.'.join(str(x) for x in first['loc'])}: {first['msg']}") from None
    return (load_policy(Path(policy)) if policy is not None else default_policy()), settings, req


def decide(policy: Policy, metadata: Metadata, access: AccessSettings, claims: Claims, action: str) -> Decision:
    return evaluate(policy, build_facts(metadata, access, claims), action)


class PolicyGate:
    """`Animator(avatar, gate=PolicyGate(...))`: refuses to animate what the policy denies."""

    def __init__(self, policy: Policy, access: AccessSettings, claims: Claims, action: str = "animate") -> None:
        self.policy, self.access, self.claims, self.action = policy, access, claims, action
        self.last: Decision | None = None

    def check(self, avatar: Any) -> None:
        if avatar.metadata is None:
            raise PolicyDenied(self.action, "no-metadata", "the avatar carries no metadata to decide on")
        decision = decide(self.policy, avatar.metadata, self.access, self.claims, self.action)
        self.last = decision
        if not decision.allowed:
            raise PolicyDenied(decision.action, decision.rule, decision.reason)
