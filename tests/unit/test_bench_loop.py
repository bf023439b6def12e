"""The benchmark's loop helpers: stops carried out as turns while timing, and the model's time counted."""

from __future__ import annotations

import pytest
from tests.unit.runner_doubles import PlaneSimulator, RaisingAgent, ScriptedAgent, echo_model, make_episode

from plugnav.bench import run_bench
from plugnav.bench.loop import KeepGoing, TimedModel, TimedSimulator, _run_timed
from plugnav.config import RunConfig
from plugnav.core import Action, Agent, GenerationSettings, Message
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.runner import Decide, Slot, model_driver, run_lockstep
from plugnav.scoring.records import EpisodeRecord


def _run(decide: Decide, agent: Agent, episodes: int = 2, max_steps: int = 5) -> list[EpisodeRecord]:
    slots = [Slot(PlaneSimulator(), agent)]
    return list(
        run_lockstep(
            slots,
            list(enumerate(make_episode(i) for i in range(episodes))),
            RunConfig(max_steps=max_steps),
            decide=decide,
        )
    )


def test_keep_going_turns_stops_into_turns_so_episodes_last_their_budget() -> None:
    plain = _run(model_driver(None), ScriptedAgent([Action.STOP]))
    assert [(r.end_reason, r.steps) for r in plain] == [("stopped", 1), ("stopped", 1)]

    keep = KeepGoing(model_driver(None))
    records = _run(keep, ScriptedAgent([Action.MOVE_FORWARD, Action.STOP]))
    assert [(r.end_reason, r.steps) for r in records] == [("max_steps", 5), ("max_steps", 5)]
    assert keep.stops_replaced == 2 * 4
    actions = [d.action for d in records[0].decisions]
    assert actions == [Action.MOVE_FORWARD] + [Action.TURN_LEFT] * 4
    assert records[0].decisions[1].reflection == "ok"  # the rest of the decision is the agent's own


def test_keep_going_passes_errors_through() -> None:
    keep = KeepGoing(model_driver(None))
    records = _run(keep, RaisingAgent([Action.STOP], fail_at=2), episodes=1)
    assert records[0].end_reason == "error" and "ConnectionError" in (records[0].error or "")
    assert keep.stops_replaced == 1


def test_timed_model_passes_calls_through_and_adds_up_their_time() -> None:
    inner = echo_model('{"action": "stop"}')
    model = TimedModel(inner)
    assert model.prefers_visual_input == "images"
    batch = [[Message("user", ("go",))], [Message("user", ("turn",))]]
    replies = model.generate(batch, GenerationSettings(max_new_tokens=8, temperature=0.0))
    assert [r.text for r in replies] == ['{"action": "stop"}'] * 2
    assert inner.batch_sizes == [2]
    first = model.seconds
    assert first > 0.0
    model.generate(batch[:1], GenerationSettings(max_new_tokens=8, temperature=0.0))
    assert inner.batch_sizes == [2, 1] and model.seconds > first


def _timed(agent: Agent, episodes: int, steps: int) -> None:
    slots = [Slot(TimedSimulator(PlaneSimulator()), agent)]
    _run_timed(slots, [make_episode(i) for i in range(episodes)], model_driver(None), steps=steps, max_steps=10)


def test_a_timed_run_whose_model_fails_says_why_instead_of_measuring_less() -> None:
    with pytest.raises(PlugnavError, match="ConnectionError: model server unreachable"):
        _timed(RaisingAgent([Action.MOVE_FORWARD], fail_at=2), episodes=3, steps=5)


def test_a_timed_run_that_runs_out_of_episodes_says_so() -> None:
    with pytest.raises(PlugnavError, match="ran out after 2 of 5 lockstep steps"):
        _timed(ScriptedAgent([Action.STOP]), episodes=2, steps=5)
    _timed(ScriptedAgent([Action.MOVE_FORWARD]), episodes=1, steps=5)  # enough steps: no error


@pytest.mark.parametrize(
    ("only", "url", "model", "message"),
    [
        ("sim", None, "m", "--server-model: only with --server-url"),
        ("sim,tokens", "http://127.0.0.1:8000/v1", None, "the server section is not measured"),
        ("server", "http://a:1/v1,http://b:1/v1", None, "expected one http"),
        ("server", "127.0.0.1:8000/v1", None, "expected one http"),
    ],
)
def test_server_options_that_would_be_ignored_or_cannot_work_are_errors(
    only: str, url: str | None, model: str | None, message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        run_bench(quick=True, only=only, server_url=url, server_model=model)
