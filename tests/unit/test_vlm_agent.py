"""VLMAgent with a scripted fake model: prompts, retries, fallback, sums, frames, batching."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest

from plugnav.agent.parsing import reply_schema
from plugnav.agent.vlm_agent import VLMAgent
from plugnav.config import AgentConfig, Config
from plugnav.core import (
    Action,
    AgentContext,
    AgentSpec,
    Completion,
    Decision,
    Episode,
    GenerationSettings,
    ImagePart,
    Message,
    Observation,
    VideoPart,
)
from plugnav.errors import ConfigError
from plugnav.eval.components import agent_class
from plugnav.eval.driver import drive, drive_one
from plugnav.scoring.records import StepDecision

EPISODE = Episode("ep1", "house/1", "Walk to the kitchen.", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (3.0, 0.0, 0.0))
SPEC = AgentSpec()


@dataclass
class Call:
    batch: list[list[Message]]
    max_new_tokens: int
    temperature: float
    json_schema: dict | None


@dataclass
class ScriptedModel:
    """Answers each conversation with the next scripted reply; records every call."""

    replies: list[str]
    latency_s: float = 0.5
    prompt_tokens: int | None = 100
    completion_tokens: int | None = 10
    calls: list[Call] = field(default_factory=list)

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        schema = dict(settings.json_schema) if settings.json_schema is not None else None
        self.calls.append(Call([list(c) for c in batch], settings.max_new_tokens, settings.temperature, schema))
        return [
            Completion(self.replies.pop(0), self.latency_s, self.prompt_tokens, self.completion_tokens) for _ in batch
        ]


class FailingModel:
    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        raise ConnectionError("server down")


@dataclass(frozen=True)
class Stepped:
    """A decision with the per-call figures a run record derives from its traces."""

    decision: Decision
    view: StepDecision

    def __getattr__(self, name: str) -> object:
        return getattr(self.decision if name in ("action", "reflection", "calls", "extras") else self.view, name)


class Driven:
    """A VLMAgent whose steps are run by the driver against ``model``."""

    def __init__(self, agent: VLMAgent, model: object) -> None:
        self.agent = agent
        self.model = model

    def act(self, observation: Observation) -> Stepped:
        decision = drive_one(self.model, self.agent.plan_step(observation))  # type: ignore[arg-type]
        return Stepped(decision, StepDecision(decision.action.value, decision.reflection, calls=decision.calls))

    def __getattr__(self, name: str) -> object:
        return getattr(self.agent, name)


def _obs(value: int) -> Observation:
    return Observation(rgb=np.full((4, 4, 3), value, np.uint8), position=(0.0, 0.0, 0.0), heading_rad=0.0)


def _reply(action: str, reflection: str = "ok") -> str:
    return f'{{"action": "{action}", "reflection": "{reflection}"}}'


def _agent(model: object, visual_input: str = "video", **overrides: object) -> Driven:
    agent = VLMAgent(AgentConfig(**overrides), visual_input=visual_input)  # type: ignore[arg-type]
    agent.reset(EPISODE, SPEC, max_steps=20)
    return Driven(agent, model)


def _text(messages: Sequence[Message]) -> str:
    return "\n".join(p for m in messages for p in m.content if isinstance(p, str))


def test_a_good_reply_becomes_the_decision_with_its_records() -> None:
    model = ScriptedModel([_reply("move_forward", "I see a door")])
    decision = _agent(model).act(_obs(0))
    assert decision.action is Action.MOVE_FORWARD
    assert decision.reflection == "I see a door"
    assert decision.raw_text == _reply("move_forward", "I see a door")
    assert decision.parse_error is None and decision.retries == 0
    assert (decision.prompt_tokens, decision.completion_tokens, decision.latency_s) == (100, 10, 0.5)
    assert len(model.calls) == 1 and len(model.calls[0].batch) == 1


def test_a_reflection_longer_than_the_cap_is_cut_to_it() -> None:
    model = ScriptedModel([_reply("turn_left", "x" * 130)])
    decision = _agent(model, reflection_max_chars=120).act(_obs(0))
    assert decision.reflection == "x" * 120
    assert decision.raw_text == _reply("turn_left", "x" * 130)


def test_history_window_is_honoured_in_the_prompt() -> None:
    model = ScriptedModel([_reply("turn_left", f"reflection number {i}") for i in range(6)])
    agent = _agent(model, history_window=2)
    for i in range(6):
        agent.act(_obs(i))
    last_prompt = _text(model.calls[-1].batch[0])
    assert "step 4: turn_left" in last_prompt and "step 5: turn_left" in last_prompt
    assert "step 3:" not in last_prompt
    assert 'Last time you concluded: "reflection number 4"' in last_prompt
    assert "This is step 6 of at most 20 (15 steps left" in last_prompt


def test_reset_clears_history_and_frames() -> None:
    model = ScriptedModel([_reply("turn_left", "first episode")] * 3)
    agent = _agent(model)
    agent.act(_obs(1))
    agent.act(_obs(2))
    agent.reset(EPISODE, SPEC, max_steps=20)
    agent.act(_obs(3))
    prompt = model.calls[-1].batch[0]
    assert "first episode" not in _text(prompt)
    assert "start of the episode" in _text(prompt)
    video = next(p for p in prompt[1].content if isinstance(p, VideoPart))
    assert [int(f[0, 0, 0]) for f in video.frames] == [3]


def test_retry_states_the_error_then_succeeds() -> None:
    model = ScriptedModel(["I think I should go left", _reply("turn_right", "fixed")])
    decision = _agent(model).act(_obs(0))
    assert decision.action is Action.TURN_RIGHT and decision.parse_error is None and decision.retries == 1
    retry = model.calls[1].batch[0]
    assert [m.role for m in retry] == ["system", "user", "assistant", "user"]
    assert retry[2].content == ("I think I should go left",)
    assert "not a JSON object" in retry[3].content[0]
    assert (decision.prompt_tokens, decision.completion_tokens, decision.latency_s) == (200, 20, 1.0)


def test_retries_exhausted_falls_back_and_records_the_error() -> None:
    model = ScriptedModel(["garbage 1", "garbage 2", "garbage 3"])
    agent = _agent(model, parse_retries=2, fallback_action=Action.TURN_RIGHT)
    decision = agent.act(_obs(0))
    assert decision.action is Action.TURN_RIGHT
    assert decision.retries == 2 and decision.parse_error is not None and decision.raw_text == "garbage 3"
    assert len(model.calls) == 3 and len(model.calls[2].batch[0]) == 6  # two bad replies and two re-asks
    assert decision.latency_s == pytest.approx(1.5) and decision.prompt_tokens == 300
    last = agent.history.last()
    assert last is not None and last.action is Action.TURN_RIGHT and last.reflection == ""


def test_no_retry_when_parse_retries_is_zero() -> None:
    model = ScriptedModel(["garbage"])
    decision = _agent(model, parse_retries=0).act(_obs(0))
    assert decision.action is Action.TURN_LEFT and decision.retries == 0 and len(model.calls) == 1


def test_token_counts_missing_stay_none() -> None:
    model = ScriptedModel([_reply("stop")], prompt_tokens=None, completion_tokens=None)
    decision = _agent(model).act(_obs(0))
    assert decision.prompt_tokens is None and decision.completion_tokens is None


@pytest.mark.parametrize(
    ("k", "expected"), [(1, [[0], [1], [2]]), (2, [[0], [0, 1], [1, 2]]), (3, [[0], [0, 1], [0, 1, 2]])]
)
def test_last_k_frames_oldest_first(k: int, expected: list[list[int]]) -> None:
    model = ScriptedModel([_reply("move_forward")] * 3)
    agent = _agent(model, frames=k)
    for i in range(3):
        agent.act(_obs(i))
    for call, want in zip(model.calls, expected, strict=True):
        video = next(p for p in call.batch[0][1].content if isinstance(p, VideoPart))
        assert [int(f[0, 0, 0]) for f in video.frames] == want


def test_images_mode_sends_one_image_part_per_frame() -> None:
    model = ScriptedModel([_reply("move_forward")] * 2)
    agent = _agent(model, visual_input="images")
    agent.act(_obs(5))
    agent.act(_obs(6))
    images = [p for p in model.calls[1].batch[0][1].content if isinstance(p, ImagePart)]
    assert [int(p.image[0, 0, 0]) for p in images] == [5, 6]


def test_json_schema_only_with_structured_output() -> None:
    on = ScriptedModel([_reply("stop")])
    _agent(on, structured_output=True, reflection_max_chars=77, max_new_tokens=64, temperature=0.3).act(_obs(0))
    assert on.calls[0].json_schema == reply_schema(77)
    assert (on.calls[0].max_new_tokens, on.calls[0].temperature) == (64, 0.3)
    off = ScriptedModel([_reply("stop")])
    _agent(off, structured_output=False).act(_obs(0))
    assert off.calls[0].json_schema is None


def test_model_errors_propagate() -> None:
    agent = _agent(FailingModel())
    with pytest.raises(ConnectionError):
        agent.act(_obs(0))


def test_a_batch_of_agents_makes_one_call_per_round() -> None:
    # Agent 0 answers well; agent 1 needs one re-ask: round 1 has both prompts, round 2 only agent 1's.
    model = ScriptedModel([_reply("move_forward", "a"), "nonsense", _reply("stop", "b")])
    agents = [_agent(model).agent, _agent(model).agent]
    decisions = drive(model, [agents[0].plan_step(_obs(0)), agents[1].plan_step(_obs(1))])
    assert [d.action for d in decisions] == [Action.MOVE_FORWARD, Action.STOP]  # type: ignore[union-attr]
    assert [len(c.batch) for c in model.calls] == [2, 1]
    assert [[c.tag for c in d.calls] for d in decisions] == [["decide"], ["decide", "retry"]]  # type: ignore[union-attr]


def test_a_step_is_a_program_of_calls_and_replies() -> None:
    agent = _agent(ScriptedModel([])).agent
    program = agent.plan_step(_obs(0))
    (first,) = next(program)
    assert first.tag == "decide" and [m.role for m in first.messages] == ["system", "user"]
    (again,) = program.send([Completion("???", 0.1)])
    assert again.tag == "retry" and len(again.messages) == 4
    with pytest.raises(StopIteration) as stop:
        program.send([Completion(_reply("turn_left"), 0.1)])
    decision = stop.value.value
    assert decision.action is Action.TURN_LEFT
    assert [c.reply for c in decision.calls] == ["???", _reply("turn_left")]
    assert decision.calls[0].parse_error and decision.calls[1].parse_error is None


def test_a_trace_names_the_episode_frames_the_prompt_showed() -> None:
    model = ScriptedModel([_reply("move_forward")] * 3)
    agent = _agent(model, frames=2)
    steps = [agent.act(_obs(i)) for i in range(3)]
    assert "<video frames 0>" in steps[0].calls[0].prompt
    assert "<video frames 1,2>" in steps[2].calls[0].prompt
    images = _agent(ScriptedModel([_reply("stop")] * 2), visual_input="images", frames=2)
    images.act(_obs(0))
    assert "<image frame 0>\n<image frame 1>" in images.act(_obs(1)).calls[0].prompt


def test_act_before_reset_is_an_error() -> None:
    agent = VLMAgent(AgentConfig(), visual_input="video")
    with pytest.raises(RuntimeError, match="reset"):
        drive_one(ScriptedModel([]), agent.plan_step(_obs(0)))


@pytest.mark.parametrize(
    ("overrides", "visual_input", "message"),
    [({}, "auto", "resolve 'auto'"), ({"frames": 0}, "video", "frames"), ({"prompt": "nope"}, "video", "variant")],
)
def test_bad_settings_fail_at_construction(overrides: dict, visual_input: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        VLMAgent(AgentConfig(**overrides), visual_input=visual_input)


def test_the_agents_table_builds_the_vlm_agent_and_it_needs_a_model() -> None:
    config = Config(agent=AgentConfig(kind="vlm"))
    agent = agent_class(config).from_config(config, AgentContext(model=ScriptedModel([]), visual_input="images"))
    assert isinstance(agent, VLMAgent) and agent.visual_input == "images"
    with pytest.raises(ConfigError, match="needs a vision-language model"):
        agent_class(config).from_config(config, AgentContext(visual_input="video"))
