"""Every bound on outside input lives in `arfsec.limits.Limits` (module constants may name a
field of DEFAULT_LIMITS, never a number of their own)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "arfsec"
CAP = re.compile(r"^(_?MAX_[A-Z0-9_]+)(?:, *_?MAX_[A-Z0-9_]+)* *(?::[^=]+)?= *(.+)$", re.M)
# Not bounds on outside input: format constants and internal tuning, each with its reason.
NOT_INPUT_CAPS = {
    ("stream/batch.py", "_MAX_PERIOD"),  # a search depth of the batch decoder, not a size
    ("stream/batch.py", "_MAX_HISTORY"),
    ("stream/live.py", "_MAX_DECODERS"),  # a cache of the live fast path: past it units still decode
    ("security/_hashing.py", "MAX_WORKERS"),  # threads, chosen by us
    ("security/protect.py", "MAX_SEGMENT"),  # the scheme's segment size range (ARF.md section 5)
    ("security/protect.py", "MAX_RECORDS"),  # a uint32 record index: the format's own bound
    ("container/inplace.py", "MAX_TAIL"),  # what the in-place writer rewrites: our own writes
}
NOT_INPUT_MODULES = {"stream/layout.py"}  # field widths of the AAU layout (ARF.md section 7), not caps


def test_no_cap_is_a_bare_number_outside_limits() -> None:
    offenders = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = str(path.relative_to(ROOT))
        if rel == "limits.py" or rel in NOT_INPUT_MODULES:
            continue
        for m in CAP.finditer(path.read_text()):
            if (rel, m.group(1)) in NOT_INPUT_CAPS or "DEFAULT_LIMITS" in m.group(2) or "limits." in m.group(2):
                continue
            offenders.append(f"{rel}: {m.group(0)}")
    assert not offenders, "move these bounds into arfsec.limits.Limits:\n" + "\n".join(offenders)
