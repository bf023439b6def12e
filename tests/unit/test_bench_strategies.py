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
