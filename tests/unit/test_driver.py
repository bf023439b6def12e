"""The step driver: rounds, batching by settings, zero-call steps, failures that cost one slot, bugs that surface."""

from __future__ import annotations

from dataclasses import replace

import pytest
from tests.unit.runner_doubles import ScriptedAgent, echo_model, make_episode

from plugnav.agent.vlm_agent import VLMAgent
from plugnav.config import AgentConfig
from plugnav.core import Action, Completion, Decision, GenerationSettings, Message, ModelCall, StepProgram, decided
from plugnav.eval.driver import NoModelError, drive, drive_one
from plugnav.testing import PlaneSimulator, ScriptedModel

F = Action.MOVE_FORWARD
FAST = GenerationSettings(max_new_tokens=4, temperature=0.0)
SLOW = GenerationSettings(max_new_tokens=64, temperature=0.0)


def _vlm_agents(n: int) -> list[VLMAgent]:
    agents = [VLMAgent(AgentConfig(parse_retries=1), visual_input="images") for _ in range(n)]
    for agent in agents:
        agent.reset(make_episode(0), PlaneSimulator().spec, 10)
    return agents


def _observation():
    return PlaneSimulator().reset(make_episode(0))


def _call(text: str, settings: GenerationSettings = FAST, tag: str = "decide") -> ModelCall:
    return ModelCall((Message("user", (text,)),), settings, tag)


def _two_rounds(first: list[ModelCall], second: list[ModelCall]) -> StepProgram:
    replies = yield first
    more = yield second
    return Decision(Action.STOP, reflection="|".join(c.text for c in [*replies, *more]))


def test_a_round_goes_to_the_model_as_one_batch_per_settings() -> None:
    model = echo_model("not json at all")
    outcomes = drive(model, [a.plan_step(_observation()) for a in _vlm_agents(4)])
    assert model.batch_sizes == [4, 4]  # the four prompts, then the four re-asks, each in one call
    assert all(isinstance(o, Decision) for o in outcomes)
    for outcome in outcomes:
        assert [c.tag for c in outcome.calls] == ["decide", "retry"]
        assert all(c.reply == "not json at all" and c.parse_error for c in outcome.calls)
        assert outcome.action is AgentConfig().fallback_action


def test_calls_with_other_settings_go_in_another_batch_and_replies_keep_their_order() -> None:
    model = ScriptedModel(lambda conversation: str(conversation[0].content[0]).upper())
    programs = [
        _two_rounds([_call("a"), _call("b", SLOW)], [_call("c")]),
        _two_rounds([_call("d")], [_call("e", SLOW), _call("f")]),
    ]
    outcomes = drive(model, programs)
    assert [o.reflection for o in outcomes] == ["A|B|C", "D|E|F"]  # type: ignore[union-attr]
    assert sorted(model.batch_sizes) == [1, 1, 2, 2]  # round 1: {a, d} and {b}; round 2: {c, f} and {e}


def test_steps_that_yield_nothing_cost_no_call_and_need_no_model() -> None:
    def empty_rounds() -> StepProgram:
        nothing = yield []
        assert nothing == []
        return Decision(Action.TURN_LEFT)

    outcomes = drive(None, [decided(Decision(F)), empty_rounds()])
    assert [o.action for o in outcomes] == [F, Action.TURN_LEFT]  # type: ignore[union-attr]
    with pytest.raises(NoModelError, match="no vision-language model"):
        drive(None, [_two_rounds([_call("a")], [])])


def test_a_failed_batch_is_asked_row_by_row_and_costs_only_the_failing_slots() -> None:
    class PickyModel(ScriptedModel):
        """Rejects any batch that holds the long prompt, as a server rejects one over its context."""

        def generate(self, batch, settings):
            if any("too long" in str(c[0].content) for c in batch):
                self.batch_sizes.append(len(batch))
                raise ValueError("400: prompt too long")
            return super().generate(batch, settings)

    model = PickyModel(['{"action": "stop", "reflection": "here"}'])
    agents = _vlm_agents(3)
    agents[1].reset(replace(make_episode(1), instruction_text="too long " * 50), PlaneSimulator().spec, 10)
    outcomes = drive(model, [a.plan_step(_observation()) for a in agents])
    assert isinstance(outcomes[1], ValueError)
    assert isinstance(outcomes[0], Decision) and isinstance(outcomes[2], Decision)
    assert outcomes[0].action is Action.STOP and outcomes[2].action is Action.STOP
    assert model.batch_sizes == [3, 1, 1, 1]  # the batch, then each row alone


def test_a_server_that_is_down_ends_every_slot_in_an_error() -> None:
    class DownModel(ScriptedModel):
        def generate(self, batch, settings):
            self.batch_sizes.append(len(batch))
            raise ConnectionError("connection refused")

    model = DownModel([""])
    outcomes = drive(model, [a.plan_step(_observation()) for a in _vlm_agents(2)])
    assert all(isinstance(o, ConnectionError) for o in outcomes)
    assert model.batch_sizes == [2, 1, 1]


def test_a_bug_in_an_agent_propagates_instead_of_becoming_an_episode_error() -> None:
    def buggy() -> StepProgram:
        yield [_call("a")]
        raise AttributeError("'NoneType' object has no attribute 'shape'")

    with pytest.raises(AttributeError, match="shape"):
        drive(echo_model(), [buggy(), decided(Decision(F))])


def test_a_transient_failure_inside_an_agent_costs_its_slot_only() -> None:
    def offline() -> StepProgram:
        yield [_call("a")]
        raise OSError("cache file vanished")

    outcomes = drive(echo_model(), [offline(), decided(Decision(F))])
    assert isinstance(outcomes[0], OSError) and isinstance(outcomes[1], Decision)


def test_a_program_that_yields_something_else_is_a_type_error() -> None:
    def wrong() -> StepProgram:
        yield ["not a call"]  # type: ignore[list-item]
        return Decision(F)

    with pytest.raises(TypeError, match="list of ModelCall"):
        drive(echo_model(), [wrong()])


def test_drive_one_returns_the_decision_or_raises_the_models_error() -> None:
    agent = ScriptedAgent([F])
    assert drive_one(None, agent.plan_step(_observation())).action is F

    class Refusing(ScriptedModel):
        def generate(self, batch, settings):
            raise ValueError("422: bad request")

    with pytest.raises(ValueError, match="422"):
        drive_one(Refusing([""]), _two_rounds([_call("a")], []))


def test_completions_reach_the_program_in_the_order_it_yielded_its_calls() -> None:
    received: list[list[Completion]] = []

    def recorder() -> StepProgram:
        received.append((yield [_call("x"), _call("y", SLOW), _call("z")]))
        return Decision(F)

    drive(ScriptedModel(lambda c: str(c[0].content[0])), [recorder()])
    assert [c.text for c in received[0]] == ["x", "y", "z"]


class _TagAnswerer:
    """Answers whole calls (``AnswersCalls``) with each call's tag and text; ``generate`` must never be used."""

    def __init__(self) -> None:
        self.rounds: list[list[str]] = []

    def answer(self, calls) -> list[Completion]:
        self.rounds.append([f"{c.tag}:{c.messages[0].content[0]}" for c in calls])
        return [Completion(f"{c.tag}={c.messages[0].content[0]}", 0.0) for c in calls]

    def generate(self, batch, settings) -> list[Completion]:
        raise AssertionError("a model that answers calls is never handed bare conversations")


def test_a_model_that_answers_calls_gets_each_round_whole_in_yield_order_with_its_tags() -> None:
    answerer = _TagAnswerer()
    programs = [
        _two_rounds([_call("a", SLOW, "describe"), _call("b", FAST, "verify_stop")], [_call("c")]),
        _two_rounds([_call("d", FAST, "decide")], [_call("e", SLOW, "retry"), _call("f")]),
    ]
    outcomes = drive(answerer, programs)
    # one list per round across the slots, whatever the settings: nothing is regrouped or reordered
    assert answerer.rounds == [
        ["describe:a", "verify_stop:b", "decide:d"],
        ["decide:c", "retry:e", "decide:f"],
    ]
    assert [o.reflection for o in outcomes] == [  # type: ignore[union-attr]
        "describe=a|verify_stop=b|decide=c",
        "decide=d|retry=e|decide=f",
    ]
