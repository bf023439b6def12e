"""The VLM agent: history + prompt -> ``VisionLanguageModel`` -> parser -> ``Decision``.

A step is split in two so that a lockstep runner can drive many agents with one ``generate``
call per round (issue 7):

* ``prepare(observation) -> ModelRequest``: remember the frame, render the prompt;
* ``consume(completion) -> Decision | ModelRequest``: parse the reply; a ``Decision`` ends the
  step (history updated), a ``ModelRequest`` is the re-ask after an unusable reply (the bad reply
  and the reason appended to the conversation), to be sent in the next round.

``decide_batch(model, agents, observations)`` runs those rounds for a batch: round 1 sends every
agent's prompt in one call, round 2 only the re-asks, and so on; ``VLMAgent.act`` is
``decide_batch`` with a batch of one, so single and batched runs take the same code path.
Model exceptions propagate: the runner records them as episode errors.

A step's ``Decision`` carries the last attempt's ``raw_text`` and ``parse_error`` (``None`` when a
re-ask succeeded), ``retries`` (re-asks sent), and tokens and latency summed over all attempts.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from plugnav.agent.history import HistoryBuffer
from plugnav.agent.parsing import parse_reply, reply_schema
from plugnav.agent.prompt import VISUAL_INPUTS, PromptBuilder, PromptState, load_templates
from plugnav.config import AgentConfig
from plugnav.core import AgentSpec, Completion, Decision, Episode, Message, Observation, VisionLanguageModel
from plugnav.errors import ConfigError


@dataclass(frozen=True, eq=False)
class ModelRequest:
    """One conversation to send, with the generation settings to send it with."""

    messages: tuple[Message, ...]
    max_new_tokens: int
    temperature: float
    json_schema: dict | None  # the reply schema when structured output is on

    def settings_key(self) -> tuple[int, float, str]:
        """Requests with equal keys can share one ``generate`` call."""
        return (self.max_new_tokens, self.temperature, json.dumps(self.json_schema, sort_keys=True))


@dataclass
class _Step:
    """The step in flight between ``prepare`` and the final ``consume``."""

    state: PromptState
    request: ModelRequest
    retries: int = 0
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    latency_s: float = 0.0


class VLMAgent:
    """``core.Agent`` backed by a frozen VLM.

    Args:
        model: any ``VisionLanguageModel``.
        config: the agent's settings (history window, frames, prompt, retries, fallback, ...).
        visual_input: ``"video"`` or ``"images"``, already resolved from ``"auto"``
            (``plugnav.agent.prompt.resolve_visual_input``).

    Raises:
        ConfigError: a bad setting, or a prompt template that does not render (at construction).
    """

    def __init__(self, model: VisionLanguageModel, config: AgentConfig, *, visual_input: str) -> None:
        if visual_input not in VISUAL_INPUTS:
            raise ConfigError(f"VLMAgent: visual_input must be video or images (resolve 'auto'); got {visual_input!r}")
        for name, low in (("frames", 1), ("history_window", 0), ("parse_retries", 0), ("max_new_tokens", 1)):
            if getattr(config, name) < low:
                raise ConfigError(f"agent.{name} must be >= {low}; got {getattr(config, name)}")
        load_templates(config)  # fail at start-up on a broken prompt, not at the first step
        self.model = model
        self.config = config
        self.visual_input = visual_input
        self._schema = reply_schema(config.reflection_max_chars) if config.structured_output else None
        self._builder: PromptBuilder | None = None
        self._history = HistoryBuffer()
        self._frames: deque[np.ndarray] = deque(maxlen=config.frames)  # oldest first
        self._instruction = ""
        self._max_steps = 0
        self._steps_done = 0
        self._step: _Step | None = None

    @property
    def history(self) -> HistoryBuffer:
        """This episode's decisions so far (read-only use)."""
        return self._history

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        if self._builder is None or self._builder.spec != spec:
            self._builder = PromptBuilder(self.config, spec, visual_input=self.visual_input)
        self._history.reset()
        self._frames.clear()
        self._instruction = episode.instruction_text
        self._max_steps = max_steps
        self._steps_done = 0
        self._step = None

    def prepare(self, observation: Observation) -> ModelRequest:
        """Start a step: keep the frame and render the prompt to send."""
        if self._builder is None:
            raise RuntimeError("VLMAgent.reset must be called before the first step of an episode")
        self._frames.append(observation.rgb)
        state = PromptState(
            instruction=self._instruction,
            step=self._steps_done + 1,
            max_steps=self._max_steps,
            history=self._history.window(self.config.history_window),
            last=self._history.last(),
        )
        messages = self._builder.build(state, list(self._frames))
        request = ModelRequest(tuple(messages), self.config.max_new_tokens, self.config.temperature, self._schema)
        self._step = _Step(state=state, request=request)
        return request

    def consume(self, completion: Completion) -> Decision | ModelRequest:
        """Take the model's reply: a ``Decision`` ends the step, a ``ModelRequest`` asks again."""
        step = self._step
        if step is None or self._builder is None:
            raise RuntimeError("VLMAgent.consume called without a prepared step")
        step.prompt_tokens = _add(step.prompt_tokens, completion.prompt_tokens)
        step.completion_tokens = _add(step.completion_tokens, completion.completion_tokens)
        step.latency_s += completion.latency_s
        parsed = parse_reply(completion.text, fallback=self.config.fallback_action)
        if parsed.parse_error is not None and step.retries < self.config.parse_retries:
            messages = self._builder.retry(step.state, step.request.messages, completion.text, parsed.parse_error)
            step.request = replace(step.request, messages=tuple(messages))
            step.retries += 1
            return step.request
        decision = replace(
            parsed,
            # The prompt promises the cap; a constrained decoder can overshoot it by a few replacement characters.
            reflection=parsed.reflection[: self.config.reflection_max_chars],
            retries=step.retries,
            prompt_tokens=step.prompt_tokens,
            completion_tokens=step.completion_tokens,
            latency_s=step.latency_s,
        )
        self._history.append(step.state.step, decision.action, decision.reflection)
        self._steps_done += 1
        self._step = None
        return decision

    def act(self, observation: Observation) -> Decision:
        outcome = decide_batch(self.model, [self], [observation])[0]
        if isinstance(outcome, Exception):
            raise outcome
        return outcome


def decide_batch(
    model: VisionLanguageModel, agents: Sequence[VLMAgent], observations: Sequence[Observation]
) -> list[Decision | Exception]:
    """One step for each agent, with one ``generate`` call per round (per distinct generation settings).

    Round 1 sends every agent's prompt; each later round only the re-asks of agents whose reply did
    not parse (at most ``parse_retries`` rounds more). When a batched call fails, each of its rows is
    asked alone, so one bad request (too long, rejected) costs only its own agent: that agent's
    outcome is the exception.
    """
    if len(agents) != len(observations):
        raise ValueError(f"{len(agents)} agents but {len(observations)} observations")
    outcomes: list[Decision | Exception | None] = [None] * len(agents)
    pending = {i: agent.prepare(obs) for i, (agent, obs) in enumerate(zip(agents, observations, strict=True))}
    while pending:
        groups: dict[tuple[int, float, str], list[int]] = {}
        for i, request in pending.items():
            groups.setdefault(request.settings_key(), []).append(i)
        next_pending: dict[int, ModelRequest] = {}
        for indices in groups.values():
            for i, completion in _generate(model, [(i, pending[i]) for i in indices]):
                if isinstance(completion, Exception):
                    outcomes[i] = completion
                    continue
                outcome = agents[i].consume(completion)
                if isinstance(outcome, Decision):
                    outcomes[i] = outcome
                else:
                    next_pending[i] = outcome
        pending = next_pending
    return [o for o in outcomes if o is not None]


def _generate(
    model: VisionLanguageModel, rows: Sequence[tuple[int, ModelRequest]]
) -> list[tuple[int, Completion | Exception]]:
    """Completions for requests that share their settings: one call, or one call per row if that fails."""
    first = rows[0][1]
    try:
        completions = model.generate(
            [request.messages for _, request in rows],
            max_new_tokens=first.max_new_tokens,
            temperature=first.temperature,
            json_schema=first.json_schema,
        )
        if len(completions) != len(rows):
            raise RuntimeError(f"the model returned {len(completions)} completions for {len(rows)} prompts")
    except Exception as exc:
        if len(rows) == 1:
            return [(rows[0][0], exc)]
        return [pair for row in rows for pair in _generate(model, [row])]
    return [(i, completion) for (i, _), completion in zip(rows, completions, strict=True)]


def _add(total: int | None, value: int | None) -> int | None:
    """Token sums where a backend may not report counts: ``None`` only while nothing was reported."""
    if value is None:
        return total
    return value if total is None else total + value
