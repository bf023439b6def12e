"""The lazy tables: every entry imports to a class that builds itself; a module:Class name plugs in; names derive."""

from __future__ import annotations

import subprocess
import sys

import pytest

from plugnav.cli import build_parser
from plugnav.config import CHOICES, ConfigError, apply_overrides
from plugnav.config import Config as PlugnavConfig
from plugnav.tables import AGENTS, EXECUTORS, SIMULATORS, STRATEGIES, TABLES, VLM_BACKENDS, resolve

# Which package each kind lives in: the import-linter contracts keep heavy imports inside these.
PACKAGES = {
    "simulator": "plugnav.sim.",
    "VLM backend": "plugnav.vlm.",
    "agent": "plugnav.agent.",
    "strategy": "plugnav.agent.",
    "expert": "plugnav.train.",
    "executor": "plugnav.eval.",
}


@pytest.mark.parametrize("kind", list(TABLES))
def test_every_entry_lives_in_its_package_and_builds_itself(kind: str) -> None:
    for name, entry in TABLES[kind].items():
        assert entry.target.startswith(PACKAGES[kind]), f"{kind} {name}: {entry.target}"
        cls = resolve(TABLES[kind], name, key=kind)
        assert callable(getattr(cls, "from_config", None)), f"{entry.target} has no from_config"
        if kind == "simulator":
            assert "rgb" in cls.provides
        if kind in ("agent", "strategy"):
            assert isinstance(cls.requires, frozenset)
        if kind == "executor":
            assert callable(getattr(cls, "run", None)), f"{entry.target} has no run(request)"


def test_every_strategy_of_plugnav_has_an_expert_to_label_its_export() -> None:
    from plugnav.tables import EXPERTS

    assert list(EXPERTS) == list(STRATEGIES)


def test_importing_the_tables_imports_no_backend() -> None:
    heavy = "('plugnav.sim', 'plugnav.vlm', 'plugnav.agent', 'torch', 'miniworld')"
    loaded = f"sorted(m for m in sys.modules if m.startswith({heavy}))"
    code = f"import sys, plugnav.tables, plugnav.config, plugnav.cli; print({loaded})"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]"


def test_config_choices_and_cli_choices_come_from_the_tables() -> None:
    assert CHOICES == {
        "sim.backend": SIMULATORS,
        "vlm.backend": VLM_BACKENDS,
        "agent.kind": AGENTS,
        "agent.strategy": STRATEGIES,
        "run.executor": EXECUTORS,
    }
    eval_parser = build_parser()._subparsers._group_actions[0].choices["eval"]  # type: ignore[union-attr]
    choices = {a.dest: a.choices for a in eval_parser._actions if a.choices}
    assert list(choices["sim"]) == list(SIMULATORS) and list(choices["agent"]) == list(AGENTS)
    assert list(choices["strategy"]) == list(STRATEGIES) and list(choices["vlm"]) == list(VLM_BACKENDS)
    assert list(choices["executor"]) == list(EXECUTORS)


def test_an_unknown_name_is_an_error_naming_the_key_and_the_known_names() -> None:
    with pytest.raises(ConfigError, match=r"'sim\.backend' must be one of house, habitat, habitat-lab"):
        apply_overrides(PlugnavConfig(), {"sim.backend": "unity"})
    with pytest.raises(ConfigError, match=r"agent\.strategy: cannot import 'no_such_module'"):
        resolve(STRATEGIES, "no_such_module:Strategy", key="agent.strategy")
    with pytest.raises(ConfigError, match=r"'plugnav.tables' has no 'Nope'"):
        resolve(STRATEGIES, "plugnav.tables:Nope", key="agent.strategy")


def test_a_table_line_is_all_a_new_strategy_needs(monkeypatch: pytest.MonkeyPatch) -> None:
    from plugnav.eval.components import agent_class
    from plugnav.tables import Entry

    monkeypatch.setitem(STRATEGIES, "two-calls", Entry("tests.integration.two_call_strategy:TwoCallStrategy", "test"))  # type: ignore[index]
    config = apply_overrides(PlugnavConfig(), {"agent.strategy": "two-calls"})
    assert agent_class(config).__name__ == "TwoCallStrategy"


def test_a_table_backed_flag_takes_a_module_class_and_refuses_other_names(capsys: pytest.CaptureFixture[str]) -> None:
    args = build_parser().parse_args(["eval", "--strategy", "my_pkg.mod:Strategy", "--out", "runs/x"])
    assert args.strategy == "my_pkg.mod:Strategy"
    with pytest.raises(SystemExit) as refused:
        build_parser().parse_args(["eval", "--strategy", "seeds", "--out", "runs/x"])
    assert refused.value.code == 2 and "invalid choice: 'seeds'" in capsys.readouterr().err
