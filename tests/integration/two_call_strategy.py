"""A test strategy and a test backend that plug in as ``module:Class`` names, with no change to plugnav.

``TwoCallStrategy`` makes, in turn: a step with two calls in two rounds (``describe``, then ``decide``), a
step with no call (it plays out the move it committed to), and a step with one call in a round with a
second call of other settings. ``PromptEcho`` answers from the conversation alone, so replies do not
depend on batching, order or process. Ray actors import this module by name: the repository root is on
their ``PYTHONPATH``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

from plugnav.config import Config
from plugnav.core import (
    Action,
    AgentContext,
    AgentSpec,
    CallTrace,
    Completion,
    Decision,
    Episode,
    GenerationSettings,
    Message,
    ModelCall,
    Observation,
    StepProgram,
    render_messages,
    trace_call,
)

SHORT = GenerationSettings(max_new_tokens=8, temperature=0.0)
LONG = GenerationSettings(max_new_tokens=16, temperature=0.0)
MOVES = (Action.MOVE_FORWARD, Action.MOVE_FORWARD, Action.TURN_LEFT, Action.MOVE_FORWARD, Action.TURN_RIGHT)


class PromptEcho:
    """A model whose reply is a digest of the conversation's text (frames count by their pixels)."""

    prefers_visual_input = "images"

    @classmethod
    def from_config(cls, config: Config) -> PromptEcho:
        return cls()

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        return [self._reply(conversation, settings) for conversation in batch]

    def _reply(self, conversation: Sequence[Message], settings: GenerationSettings) -> Completion:
        digest = hashlib.sha256(render_messages(conversation).encode())
        for message in conversation:
            for part in message.content:
                image = getattr(part, "image", None)
                if image is not None:
                    digest.update(image.tobytes())
        text = digest.hexdigest()[: settings.max_new_tokens]
        return Completion(text=text, latency_s=0.0, prompt_tokens=len(conversation), completion_tokens=len(text))


class TwoCallStrategy:
    """Two calls, then none, then two calls of different settings in one round; picks moves from the replies."""

    requires = frozenset({"rgb"})

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> TwoCallStrategy:
        return cls()

    def __init__(self) -> None:
        self._step = 0
        self._instruction = ""
        self._committed: Action | None = None

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._step = 0
        self._instruction = episode.instruction_text
        self._committed = None

    def plan_step(self, observation: Observation) -> StepProgram:
        step, self._step = self._step, self._step + 1
        if step % 3 == 1 and self._committed is not None:
            action, self._committed = self._committed, None
            return Decision(action, reflection="playing out the committed move", extras={"planned": True})
        view = hashlib.sha256(observation.rgb.tobytes()).hexdigest()[:12]
        frame = Message("user", (f"step {step}, view {view}: {self._instruction}",))
        calls: list[CallTrace] = []
        if step % 3 == 0:
            describe = ModelCall((frame,), SHORT, "describe")
            (description,) = yield [describe]
            calls.append(trace_call(describe, description))
            decide = ModelCall((frame, Message("user", (description.text,))), LONG, "decide")
            (reply,) = yield [decide]
            calls.append(trace_call(decide, reply))
            self._committed = _pick(reply.text[::-1])
        else:
            decide, check = ModelCall((frame,), LONG, "decide"), ModelCall((frame,), SHORT, "check")
            reply, checked = yield [decide, check]
            calls.extend([trace_call(decide, reply), trace_call(check, checked)])
        return Decision(_pick(reply.text), reflection=f"reply {reply.text}", calls=tuple(calls), extras={"step": step})


def _pick(text: str) -> Action:
    """A move chosen by the reply (stop when the digest starts with 'ff', which happens now and then)."""
    if text.startswith("ff"):
        return Action.STOP
    return MOVES[int(text[:2], 16) % len(MOVES)]
