"""Shared fakes and the conformance check of the ``VisionLanguageModel`` seam, for backend authors and tests.

* :class:`PlaneSimulator` — an endless floor with exact motion (geodesic = Euclidean), optional failures
  and a wall; it renders flat frames, so the whole loop runs in milliseconds.
* :class:`ScriptedModel` — a ``VisionLanguageModel`` whose replies come from a script or a function of
  the conversation; it counts calls and batch sizes.
* :func:`check_vlm_backend` — what every backend must do: one completion per conversation, in order,
  for any batch size (empty included); token counts that are ints or ``None``; a reply constrained
  to the agent's reply schema that parses. ``sim/check.py`` has the simulator's counterpart.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from plugnav.agent.parsing import parse_reply, reply_schema
from plugnav.config import SimConfig
from plugnav.core import (
    Action,
    AgentSpec,
    Completion,
    Episode,
    GenerationSettings,
    ImagePart,
    Message,
    Observation,
    Point,
    VideoPart,
    VisionLanguageModel,
)
from plugnav.geometry import forward_vector, quaternion_to_yaw, wrap_angle

Reply = str | Callable[[Sequence[Message]], str]


class ScriptedModel:
    """Answers from ``replies``: strings used in turn (the last one repeats), or one function of the conversation.

    Attributes:
        batch_sizes: the size of every ``generate`` batch so far.
        conversations: every conversation answered, in order.
        settings: the settings of every ``generate`` call.
    """

    prefers_visual_input = "images"

    def __init__(self, replies: Sequence[str] | Callable[[Sequence[Message]], str], *, tokens: bool = True) -> None:
        self._replies = replies
        self._tokens = tokens
        self.batch_sizes: list[int] = []
        self.conversations: list[Sequence[Message]] = []
        self.settings: list[GenerationSettings] = []

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        self.batch_sizes.append(len(batch))
        self.settings.append(settings)
        out = []
        for conversation in batch:
            text = self._next(conversation)
            self.conversations.append(conversation)
            prompt = sum(len(p) if isinstance(p, str) else 64 for m in conversation for p in m.content)
            out.append(
                Completion(
                    text=text,
                    latency_s=0.001,
                    prompt_tokens=prompt if self._tokens else None,
                    completion_tokens=len(text.split()) if self._tokens else None,
                )
            )
        return out

    def _next(self, conversation: Sequence[Message]) -> str:
        if callable(self._replies):
            return self._replies(conversation)
        index = min(len(self.conversations), len(self._replies) - 1)
        return self._replies[index]


PLANE_BACKEND = "plugnav.testing:PlaneSimulator"
"""``sim.backend`` for runs on the plane (its episodes' scenes are no embedded houses)."""


class PlaneSimulator:
    """An endless floor: forward moves ``spec.forward_step_m``, turns ``spec.turn_deg``, geodesic = Euclidean.

    Args:
        spec: the embodiment (default: VLN-CE's, at 8 x 8 pixels).
        fail_on_step: raise ``RuntimeError`` on that step of every episode (1-based).
        wall_x: a wall at this x that blocks forward moves (collided, no motion).
        depth: also render a flat depth image (metres).
    """

    provides = frozenset({"rgb", "depth"})

    @classmethod
    def from_config(cls, sim_cfg: SimConfig, spec: AgentSpec) -> PlaneSimulator:
        return cls(spec, depth=sim_cfg.depth)

    def __init__(
        self,
        spec: AgentSpec | None = None,
        *,
        fail_on_step: int | None = None,
        wall_x: float | None = None,
        depth: bool = False,
    ) -> None:
        self.spec = spec if spec is not None else AgentSpec(width=8, height=8)
        self.fail_on_step = fail_on_step
        self.wall_x = wall_x
        self.depth = depth
        self.position: Point = (0.0, 0.0, 0.0)
        self.heading = 0.0
        self.steps = 0
        self.closed = False

    def _observe(self, collided: bool = False) -> Observation:
        shade = int(self.steps * 10 % 256)
        rgb = np.full((self.spec.height, self.spec.width, 3), shade, dtype=np.uint8)
        depth = np.full((self.spec.height, self.spec.width), 5.0, dtype=np.float32) if self.depth else None
        return Observation(rgb=rgb, position=self.position, heading_rad=self.heading, depth=depth, collided=collided)

    def reset(self, episode: Episode) -> Observation:
        self.position = episode.start_position
        self.heading = quaternion_to_yaw(episode.start_rotation)
        self.steps = 0
        return self._observe()

    def step(self, action: Action) -> Observation:
        if action is Action.STOP:
            raise ValueError("the runner must never step with STOP")
        self.steps += 1
        if self.fail_on_step is not None and self.steps == self.fail_on_step:
            raise RuntimeError("renderer lost its context")
        collided = False
        if action is Action.MOVE_FORWARD:
            fx, _, fz = forward_vector(self.heading)
            x, y, z = self.position
            nx, nz = x + self.spec.forward_step_m * fx, z + self.spec.forward_step_m * fz
            if self.wall_x is not None and nx > self.wall_x:
                collided = True
            else:
                self.position = (round(nx, 9), y, round(nz, 9))
        elif action is Action.TURN_LEFT:
            self.heading = wrap_angle(self.heading + math.radians(self.spec.turn_deg))
        else:
            self.heading = wrap_angle(self.heading - math.radians(self.spec.turn_deg))
        return self._observe(collided)

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return math.dist(a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return [a, b]

    def close(self) -> None:
        self.closed = True


CHECK_FRAME_PX = 56  # side of the check's synthetic frames (two 28-pixel patches for Qwen2.5-VL)
CHECK_BATCH = 9  # a batch larger than the OpenAI backend's default concurrency (8)


def check_conversation(number: int, *, video: bool = False) -> list[Message]:
    """A small navigation-like conversation whose text and frames depend on ``number``."""
    rng = np.random.default_rng(number)
    frames = tuple(rng.integers(0, 256, (CHECK_FRAME_PX, CHECK_FRAME_PX, 3), dtype=np.uint8) for _ in range(2))
    visual: tuple[ImagePart | VideoPart, ...] = (VideoPart(frames),) if video else tuple(ImagePart(f) for f in frames)
    return [
        Message("system", ("You move through a house with move_forward, turn_left, turn_right and stop.",)),
        Message("user", (f"Instruction {number}: walk to door number {number} and stop.", *visual)),
    ]


def check_vlm_backend(
    model: VisionLanguageModel,
    *,
    structured_output: bool = True,
    prompt_dependent: bool = True,
    video: bool = False,
    max_new_tokens: int = 48,
) -> None:
    """Raise ``AssertionError`` with what is wrong unless ``model`` keeps the ``VisionLanguageModel`` contract.

    Args:
        model: the backend under test.
        structured_output: the backend constrains replies to a JSON schema (then a reply to the agent's reply
            schema must parse). ``False`` for servers that accept the schema but ignore it.
        prompt_dependent: greedy replies depend only on the conversation (then a reversed batch must give the
            reversed replies, and a row answered alone the same reply as in a batch). ``False`` for scripted fakes.
        video: send the frames as one video part instead of two images.
        max_new_tokens: the completion budget of every call.
    """
    greedy = GenerationSettings(max_new_tokens=max_new_tokens, temperature=0.0)
    empty = model.generate([], greedy)
    assert isinstance(empty, list), f"generate must return a list; got {type(empty).__name__}"
    assert empty == [], f"an empty batch must give an empty list; got {empty!r:.200}"
    batch = [check_conversation(i, video=video) for i in range(CHECK_BATCH)]
    completions = model.generate(batch, greedy)
    assert isinstance(completions, list), f"generate must return a list; got {type(completions).__name__}"
    assert len(completions) == len(batch), f"{len(completions)} completions for a batch of {len(batch)}"
    for i, completion in enumerate(completions):
        _check_completion(completion, f"row {i}")
    if prompt_dependent:
        texts = [c.text for c in completions]
        reversed_texts = [c.text for c in model.generate(batch[::-1], greedy)]
        assert reversed_texts == texts[::-1], "a reversed batch must give the replies in reversed order"
        for i in (0, CHECK_BATCH // 2, CHECK_BATCH - 1):
            (alone,) = model.generate([batch[i]], greedy)
            assert alone.text == texts[i], f"row {i} alone answered {alone.text!r}, in the batch {texts[i]!r}"
    schema = reply_schema(120)
    constrained = model.generate(batch[:2], GenerationSettings(max_new_tokens, 0.0, json_schema=schema))
    assert len(constrained) == 2, f"{len(constrained)} completions for a constrained batch of 2"
    for i, completion in enumerate(constrained):
        _check_completion(completion, f"constrained row {i}")
        if structured_output:
            parsed = parse_reply(completion.text, fallback=Action.STOP)
            assert parsed.parse_error is None, f"a reply constrained to the reply schema did not parse: {parsed}"


def _check_completion(completion: Completion, where: str) -> None:
    assert isinstance(completion, Completion), f"{where}: expected a Completion; got {type(completion).__name__}"
    assert isinstance(completion.text, str), f"{where}: text must be a str; got {type(completion.text).__name__}"
    for name in ("prompt_tokens", "completion_tokens"):
        value = getattr(completion, name)
        ok = value is None or (isinstance(value, int) and not isinstance(value, bool) and value >= 0)
        assert ok, f"{where}: {name} must be a non-negative int or None; got {value!r}"
    latency = completion.latency_s
    assert isinstance(latency, float | int) and math.isfinite(latency) and latency >= 0, f"{where}: latency {latency!r}"
