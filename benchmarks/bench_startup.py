"""Whole-process start-up of `arf` commands against `python -c pass`, in one run.

    .venv/bin/python benchmarks/bench_startup.py [--repeat 15] [--bytecode]

Every command runs as users run it (the venv's `arf` script), with PYTHONDONTWRITEBYTECODE=1
as on our machines, in a temporary ARFSEC_HOME holding one key and one trusted key, on a
small package (`arf sample --vertices 300`, ~0.4 MiB). Runs are interleaved (one of each
command per round), so a machine whose load changes affects every row alike; the table gives
each median, its ratio to the baseline's median in the same run, and the verdict against
PERF.md's budget of 100 ms (whole process, median). The budget is absolute: the machine's load
moves every row, so read the verdicts of a run whose `python -c pass` is near its idle ~20 ms
(with the project installed as `make` installs it: a path entry, not setuptools' import hook,
docs/dependencies.md).

Baselines in the same run: `python -c pass`, `python -c "import click"` (the CLI layer's
floor) and `python -c "import typer"` (what the CLI used before; docs/dependencies.md).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import machine_speed  # benchmarks run as scripts from this directory

BIN = Path(sys.executable).parent
BUDGET_MS = 100.0


def _commands(pkg: Path) -> list[tuple[str, list[str]]]:
    arf = str(BIN / "arf")
    return [
        ("arf --help", [arf, "--help"]),
        ("arf -h", [arf, "-h"]),
        ("arf --version", [arf, "--version"]),
        ("arf --version --json", [arf, "--version", "--json"]),
        ("arf verify --help", [arf, "verify", "--help"]),
        ("arf keys --help", [arf, "keys", "--help"]),
        ("arf keys list", [arf, "keys", "list"]),
        ("arf keys list --json", [arf, "keys", "list", "--json"]),
        ("arf trust list", [arf, "trust", "list"]),
        ("arf policy show-default", [arf, "policy", "show-default"]),
        ("arf schema", [arf, "schema"]),
        ("arf inspect small.arf", [arf, "inspect", str(pkg)]),
        ("arf validate small.arf", [arf, "validate", str(pkg)]),
        ("arf verify small.arf", [arf, "verify", str(pkg), "--trust", "alice"]),
    ]


def _time(argv: list[str], env: dict[str, str]) -> float:
    t = time.perf_counter()
    subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--before", type=Path, help="Another `arf` (e.g. main's .venv/bin/arf, on typer) measured "
                    "in the same rounds, for before/after figures.")
    ap.add_argument("--bytecode", action="store_true", help="Let Python write and use bytecode (no "
                    "PYTHONDONTWRITEBYTECODE).")
    args = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        home = Path(tmp) / "home"
        env = {**os.environ, "ARFSEC_HOME": str(home), "ARFSEC_PASSPHRASE": "bench passphrase"}
        env.pop("ARFSEC_DEBUG", None)
        if not args.bytecode:
            env["PYTHONDONTWRITEBYTECODE"] = "1"
        pkg = Path(tmp) / "small.arf"
        arf = str(BIN / "arf")
        subprocess.run([arf, "sample", "--vertices", "300", "-o", str(pkg)], env=env, check=True,
                       stdout=subprocess.DEVNULL)
        subprocess.run([arf, "keys", "generate", "alice"], env=env, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        subprocess.run([arf, "sign", str(pkg), "--key", "alice", "--name", "alice/small", "--version", "1.0.0"],
                       env=env, check=True, stdout=subprocess.DEVNULL)
        pub = Path(tmp) / "alice.pem"
        pub.write_bytes(subprocess.run([arf, "keys", "export", "alice"], env=env, check=True,
                                       capture_output=True).stdout)
        subprocess.run([arf, "trust", "add", str(pub)], env=env, check=True, stdout=subprocess.DEVNULL)
        env.pop("ARFSEC_PASSPHRASE")
        rows: list[tuple[str, list[str]]] = [
            ("python -c pass", [py, "-c", "pass"]),
            ("python -c 'import click'", [py, "-c", "import click"]),
        ]
        if shutil.which("typer", path=str(BIN)) or (BIN.parent / "lib").exists():
            rows.append(("python -c 'import typer'", [py, "-c", "import typer"]))
        rows += _commands(pkg)
        if args.before is not None:
            other = [(f"before: {name}", [str(args.before), *argv[1:]]) for name, argv in _commands(pkg)
                     if name in ("arf --help", "arf --version", "arf verify --help", "arf keys list",
                                 "arf policy show-default")]
            rows += other
        times: dict[str, list[float]] = {name: [] for name, _ in rows}
        for _name, argv in rows:  # warm the page cache once
            _time(argv, env)
        for _ in range(args.repeat):
            for name, argv in rows:
                times[name].append(_time(argv, env))
    base = statistics.median(times["python -c pass"]) * 1000
    print(machine_speed())
    print(f"start-up, whole process, median of {args.repeat} interleaved runs "
          f"({'bytecode allowed' if args.bytecode else 'PYTHONDONTWRITEBYTECODE=1'}; {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f})")
    print(f"{'command':<28} {'median ms':>10} {'min ms':>8} {'x pass':>7}  budget ({BUDGET_MS:.0f} ms median)")
    for name, _ in rows:
        med = statistics.median(times[name]) * 1000
        ratio = med / base
        verdict = "" if name.startswith("python") else ("ok" if med <= BUDGET_MS else "over")
        print(f"{name:<28} {med:10.1f} {min(times[name]) * 1000:8.1f} {ratio:7.2f}  {verdict}")


if __name__ == "__main__":
    main()
