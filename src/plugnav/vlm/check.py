"""``plugnav vlm check``: one two-frame, navigation-style request to the configured backend.

The first thing to run against a new server or checkpoint: it shows the reply, the token counts and the latency
of exactly the kind of request an evaluation sends (a system prompt, an instruction, two frames, a JSON reply).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from PIL import Image

from plugnav.config import VLMConfig
from plugnav.core import ImagePart, Message, VideoPart
from plugnav.errors import ConfigError
from plugnav.vlm import make_vlm

CHECK_SYSTEM_PROMPT = (
    "You are a navigation agent in an indoor house. You see through a forward-facing camera. "
    "Each step you choose one action: move_forward (0.25 m), turn_left (15 degrees), turn_right (15 degrees) "
    "or stop."
)
CHECK_USER_PROMPT = (
    "Instruction: walk through the doorway ahead and stop next to the table. Step 1 of 50, 49 steps left. "
    "First frame: before your last action; second frame: now. Answer with exactly one JSON object with the keys "
    '"action" (one of move_forward, turn_left, turn_right, stop) and "reflection" (what you see, what is done, '
    "what comes next)."
)
# The reply schema the check asks for (the agent builds its own; vlm/ does not import agent/).
CHECK_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "action": {"enum": ["move_forward", "turn_left", "turn_right", "stop"]},
        "reflection": {"type": "string", "maxLength": 120},
    },
    "required": ["action", "reflection"],
    "additionalProperties": False,
}
CHECK_MAX_NEW_TOKENS = 96  # enough for the action and a 120-character reflection from a real model
CHECK_FRAME_SIZE = 256  # synthetic frames: square, pixels per side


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


def check_request(frames: tuple[np.ndarray, np.ndarray], visual_input: str) -> list[Message]:
    """The check's conversation: static text first, then the two frames, as the agent lays it out."""
    visual: tuple[ImagePart, ...] | tuple[VideoPart] = (
        (VideoPart(frames),) if visual_input == "video" else tuple(ImagePart(f) for f in frames)
    )
    return [
        Message("system", (CHECK_SYSTEM_PROMPT,)),
        Message("user", (CHECK_USER_PROMPT, *visual)),
    ]


def check_vlm(
    config: VLMConfig,
    *,
    frames: tuple[np.ndarray, np.ndarray] | None = None,
    visual_input: Literal["auto", "video", "images"] = "auto",
    structured: bool = True,
    max_new_tokens: int | None = None,
) -> CheckResult:
    """Build the configured backend, send one two-frame request, report what came back.

    ``frames`` default to two synthetic gradients; ``max_new_tokens`` to ``CHECK_MAX_NEW_TOKENS``.
    """
    model = make_vlm(config)
    try:
        mode = model.prefers_visual_input if visual_input == "auto" else visual_input
        if mode not in ("video", "images"):
            raise ConfigError(f"--visual-input: expected auto, video or images; got {visual_input!r}")
        conversation = check_request(frames if frames is not None else synthetic_frames(), mode)
        (completion,) = model.generate(
            [conversation],
            max_new_tokens=max_new_tokens or CHECK_MAX_NEW_TOKENS,
            temperature=0.0,
            json_schema=CHECK_SCHEMA if structured else None,
        )
    finally:
        close = getattr(model, "close", None)
        if close is not None:
            close()
    return CheckResult(
        backend=config.backend,
        model=config.model,
        visual_input=mode,
        structured=structured,
        structured_output_degraded=bool(getattr(model, "structured_output_degraded", False)),
        text=completion.text,
        prompt_tokens=completion.prompt_tokens,
        completion_tokens=completion.completion_tokens,
        latency_s=completion.latency_s,
    )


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
        ]
    )
