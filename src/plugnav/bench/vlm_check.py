"""``plugnav vlm check``: one step of the real agent against the configured backend.

The first thing to run against a new server or checkpoint: it builds the VLM agent of the configuration
(its prompt builder, its reply schema, its generation settings), shows it two frames on a sample
instruction, and prints the reply, the token counts and the latency of exactly the request an
evaluation sends at its first step after a move.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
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
    Episode,
    GenerationSettings,
    Message,
    Observation,
    ReportsStructuredOutput,
    yaw_to_quaternion,
)
from plugnav.errors import ConfigError
from plugnav.eval.components import make_agent, make_model
from plugnav.eval.driver import drive_one

CHECK_INSTRUCTION = "Walk through the doorway ahead and stop next to the table."
CHECK_MAX_STEPS = 50  # the step budget the prompt states (the paper's protocol)
CHECK_FRAME_SIZE = 256  # synthetic frames: square, pixels per side
FIRST_REFLECTION = "The doorway is ahead, a little to the left; turning to face it."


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
    """Build the configured backend and agent, run one agent step on two frames, report the reply.

    ``frames`` default to two synthetic gradients; ``max_new_tokens`` to ``agent.max_new_tokens``;
    ``structured`` off sends no reply schema.
    """
    agent_cfg = replace(
        config.agent,
        structured_output=config.agent.structured_output and structured,
        max_new_tokens=max_new_tokens or config.agent.max_new_tokens,
        parse_retries=0,
    )
    shown = frames if frames is not None else synthetic_frames(config.spec.width)
    # The seed strategy's agent, built as a run builds it (the configured visual input replaced by the flag's).
    checked = replace(config, agent=replace(agent_cfg, kind="vlm", strategy="seed", visual_input=visual_input))
    model = make_model(checked)
    try:
        agent = make_agent(checked, None, model)
        mode = agent.visual_input
        agent.reset(_check_episode(), config.spec, CHECK_MAX_STEPS)
        drive_one(_FirstReply(), agent.plan_step(_observation(shown[0])))
        decision = drive_one(model, agent.plan_step(_observation(shown[1])))
    finally:
        if isinstance(model, Closeable):
            model.close()
    (call,) = decision.calls
    return CheckResult(
        backend=config.vlm.backend,
        model=config.vlm.model,
        visual_input=mode,
        structured=agent_cfg.structured_output,
        structured_output_degraded=isinstance(model, ReportsStructuredOutput) and model.structured_output_degraded,
        text=call.reply,
        prompt_tokens=call.prompt_tokens,
        completion_tokens=call.completion_tokens,
        latency_s=call.latency_s,
        action=decision.action.value,
        parse_error=call.parse_error,
    )


class _FirstReply:
    """Answers the check's first step with a fixed turn, so the step sent to the model has history and two frames."""

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        reply = json.dumps({"action": Action.TURN_LEFT.value, "reflection": FIRST_REFLECTION})
        return [Completion(text=reply, latency_s=0.0) for _ in batch]


def _check_episode() -> Episode:
    return Episode(
        episode_id="vlm-check",
        scene_id="check/0",
        instruction_text=CHECK_INSTRUCTION,
        start_position=(0.0, 0.0, 0.0),
        start_rotation=yaw_to_quaternion(0.0),
        goal_position=(0.0, 0.0, -3.0),
    )


def _observation(frame: np.ndarray) -> Observation:
    return Observation(rgb=frame, position=(0.0, 0.0, 0.0), heading_rad=0.0)


def format_check(result: CheckResult) -> str:
    """A few human-readable lines (the reply shown with escapes, so control characters are visible)."""
    structured = "on" if result.structured else "off"
    if result.structured_output_degraded:
        structured += " (rejected by the server; sent without it)"
    where = f"{result.backend} {result.model}"
    return "\n".join(
        [
            f"backend:     {where}",
            f"frames:      2 as {result.visual_input}",
            f"structured:  {structured}",
            f"reply:       {result.text!r}",
            f"tokens:      prompt {result.prompt_tokens}, completion {result.completion_tokens}",
            f"latency:     {result.latency_s:.3f} s",
            f"parsed:      {result.action}" + (f" (fallback: {result.parse_error})" if result.parse_error else ""),
        ]
    )
