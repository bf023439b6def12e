"""The ``strategies`` section of ``plugnav bench``: call efficiency and success per strategy at 50 and 500 steps.

Runs the oracle choosers (``oracle``: one primitive per decision; ``waypoints-oracle``: the waypoint proposals,
the one nearest the goal chosen), the blind chooser in each strategy's action space (``--vlm random``: a
random answer the reply schema allows) and the VLM strategies with the tiny checkpoint on the first episodes of
``embedded:val_unseen``, at Duan and Tang's 50 steps and VLN-CE's 500, and keeps from each run's summary the
success rate, decisions per episode and model calls per metre travelled. The tiny model's success says
nothing about navigation (its weights are random); its decisions and calls per metre show what each strategy
costs in model calls.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from plugnav.config import build_config

STEP_LIMITS = (50, 500)
MODEL_FREE: tuple[tuple[str, dict[str, Any]], ...] = (
    ("oracle", {"agent.kind": "oracle"}),
    ("waypoints_oracle", {"agent.kind": "waypoints-oracle"}),
    ("seed_blind", {"agent.kind": "vlm", "agent.strategy": "seed", "vlm.backend": "random"}),
    ("waypoints_blind", {"agent.kind": "vlm", "agent.strategy": "waypoints", "vlm.backend": "random"}),
)
"""The runs without a model to load: as many episodes as the oracles get."""
MODEL_STRATEGIES: tuple[tuple[str, dict[str, Any]], ...] = (
    ("seed_tiny", {"agent.kind": "vlm", "agent.strategy": "seed"}),
    ("waypoints_tiny", {"agent.kind": "vlm", "agent.strategy": "waypoints"}),
)
MEASURES = (("success", "sr"), ("decisions", "decisions"), ("model_calls_per_m", "calls_per_m"))


def measure_strategies(
    checkpoint: Path,
    *,
    episodes: int,
    model_episodes: int,
    model_limits: tuple[int, ...] = STEP_LIMITS,
    max_new_tokens: int,
    say: Callable[[str], None],
) -> dict[str, Any]:
    """``strategy_<name>_<measure>_<limit>`` for every run; the model strategies first (transformers before
    MiniWorld in one process)."""
    from plugnav.eval.evaluation import evaluate

    runs = [(name, o, model_episodes, model_limits) for name, o in MODEL_STRATEGIES]
    runs += [(name, o, episodes, STEP_LIMITS) for name, o in MODEL_FREE]
    out: dict[str, Any] = {"strategy_episodes": episodes, "strategy_model_episodes": model_episodes}
    for name, overrides, count, limits in runs:
        for limit in limits:
            say(f"strategies: {name}, {count} episodes, {limit} steps")
            config = build_config(
                overrides={
                    "run.episodes": f"embedded:val_unseen:{count}",
                    "run.max_steps": limit,
                    "run.save_frames": "off",
                    "vlm.backend": "hf",
                    "vlm.model": str(checkpoint),
                    "agent.max_new_tokens": max_new_tokens,
                    **overrides,
                }
            )
            with tempfile.TemporaryDirectory(prefix="plugnav-bench-strategy-") as folder:
                summary = evaluate(config, folder, command=["plugnav", "bench"], progress=False).summary
            for key, short in MEASURES:
                out[f"strategy_{name}_{short}_{limit}"] = summary.get(key)
    return out


def strategy_rows() -> list[tuple[str, str, str]]:
    """The bench table's rows of this section: (result key, label, format)."""
    rows = []
    labels = {"oracle": "oracle", "waypoints_oracle": "waypoints-oracle", "seed_blind": "seed, blind chooser",
              "waypoints_blind": "waypoints, blind chooser", "seed_tiny": "seed, tiny model",
              "waypoints_tiny": "waypoints, tiny model"}  # fmt: skip
    for name, label in labels.items():
        for limit in STEP_LIMITS:
            rows.append((f"strategy_{name}_sr_{limit}", f"{label}: SR at {limit} steps", "{:.0%}"))
            rows.append((f"strategy_{name}_decisions_{limit}", f"{label}: decisions/episode, {limit} steps", "{:.1f}"))
            rows.append((f"strategy_{name}_calls_per_m_{limit}", f"{label}: model calls/m, {limit} steps", "{:.2f}"))
    return rows
