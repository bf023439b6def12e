"""Mutation scores per module from a finished ``mutmut run``, with the accepted equivalent mutants taken out.

Reads mutmut's per-file results (``mutants/<path>.meta``) and the table of accepted equivalent mutants in
``docs/testing.md`` (rows ``| `mutant name` | `mutated line` | why |``). A listed mutant counts as equivalent
only while it still survives and its mutated line is still the one listed: mutmut numbers mutants in source
order, so an edit of the module can move a name onto another mutant, and that one must be judged again.

Score = killed / (mutants - accepted equivalents). A mutant without any test, a suspicious one and a
surviving one all count against the score; a timeout counts as killed (the tests noticed: they hung).

Usage: ``python tools/mutation_scores.py`` after ``mutmut run`` (``make mutation`` runs both). Exit status
1 when a module is under its target.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MUTANTS = REPO / "mutants"
DOC = REPO / "docs" / "testing.md"
MUTMUT = Path(sys.executable).with_name("mutmut")

# module -> target score (fraction of non-equivalent mutants killed)
TARGETS: dict[str, float] = {
    "src/plugnav/scoring/metrics.py": 0.90,
    "src/plugnav/agent/parsing.py": 0.90,
    "src/plugnav/scoring/records.py": 0.80,
    "src/plugnav/eval/run_folder.py": 0.80,
    "src/plugnav/scoring/summary.py": 0.80,
    "src/plugnav/data/r2r.py": 0.80,
}

KILLED = {1, 3}  # a test failed; 3: pytest's internal error, also a failure caused by the mutant
TIMEOUT = {36, 24, -24, 152, 255}  # the tests ran past the limit (SIGXCPU)
SURVIVED = {0}
NO_TESTS = {5, 33}
_ROW = re.compile(r"^\|\s*`(?P<name>[\w.]+__mutmut_\d+)`\s*\|\s*`(?P<line>(?:[^`]|``)*)`\s*\|")


@dataclass
class ModuleScore:
    path: str
    killed: list[str] = field(default_factory=list)
    survived: list[str] = field(default_factory=list)
    no_tests: list[str] = field(default_factory=list)
    other: list[str] = field(default_factory=list)  # suspicious, segfault, not checked, skipped
    equivalent: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        return len(self.killed) + len(self.survived) + len(self.no_tests) + len(self.other) + len(self.equivalent)

    @property
    def score(self) -> float:
        judged = self.total - len(self.equivalent)
        return len(self.killed) / judged if judged else 1.0


def accepted_equivalents(doc: Path = DOC) -> dict[str, str]:
    """Mutant name -> the mutated line it was accepted with, from the table in ``docs/testing.md``."""
    rows: dict[str, str] = {}
    for line in doc.read_text(encoding="utf-8").splitlines():
        match = _ROW.match(line.replace("\\|", "|"))
        if match:
            rows[match["name"]] = match["line"].strip()
    return rows


def mutated_lines(name: str) -> list[str]:
    """The ``+`` lines of ``mutmut show NAME``, stripped."""
    shown = subprocess.run([str(MUTMUT), "show", name], capture_output=True, text=True, cwd=REPO, check=True).stdout
    return [line[1:].strip() for line in shown.splitlines() if line.startswith("+") and not line.startswith("+++")]


def collect(targets: dict[str, float], equivalents: dict[str, str]) -> tuple[list[ModuleScore], list[str]]:
    scores: list[ModuleScore] = []
    stale: list[str] = []
    seen: dict[str, int | None] = {}
    for path in targets:
        meta = MUTANTS / f"{path}.meta"
        if not meta.is_file():
            raise SystemExit(f"{meta}: no mutmut results for {path}; run `mutmut run` first (make mutation)")
        module = ModuleScore(path)
        for name, code in sorted(json.loads(meta.read_text())["exit_code_by_key"].items()):
            seen[name] = code
            if code in KILLED or code in TIMEOUT:
                module.killed.append(name)
            elif code in SURVIVED and name in equivalents and equivalents[name] in mutated_lines(name):
                module.equivalent.append(name)
            elif code in SURVIVED:
                module.survived.append(name)
            elif code in NO_TESTS:
                module.no_tests.append(name)
            else:
                module.other.append(f"{name} (exit code {code})")
        scores.append(module)
    for name, line in equivalents.items():
        if name not in seen:
            stale.append(f"{name}: no such mutant any more")
        elif seen[name] is None:
            stale.append(f"{name}: not checked in the last run")
        elif seen[name] not in SURVIVED:
            stale.append(f"{name}: no longer survives (exit code {seen[name]}); take it off the list")
        elif not any(name in module.equivalent for module in scores):
            stale.append(f"{name}: listed with `{line}`, but that is not its change any more; judge it again")
    return scores, stale


def main() -> int:
    scores, stale = collect(TARGETS, accepted_equivalents())
    failed = False
    print(f"{'module':<32} {'killed/judged':>14} {'score':>7} {'target':>7}  survived  no tests  equivalent  total")
    for module in scores:
        target = TARGETS[module.path]
        judged = module.total - len(module.equivalent)
        mark = "" if module.score >= target else "  BELOW TARGET"
        failed |= module.score < target
        print(
            f"{module.path.removeprefix('src/plugnav/'):<32} {len(module.killed):>6}/{judged:<7} {module.score:>7.1%}"
            f" {target:>7.0%}  {len(module.survived):>8}  {len(module.no_tests):>8}  {len(module.equivalent):>10}"
            f"  {module.total:>5}{mark}"
        )
    for module in scores:
        for kind, names in (("survived", module.survived), ("no tests", module.no_tests), ("other", module.other)):
            for name in names:
                print(f"  {kind}: {name}")
    for line in stale:
        print(f"  stale equivalent: {line}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
