"""Configuration: one frozen dataclass per component and per backend, file loading, presets, ``--set a.b=c``.

Every field has a default that works offline on a laptop and a comment saying what it is for and
which values are valid (checked at construction: ``RANGES``, ``CHOICES``, ``Literal`` types).
A configuration file (TOML or JSON) holds the same nested keys as the dataclasses; unknown keys
are errors that list the valid ones, and a renamed key is an error that names the new one (``RENAMED``).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from plugnav.core import Action, AgentSpec
from plugnav.errors import ConfigError
from plugnav.tables import AGENTS, SIMULATORS, STRATEGIES, VLM_BACKENDS, Entry, is_target


class _Validated:
    """Checks every field against ``RANGES``, ``CHOICES`` and its ``Literal`` type at construction.

    No invalid config exists, whether it is built by ``--set``, from a file or by a direct call.
    """

    def __post_init__(self) -> None:
        section = SECTIONS.get(type(self).__name__)
        if section is None:
            return
        hints = _type_hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            key, value = f"{section}.{f.name}", getattr(self, f.name)
            if typing.get_origin(hints[f.name]) is Literal and value not in typing.get_args(hints[f.name]):
                choices = ", ".join(map(str, typing.get_args(hints[f.name])))
                raise ConfigError(f"'{key}' must be one of {choices}; got {value!r}")
            _check_value(key, value)


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


@dataclass(frozen=True)
class SimConfig(_Validated):
    backend: str = "house"  # a name in plugnav.tables.SIMULATORS; the embedded MiniWorld houses need no GPU
    depth: bool = False  # also render depth (metres) into each observation
    # >= 0; > 0: the lockstep simulators live in this many spawned processes, stepped in parallel. Habitat:
    # one simulator per process, so 0 means run.batch processes when run.batch > 1, and fewer is an error.
    workers: int = 0
    scenes_dir: str = "data/scene_datasets"  # Habitat: folder that scene_id paths are relative to
    gpu_device_id: int = 0  # Habitat: CUDA/EGL device used for rendering
    habitat_lab_config: str = "benchmark/nav/vln_r2r.yaml"  # habitat-lab cross-check: task config path
    # Habitat: habitat-sim's scene_dataset_config_file; "default" suits MP3D .glb scenes as VLN-CE uses them.
    scene_dataset: str = "default"
    # habitat-lab cross-check: its Success measure's radius; VLN-CE and the paper use 3.0, habitat-lab's default is 0.2.
    habitat_lab_success_distance: float = 3.0


@dataclass(frozen=True)
class AgentConfig(_Validated):
    """Who acts, and how the VLM agent prompts and parses.

    ``agent.kind = vlm`` has one strategy so far, ``seed`` (``agent/vlm_agent.py``), so its settings live here
    under ``agent.*`` with the baselines' few; a strategy with settings of its own would get its own section.
    """

    kind: str = "vlm"  # who acts: vlm, zero, random, forward, oracle (plugnav.tables.AGENTS) or module:Class
    strategy: str = "seed"  # how agent.kind = vlm decides: seed (plugnav.tables.STRATEGIES) or module:Class
    history_window: int = 5  # W: last W (step, action, reflection) entries in the prompt; >= 0, 0 = none
    frames: int = 2  # frames per step: the last k frames; >= 1 (2 = before the last action + now)
    visual_input: Literal["auto", "video", "images"] = "auto"  # auto: video for transformers, images for servers
    prompt: str = "default"  # name of a shipped prompt variant (agent/prompts/<name>/)
    prompt_dir: str = ""  # folder with your own system.j2 / user.j2; overrides `prompt`
    parse_retries: int = 1  # re-ask this many times, with the parse error stated, before falling back; >= 0
    fallback_action: Action = Action.TURN_LEFT  # used when no reply parses; turning changes the view
    # Turn a full circle (360 / spec.turn_deg turns, each a counted step) and show a strip of views to the
    # decision: never, at the episode's start, or before every decision; auto = never for seed, start for waypoints.
    look_around: Literal["auto", "never", "start", "every_decision"] = "auto"
    look_around_views: int = 6  # views in the look-around strip, evenly spaced, each labelled with its heading; 1-24
    # Model calls that must agree before a stop is carried out: 1 = no check, 2 = one verify_stop confirmation; 1-5.
    stop_votes: int = 1
    structured_output: bool = True  # constrain decoding to the reply schema where the backend can
    max_new_tokens: int = 128  # completion budget per call; >= 1
    reflection_max_chars: int = 300  # schema cap on the reflection, so constrained replies finish; >= 1
    temperature: float = 0.0  # sampling temperature; >= 0, 0 = greedy
    random_seed: int = 0  # the random baseline's seed
    random_stop_prob: float = 0.02  # the random baseline's chance to stop at each step; 0-1
    oracle_stop_m: float = 0.5  # the oracle stops this close to the goal (geodesic metres); >= 0
    # Refuse episodes whose instruction is longer (words, split on whitespace): R2R's longest are ~200, and a
    # very long text is a broken file or a prompt that would not fit the model's context. 1 to 100000.
    max_instruction_words: int = 400


@dataclass(frozen=True)
class WaypointsConfig(_Validated):
    """The waypoints strategy and the waypoints-oracle: navigable directions from depth, drawn on the frame."""

    direction_step_deg: float = 5.0  # free space is measured along a direction every this many degrees; 0.5-45
    min_free_m: float = 1.0  # a direction is navigable when the agent's body can walk this far (metres); >= 0
    max_waypoint_m: float = 1.5  # a waypoint lies at most this far away (metres); >= 0.05 (2 m: SR 85%, 1.5 m: 90%)
    obstacle_margin_m: float = 0.5  # and this much short of the first obstacle along its direction; >= 0
    max_proposals: int = 5  # navigable directions offered at most (turning is offered besides); 1-9
    # Also offer turning 90 degrees left and right on the spot: a 90-degree camera never sees its sides otherwise
    # (with it off, these two are offered only when no direction is navigable).
    side_turns: bool = True
    merge_deg: float = 30.0  # neighbouring navigable directions within this span become one proposal; 0.5-180
    edge_margin_deg: float = 5.0  # directions this close to the edge of a view are not proposed (half unseen); 0-45
    obstacle_min_height_m: float = 0.1  # depth points at least this high above the floor are obstacles; >= 0
    max_range_m: float = 10.0  # free distance assumed along a direction that shows no obstacle; >= 0.1
    plain_frame: bool = False  # also send the unannotated frame next to the annotated one
    goal_stop_m: float = 1.0  # waypoints-oracle: stop this close to the goal (geodesic metres); >= 0


@dataclass(frozen=True)
class VLMConfig(_Validated):
    """What every VLM backend takes; each backend's own settings are its section (``hf``, ``openai``)."""

    backend: str = "hf"  # a name in plugnav.tables.VLM_BACKENDS: in-process transformers (hf), or a server (openai)
    model: str = "Qwen/Qwen2.5-VL-7B-Instruct"  # hub id, local folder, or the server's model name
    top_p: float = 1.0  # nucleus sampling, used only when agent.temperature > 0; 0-1 (1.0 = off)


@dataclass(frozen=True)
class HFConfig(_Validated):
    """The transformers backend (``vlm.backend = hf``): how the model is loaded and run in this process."""

    device: str = "auto"  # transformers device_map: auto (the GPUs if any, else the CPU), cpu, cuda, cuda:N, ...
    # Weights' dtype; auto = the checkpoint's own on a GPU, float32 on the CPU (bfloat16 matmuls are slow there).
    dtype: Literal["auto", "bfloat16", "float16", "float32"] = "auto"
    min_pixels: int = 256 * 28 * 28  # Qwen2.5-VL processor: lower bound on pixels per image/frame; >= 1
    max_pixels: int = 640 * 28 * 28  # Qwen2.5-VL processor: upper bound on pixels per image/frame; >= 1
    # torch's CPU threads; >= 0, 0 = torch's default (all cores). On a small CPU box that also renders, 1 avoids
    # OpenMP threads spinning against the renderer (measured: much faster there).
    cpu_threads: int = 0
    # Penalises tokens already in the sequence; >= 0.001 (1.0 = off). Set explicitly: the 7B's generation_config
    # has 1.05.
    repetition_penalty: float = 1.0


@dataclass(frozen=True)
class OpenAIConfig(_Validated):
    """The OpenAI-compatible backend (``vlm.backend = openai``): which servers, and how requests are sent."""

    base_url: str = "http://127.0.0.1:8000/v1"  # endpoint(s) ending in /v1; comma-separated = round-robin
    api_key_env: str = "OPENAI_API_KEY"  # name of the environment variable holding the key (the key is never stored)
    timeout_s: float = 120.0  # per request, seconds; >= 0.001
    max_retries: int = 3  # on connection errors, timeouts, 429 and 5xx, with exponential backoff and jitter; >= 0
    concurrency: int = 8  # requests in flight per batch; >= 1
    jpeg_quality: int = 90  # frames are sent as JPEG data URLs of this quality; 1-100
    retry_backoff_s: float = 1.0  # first retry wait, seconds; doubles each try, plus up to as much jitter; >= 0
    # How a JSON schema is sent: OpenAI's response_format, vLLM's extra_body structured_outputs, or not at all.
    # A server that rejects it (400/422) is asked again without it, with one warning.
    structured_output_style: Literal["response_format", "vllm", "none"] = "response_format"


@dataclass(frozen=True)
class RunConfig(_Validated):
    episodes: str = "embedded:val_unseen"  # an R2R VLN-CE file (.json/.json.gz) or embedded:SPLIT[:COUNT]
    gt_path: str = ""  # the split's *_gt.json.gz for nDTW on dense paths; "" = look beside the file
    limit: int = 0  # evaluate the first N episodes in run.order; >= 0, 0 = all
    max_steps: int = 500  # VLN-CE's step limit; >= 1; the seed paper used 50
    stop_on_success: bool = False  # end an episode once within success distance (privileged!)
    save_frames: Literal["auto", "on", "off"] = "auto"  # JPEG per step; auto = on for runs up to 200 episodes
    batch: int = 1  # K episodes stepped in lockstep, one batched model call per step; >= 1
    retry_errors: bool = False  # on resume, run again the episodes that ended in an error (a server was down)
    # Stop the run after this many episodes in a row ended in an error (a server down, scenes missing): exit
    # non-zero with what failed and how to resume, instead of recording every episode as an error. 0 = never.
    max_consecutive_errors: int = 3
    score_errors: bool = False  # count episodes that ended in an error in the metric means (they are always counted)
    allow_off_map: bool = False  # run episodes whose start or goal is off the navigable floor (warn, not refuse)
    # Comma-separated episode ids: run only these (again, if the folder holds them: their records are replaced).
    # "" = every episode of the run. Each id must be in the run's episode list.
    episode_ids: str = ""
    # This folder holds shard I of N ("I/N", 1-based; contiguous blocks of the episode list); "" = all episodes.
    shard: str = ""
    executor: Literal["local", "ray"] = "local"  # where episodes run: this process, or Ray actors (section ray)
    # Episode order: "file" as the source lists them; "habitat" grouped by scene, scenes in order of first
    # appearance (habitat-lab's EpisodeIterator default, which VLN-CE's evaluation keeps). Before run.limit.
    order: Literal["file", "habitat"] = "file"
    # MP4 per episode (frames beside the top-down map, action and reflection as caption); auto = on for runs up to
    # 20 episodes that save frames. Needs the `video` extra (imageio, imageio-ffmpeg); auto without it says so once.
    video: Literal["auto", "on", "off"] = "auto"
    # RxR-CE: keep only instructions in this language (VLN-CE's RxR LANGUAGES); "all" keeps every one.
    language: Literal["all", "en-US", "en-IN", "hi-IN", "te-IN"] = "all"


@dataclass(frozen=True)
class RayConfig(_Validated):
    """The Ray executor (``run.executor = ray``): which cluster, how many actors, what each reserves."""

    # "" = start a private Ray on this machine (shut down at the end); "auto" = the cluster of `ray start`;
    # or HOST:PORT of a cluster's head.
    address: str = ""
    # Actors, each owning one simulator, agent and (transformers) model; >= 0, 0 = as many as fit.
    # Not sim.workers, which puts the lockstep simulators of a local run in spawned processes.
    workers: int = 0
    actor_cpus: float = 1.0  # CPUs reserved per actor; >= 0 (fractions let more actors share a core)
    actor_gpus: float = 0.0  # GPUs per actor; >= 0; 1 for an in-process transformers model (Habitat: > 0)
    episode_retries: int = 1  # re-runs of an episode whose actor died before it is recorded as an error; >= 0


@dataclass(frozen=True)
class MetricsConfig(_Validated):
    # DTW inside nDTW/sDTW: "exact", or "fastdtw" (PyPI fastdtw, radius 1, as VLN-CE computes it by default).
    # fastdtw's distance is never below the exact one, so its nDTW/sDTW are never above: use it to compare
    # with published VLN-CE numbers. summary.json says which was used.
    dtw: Literal["exact", "fastdtw"] = "exact"


@dataclass(frozen=True)
class AblationConfig(_Validated):
    """Unimodal ablations: what the model is shown instead of the real frames or instruction.

    The simulator, the waypoints drawn from the real depth, the metrics, the records and the frames on disk are
    unchanged; only the view and the instruction handed to a model-driven agent change. Agents that call no model
    (baselines, oracles) accept it and record it as not applying.
    """

    # none; blank (every pixel 0); shuffle (a view of another episode of the same episode file, drawn per step from
    # (episode id, step, seed)); noise (uniform random pixels, drawn per step from (episode id, step, seed)).
    vision: Literal["none", "blank", "shuffle", "noise"] = "none"
    # none; empty (""); shuffle (the instruction's words in an order drawn from (episode id, seed)).
    language: Literal["none", "empty", "shuffle"] = "none"
    seed: int = 0  # seeds every draw above; >= 0
    # vision = shuffle: donor episodes whose views are rendered once per process at start (4 headings each, from
    # each donor's start); 2-1000. Each costs one simulator reset (~0.45 s for an embedded house).
    pool: int = 16


@dataclass(frozen=True)
class Config:
    spec: AgentSpec = field(default_factory=AgentSpec)
    sim: SimConfig = field(default_factory=SimConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    waypoints: WaypointsConfig = field(default_factory=WaypointsConfig)  # the waypoints strategy and its oracle
    vlm: VLMConfig = field(default_factory=VLMConfig)
    hf: HFConfig = field(default_factory=HFConfig)
    openai: OpenAIConfig = field(default_factory=OpenAIConfig)
    run: RunConfig = field(default_factory=RunConfig)
    ray: RayConfig = field(default_factory=RayConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    ablate: AblationConfig = field(default_factory=AblationConfig)  # unimodal ablations of what the model is shown


PRESETS: dict[str, dict[str, Any]] = {
    # The seed paper's protocol: first 20 episodes, 50 steps, 256x256 RGB at HFOV 120.
    "paper": {
        "spec.width": 256,
        "spec.height": 256,
        "spec.hfov_deg": 120.0,
        "spec.forward_step_m": 0.25,
        "spec.turn_deg": 15.0,
        "run.max_steps": 50,
        "run.limit": 20,
    },
    # VLN-CE's standard evaluation: every episode, 500 steps, RGB 224x224 at HFOV 90, episodes grouped by scene.
    # Differs from VLN-CE in depth: it is rendered at the RGB size (224x224), not VLN-CE's 256x256, and nDTW
    # uses exact DTW unless metrics.dtw = fastdtw.
    "vlnce": {
        "spec.width": 224,
        "spec.height": 224,
        "spec.hfov_deg": 90.0,
        "spec.forward_step_m": 0.25,
        "spec.turn_deg": 15.0,
        "run.max_steps": 500,
        "run.limit": 0,
        "run.order": "habitat",
    },
}


RXR_PRESET: dict[str, Any] = {
    # VLN-CE's RxR-CE task (habitat_extensions/config/rxr_vlnce_english_task.yaml): 30 degree turns, 640x480 RGB
    # at HFOV 79, sensor and agent 0.88 m high, radius 0.18 m, success within 3 m, 500 steps.
    "spec.turn_deg": 30.0,
    "spec.width": 640,
    "spec.height": 480,
    "spec.hfov_deg": 79.0,
    "spec.camera_height_m": 0.88,
    "spec.agent_height_m": 0.88,
    "spec.radius_m": 0.18,
    "spec.forward_step_m": 0.25,
    "run.max_steps": 500,
}
PRESETS["rxr"] = RXR_PRESET


SECTIONS: dict[str, str] = {
    "SimConfig": "sim",
    "AgentConfig": "agent",
    "VLMConfig": "vlm",
    "HFConfig": "hf",
    "OpenAIConfig": "openai",
    "RunConfig": "run",
    "RayConfig": "ray",
    "MetricsConfig": "metrics",
}
"""The ``--set`` section of each validated config class."""
SECTIONS["WaypointsConfig"] = "waypoints"
SECTIONS["AblationConfig"] = "ablate"

CHOICES: dict[str, Mapping[str, Entry]] = {
    "sim.backend": SIMULATORS,
    "vlm.backend": VLM_BACKENDS,
    "agent.kind": AGENTS,
    "agent.strategy": STRATEGIES,
}
"""Keys whose value must be a name in one of the lazy tables."""


def valid_keys(cfg: Any = None) -> list[str]:
    """Every dotted key that ``--set`` accepts, in declaration order."""
    return [key for key, _ in _leaves(cfg if cfg is not None else Config(), "")]


def _leaves(obj: Any, prefix: str) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            out.extend(_leaves(value, key + "."))
        else:
            out.append((key, value))
    return out


def to_dict(cfg: Any) -> dict[str, Any]:
    """Nested plain-JSON dict of a config (enums as their values)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, Action):
            out[f.name] = value.value
        else:
            out[f.name] = value
    return out


def flatten(nested: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out: dict[str, Any] = {}
    for key, value in nested.items():
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


RENAMED: dict[str, str] = {
    "vlm.device": "hf.device",
    "vlm.dtype": "hf.dtype",
    "vlm.min_pixels": "hf.min_pixels",
    "vlm.max_pixels": "hf.max_pixels",
    "vlm.cpu_threads": "hf.cpu_threads",
    "vlm.repetition_penalty": "hf.repetition_penalty",
    "vlm.base_url": "openai.base_url",
    "vlm.api_key_env": "openai.api_key_env",
    "vlm.timeout_s": "openai.timeout_s",
    "vlm.max_retries": "openai.max_retries",
    "vlm.concurrency": "openai.concurrency",
    "vlm.jpeg_quality": "openai.jpeg_quality",
    "vlm.retry_backoff_s": "openai.retry_backoff_s",
    "vlm.structured_output_style": "openai.structured_output_style",
    "run.ray_address": "ray.address",
    "run.ray_workers": "ray.workers",
    "run.ray_actor_cpus": "ray.actor_cpus",
    "run.ray_actor_gpus": "ray.actor_gpus",
    "run.ray_episode_retries": "ray.episode_retries",
}
"""Keys of earlier versions (old dotted key -> its new name): an error in ``--set`` and config files, read
silently from a run folder's ``config.json`` (:func:`migrate_keys`)."""


def migrate_keys(nested: Mapping[str, Any]) -> dict[str, Any]:
    """``nested`` with the keys in ``RENAMED`` under their new names (a new name given as well wins).

    For configurations saved by earlier versions (a run folder's ``config.json``), which must stay readable.
    """
    flat = flatten(nested)
    migrated = {RENAMED.get(key, key): value for key, value in flat.items() if key not in RENAMED}
    for key, value in flat.items():
        if key in RENAMED:
            migrated.setdefault(RENAMED[key], value)
    out: dict[str, Any] = {}
    for key, value in migrated.items():
        *sections, name = key.split(".")
        node = out
        for section in sections:
            node = node.setdefault(section, {})
        node[name] = value
    return out


def from_dict(nested: Mapping[str, Any], *, source: str = "config", legacy: bool = False) -> Config:
    """Build a ``Config`` from nested values (as in a config file or a run's config.json).

    Args:
        nested: sections of keys, as :func:`to_dict` writes them.
        source: where the values come from, for error messages.
        legacy: accept the old names in ``RENAMED`` (a run folder's saved configuration); otherwise they are errors.
    """
    return apply_overrides(Config(), flatten(migrate_keys(nested) if legacy else nested), source=source)


def apply_overrides(cfg: Config, overrides: Mapping[str, Any], *, source: str = "--set") -> Config:
    """A copy of ``cfg`` with dotted keys replaced; string values are parsed by the field's type.

    Raises:
        ConfigError: an unknown or renamed key (see ``RENAMED``), a value of the wrong type, or one out of its
            range (see ``RANGES``).
    """
    keys = valid_keys(cfg)
    for key, raw in overrides.items():
        if key in RENAMED:
            raise ConfigError(f"{source}: '{key}' is now '{RENAMED[key]}'")
        if key not in keys:
            close = difflib.get_close_matches(key, keys, n=3, cutoff=0.6)
            hint = f" Did you mean {' or '.join(repr(k) for k in close)}?" if close else ""
            raise ConfigError(f"{source}: unknown key '{key}'.{hint} Valid keys: {', '.join(keys)}")
        try:
            cfg = _replace_path(cfg, key.split("."), raw, key, source)
        except ConfigError as exc:
            message = str(exc)
            raise ConfigError(message if message.startswith(f"{source}: ") else f"{source}: {message}") from None
    for key in overrides:
        if key.startswith("spec."):
            _check_value(key, _value_at(cfg, key), source=source)
    return cfg


# Allowed ranges of numeric keys: (lowest, highest), either end inclusive; None = unbounded.
RANGES: dict[str, tuple[float | None, float | None]] = {
    "spec.forward_step_m": (1e-3, None),
    "spec.turn_deg": (1e-3, 180.0),
    "spec.hfov_deg": (1.0, 179.0),
    "spec.width": (1, None),
    "spec.height": (1, None),
    "spec.radius_m": (0.0, None),
    "spec.camera_height_m": (0.0, None),
    "spec.agent_height_m": (0.0, None),
    "spec.panorama_views": (0, 36),
    "agent.look_around_views": (1, 24),
    "agent.stop_votes": (1, 5),
    "waypoints.direction_step_deg": (0.5, 45.0),
    "waypoints.min_free_m": (0.0, None),
    "waypoints.max_waypoint_m": (0.05, None),
    "waypoints.obstacle_margin_m": (0.0, None),
    "waypoints.max_proposals": (1, 9),
    "waypoints.merge_deg": (0.5, 180.0),
    "waypoints.edge_margin_deg": (0.0, 45.0),
    "waypoints.obstacle_min_height_m": (0.0, None),
    "waypoints.max_range_m": (0.1, None),
    "waypoints.goal_stop_m": (0.0, None),
    "agent.history_window": (0, None),
    "agent.frames": (1, None),
    "agent.parse_retries": (0, None),
    "agent.max_new_tokens": (1, None),
    "agent.reflection_max_chars": (1, None),
    "agent.temperature": (0.0, None),
    "agent.random_stop_prob": (0.0, 1.0),
    "agent.oracle_stop_m": (0.0, None),
    "agent.max_instruction_words": (1, 100_000),
    "vlm.top_p": (0.0, 1.0),
    "hf.min_pixels": (1, None),
    "hf.max_pixels": (1, None),
    "hf.cpu_threads": (0, None),
    "hf.repetition_penalty": (1e-3, None),
    "openai.timeout_s": (1e-3, None),
    "openai.max_retries": (0, None),
    "openai.concurrency": (1, None),
    "openai.jpeg_quality": (1, 100),
    "openai.retry_backoff_s": (0.0, None),
    "run.limit": (0, None),
    "run.max_steps": (1, None),
    "run.batch": (1, None),
    "run.max_consecutive_errors": (0, None),
    "sim.workers": (0, None),
    "ray.workers": (0, None),
    "ray.actor_cpus": (0.0, None),
    "ray.actor_gpus": (0.0, None),
    "ray.episode_retries": (0, None),
    "ablate.seed": (0, None),
    "ablate.pool": (2, 1000),
}


def _value_at(cfg: Config, key: str) -> Any:
    value: Any = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


def range_missed(value: float, low: float | None, high: float | None) -> str | None:
    """What ``value`` should have been (``"at least 1"``, ``"between 0 and 1000000"``); ``None`` when in range."""
    if not ((low is not None and value < low) or (high is not None and value > high)):
        return None
    if high is None:
        return f"at least {_plain(low)}"
    if low is None:
        return f"at most {_plain(high)}"
    return f"between {_plain(low)} and {_plain(high)}"


def _plain(value: float | None) -> str:
    return str(int(value)) if value is not None and float(value).is_integer() else f"{value:g}"


def _check_value(key: str, value: Any, *, source: str = "") -> None:
    """Raise ``ConfigError`` naming ``key`` when ``value`` is outside its range or not a known name."""
    prefix = f"{source}: " if source else ""
    if key in CHOICES and value not in CHOICES[key] and not is_target(str(value)):
        known = ", ".join(CHOICES[key])
        raise ConfigError(f"{prefix}'{key}' must be one of {known}, or a module:Class of your own; got {value!r}")
    if key not in RANGES:
        return
    expected = range_missed(value, *RANGES[key])
    if expected is not None:
        raise ConfigError(f"{prefix}'{key}' must be {expected}; got {value!r}")


def _replace_path(obj: Any, parts: list[str], raw: Any, key: str, source: str) -> Any:
    name = parts[0]
    if len(parts) > 1:
        return dataclasses.replace(obj, **{name: _replace_path(getattr(obj, name), parts[1:], raw, key, source)})
    hint = typing.get_type_hints(type(obj))[name]
    return dataclasses.replace(obj, **{name: _coerce(raw, hint, key, source)})


def _coerce(raw: Any, hint: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(hint)
    if origin is Literal:
        choices = typing.get_args(hint)
        if raw in choices:
            return raw
        raise ConfigError(f"{source}: '{key}' must be one of {', '.join(map(str, choices))}; got {raw!r}")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if raw is None or (isinstance(raw, str) and raw.lower() in ("none", "null", "")):
            return None
        return _coerce(raw, args[0], key, source)
    if isinstance(hint, type) and issubclass(hint, Action):
        try:
            return Action(str(raw).lower())
        except ValueError:
            names = ", ".join(a.value for a in Action)
            raise ConfigError(f"{source}: '{key}' must be one of {names}; got {raw!r}") from None
    if hint is bool:
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, str) and raw.lower() in ("1", "true", "yes", "on"):
            return True
        if isinstance(raw, str) and raw.lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{source}: '{key}' must be true or false; got {raw!r}")
    if hint is int:
        if isinstance(raw, bool):
            raise ConfigError(f"{source}: '{key}' must be an integer; got {raw!r}")
        try:
            value = int(raw) if not isinstance(raw, float) or raw.is_integer() else None
        except (TypeError, ValueError):
            value = None
        if value is None:
            raise ConfigError(f"{source}: '{key}' must be an integer; got {raw!r}")
        return value
    if hint is float:
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: '{key}' must be a number; got {raw!r}") from None
        if isinstance(raw, bool) or not math.isfinite(value):
            raise ConfigError(f"{source}: '{key}' must be a finite number; got {raw!r}")
        return value
    if hint is str:
        if not isinstance(raw, str):
            raise ConfigError(f"{source}: '{key}' must be a string; got {raw!r}")
        return raw
    raise ConfigError(f"{source}: '{key}' has a type plugnav cannot parse ({hint!r})")


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Flat dotted overrides from a TOML or JSON file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config file ({exc.strerror})") from None
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            import tomllib

            data = tomllib.loads(text)
    except ValueError as exc:
        raise ConfigError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'}: {exc}") from None
    if not isinstance(data, dict):
        sections = ", ".join(f.name for f in dataclasses.fields(Config))
        raise ConfigError(f"{path}: expected a table of sections ({sections})")
    return flatten(data)


def parse_set_args(items: list[str]) -> dict[str, str]:
    """``["a.b=c", ...]`` -> ``{"a.b": "c"}``."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects key=value (for example run.max_steps=50); got {item!r}")
        out[key.strip()] = value.strip()
    return out


def command_overrides(set_items: list[str], flags: Mapping[str, Any]) -> dict[str, Any]:
    """A command's overrides: its ``--set`` items, then the flags it was given (``None``: not given; flags win)."""
    return {**parse_set_args(set_items), **{k: v for k, v in flags.items() if v is not None}}


def build_config(
    *,
    preset: str | None = None,
    config_file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    base: Config | None = None,
) -> Config:
    """``base`` (default: the defaults), then the preset, then the file, then explicit overrides (later wins)."""
    cfg = base if base is not None else Config()
    if preset:
        if preset not in PRESETS:
            raise ConfigError(f"--preset: unknown preset '{preset}'. Known: {', '.join(PRESETS)}")
        cfg = apply_overrides(cfg, PRESETS[preset], source=f"preset {preset}")
    if config_file:
        cfg = apply_overrides(cfg, load_config_file(config_file), source=str(config_file))
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    return cfg


def diff_configs(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """Dotted keys whose values differ between two nested config dicts."""
    fa, fb = flatten(a), flatten(b)
    return sorted(k for k in set(fa) | set(fb) if fa.get(k) != fb.get(k))
