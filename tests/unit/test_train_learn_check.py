"""The learning check's paired tests and behaviour table, on runs of the baselines on a plane."""

from __future__ import annotations

from pathlib import Path

from plugnav.agent.baselines import ForwardAgent, ZeroAgent
from plugnav.config import build_config
from plugnav.eval.components import Components
from plugnav.eval.evaluation import evaluate
from plugnav.eval.run_folder import read_records
from plugnav.testing import PlaneSimulator
from plugnav.train.learn_check import binomial_two_sided, paired, report


def test_the_exact_binomial_test_matches_hand_counts() -> None:
    assert binomial_two_sided(0, 5) == 2 / 32
    assert binomial_two_sided(5, 10) == 1.0
    assert binomial_two_sided(1, 6) == 2 * (1 + 6) / 64
    assert binomial_two_sided(0, 0) == 1.0


def _run(tmp_path: Path, name: str, agent) -> Path:
    config = build_config(overrides={"run.episodes": "embedded:val_unseen:4", "run.max_steps": 6, "agent.kind": name})
    components = Components(simulator=lambda c: PlaneSimulator(), model=lambda c: None, agent=lambda c, s, m: agent)
    evaluate(config, tmp_path / name, components=components, progress=False)
    return tmp_path / name


def test_paired_comparison_counts_episodes_and_the_table_shows_behaviour(tmp_path: Path) -> None:
    zero, forward = _run(tmp_path, "zero", ZeroAgent()), _run(tmp_path, "forward", ForwardAgent())
    result = paired(read_records(forward), read_records(zero))
    assert result.episodes == 4
    assert result.closer + result.farther <= 4 and result.closer + result.farther > 0
    text = report(forward, [zero])
    assert "| zero | 4 |" in text
    assert "| forward | 24 | 100 / 0 / 0 / 0 |" in text
    assert "| zero | 4 | 0 / 0 / 0 / 100 | 0 | 4/4 | 1.0 |" in text
