"""Call efficiency of a run: decisions and model calls per episode, calls per metre, vetoed stops.

A strategy that plays out a plan over several steps (``waypoints``) or turns on the spot to look around marks
those steps ``"decision": false`` in their extras; these figures make the model calls per strategy visible
in every run's ``summary.json`` and results table, real-model runs included.
"""

from __future__ import annotations

from collections.abc import Sequence

from plugnav.scoring.records import EpisodeRecord, StepDecision

DECISION_KEY = "decision"
"""The extras key with which a strategy marks a step that is not a decision of its own (``False``)."""


VETOED_KEY = "vetoed_stop"
"""The extras key with which a strategy marks a stop that its stop check replaced."""


def is_decision(decision: StepDecision) -> bool:
    """Whether a step was a decision: it called the model, or it is not marked ``"decision": false`` in its extras.

    A primitive of a plan being played out and a look-around turn are marked ``false``; a baseline's steps
    (each decided on its own, with no model) and every step that called the model are decisions.
    """
    return bool(decision.calls) or bool(decision.extras.get(DECISION_KEY, True))


def call_efficiency(records: Sequence[EpisodeRecord]) -> dict[str, float | None]:
    """Per episode means of model calls and decisions, model calls per metre travelled, and vetoed stops (a count)."""
    if not records:
        return {"model_calls": None, "decisions": None, "model_calls_per_m": None, "vetoed_stops": 0}
    calls = sum(len(d.calls) for r in records for d in r.decisions)
    decisions = sum(is_decision(d) for r in records for d in r.decisions)
    metres = sum(float(r.metrics.get("path_length", 0.0)) for r in records)
    return {
        "model_calls": calls / len(records),
        "decisions": decisions / len(records),
        "model_calls_per_m": calls / metres if metres > 0 else None,
        "vetoed_stops": sum(bool(d.extras.get(VETOED_KEY)) for r in records for d in r.decisions),
    }
