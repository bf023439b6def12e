"""``plugnav vlm serve-args``: the ``vllm serve`` flags a configuration needs, from its strategy's call budget.

A strategy states the most images, videos and prompt tokens one of its calls sends
(:class:`plugnav.core.CallBudget`); a vLLM server started with smaller ``--limit-mm-per-prompt`` or
``--max-model-len`` refuses those calls. Printing the flags from the budget keeps the server command and the
strategy's options from disagreeing.
"""

from __future__ import annotations

import json
import math
import shlex
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from plugnav.agent.prompt import resolve_visual_input
from plugnav.config import Config
from plugnav.core import CallBudget, StatesCallBudget
from plugnav.errors import ConfigError
from plugnav.tables import STRATEGIES, VLM_BACKENDS, resolve

MODEL_LEN_STEP = 256  # --max-model-len is rounded up to a multiple of this
# vLLM's structured outputs with xgrammar; no whitespace between JSON tokens gives replies the transformers
# backend's fixed separators (and shorter replies).
STRUCTURED_OUTPUTS_CONFIG = {"backend": "xgrammar", "disable_any_whitespace": True}


@dataclass(frozen=True)
class ServeArgs:
    """The flags, and what they were derived from."""

    budget: CallBudget  # the strategy's per-call bounds under the configuration
    strategy: str
    max_model_len: int  # prompt bound + agent.max_new_tokens, rounded up; capped by the checkpoint's context
    model_context: int | None  # the checkpoint's max_position_embeddings, where a local folder says it
    args: tuple[str, ...]

    @property
    def capped(self) -> bool:
        """The budget's bound is larger than the checkpoint's context, so ``--max-model-len`` is the context."""
        return self.model_context is not None and self.max_model_len >= self.model_context

    def command_line(self) -> str:
        """The flags as one shell-quoted line."""
        return shlex.join(self.args)


def call_budget(config: Config) -> CallBudget:
    """The per-call budget of ``config``'s strategy, ``agent.visual_input = auto`` resolved for its backend.

    Raises:
        ConfigError: the strategy does not state a budget (no ``call_budget`` classmethod).
    """
    strategy = resolve(STRATEGIES, config.agent.strategy, key="agent.strategy")
    if not isinstance(strategy, StatesCallBudget):
        raise ConfigError(
            f"agent.strategy: {config.agent.strategy!r} does not state its per-call budget "
            "(a classmethod call_budget(config) returning plugnav.core.CallBudget)"
        )
    if config.agent.visual_input == "auto":
        backend = resolve(VLM_BACKENDS, config.vlm.backend, key="vlm.backend")
        preferred = getattr(backend, "prefers_visual_input", None)
        if isinstance(preferred, str):
            visual = resolve_visual_input("auto", preferred)
            config = replace(config, agent=replace(config.agent, visual_input=visual))
    return strategy.call_budget(config)


def serve_args(config: Config, model: str | None = None) -> ServeArgs:
    """The ``vllm serve`` flags ``config`` needs.

    Args:
        config: the run's configuration (strategy, options, frame size, ``openai.structured_output_style``).
        model: a local checkpoint folder; its ``config.json`` caps ``--max-model-len`` at the model's context.
    """
    budget = call_budget(replace(config, vlm=replace(config.vlm, backend="openai")))  # a vLLM server's client
    needed = budget.prompt_tokens + config.agent.max_new_tokens
    length = math.ceil(needed / MODEL_LEN_STEP) * MODEL_LEN_STEP
    context = model_context(Path(model)) if model else None
    if context is not None:
        length = min(length, context)
    limits = {"image": budget.images, "video": budget.videos}
    args = ["--limit-mm-per-prompt", json.dumps(limits), "--max-model-len", str(length)]
    if config.openai.structured_output_style != "none" and config.agent.structured_output:
        args += ["--structured-outputs-config", json.dumps(STRUCTURED_OUTPUTS_CONFIG)]
    return ServeArgs(budget, config.agent.strategy, length, context, tuple(args))


def widest_serve_args(configs: Sequence[Config], model: str | None = None) -> ServeArgs:
    """The flags of one server that takes every call of every configuration in ``configs`` (at least one)."""
    results = [serve_args(config, model) for config in configs]
    budget = results[0].budget
    for result in results[1:]:
        budget = budget.widest(result.budget)
    widest = max(results, key=lambda r: r.max_model_len)
    limits = json.dumps({"image": budget.images, "video": budget.videos})
    args = ["--limit-mm-per-prompt", limits, "--max-model-len", str(widest.max_model_len)]
    structured = next((r.args[-2:] for r in results if "--structured-outputs-config" in r.args), ())
    return ServeArgs(
        budget,
        "+".join(dict.fromkeys(r.strategy for r in results)),
        widest.max_model_len,
        widest.model_context,
        (*args, *structured),
    )


def model_context(folder: Path) -> int | None:
    """``max_position_embeddings`` of a local checkpoint (its text part), or None where the folder does not say."""
    path = folder / "config.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    for section in (data.get("text_config"), data):
        if isinstance(section, dict) and isinstance(section.get("max_position_embeddings"), int):
            return section["max_position_embeddings"]
    return None


def format_note(result: ServeArgs) -> str:
    """One line for stderr: the budget the flags come from (and the cap, where the checkpoint's context set it)."""
    budget = result.budget
    note = (
        f"plugnav: {result.strategy}: at most {budget.images} image(s), {budget.videos} video(s) and "
        f"{budget.prompt_tokens} prompt tokens (an upper bound) per call"
    )
    if result.capped:
        note += f"; --max-model-len capped at the checkpoint's context, {result.model_context}"
    return note
