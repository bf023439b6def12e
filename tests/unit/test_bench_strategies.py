"""The bench's strategies section: its name, its rows in the table."""

from __future__ import annotations

from plugnav.bench import SECTIONS, format_bench, parse_sections
from plugnav.bench.strategies import STEP_LIMITS, strategy_rows


def test_the_section_is_selectable() -> None:
    assert "strategies" in SECTIONS
    assert parse_sections("strategies") == ("strategies",)


def test_every_strategy_has_sr_decisions_and_calls_per_metre_at_both_limits() -> None:
    keys = [key for key, _, _ in strategy_rows()]
    for name in ("oracle", "waypoints_oracle", "seed_blind", "waypoints_blind", "seed_tiny", "waypoints_tiny"):
        for limit in STEP_LIMITS:
            for measure in ("sr", "decisions", "calls_per_m"):
                assert f"strategy_{name}_{measure}_{limit}" in keys
    table = format_bench({"strategy_waypoints_oracle_sr_500": 0.85, "strategy_seed_tiny_calls_per_m_50": None})
    assert "waypoints-oracle: SR at 500 steps" in table and "85%" in table
    assert "seed, tiny model: model calls/m, 50 steps" in table and "unknown" in table


def test_each_run_gets_its_own_backend_and_the_model_runs_the_checkpoint(monkeypatch, tmp_path) -> None:
    import types

    from plugnav.bench import strategies
    from plugnav.eval import evaluation

    configs = []

    def evaluate(config, folder, **kwargs):
        configs.append(config)
        return types.SimpleNamespace(summary={"success": 0.5, "decisions": 2.0, "model_calls_per_m": 1.0})

    monkeypatch.setattr(evaluation, "evaluate", evaluate)
    out = strategies.measure_strategies(
        tmp_path / "tiny", episodes=3, model_episodes=1, model_limits=(50,), max_new_tokens=8, say=lambda line: None
    )
    runs = {(c.agent.kind, c.agent.strategy, c.vlm.backend, c.run.max_steps): c for c in configs}
    assert ("vlm", "waypoints", "random", 500) in runs and ("vlm", "seed", "random", 50) in runs
    assert runs[("vlm", "seed", "hf", 50)].vlm.model == str(tmp_path / "tiny")
    assert runs[("vlm", "seed", "hf", 50)].run.episodes == "embedded:val_unseen:1"
    assert runs[("waypoints-oracle", "seed", "hf", 500)].run.episodes == "embedded:val_unseen:3"
    assert len(configs) == 2 + 4 * 2  # the model strategies at 50 steps, the model-free runs at 50 and 500
    assert out["strategy_waypoints_blind_sr_500"] == 0.5
