"""The pieces of a strategy's per-call budget (:class:`plugnav.core.CallBudget`): frames and prompt text.

Prompt tokens are an upper bound, not a guess: a byte-level BPE tokenizer (Qwen's) spends at most one token per
UTF-8 byte of text, so the text is counted in bytes, from the template files themselves (the rendered text
is shorter: tags and comments are dropped) plus what fills them at their longest: the instruction at
``agent.max_instruction_words`` words, a full history window of reflections at ``agent.reflection_max_chars``,
the look-around labels, every re-ask. Frames are counted as Qwen2.5-VL's vision encoder sees them at the
configured frame size.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from plugnav.agent.options import LOOK_NEVER, OPTIONS_DIR, look_around_turns
from plugnav.config import Config

INSTRUCTION_WORD_BYTES = 12  # a word and its space; English R2R/RxR words average ~5 characters, few exceed 11
HISTORY_ENTRY_BYTES = 80  # what an entry adds around its reflection: "step 12: move_forward (walk 1.5 m, ...)"
VIEW_LABEL_BYTES = 24  # "View 120 deg right:" and its separator
MESSAGE_TOKENS = 8  # chat template tokens around each message (<|im_start|>role\n ... <|im_end|>\n)
FRAME_MARKER_TOKENS = 2  # <|vision_start|> and <|vision_end|> around each image or video
PATCH = 28  # Qwen2.5-VL: 14-pixel patches merged 2x2, so one token per 28x28 pixels
TEMPORAL_PATCH = 2  # Qwen2.5-VL video: two frames per temporal patch
QWEN_MIN_PIXELS = 56 * 56  # the processor's defaults, which a server's checkpoint may keep
QWEN_MAX_PIXELS = 28 * 28 * 1280


def look_around_views(config: Config, mode: str) -> int:
    """Views in a decision's look-around strip: none, or ``agent.look_around_views`` of what the circle shows."""
    if mode == LOOK_NEVER:
        return 0
    spec = config.spec
    seen = 1 + spec.panorama_views if spec.panorama_views else look_around_turns(spec)
    return min(config.agent.look_around_views, seen)


def frame_tokens(config: Config) -> int:
    """Tokens of one image at the configured frame size, the larger of the checkpoint defaults and ``hf``'s caps."""
    height, width = config.spec.height, config.spec.width
    return max(
        _resized_tokens(height, width, QWEN_MIN_PIXELS, QWEN_MAX_PIXELS),
        _resized_tokens(height, width, config.hf.min_pixels, config.hf.max_pixels),
    )


def video_tokens(config: Config, frames: int) -> int:
    """Tokens of one video of ``frames`` frames (pairs of frames share a temporal patch)."""
    return math.ceil(frames / TEMPORAL_PATCH) * frame_tokens(config)


def text_tokens(templates: Iterable[Path], config: Config, *, extra_bytes: int = 0) -> int:
    """Upper bound on the text tokens of a call rendered from ``templates`` and filled at their longest.

    Args:
        templates: every template file whose text can be in the call.
        config: gives the instruction, history and reflection bounds.
        extra_bytes: what the strategy adds besides (option lists, view labels).
    """
    agent = config.agent
    fixed = sum(path.stat().st_size for path in templates)
    instruction = agent.max_instruction_words * INSTRUCTION_WORD_BYTES
    history = agent.history_window * (agent.reflection_max_chars + HISTORY_ENTRY_BYTES)
    return fixed + instruction + history + extra_bytes


def strip_text_bytes(views: int) -> int:
    """The look-around strip's introduction and labels."""
    return (OPTIONS_DIR / "views.j2").stat().st_size + views * VIEW_LABEL_BYTES if views else 0


def retry_tokens(config: Config, retry_template: Path) -> int:
    """What the re-asks after unusable replies add: each bad reply (at most ``max_new_tokens``) and the re-ask."""
    agent = config.agent
    return agent.parse_retries * (agent.max_new_tokens + retry_template.stat().st_size + 2 * MESSAGE_TOKENS)


def image_tokens(config: Config) -> int:
    """Tokens of one image in a call: the frame at the configured size and its vision markers."""
    return frame_tokens(config) + FRAME_MARKER_TOKENS


def decision_text_tokens(
    config: Config, templates: Iterable[Path], retry_template: Path, views: int, extra_bytes: int = 0
) -> int:
    """Upper bound on a decision call's text: its two messages from ``templates``, the look-around strip's labels
    for ``views`` views, ``extra_bytes`` the strategy adds (option lists), and the re-asks from ``retry_template``."""
    return (
        text_tokens(templates, config, extra_bytes=strip_text_bytes(views) + extra_bytes)
        + 2 * MESSAGE_TOKENS
        + retry_tokens(config, retry_template)
    )


def verify_text_tokens(config: Config, extra_bytes: int = 0) -> int:
    """Upper bound on a verify_stop call's text: its template, the instruction, the history, the options."""
    agent = config.agent
    return (
        (OPTIONS_DIR / "verify_stop.j2").stat().st_size
        + agent.max_instruction_words * INSTRUCTION_WORD_BYTES
        + agent.history_window * HISTORY_ENTRY_BYTES
        + extra_bytes
        + MESSAGE_TOKENS
    )


def _resized_tokens(height: int, width: int, min_pixels: int, max_pixels: int) -> int:
    """Qwen2.5-VL's ``smart_resize``: sides to multiples of 28 within the pixel bounds, one token per 28x28."""
    h = max(PATCH, round(height / PATCH) * PATCH)
    w = max(PATCH, round(width / PATCH) * PATCH)
    if h * w > max_pixels:
        scale = math.sqrt(height * width / max_pixels)
        h = max(PATCH, math.floor(height / scale / PATCH) * PATCH)
        w = max(PATCH, math.floor(width / scale / PATCH) * PATCH)
    elif h * w < min_pixels:
        scale = math.sqrt(min_pixels / (height * width))
        h = math.ceil(height * scale / PATCH) * PATCH
        w = math.ceil(width * scale / PATCH) * PATCH
    return (h // PATCH) * (w // PATCH)
