"""Prompt and completion tokens per step, counted by the transformers backend on the tiny checkpoint.

The tiny checkpoint's image and video processors are Qwen2.5-VL's with the 7B's settings (patch 14,
merge 2, temporal patch 2) and the backend passes ``HFConfig.min_pixels``/``max_pixels`` to both, so
the visual token counts are the 7B's exactly. Its tokenizer is a ~1,000-token BPE trained on navigation
prose (``plugnav.vlm.tiny_corpus``), not Qwen's 151k vocabulary: text costs about 1.1-1.25 tokens per
word piece here where Qwen's costs about one, so the visual counts are reported on their own too (the
prompt's tokens minus those of the same prompt without its frames).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from plugnav.agent.history import HistoryEntry
from plugnav.agent.parsing import reply_schema
from plugnav.agent.prompt import PromptBuilder, PromptState
from plugnav.bench.instant import SCRIPT
from plugnav.config import AgentConfig
from plugnav.core import (
    AgentSpec,
    GenerationSettings,
    ImagePart,
    Message,
    VideoPart,
    VisionLanguageModel,
    render_messages,
)

# (name, frames per step, visual input): one frame; two frames as one video part; two frames as two images.
LAYOUTS: tuple[tuple[str, int, str], ...] = (("image1", 1, "images"), ("video2", 2, "video"), ("images2", 2, "images"))
WINDOWS = (0, 5)  # history windows W counted
STEP = 6  # the step counted: late enough for a full W = 5 history
COMPLETION_ROWS = 4  # replies generated to average completion tokens over
FRAME_SEED = 0  # random frames: the count depends on the size only


def _history(steps: int) -> tuple[HistoryEntry, ...]:
    """Past entries with the instant model's reflections (typical length)."""
    return tuple(HistoryEntry(i + 1, *SCRIPT[i % len(SCRIPT)]) for i in range(steps))


def step_prompt(
    agent_cfg: AgentConfig, spec: AgentSpec, visual_input: str, instruction: str, step: int = STEP
) -> list[Message]:
    """The conversation the agent sends at ``step`` of an episode (frames random, history scripted)."""
    history = _history(step - 1)
    state = PromptState(
        instruction=instruction,
        step=step,
        max_steps=500,
        history=history[-agent_cfg.history_window :] if agent_cfg.history_window else (),
        last=history[-1] if history else None,
    )
    rng = np.random.default_rng(FRAME_SEED)
    frames = [rng.integers(0, 256, (spec.height, spec.width, 3), dtype=np.uint8) for _ in range(agent_cfg.frames)]
    return PromptBuilder(agent_cfg, spec, visual_input=visual_input).build(state, frames)


def _without_frames(messages: Sequence[Message]) -> list[Message]:
    return [Message(m.role, tuple(p for p in m.content if not isinstance(p, (ImagePart, VideoPart)))) for m in messages]


def _prompt_tokens(model: VisionLanguageModel, messages: Sequence[Message]) -> int:
    completion = model.generate([messages], GenerationSettings(max_new_tokens=1, temperature=0.0))[0]
    if completion.prompt_tokens is None:
        raise RuntimeError("the model did not report prompt tokens")
    return completion.prompt_tokens


def measure_tokens(
    model: VisionLanguageModel, *, agent_cfg: AgentConfig, spec: AgentSpec, instruction: str
) -> dict[str, float]:
    """``prompt_tokens_<layout>[_w<W>]``, ``visual_tokens_<layout>``, ``completion_tokens_mean`` and ratios.

    The unsuffixed ``prompt_tokens_<layout>`` is at W = 5 (the default window).
    """
    out: dict[str, float] = {}
    for window in WINDOWS:
        for name, frames, visual_input in LAYOUTS:
            cfg = replace(agent_cfg, frames=frames, history_window=window)
            messages = step_prompt(cfg, spec, visual_input, instruction)
            total = _prompt_tokens(model, messages)
            out[f"prompt_tokens_{name}_w{window}"] = float(total)
            if window == WINDOWS[-1]:
                out[f"prompt_tokens_{name}"] = float(total)
                out[f"visual_tokens_{name}"] = float(total - _prompt_tokens(model, _without_frames(messages)))
    out["video2_to_image1_ratio"] = out["prompt_tokens_video2"] / out["prompt_tokens_image1"]
    out["visual_video2_to_image1_ratio"] = out["visual_tokens_video2"] / out["visual_tokens_image1"]
    out["images2_to_video2_ratio"] = out["prompt_tokens_images2"] / out["prompt_tokens_video2"]

    # Completion tokens with the agent's own settings (budget, reply schema) on the default layout.
    messages = step_prompt(agent_cfg, spec, "video", instruction)
    schema = reply_schema(agent_cfg.reflection_max_chars) if agent_cfg.structured_output else None
    settings = GenerationSettings(agent_cfg.max_new_tokens, agent_cfg.temperature, json_schema=schema)
    replies = model.generate([messages] * COMPLETION_ROWS, settings)
    counts = [c.completion_tokens for c in replies if c.completion_tokens is not None]
    out["completion_tokens_mean"] = float(np.mean(counts)) if counts else float("nan")
    out["completion_tokens_budget"] = float(agent_cfg.max_new_tokens)
    out.update(prefix_sharing(agent_cfg, spec, instruction))
    return out


def prefix_sharing(agent_cfg: AgentConfig, spec: AgentSpec, instruction: str) -> dict[str, float]:
    """How much of a step's prompt text is identical to the step before's (what prefix caching can reuse).

    Characters of the conversation as text (frames as placeholders); ``instruction_in_shared_prefix``
    is 1.0 when the instruction lies inside the shared prefix, as the layout intends.
    """
    before = render_messages(step_prompt(agent_cfg, spec, "video", instruction, STEP))
    after = render_messages(step_prompt(agent_cfg, spec, "video", instruction, STEP + 1))
    differs = (i for i, (a, b) in enumerate(zip(before, after, strict=False)) if a != b)
    shared = next(differs, min(len(before), len(after)))
    position = after.find(instruction)
    return {
        "prompt_shared_prefix_chars": float(shared),
        "prompt_chars": float(len(after)),
        "prompt_shared_prefix_fraction": shared / len(after),
        "instruction_in_shared_prefix": float(position >= 0 and position + len(instruction) <= shared),
    }
