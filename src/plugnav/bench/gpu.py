"""The GPU check's measurements: the seed agent's step on a model, batched as in lockstep, and one evaluation.

:func:`measure_steps` times the seed agent's own step conversation (``plugnav.bench.tokens.step_prompt``:
the paper's prompt, two frames as one video part, a full history window) sent as one ``generate`` batch of K
rows, as the lockstep driver sends K slots' calls, through :class:`plugnav.bench.loop.TimedModel`. It needs no
simulator, so it runs where rendering does not. :func:`measure_decode` separates decoding from the prompt's
prefill and compares it with the memory-bandwidth limit. :func:`measure_eval` runs a short real evaluation
(house simulators, the runner, the run folder). :class:`StageLog` writes the result after every stage.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from plugnav.agent.parsing import reply_schema
from plugnav.bench.loop import TimedModel, bench_episodes
from plugnav.bench.tokens import step_prompt
from plugnav.config import AgentConfig, Config, build_config
from plugnav.core import AgentSpec, GenerationSettings, VisionLanguageModel
from plugnav.errors import PlugnavError

PRESET = "paper"  # the seed paper's protocol: 256x256 frames at HFOV 120, its prompt


@dataclass(frozen=True)
class CheckSettings:
    """How much the GPU check measures; the defaults (``FULL``) fit in about five minutes on one H100."""

    batch_sizes: tuple[int, ...] = (1, 8)  # lockstep K measured; speed-ups are relative to the first
    timed_steps: int = 3  # timed steps per K (after one warm-up step)
    max_new_tokens: int = 64  # completion budget: forced length without the grammar, the cap with it
    sft_steps: int = 20  # LoRA optimizer steps
    sft_batch_size: int = 4  # examples per SFT step
    export_episodes: int = 4  # embedded train episodes exported as SFT data when none is carried
    export_max_steps: int = 20  # their step limit
    eval_episodes: int = 4  # embedded val_unseen episodes evaluated
    eval_batch: int = 4  # lockstep K of the evaluation
    eval_max_steps: int = 10  # their step limit
    compare_base: bool = True  # also measure the ``base`` tiny model, for comparison with CPU numbers
    pixels: int = 0  # pixels per frame (hf.min_pixels = max_pixels); 0 = the 7B's processor bounds
    decode_repeats: int = 3  # calls averaged per decode measurement
    decode_tokens: int = 64  # tokens generated (forced) per decode measurement


FULL = CheckSettings()
SMOKE = CheckSettings(
    batch_sizes=(1, 2),
    timed_steps=1,
    max_new_tokens=8,
    sft_steps=2,
    sft_batch_size=2,
    export_episodes=2,
    export_max_steps=3,
    eval_episodes=2,
    eval_batch=2,
    eval_max_steps=2,
    compare_base=False,
    pixels=28224,  # 168 x 168: 36 visual tokens per frame pair instead of 256, so the CPU keeps up
    decode_repeats=1,
    decode_tokens=32,  # enough decoding to stand out of a noisy CPU's prefill time
)


class StageLog:
    """The check's result: one JSON document rewritten (atomically) as each stage finishes, and a log.

    A stage that raises is recorded as ``skipped`` with its reason and the next stage runs; a check killed
    by its timeout leaves every finished stage's numbers on disk.
    """

    def __init__(self, json_path: str | Path, header: dict[str, Any], say: Callable[[str], None]) -> None:
        self.path = Path(json_path)
        self.say = say
        self.result: dict[str, Any] = {**header, "stages": {}}
        self._write()

    def stage(self, name: str, measure: Callable[[], dict[str, Any]]) -> dict[str, Any] | None:
        """Run ``measure``; its numbers go under ``result[name]`` with its wall time and status."""
        self.say(f"{name}: started")
        start = time.perf_counter()
        try:
            numbers = measure()
        except Exception as exc:  # a failed stage is a result too; the others still run
            reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
            self.result["stages"][name] = {"status": "skipped", "reason": reason, "seconds": _since(start)}
            self.say(f"{name}: skipped ({reason})")
            self.say("".join(traceback.format_exception(exc)).rstrip())
            self._write()
            return None
        self.result["stages"][name] = {"status": "ok", "seconds": _since(start)}
        self.result[name] = numbers
        self.say(f"{name}: done in {_since(start):.1f} s: {json.dumps(numbers, sort_keys=True)}")
        self._write()
        return numbers

    def note(self, key: str, value: Any) -> None:
        """A top-level entry (the modules the check imported, the total time)."""
        self.result[key] = value
        self._write()

    def _write(self) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(self.result, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        os.replace(tmp, self.path)


def _since(start: float) -> float:
    return round(time.perf_counter() - start, 3)


def paper_config(overrides: dict[str, Any] | None = None) -> Config:
    """The paper preset with ``overrides`` (dotted keys)."""
    return build_config(preset=PRESET, overrides=overrides or {})


def measure_steps(
    model: VisionLanguageModel,
    *,
    agent_cfg: AgentConfig,
    spec: AgentSpec,
    batch_sizes: Sequence[int],
    timed_steps: int,
    structured: bool,
) -> dict[str, float]:
    """Seconds per lockstep step, steps/s, tokens/s per K and the speed-ups over the first K.

    Args:
        model: the backend; for a fixed reply length build it with ``hf.min_new_tokens = agent_cfg.max_new_tokens``.
        agent_cfg: the seed agent's settings (prompt, frames, window, budget).
        spec: the camera (the frames' size).
        batch_sizes: K values; each step sends K copies of the step's conversation in one ``generate`` call.
        timed_steps: timed calls per K, after one untimed warm-up call.
        structured: constrain decoding to the reply schema (natural length) instead of the plain budget.
    """
    instruction = bench_episodes(1)[0].instruction_text
    messages = step_prompt(agent_cfg, spec, "video", instruction)
    schema = reply_schema(agent_cfg.reflection_max_chars) if structured else None
    settings = GenerationSettings(agent_cfg.max_new_tokens, temperature=0.0, json_schema=schema)
    timed = TimedModel(model)
    out: dict[str, float] = {}
    for k in batch_sizes:
        timed.generate([messages] * k, settings)  # warm-up: kernels, the grammar's compilation, allocator
        timed.seconds = 0.0
        prompt = completion = 0
        for _ in range(timed_steps):
            for reply in timed.generate([messages] * k, settings):
                prompt += reply.prompt_tokens or 0
                completion += reply.completion_tokens or 0
        seconds = timed.seconds / timed_steps  # one lockstep step: one batched call
        out[f"s_per_step_k{k}"] = seconds
        out[f"steps_per_s_k{k}"] = k / seconds
        out[f"prompt_tokens_per_step_k{k}"] = prompt / (timed_steps * k)
        out[f"completion_tokens_per_step_k{k}"] = completion / (timed_steps * k)
        out[f"tokens_per_s_k{k}"] = (prompt + completion) / timed.seconds
        out[f"completion_tokens_per_s_k{k}"] = completion / timed.seconds
    first = batch_sizes[0]
    for k in batch_sizes[1:]:
        out[f"speedup_k{k}"] = out[f"steps_per_s_k{k}"] / out[f"steps_per_s_k{first}"]
    return out


def measure_decode(
    model: VisionLanguageModel,
    *,
    agent_cfg: AgentConfig,
    spec: AgentSpec,
    weight_bytes: int,
    bandwidth_gbs: float,
    tokens: int = 64,
    repeats: int = 3,
) -> dict[str, float]:
    """Prefill and decode rates at batch 1 against the memory-bandwidth limit.

    The same conversation is generated with a budget of 1 token (the prefill and one step) and of ``tokens``
    (forced: build the model with ``hf.min_new_tokens >= tokens``); the difference is pure decoding. Each decoded
    token reads every weight once, so ``bandwidth / weight bytes`` bounds the decode rate at batch 1.
    """
    instruction = bench_episodes(1)[0].instruction_text
    messages = step_prompt(agent_cfg, spec, "video", instruction)
    timed = TimedModel(model)

    def mean_seconds(budget: int) -> tuple[float, int, int]:
        settings = GenerationSettings(budget, temperature=0.0)
        timed.generate([messages], settings)  # warm-up
        timed.seconds = 0.0
        replies = [timed.generate([messages], settings)[0] for _ in range(repeats)]
        return timed.seconds / repeats, replies[-1].prompt_tokens or 0, replies[-1].completion_tokens or 0

    prefill_s, prompt_tokens, _ = mean_seconds(1)
    full_s, _, completion_tokens = mean_seconds(tokens)
    if completion_tokens < 2 or full_s <= prefill_s:
        raise PlugnavError(
            f"decode: {completion_tokens} tokens in {full_s:.3f} s against a prefill of {prefill_s:.3f} s: "
            "the length was not forced, or decoding drowned in timing noise"
        )
    decode_rate = (completion_tokens - 1) / (full_s - prefill_s)
    limit = bandwidth_gbs * 1e9 / weight_bytes
    return {
        "prefill_s": prefill_s,
        "prompt_tokens": float(prompt_tokens),
        "prefill_tokens_per_s": prompt_tokens / prefill_s,
        "decode_tokens": float(completion_tokens),
        "decode_tokens_per_s": decode_rate,
        "decode_ms_per_token": 1000.0 / decode_rate,
        "weight_gb": weight_bytes / 1e9,
        "bandwidth_gbs": bandwidth_gbs,
        "decode_limit_tokens_per_s": limit,
        "decode_fraction_of_limit": decode_rate / limit,
    }


def measure_eval(config: Config, out_dir: str | Path, model: VisionLanguageModel | None = None) -> dict[str, Any]:
    """A real evaluation into ``out_dir`` (house simulators, the runner, the run folder): seconds per step.

    Args:
        config: the run (episodes, batch, step limit, model).
        out_dir: a fresh run folder.
        model: a model already loaded for ``config`` (the 7B-shaped one is not built twice); default: build it.
    """
    from plugnav.eval.evaluation import DEFAULT_COMPONENTS, evaluate

    components = DEFAULT_COMPONENTS if model is None else replace(DEFAULT_COMPONENTS, model=lambda _config: model)
    start = time.perf_counter()
    result = evaluate(
        config, out_dir, command=["gpu-check", "eval"], progress=False, components=components, label="gpu-check"
    )
    seconds = time.perf_counter() - start
    steps = errors = 0
    with (Path(result.run_dir) / "episodes.jsonl").open(encoding="utf-8") as lines:
        for line in lines:
            record = json.loads(line)
            steps += int(record["steps"])
            errors += bool(record.get("error"))
    if errors:
        raise PlugnavError(f"eval: {errors} of {result.ran} episodes ended in an error (see {result.run_dir})")
    return {
        "episodes": float(result.ran),
        "batch": float(config.run.batch),
        "steps": float(steps),
        "seconds": seconds,
        "s_per_step": seconds / steps if steps else None,
        "steps_per_s": steps / seconds,
        "model_s_per_step": result.summary.get("model_s_per_step"),
        "summary_s_per_step": result.summary.get("s_per_step"),
        "prompt_tokens_per_step": result.summary.get("prompt_tokens_per_step"),
        "completion_tokens_per_step": result.summary.get("completion_tokens_per_step"),
    }


def fixed_length(agent_cfg: AgentConfig) -> AgentConfig:
    """The agent's settings for the forced-length run: no grammar (its processor fails when min = max)."""
    return replace(agent_cfg, structured_output=False)


def imported_modules() -> list[str]:
    """Top-level names of every module imported so far (which wheels the check needs where it runs)."""
    return sorted({name.split(".")[0] for name in sys.modules if not name.startswith("_")})
