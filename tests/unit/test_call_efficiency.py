"""summary.json's decisions, model calls, calls per metre and vetoed stops, recomputed from the records."""

from __future__ import annotations

from dataclasses import asdict

import pytest
from tests.unit.runner_doubles import GoalSeekingAgent, make_episode

from plugnav.config import RunConfig
from plugnav.core import CallTrace
from plugnav.eval.runner import run_episode
from plugnav.scoring.calls import call_efficiency, is_decision
from plugnav.scoring.records import EpisodeRecord, StepDecision
from plugnav.scoring.summary import summarize
from plugnav.testing import PlaneSimulator

CALL = CallTrace("decide", "p", "r")


def _record(decisions: list[StepDecision], path_m: float = 2.0) -> EpisodeRecord:
    record = run_episode(PlaneSimulator(), GoalSeekingAgent(), make_episode(0), RunConfig(max_steps=40))
    data = {**record.to_dict(), "decisions": [asdict(d) for d in decisions]}
    return EpisodeRecord.from_dict({**data, "metrics": {**record.metrics, "path_length": path_m}})


def test_what_counts_as_a_decision() -> None:
    assert is_decision(StepDecision("move_forward", calls=(CALL,)))
    assert is_decision(StepDecision("move_forward"))  # a baseline decides every step itself
    assert not is_decision(StepDecision("move_forward", extras={"decision": False}))
    assert is_decision(StepDecision("turn_left", calls=(CALL,), extras={"decision": False}))  # it asked the model
    assert is_decision(StepDecision("stop", extras={"decision": True}))


def test_means_per_episode_and_calls_per_metre() -> None:
    planned = StepDecision("move_forward", extras={"decision": False})
    first = _record([StepDecision("turn_left", calls=(CALL, CALL), extras={"decision": True}), planned, planned])
    second = _record([StepDecision("stop", calls=(CALL,), extras={"decision": True, "vetoed_stop": True})], 1.0)
    figures = call_efficiency([first, second])
    assert figures["model_calls"] == pytest.approx(1.5)
    assert figures["decisions"] == pytest.approx(1.0)
    assert figures["model_calls_per_m"] == pytest.approx(3 / 3.0)
    assert figures["vetoed_stops"] == 1


def test_the_summary_carries_them() -> None:
    summary = summarize([_record([StepDecision("stop")])])
    assert summary["decisions"] == 1.0 and summary["model_calls"] == 0.0 and summary["vetoed_stops"] == 0
    assert call_efficiency([])["decisions"] is None
