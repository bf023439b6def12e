"""``summary.json``: the means of the episode metrics and the run's timing and token figures.

Always recomputed from ``episodes.jsonl`` (and ``config.json``), so a summary matches the records it came from.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from plugnav.scoring.breakdowns import breakdowns
from plugnav.scoring.calls import call_efficiency
from plugnav.scoring.metrics import aggregate
from plugnav.scoring.records import END_ERROR, EpisodeRecord, compute_metrics

# --- summary.json -----------------------------------------------------------------------------------


def summarize(records: Sequence[EpisodeRecord], config: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The run's summary: metric means (fractions 0-1 and metres), counts, timing and token figures.

    Metrics are recomputed from each record, so a summary always matches the records it came from.
    ``config`` is the nested config dict of the run (for the protocol and the privileged-stop flag).
    Episodes that ended in an error are counted (``errors``) but left out of the metric means, unless
    the run's ``run.score_errors`` says to score them (as failures).
    """
    ordered = sorted(records, key=lambda r: (r.index, r.episode_id))
    run = dict((config or {}).get("run", {}))
    dtw = dict((config or {}).get("metrics", {})).get("dtw", "exact")
    score_errors = bool(run.get("score_errors", False))
    scored = [r for r in ordered if r.has_goal and (score_errors or r.end_reason != END_ERROR)]
    summary: dict[str, Any] = dict(aggregate([compute_metrics(r, dtw=dtw) for r in scored]))
    summary["episodes"] = len(ordered)
    summary["errors"] = sum(r.end_reason == END_ERROR for r in ordered)
    summary["scored_episodes"] = len(scored)  # the episodes the metric means are over
    summary["score_errors"] = score_errors
    goal_free = sum(not r.has_goal for r in ordered)
    if goal_free:
        summary["unscored"] = (
            f"{goal_free} episode(s) have no goal (a test split): they have no metrics, "
            "and the metric means cover the other episodes only"
        )
    summary["breakdowns"] = breakdowns(scored)
    languages = Counter(r.language for r in ordered if r.language is not None)
    if languages:  # an RxR-CE run: its tables lead with nDTW, RxR's primary metric
        summary["languages"] = dict(sorted(languages.items()))
    summary["end_reasons"] = {reason: n for reason, n in Counter(r.end_reason for r in ordered).items()}
    summary.update(_timing(ordered))
    summary["stop_on_success"] = bool(run.get("stop_on_success", False))
    if summary["stop_on_success"]:
        summary["privileged"] = "stop_on_success: episodes were ended by the runner once within the success distance"
    summary["protocol"] = {
        "episodes_source": run.get("episodes"),
        "episodes": len(ordered),
        "max_steps": run.get("max_steps"),
        "scenes": len({r.scene_id for r in ordered}),
        "order": run.get("order", "file"),
        "dtw": dtw,  # nDTW/sDTW above: "exact", or "fastdtw" as VLN-CE (never above the exact values)
    }
    summary["ablation"] = ablation_summary(config or {})
    summary.update(call_efficiency(ordered))
    return summary


def ablation_summary(config: Mapping[str, Any]) -> dict[str, Any]:
    """The run's ``ablate`` section and whether it applied (only an agent that calls a model is shown anything)."""
    ablate = dict(config.get("ablate", {}))
    out: dict[str, Any] = {
        "vision": ablate.get("vision", "none"),
        "language": ablate.get("language", "none"),
        "seed": ablate.get("seed", 0),
    }
    active = out["vision"] != "none" or out["language"] != "none"
    kind = dict(config.get("agent", {})).get("kind", "vlm")
    out["applies"] = active and kind == "vlm"
    if active and not out["applies"]:
        out["note"] = f"agent.kind = {kind} calls no model: the ablation does not apply and changed nothing"
    return out


def _timing(records: Sequence[EpisodeRecord]) -> dict[str, float | None]:
    decisions = [d for r in records for d in r.decisions]
    steps = len(decisions)
    called = [d for d in decisions if d.calls]
    zero = 0.0 if steps else None
    busy_s = _union_length((r.started_at, r.started_at + r.wall_time_s) for r in records)
    prompt = [d.prompt_tokens for d in decisions if d.prompt_tokens is not None]
    completion = [d.completion_tokens for d in decisions if d.completion_tokens is not None]
    both = [
        d.prompt_tokens + d.completion_tokens
        for d in decisions
        if d.prompt_tokens is not None and d.completion_tokens is not None
    ]
    return {
        "mean_steps": steps / len(records) if records else None,
        "total_steps": steps,
        # Of the steps that asked the model, the share whose reply could not be used (0 when none asked).
        "parse_error_share": sum(d.parse_error is not None for d in called) / len(called) if called else zero,
        "prompt_tokens_per_step": sum(prompt) / len(prompt) if prompt else None,
        "completion_tokens_per_step": sum(completion) / len(completion) if completion else None,
        "tokens_per_step": sum(both) / len(both) if both else None,
        # Model latency a decision waited for: in a lockstep batch every row waits the batch's time, so this is
        # not the amortised cost (s_per_step, from the wall clock, is).
        "model_s_per_step": sum(d.latency_s for d in decisions) / steps if steps else None,
        # Wall time while episodes ran (overlapping lockstep episodes and resume gaps counted once/not at all).
        "wall_time_s": busy_s,
        "s_per_step": busy_s / steps if steps else None,
        "episodes_per_hour": 3600.0 * len(records) / busy_s if busy_s > 0 else None,
    }


def _union_length(intervals: Iterable[tuple[float, float]]) -> float:
    total, end = 0.0, -math.inf
    for lo, hi in sorted(intervals):
        if hi <= end:
            continue
        total += hi - max(lo, end)
        end = hi
    return total
