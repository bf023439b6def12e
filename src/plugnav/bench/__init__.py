"""``plugnav bench``: how fast the simulator, the loop around the model and the batched model calls are.

:func:`run_bench` measures, at 256x256 with two frames and a history window of 5:

* ``sim`` — house simulator steps/s (render + motion), first reset and reset into another house,
  in a freshly spawned process (``plugnav.bench.sim.measure_sim``);
* ``overhead`` — agent + runner time per step around the :class:`~plugnav.bench.instant.InstantModel`
  (prompt building, parsing, distance to goal, records, frame hand-off), once with the OpenAI-compatible
  backend's client-side JPEG/base64 encoding of the frames included (the primary number) and once without;
* ``inprocess`` — end-to-end lockstep steps/s at K = 1, 4, 8 with the tiny Qwen2.5-VL checkpoint in this
  process (transformers backend, one padded ``generate`` per step), speed-ups relative to K = 1;
* ``server`` — the same against ``transformers serve --continuous-batching`` on loopback (K concurrent requests),
  or against a server already running (``server_url``: vLLM, SGLang, ...);
* ``tokens`` — prompt tokens per step for one frame, two frames as video, two frames as images at W = 0 and
  W = 5, completion tokens per step, and how much of each prompt the next step shares (prefix caching);
* ``strategies`` — per strategy (the oracle choosers, and seed and waypoints with the tiny checkpoint): SR,
  decisions per episode and model calls per metre at 50 and 500 steps (``plugnav.bench.strategies``).

Numbers depend on the machine and on what else runs on it; ``machine`` is part of the result.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from plugnav.bench.instant import InstantModel
from plugnav.bench.loop import bench_episodes, measure_lockstep, measure_overhead, warm_up_houses
from plugnav.config import AgentConfig, Config, OpenAIConfig, VLMConfig
from plugnav.core import AgentSpec
from plugnav.errors import ConfigError

SECTIONS = ("sim", "overhead", "inprocess", "server", "tokens", "strategies")
BATCH_SIZES = (1, 4, 8)  # K measured end to end; speed-ups are relative to the first
SERVER_CONCURRENCY = 8  # concurrent requests the OpenAI-compatible client may have in flight (= the largest K)

# Throughput targets; checked in the bench's table, never in tests (this machine is too noisy for that).
TARGETS: dict[str, tuple[str, float]] = {
    "overhead_ms_median": ("<=", 5.0),
    "inprocess_speedup_k8": (">=", 3.0),
    "server_speedup_k8": (">=", 3.0),
    # Two frames as one video vs one image, visual tokens only: the text around them differs (it describes
    # two frames instead of one), and that is reported beside it as video2_to_image1_ratio.
    "visual_video2_to_image1_ratio": ("<=", 1.0),
    "sim_steps_per_s": (">=", 200.0),
}


@dataclass(frozen=True)
class BenchSettings:
    """How much to measure; the defaults (``FULL``) are the full benchmark, ``QUICK`` fits in about two minutes
    on a 2-core CPU."""

    sim_steps: int = 1000  # simulator steps timed
    overhead_steps: int = 500  # steps timed around the instant model
    overhead_episode_steps: int = 50  # step budget of those episodes (records are written as they end)
    lockstep_steps: tuple[int, ...] = (12, 6, 4)  # lockstep steps timed per K in BATCH_SIZES (after one warm-up step)
    # Completion budget end to end (the tiny random model uses nearly all of it): a real reply's length,
    # {"action": ..., "reflection": ...} with a reflection of about 200 characters is ~64 tokens (a 300-character
    # one, the prompt's limit, ~85). The tiny model's replies never parse against transformers serve (which
    # ignores the reply schema), so each step there is a request plus a re-ask: keep the step counts small.
    max_new_tokens: int = 64
    strategy_episodes: int = 20  # strategies section: episodes per oracle run (at 50 and at 500 steps)
    strategy_model_episodes: int = 3  # strategies section: episodes per tiny-model strategy run
    strategy_model_limits: tuple[int, ...] = (50, 500)  # strategies section: step limits of the tiny-model runs


FULL = BenchSettings()
QUICK = BenchSettings(
    sim_steps=300,
    overhead_steps=100,
    overhead_episode_steps=25,
    lockstep_steps=(4, 2, 2),
    strategy_episodes=5,
    strategy_model_episodes=1,
    strategy_model_limits=(50,),  # the seed strategy calls the model at every one of 500 steps: minutes here
)


def machine() -> str:
    """CPU model (from /proc/cpuinfo where there is one) and the cores this process may use."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model or 'unknown CPU'}, {cores} cores"


def parse_sections(only: str | Iterable[str] | None) -> tuple[str, ...]:
    """``"sim,tokens"`` or a list -> the sections in canonical order; ``None`` -> all.

    Raises:
        ConfigError: an unknown section name.
    """
    if only is None:
        return SECTIONS
    names = [n.strip() for n in (only.split(",") if isinstance(only, str) else only) if n.strip()]
    unknown = sorted(set(names) - set(SECTIONS))
    if unknown or not names:
        raise ConfigError(f"--only: expected a comma-separated subset of {','.join(SECTIONS)}; got {only!r}")
    return tuple(s for s in SECTIONS if s in names)


def run_bench(
    *,
    quick: bool = False,
    json_path: str | Path | None = None,
    only: str | Iterable[str] | None = None,
    checkpoint: str | Path | None = None,
    server_url: str | None = None,
    server_model: str | None = None,
    log: Callable[[str], None] | None = None,
    settings: BenchSettings | None = None,
) -> dict[str, Any]:
    """Measure the sections ``only`` names (default: all) and return one flat dict (also written to ``json_path``).

    Args:
        quick: the smaller :data:`QUICK` settings instead of :data:`FULL`.
        json_path: where to write the result as JSON.
        only: section names (see :data:`SECTIONS`), as a list or comma-separated.
        checkpoint: a tiny checkpoint folder to use; default: build one in a scratch folder.
        server_url: the ``server`` section measures this running OpenAI-compatible server (``.../v1``) instead
            of starting ``transformers serve``.
        server_model: the model name to request from ``server_url``; default: the first one it lists.
        log: called with a line as each measurement starts.
        settings: how much to measure, in place of :data:`QUICK` or :data:`FULL`.
    """
    sections = parse_sections(only)
    _check_server_options(sections, server_url, server_model)
    settings = settings or (QUICK if quick else FULL)
    say = log or (lambda _line: None)
    spec = AgentSpec()  # 256 x 256, HFOV 90
    agent_cfg = AgentConfig(frames=2, history_window=5)
    e2e_cfg = replace(agent_cfg, max_new_tokens=settings.max_new_tokens)  # the end-to-end sections' budget
    result: dict[str, Any] = {
        "machine": machine(),
        "quick": quick,
        "sections": ",".join(sections),
        "e2e_max_new_tokens": settings.max_new_tokens,
    }

    def keep(section: str, measure: Callable[[], dict[str, Any]]) -> None:
        result.update(_timed(section, measure))
        if json_path is not None:  # after every section, so a long run that is stopped keeps what it measured
            Path(json_path).write_text(json.dumps(result, indent=2, sort_keys=True) + "\n", encoding="utf-8")

    if "sim" in sections:
        say(f"sim: {settings.sim_steps} steps in a fresh process")
        keep("sim", lambda: _sim(settings))
    if "overhead" in sections:
        say(f"overhead: {settings.overhead_steps} steps around the instant model, with and without JPEG encoding")
        keep("overhead", lambda: _overhead(settings, spec, agent_cfg))
    # The sections that need the tiny checkpoint here (a running server brings its own model).
    model_sections = [
        s for s in sections if s in ("inprocess", "tokens", "strategies") or (s == "server" and server_url is None)
    ]
    if model_sections:
        with tempfile.TemporaryDirectory(prefix="plugnav-bench-tiny-") as scratch:
            folder = Path(checkpoint) if checkpoint else _tiny_checkpoint(scratch, say)
            hf_model = _hf_model(folder) if {"tokens", "inprocess"} & set(model_sections) else None
            if "tokens" in sections:
                say("tokens: prompt tokens per layout and window, completion tokens")
                instruction = bench_episodes(1)[0].instruction_text
                keep("tokens", lambda: _tokens(hf_model, agent_cfg, spec, instruction))
            if "inprocess" in sections:
                say(f"inprocess: lockstep K = {', '.join(map(str, BATCH_SIZES))} with the tiny checkpoint")
                keep("inprocess", lambda: _lockstep("inprocess", hf_model, "video", settings, spec, e2e_cfg))
            if "server" in sections and server_url is None:
                say("server: starting transformers serve --continuous-batching on loopback")
                keep("server", lambda: _server(folder, settings, spec, e2e_cfg, say))
            if "strategies" in sections:
                # Seed 2's random weights walk (seeds 0 and 1 stop at once), as in the demo.
                moving = Path(checkpoint) if checkpoint else _tiny_checkpoint(scratch, say, seed=2)
                keep("strategies", lambda: _strategies(moving, settings, say))
    if "server" in sections and server_url is not None:
        say(f"server: measuring the running server at {server_url}")
        keep("server", lambda: _running_server(server_url, server_model, settings, spec, e2e_cfg))
    return result


def _strategies(folder: Path, settings: BenchSettings, say: Callable[[str], None]) -> dict[str, Any]:
    from plugnav.bench.strategies import measure_strategies

    return measure_strategies(
        folder,
        episodes=settings.strategy_episodes,
        model_episodes=settings.strategy_model_episodes,
        model_limits=settings.strategy_model_limits,
        max_new_tokens=settings.max_new_tokens,
        say=say,
    )


def _check_server_options(sections: Sequence[str], url: str | None, model: str | None) -> None:
    """Raises ConfigError for server options that would be ignored or cannot work."""
    if model is not None and url is None:
        raise ConfigError("bench --server-model: only with --server-url (transformers serve uses its own checkpoint)")
    if url is None:
        return
    if "server" not in sections:
        raise ConfigError(f"bench --server-url: the server section is not measured (--only {','.join(sections)})")
    if "," in url or not url.startswith(("http://", "https://")):
        raise ConfigError(f"bench --server-url: expected one http(s) URL ending in /v1; got {url!r}")


def _timed(section: str, measure: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    start = time.perf_counter()
    out = measure()
    out[f"bench_seconds_{section}"] = time.perf_counter() - start
    return out


def _sim(settings: BenchSettings) -> dict[str, Any]:
    from plugnav.bench.sim import measure_sim

    sim = measure_sim(settings.sim_steps)
    return {
        "sim_steps_per_s": sim["steps_per_s"],
        "first_reset_s": sim["first_reset_s"],
        "other_house_reset_s": sim["other_house_reset_s"],
        "same_house_reset_s": sim["same_house_reset_s"],
    }


def _overhead(settings: BenchSettings, spec: AgentSpec, agent_cfg: AgentConfig) -> dict[str, Any]:
    from plugnav.eval.components import make_model

    def overhead(model: InstantModel, visual_input: str) -> dict[str, float]:
        return measure_overhead(
            model,
            steps=settings.overhead_steps,
            episode_steps=settings.overhead_episode_steps,
            spec=spec,
            agent_cfg=agent_cfg,
            visual_input=visual_input,
        )

    # The OpenAI-compatible backend's own payload encoding (JPEG + base64 per frame); no server is contacted.
    client = make_model(Config(vlm=VLMConfig(backend="openai")))
    try:
        encoded = overhead(InstantModel(on_batch=client.encode_batch, prefers_visual_input="images"), "images")
    finally:
        client.close()
    plain = overhead(InstantModel(), "video")
    return {
        "overhead_ms_median": encoded["median"],
        "overhead_ms_p95": encoded["p95"],
        "overhead_noencode_ms_median": plain["median"],
        "overhead_noencode_ms_p95": plain["p95"],
        "overhead_steps": encoded["steps"],
    }


def _tiny_checkpoint(scratch: str, say: Callable[[str], None], *, seed: int = 0) -> Path:
    from plugnav.vlm.tiny import make_tiny_checkpoint

    say(f"building the tiny Qwen2.5-VL checkpoint (seed {seed})")
    return make_tiny_checkpoint(Path(scratch) / f"tiny-seed{seed}", seed=seed)


def _hf_model(folder: Path) -> Any:
    from plugnav.eval.components import make_model

    # HFConfig's min/max pixels are Qwen2.5-VL-7B's: the visual token counts are the 7B's.
    return make_model(Config(vlm=VLMConfig(backend="hf", model=str(folder))))


def _tokens(model: Any, agent_cfg: AgentConfig, spec: AgentSpec, instruction: str) -> dict[str, Any]:
    from plugnav.bench.tokens import measure_tokens

    return measure_tokens(model, agent_cfg=agent_cfg, spec=spec, instruction=instruction)


def _lockstep(
    prefix: str, model: Any, visual_input: str, settings: BenchSettings, spec: AgentSpec, agent_cfg: AgentConfig
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    episodes = bench_episodes(max(BATCH_SIZES))
    warm_up_houses(episodes, spec)
    for k, steps in zip(BATCH_SIZES, settings.lockstep_steps, strict=True):
        measured = measure_lockstep(
            model, k=k, steps=steps, spec=spec, agent_cfg=agent_cfg, visual_input=visual_input, episodes=episodes[:k]
        )
        out[f"{prefix}_steps_per_s_k{k}"] = measured["steps_per_s"]
        out[f"{prefix}_model_ms_per_step_k{k}"] = measured["model_ms_per_step"]
        out[f"{prefix}_stops_replaced_k{k}"] = measured["stops_replaced"]  # decisions `stop` carried out as turns
    base = out[f"{prefix}_steps_per_s_k{BATCH_SIZES[0]}"]
    base_model = out[f"{prefix}_model_ms_per_step_k{BATCH_SIZES[0]}"]
    for k in BATCH_SIZES[1:]:
        out[f"{prefix}_speedup_k{k}"] = out[f"{prefix}_steps_per_s_k{k}"] / base
        out[f"{prefix}_model_speedup_k{k}"] = base_model / out[f"{prefix}_model_ms_per_step_k{k}"]
    return out


def _server(
    folder: Path, settings: BenchSettings, spec: AgentSpec, agent_cfg: AgentConfig, say: Callable[[str], None]
) -> dict[str, Any]:
    from plugnav.bench.server import serve_checkpoint

    with serve_checkpoint(folder) as server:
        say(f"server: up at {server.base_url}")
        out = _server_lockstep(server.base_url, server.model, settings, spec, agent_cfg)
        out["server_continuous_batching"] = server.batches()
    out["server_name"] = "transformers serve --continuous-batching"
    return out


def _running_server(
    url: str, model: str | None, settings: BenchSettings, spec: AgentSpec, agent_cfg: AgentConfig
) -> dict[str, Any]:
    from plugnav.bench.server import RunningPeak, served_model

    name = model or served_model(url)
    with RunningPeak(url) as peak:
        out = _server_lockstep(url, name, settings, spec, agent_cfg)
    out["server_name"] = f"{url} ({name})"
    # Batched when the server's own gauge saw more than one request running at once; unknown without one.
    out["server_continuous_batching"] = None if peak.peak is None else peak.peak > 1
    if peak.peak is not None:
        out["server_peak_running"] = float(peak.peak)
    if peak.failed_polls:
        out["server_metrics_failed_polls"] = float(peak.failed_polls)
    return out


def _server_lockstep(
    url: str, model: str, settings: BenchSettings, spec: AgentSpec, agent_cfg: AgentConfig
) -> dict[str, Any]:
    from plugnav.eval.components import make_model

    client = make_model(
        Config(
            vlm=VLMConfig(backend="openai", model=model),
            openai=OpenAIConfig(
                base_url=url,
                concurrency=SERVER_CONCURRENCY,
                timeout_s=600.0,
                max_retries=0,  # a failure should show, not be retried into the timing
            ),
        )
    )
    try:
        return _lockstep("server", client, "images", settings, spec, agent_cfg)
    finally:
        client.close()


# --- the table ------------------------------------------------------------------------------------------

_ROWS: tuple[tuple[str, str, str], ...] = (
    ("sim_steps_per_s", "simulator steps/s, 256x256 (render + motion)", "{:.0f}"),
    ("first_reset_s", "simulator first reset in a new process (s)", "{:.2f}"),
    ("other_house_reset_s", "simulator reset into another house (s)", "{:.3f}"),
    ("overhead_ms_median", "overhead/step, median, incl. JPEG/base64 (ms)", "{:.2f}"),
    ("overhead_ms_p95", "overhead/step, p95, incl. JPEG/base64 (ms)", "{:.2f}"),
    ("overhead_noencode_ms_median", "overhead/step, median, no encoding (ms)", "{:.2f}"),
    ("overhead_noencode_ms_p95", "overhead/step, p95, no encoding (ms)", "{:.2f}"),
    ("inprocess_steps_per_s_k1", "in-process tiny model, K=1 (steps/s)", "{:.2f}"),
    ("inprocess_steps_per_s_k4", "in-process tiny model, K=4 (steps/s)", "{:.2f}"),
    ("inprocess_steps_per_s_k8", "in-process tiny model, K=8 (steps/s)", "{:.2f}"),
    ("inprocess_speedup_k4", "in-process speed-up K=4 / K=1", "{:.2f}x"),
    ("inprocess_speedup_k8", "in-process speed-up K=8 / K=1", "{:.2f}x"),
    ("inprocess_model_ms_per_step_k1", "in-process model time per step, K=1 (ms)", "{:.1f}"),
    ("inprocess_model_ms_per_step_k8", "in-process model time per step, K=8 (ms)", "{:.1f}"),
    ("inprocess_model_speedup_k8", "in-process model time speed-up K=8 / K=1", "{:.2f}x"),
    ("server_name", "server", "{}"),
    ("server_steps_per_s_k1", "server, K=1 (steps/s)", "{:.2f}"),
    ("server_steps_per_s_k4", "server, K=4 (steps/s)", "{:.2f}"),
    ("server_steps_per_s_k8", "server, K=8 (steps/s)", "{:.2f}"),
    ("server_speedup_k4", "server speed-up K=4 / K=1", "{:.2f}x"),
    ("server_speedup_k8", "server speed-up K=8 / K=1", "{:.2f}x"),
    ("server_model_speedup_k8", "server request time speed-up K=8 / K=1", "{:.2f}x"),
    ("server_continuous_batching", "server batched the VLM requests", "{}"),
    ("server_peak_running", "requests running at once, most seen (server metrics)", "{:.0f}"),
    ("prompt_tokens_image1_w0", "prompt tokens, 1 frame, W=0", "{:.0f}"),
    ("prompt_tokens_video2_w0", "prompt tokens, 2 frames as video, W=0", "{:.0f}"),
    ("prompt_tokens_images2_w0", "prompt tokens, 2 frames as images, W=0", "{:.0f}"),
    ("prompt_tokens_image1", "prompt tokens, 1 frame, W=5", "{:.0f}"),
    ("prompt_tokens_video2", "prompt tokens, 2 frames as video, W=5", "{:.0f}"),
    ("prompt_tokens_images2", "prompt tokens, 2 frames as images, W=5", "{:.0f}"),
    ("visual_tokens_image1", "visual tokens, 1 frame", "{:.0f}"),
    ("visual_tokens_video2", "visual tokens, 2 frames as video", "{:.0f}"),
    ("visual_tokens_images2", "visual tokens, 2 frames as images", "{:.0f}"),
    ("video2_to_image1_ratio", "prompt tokens video(2) / image(1), W=5", "{:.3f}"),
    ("visual_video2_to_image1_ratio", "visual tokens video(2) / image(1)", "{:.3f}"),
    ("completion_tokens_mean", "completion tokens/step (tiny model)", "{:.1f}"),
    ("prompt_shared_prefix_fraction", "prompt text shared with the previous step", "{:.0%}"),
)


def format_bench(result: dict[str, Any]) -> str:
    """The result as an aligned plain-text table, with each target and whether it was met."""
    from plugnav.bench.strategies import strategy_rows

    rows = (*_ROWS, *strategy_rows())
    lines = [f"plugnav bench{' --quick' if result.get('quick') else ''} on {result.get('machine', '?')}"]
    width = max(len(label) for _, label, _ in rows)
    lines.append(f"  {'measure':<{width}}  {'value':>10}  target")
    for key, label, fmt in rows:
        if key not in result:
            continue
        value = result[key]
        if value is None:
            text = "unknown"
        elif isinstance(value, float) and math.isnan(value):
            text = "n/a"
        else:
            text = fmt.format(value)
        lines.append(f"  {label:<{width}}  {text:>10}  {_verdict(key, value)}".rstrip())
    if "e2e_max_new_tokens" in result and any(k.endswith("_k1") for k in result):
        lines.append(f"  (end to end: max_new_tokens = {result['e2e_max_new_tokens']}, two frames, W = 5)")
    return "\n".join(lines)


def _verdict(key: str, value: Any) -> str:
    if key not in TARGETS or not isinstance(value, (int, float)):
        return ""
    op, bound = TARGETS[key]
    met = value <= bound if op == "<=" else value >= bound
    return f"{op} {bound:g}  {'met' if met else 'MISSED'}"


__all__: Sequence[str] = ("FULL", "QUICK", "SECTIONS", "TARGETS", "BenchSettings", "format_bench", "run_bench")
