"""``plugnav vlm check``: real decisions of the configured strategy against the configured backend.

The first thing to run against a new server or checkpoint: it builds the configuration's strategy (its prompt
builder, its reply schema, its parse, its options), steps it on synthetic frames (with depth and the panorama
where the configuration asks for them) through its look-around and plans, sends its first two decisions to the
model (the first carries a look-around strip, the second two frames), and, with ``agent.stop_votes`` > 1, one
stop check; it prints the reply, the token counts and the latency of the second decision and one line per
call. A server that refuses a call for a limit it was started with fails the check in one line naming the flag.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from PIL import Image

from plugnav.config import Config
from plugnav.core import (
    Action,
    Closeable,
    Completion,
    Decision,
    Episode,
    ImagePart,
    ModelCall,
    Observation,
    PanoramaView,
    ReportsStructuredOutput,
    StepProgram,
    VideoPart,
    VisionLanguageModel,
    panorama_yaw_offsets,
)
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.components import make_agent, make_model
from plugnav.geometry import yaw_to_quaternion

CHECK_INSTRUCTION = "Walk through the doorway ahead and stop next to the table."
CHECK_MAX_STEPS = 50  # the step budget the prompt states (the paper's protocol)
CHECK_FRAME_SIZE = 256  # synthetic frames: square, pixels per side
CHECK_DEPTH_M = 3.0  # synthetic depth: a wall this far ahead in every view
CHECK_DECISIONS = 2  # decisions sent to the model at least: the first (after any look-around), one with history
CHECK_MAX_STEPS_TAKEN = 200  # steps stepped at most (look-around turns, planned moves) before giving up
STOP_REFLECTION = "The table is right here; the instruction is done."


@dataclass(frozen=True)
class CheckedCall:
    """One call the check sent to the model."""

    tag: str  # "decide", "verify_stop", ...
    images: int  # image parts in its messages
    video_frames: int  # frames in its video parts
    prompt_tokens: int | None
    completion_tokens: int | None
    latency_s: float


@dataclass(frozen=True)
class CheckResult:
    backend: str
    model: str
    visual_input: str  # "video" or "images": how the two frames were sent
    structured: bool  # a JSON schema was sent
    structured_output_degraded: bool  # the server rejected the schema and the request went without it
    text: str
    prompt_tokens: int | None
    completion_tokens: int | None
    latency_s: float
    action: str  # what the agent made of the reply
    parse_error: str | None  # why the reply was unusable (the action is then the fallback)
    strategy: str = "seed"
    frames_sent: int = 2  # frames in the checked call (images, or a video's frames)
    calls: tuple[CheckedCall, ...] = ()  # every call sent to the model, in order
    stop_check: str | None = None  # with agent.stop_votes > 1: what the stop check decided (its action)


def synthetic_frames(size: int = CHECK_FRAME_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """Two (size, size, 3) uint8 gradient frames that differ, as a turn would make them."""
    ramp = np.linspace(0, 255, size, dtype=np.float32)
    first = np.stack(np.broadcast_arrays(ramp[None, :], ramp[:, None], np.full((size, size), 96.0)), axis=-1)
    second = np.roll(first, size // 8, axis=1)
    return first.astype(np.uint8), second.astype(np.uint8)


def load_frame(path: str | Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB."""
    try:
        with Image.open(path) as image:
            return np.asarray(image.convert("RGB"))
    except OSError as exc:
        raise ConfigError(f"--image {path}: cannot read the image ({exc})") from None


def check_vlm(
    config: Config,
    *,
    frames: tuple[np.ndarray, np.ndarray] | None = None,
    visual_input: Literal["auto", "video", "images"] = "auto",
    structured: bool = True,
    max_new_tokens: int | None = None,
) -> CheckResult:
    """Build the configured backend and strategy, send its first decisions (and a stop check) to the model.

    ``frames`` default to two synthetic gradients; ``max_new_tokens`` to ``agent.max_new_tokens``;
    ``structured`` off sends no reply schema.

    Raises:
        PlugnavError: the server refused or failed a call (a ``ServerLimitError`` names the serve flag).
    """
    agent_cfg = replace(
        config.agent,
        structured_output=config.agent.structured_output and structured,
        max_new_tokens=max_new_tokens or config.agent.max_new_tokens,
        parse_retries=0,
    )
    # The configured strategy's agent, built as a run builds it (the configured visual input replaced by the flag's).
    config = replace(config, agent=replace(agent_cfg, kind="vlm", visual_input=visual_input))
    shown = frames if frames is not None else synthetic_frames(config.spec.width)
    model = make_model(config)
    sent: list[tuple[ModelCall, Completion]] = []
    try:
        agent = make_agent(config, None, model)
        agent.reset(_check_episode(), config.spec, CHECK_MAX_STEPS)
        observations = (_observation(config, shown[k % 2]) for k in range(CHECK_MAX_STEPS_TAKEN))
        decisions = max(CHECK_DECISIONS, config.agent.frames)  # until the frame window is full
        checked = _decisions(agent, observations, _RealModel(model, sent), decisions)[-1]
        stop_check = None
        if config.agent.stop_votes > 1:
            verified = _decisions(agent, observations, _StopThenReal(model, sent), 1, need_tag="verify_stop")[-1]
            stop_check = verified.action.value
    finally:
        if isinstance(model, Closeable):
            model.close()
    call = next(t for t in reversed(checked.calls) if t.tag == "decide")
    checked_call = next(c for c, _ in reversed(sent) if c.tag == "decide")
    return CheckResult(
        backend=config.vlm.backend,
        model=config.vlm.model,
        visual_input=getattr(agent, "visual_input", visual_input),
        structured=agent_cfg.structured_output,
        structured_output_degraded=isinstance(model, ReportsStructuredOutput) and model.structured_output_degraded,
        text=call.reply,
        prompt_tokens=call.prompt_tokens,
        completion_tokens=call.completion_tokens,
        latency_s=call.latency_s,
        action=checked.action.value,
        parse_error=call.parse_error,
        strategy=config.agent.strategy,
        frames_sent=sum(_frames_in(checked_call)),
        calls=tuple(_checked(c, done) for c, done in sent),
        stop_check=stop_check,
    )


class _RealModel:
    """Answers every call with the model, one call at a time, remembering what was sent."""

    def __init__(self, model: VisionLanguageModel, sent: list[tuple[ModelCall, Completion]]) -> None:
        self.model = model
        self.sent = sent

    def answer(self, call: ModelCall) -> Completion:
        (completion,) = self.model.generate([call.messages], call.settings)
        self.sent.append((call, completion))
        return completion


class _StopThenReal(_RealModel):
    """A decision answered "stop" without the model, so the strategy's stop check goes to the model."""

    def answer(self, call: ModelCall) -> Completion:
        if call.tag == "verify_stop":
            return super().answer(call)
        reply = {"action": Action.STOP.value, "choice": "stop", "reflection": STOP_REFLECTION}
        return Completion(text=json.dumps(reply), latency_s=0.0)


def _decisions(
    agent: object,
    observations: Iterator[Observation],
    answerer: _RealModel,
    count: int,
    need_tag: str = "decide",
) -> list[Decision]:
    """Step ``agent`` until ``count`` decisions made a call tagged ``need_tag``; those decisions."""
    made: list[Decision] = []
    for observation in observations:
        decision = _run_step(agent.plan_step(observation), answerer)  # type: ignore[attr-defined]
        if any(t.tag == need_tag for t in decision.calls):
            made.append(decision)
            if len(made) == count:
                return made
    raise PlugnavError(
        f"vlm check: agent.strategy {type(agent).__name__} made no {need_tag} call in {CHECK_MAX_STEPS_TAKEN} steps"
    )


def _run_step(program: StepProgram, answerer: _RealModel) -> Decision:
    try:
        calls = next(program)
        while True:
            calls = program.send([answerer.answer(call) for call in calls])
    except StopIteration as stop:
        return stop.value


def _frames_in(call: ModelCall) -> tuple[int, int]:
    """Images and video frames in a call's messages."""
    parts = [part for message in call.messages for part in message.content]
    images = sum(isinstance(part, ImagePart) for part in parts)
    video = sum(len(part.frames) for part in parts if isinstance(part, VideoPart))
    return images, video


def _checked(call: ModelCall, completion: Completion) -> CheckedCall:
    images, video = _frames_in(call)
    return CheckedCall(
        call.tag, images, video, completion.prompt_tokens, completion.completion_tokens, completion.latency_s
    )


def _check_episode() -> Episode:
    return Episode(
        episode_id="vlm-check",
        scene_id="check/0",
        instruction_text=CHECK_INSTRUCTION,
        start_position=(0.0, 0.0, 0.0),
        start_rotation=yaw_to_quaternion(0.0),
        goal_position=(0.0, 0.0, -3.0),
    )


def _observation(config: Config, frame: np.ndarray) -> Observation:
    """A synthetic observation with what any strategy may need: depth, and the panorama the spec asks for."""
    depth = np.full(frame.shape[:2], CHECK_DEPTH_M, dtype=np.float32)
    panorama = tuple(
        PanoramaView(yaw, np.roll(frame, k * 7, axis=1), depth)
        for k, yaw in enumerate(panorama_yaw_offsets(config.spec.panorama_views))
    )
    return Observation(rgb=frame, position=(0.0, 0.0, 0.0), heading_rad=0.0, depth=depth, panorama=panorama)


def format_check(result: CheckResult) -> str:
    """A few human-readable lines (the reply shown with escapes, so control characters are visible)."""
    structured = "on" if result.structured else "off"
    if result.structured_output_degraded:
        structured += " (rejected by the server; sent without it)"
    where = f"{result.backend} {result.model}"
    return "\n".join(
        [
            f"backend:     {where}",
            f"strategy:    {result.strategy}",
            f"frames:      {result.frames_sent} as {result.visual_input}",
            f"structured:  {structured}",
            f"reply:       {result.text!r}",
            f"tokens:      prompt {result.prompt_tokens}, completion {result.completion_tokens}",
            f"latency:     {result.latency_s:.3f} s",
            f"parsed:      {result.action}" + (f" (fallback: {result.parse_error})" if result.parse_error else ""),
            *(
                f"call {k}:      {c.tag}, {c.images} image(s)"
                + (f", a video of {c.video_frames} frames" if c.video_frames else "")
                + f", prompt {c.prompt_tokens}, completion {c.completion_tokens}, {c.latency_s:.3f} s"
                for k, c in enumerate(result.calls, 1)
            ),
            *([f"stop check:  {result.stop_check}"] if result.stop_check is not None else []),
        ]
    )
