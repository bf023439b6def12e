"""The config sections: one frozen dataclass per component, VLM backend and executor, and ``Config`` of them all.

Each field is a :func:`~plugnav.knobs.knob`: its default, its one-line description and its range or choices
together; a comment above a field says why (measurements, interactions), never the range again.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

from plugnav.config.rules import check_field
from plugnav.core import Action, AgentSpec
from plugnav.knobs import UNBOUNDED, knob
from plugnav.tables import AGENTS, EXECUTORS, SIMULATORS, STRATEGIES, VLM_BACKENDS

AT_LEAST_0 = (0, None)
AT_LEAST_1 = (1, None)
SHARE = (0.0, 1.0)  # a probability or a fraction


class _Validated:
    """Checks every field against its knob's range or choices and its ``Literal`` type at construction.

    No invalid config exists, whether it is built by ``--set``, from a file or by a direct call.
    """

    def __post_init__(self) -> None:
        section = SECTIONS.get(type(self).__name__)
        if section is None:
            return
        hints = type_hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            check_field(f"{section}.{f.name}", getattr(self, f.name), f, hints[f.name])


@functools.cache
def type_hints(cls: type) -> dict[str, Any]:
    """``typing.get_type_hints`` of a config class, resolved once."""
    return typing.get_type_hints(cls)


@dataclass(frozen=True)
class SimConfig(_Validated):
    """Which simulator renders the episodes, and the Habitat adapters' settings."""

    backend: str = knob("house", "the simulator; the embedded MiniWorld houses need no GPU", choices=SIMULATORS)
    depth: bool = knob(False, "also render depth (metres) into each observation")
    render: Literal["auto", "on", "off"] = knob(
        "auto",
        "draw camera frames (house backend; Habitat always draws): auto = when the agent's requires names rgb, depth "
        "or panorama, or frames or videos are kept; off = black frames and no depth, for agents that do not look",
    )
    workers: int = knob(
        0,
        "spawned processes holding a local run's lockstep simulators, stepped in parallel (--workers N without Ray); "
        "Habitat: one simulator per process, so 0 = run.batch processes when run.batch > 1, and fewer is an error",
        range=AT_LEAST_0,
    )
    scenes_dir: str = knob("data/scene_datasets", "Habitat: folder that scene_id paths are relative to")
    gpu_device_id: int = knob(0, "Habitat: CUDA/EGL device used for rendering", range=UNBOUNDED)
    habitat_lab_config: str = knob("benchmark/nav/vln_r2r.yaml", "habitat-lab cross-check: task config path")
    scene_dataset: str = knob(
        "default",
        "Habitat: habitat-sim's scene_dataset_config_file; default suits MP3D .glb scenes as VLN-CE uses them",
    )
    habitat_lab_success_distance: float = knob(
        3.0,
        "habitat-lab cross-check: its Success radius, metres (VLN-CE and the paper: 3.0; habitat-lab's default: 0.2)",
        range=UNBOUNDED,
    )


@dataclass(frozen=True)
class AgentConfig(_Validated):
    """Who acts, and how the VLM agent prompts and parses.

    The settings every ``agent.kind = vlm`` strategy shares live here, with the baselines' few; a strategy's
    own settings are a section of their own (``waypoints``).
    """

    kind: str = knob("vlm", "who acts: a name in plugnav.tables.AGENTS (--agent)", choices=AGENTS)
    strategy: str = knob(
        "seed",
        "how agent.kind = vlm decides (--strategy): a name in plugnav.tables.STRATEGIES",
        choices=STRATEGIES,
    )
    history_window: int = knob(
        5, "W: last W (step, action, reflection) entries in the prompt; 0 = none", range=AT_LEAST_0
    )
    frames: int = knob(2, "frames per step: the last k frames (2 = before the last action + now)", range=AT_LEAST_1)
    visual_input: Literal["auto", "video", "images"] = knob(
        "auto", "how frames are sent; auto: video for transformers, images for servers"
    )
    prompt: str = knob("default", "name of a shipped prompt variant (agent/prompts/<name>/)")
    prompt_dir: str = knob("", "folder with your own system.j2 / user.j2; overrides agent.prompt")
    parse_retries: int = knob(
        1, "re-ask this many times, with the parse error stated, before falling back", range=AT_LEAST_0
    )
    fallback_action: Action = knob(Action.TURN_LEFT, "used when no reply parses; turning changes the view")
    # Each turn of the circle (360 / spec.turn_deg of them) is a counted step.
    look_around: Literal["auto", "never", "start", "every_decision"] = knob(
        "auto",
        "turn a full circle and show a strip of views: never, at the start, before every decision; "
        "auto = never for seed, start for waypoints",
    )
    look_around_views: int = knob(
        6, "views in the look-around strip, evenly spaced, each labelled with its heading", range=(1, 24)
    )
    stop_votes: int = knob(
        1,
        "model calls that must agree before a stop is carried out: 1 = no check, 2 = one verify_stop confirmation",
        range=(1, 5),
    )
    structured_output: bool = knob(True, "constrain decoding to the reply schema where the backend can")
    max_new_tokens: int = knob(128, "completion budget per call (tokens)", range=AT_LEAST_1)
    reflection_max_chars: int = knob(
        300, "schema cap on the reflection (characters), so constrained replies finish", range=AT_LEAST_1
    )
    temperature: float = knob(0.0, "sampling temperature; 0 = greedy", range=(0.0, None))
    random_seed: int = knob(0, "the random baseline's seed", range=UNBOUNDED)
    random_stop_prob: float = knob(0.02, "the random baseline's chance to stop at each step", range=SHARE)
    oracle_stop_m: float = knob(0.5, "the oracle stops this close to the goal (geodesic metres)", range=(0.0, None))
    # R2R's longest are ~200 words; a very long text is a broken file or a prompt that would not fit the context.
    max_instruction_words: int = knob(
        400, "refuse episodes whose instruction is longer (words, split on whitespace)", range=(1, 100_000)
    )


@dataclass(frozen=True)
class WaypointsConfig(_Validated):
    """The waypoints strategy and the waypoints-oracle: navigable directions from depth, drawn on the frame."""

    direction_step_deg: float = knob(
        5.0, "free space is measured along a direction every this many degrees", range=(0.5, 45.0)
    )
    min_free_m: float = knob(
        1.0, "a direction is navigable when the agent's body can walk this far along it (metres)", range=(0.0, None)
    )
    max_waypoint_m: float = knob(
        1.5,
        "a waypoint lies at most this far away (metres; the oracle chooser's SR: 90% at 1.5, 85% at 2)",
        range=(0.05, None),
    )
    obstacle_margin_m: float = knob(
        0.5, "and this much short of the first obstacle along its direction (metres)", range=(0.0, None)
    )
    max_proposals: int = knob(5, "navigable directions offered at most (turning is offered besides)", range=(1, 9))
    # A 90-degree camera never sees its sides otherwise.
    side_turns: bool = knob(
        True, "also offer turning 90 degrees left and right on the spot (off: only when nothing is navigable)"
    )
    merge_deg: float = knob(
        30.0, "neighbouring navigable directions within this span (degrees) become one proposal", range=(0.5, 180.0)
    )
    edge_margin_deg: float = knob(
        5.0, "directions this close to the edge of a view (degrees) are not proposed: half unseen", range=(0.0, 45.0)
    )
    obstacle_min_height_m: float = knob(
        0.1, "depth points at least this high above the floor (metres) are obstacles", range=(0.0, None)
    )
    max_range_m: float = knob(
        10.0, "free distance assumed along a direction that shows no obstacle (metres)", range=(0.1, None)
    )
    plain_frame: bool = knob(False, "also send the unannotated frame next to the annotated one")
    goal_stop_m: float = knob(1.0, "waypoints-oracle: stop this close to the goal (geodesic metres)", range=(0.0, None))


@dataclass(frozen=True)
class GraphConfig(_Validated):
    """The graph strategy and the graph-oracle: a topological map of the episode, built from depth and odometry.

    The waypoints proposals come from the ``waypoints`` section; this one says how they are remembered.
    """

    merge_radius_m: float = knob(
        0.75, "a place within this distance of a known node is that node (metres)", range=(0.1, 5.0)
    )
    max_frontiers: int = knob(
        3, "frontier nodes out of view offered at a decision, nearest along known edges", range=(0, 9)
    )
    picture: bool = knob(True, "also send a picture of the graph (drawn from the agent's memory) with the view")


@dataclass(frozen=True)
class VLMConfig(_Validated):
    """What every VLM backend takes; each backend's own settings are its section (``hf``, ``openai``)."""

    backend: str = knob(
        "hf",
        "the model backend: in-process transformers (hf), an OpenAI-compatible server (openai), or the blind chooser",
        choices=VLM_BACKENDS,
    )
    model: str = knob("Qwen/Qwen2.5-VL-7B-Instruct", "hub id, local folder, or the server's model name")
    top_p: float = knob(1.0, "nucleus sampling, used only when agent.temperature > 0; 1.0 = off", range=SHARE)


@dataclass(frozen=True)
class HFConfig(_Validated):
    """The transformers backend (``vlm.backend = hf``): how the model is loaded and run in this process."""

    device: str = knob("auto", "transformers device_map: auto (the GPUs if any, else the CPU), cpu, cuda, cuda:N")
    # bfloat16 matmuls are slow on the CPU, hence float32 there.
    dtype: Literal["auto", "bfloat16", "float16", "float32"] = knob(
        "auto", "weights' dtype; auto = the checkpoint's own on a GPU, float32 on the CPU"
    )
    min_pixels: int = knob(
        256 * 28 * 28, "Qwen2.5-VL processor: lower bound on pixels per image/frame", range=AT_LEAST_1
    )
    max_pixels: int = knob(
        640 * 28 * 28, "Qwen2.5-VL processor: upper bound on pixels per image/frame", range=AT_LEAST_1
    )
    cpu_threads: int = knob(
        0,
        "torch's CPU threads; 0 = torch's default (all cores). On a small CPU box that also renders, 1 avoids "
        "OpenMP threads spinning against the renderer",
        range=AT_LEAST_0,
    )
    repetition_penalty: float = knob(
        1.0,
        "penalises tokens already in the sequence; 1.0 = off. Set explicitly: the 7B's generation_config has 1.05",
        range=(1e-3, None),
    )
    # For timing a fixed reply length (the GPU check); xgrammar's processor fails when it equals the budget.
    min_new_tokens: int = knob(
        0,
        "generated tokens before an end of sequence is allowed, in calls without a JSON schema; 0 = off",
        range=AT_LEAST_0,
    )


@dataclass(frozen=True)
class OpenAIConfig(_Validated):
    """The OpenAI-compatible backend (``vlm.backend = openai``): which servers, and how requests are sent."""

    base_url: str = knob(
        "http://127.0.0.1:8000/v1", "endpoint(s) ending in /v1; comma-separated = round-robin (--base-url)"
    )
    api_key_env: str = knob(
        "OPENAI_API_KEY", "name of the environment variable holding the key (the key is never stored)"
    )
    timeout_s: float = knob(120.0, "per request, seconds", range=(1e-3, None))
    max_retries: int = knob(
        3, "retries on connection errors, timeouts, 429 and 5xx, with exponential backoff and jitter", range=AT_LEAST_0
    )
    concurrency: int = knob(8, "requests in flight per batch", range=AT_LEAST_1)
    jpeg_quality: int = knob(90, "frames are sent as JPEG data URLs of this quality", range=(1, 100))
    retry_backoff_s: float = knob(
        1.0, "first retry wait, seconds; doubles each try, plus up to as much jitter", range=(0.0, None)
    )
    structured_output_style: Literal["response_format", "vllm", "none"] = knob(
        "response_format",
        "how a JSON schema is sent: OpenAI's response_format, vLLM's extra_body structured_outputs, or not at all; "
        "a server that rejects it (400/422) is asked again without it, with one warning",
    )


@dataclass(frozen=True)
class RunConfig(_Validated):
    """Which episodes, how many steps, what is saved, and where episodes run."""

    episodes: str = knob("embedded:val_unseen", "an R2R VLN-CE file (.json/.json.gz) or embedded:SPLIT[:COUNT]")
    gt_path: str = knob("", "the split's *_gt.json.gz for nDTW on dense paths; empty = look beside the file")
    limit: int = knob(0, "evaluate the first N episodes in run.order; 0 = all", range=AT_LEAST_0)
    max_steps: int = knob(500, "step limit per episode (VLN-CE's; the seed paper used 50)", range=AT_LEAST_1)
    stop_on_success: bool = knob(False, "end an episode once within success distance (privileged!)")
    save_frames: Literal["auto", "on", "off"] = knob("auto", "JPEG per step; auto = on for runs up to 200 episodes")
    batch: int = knob(1, "K episodes stepped in lockstep, one batched model call per step", range=AT_LEAST_1)
    retry_errors: bool = knob(False, "on resume, run again the episodes that ended in an error (a server was down)")
    # Exits non-zero with what failed and how to resume, instead of recording every episode as an error.
    max_consecutive_errors: int = knob(
        3,
        "stop the run after this many episodes in a row ended in an error (a server down, scenes missing); 0 = never",
        range=AT_LEAST_0,
    )
    score_errors: bool = knob(
        False, "count episodes that ended in an error in the metric means (they are always counted)"
    )
    allow_off_map: bool = knob(False, "run episodes whose start or goal is off the navigable floor (warn, not refuse)")
    # Each id must be in the run's episode list; if the folder holds them, their records are replaced.
    episode_ids: str = knob("", "comma-separated episode ids: run only these; empty = every episode of the run")
    shard: str = knob(
        "", 'this folder holds shard I of N ("I/N", 1-based; contiguous blocks of the episode list); empty = all'
    )
    executor: str = knob(
        "local", "where episodes run: this process, or Ray actors (section ray), or module:Class", choices=EXECUTORS
    )
    order: Literal["file", "habitat"] = knob(
        "file",
        "episode order, before run.limit: file as the source lists them; habitat grouped by scene in order of first "
        "appearance (habitat-lab's EpisodeIterator default, which VLN-CE's evaluation keeps)",
    )
    # Needs the `video` extra (imageio, imageio-ffmpeg); auto without it says so once.
    video: Literal["auto", "on", "off"] = knob(
        "auto",
        "MP4 per episode (frames beside the top-down map, captioned); auto = on for up to 20 episodes saving frames",
    )
    language: Literal["all", "en-US", "en-IN", "hi-IN", "te-IN"] = knob(
        "all", "RxR-CE: keep only instructions in this language (VLN-CE's RxR LANGUAGES); all keeps every one"
    )


@dataclass(frozen=True)
class RayConfig(_Validated):
    """The Ray executor (``run.executor = ray``): which cluster, how many actors, what each reserves."""

    address: str = knob(
        "",
        'empty = a private Ray on this machine (shut down at the end); "auto" = the cluster of ray start; or HOST:PORT '
        "of a cluster's head (--ray-address)",
    )
    workers: int = knob(
        0,
        "actors, each owning one simulator, agent and (transformers) model; 0 = as many as fit (--workers N with "
        "--executor ray). Not sim.workers",
        range=AT_LEAST_0,
    )
    actor_cpus: float = knob(1.0, "CPUs reserved per actor (fractions let more actors share a core)", range=(0.0, None))
    actor_gpus: float = knob(
        0.0, "GPUs per actor; 1 for an in-process transformers model (Habitat: > 0)", range=(0.0, None)
    )
    episode_retries: int = knob(
        1, "re-runs of an episode whose actor died before it is recorded as an error", range=AT_LEAST_0
    )


@dataclass(frozen=True)
class MetricsConfig(_Validated):
    """How the metrics are computed."""

    # fastdtw's distance is never below the exact one, so its nDTW/sDTW are never above.
    dtw: Literal["exact", "fastdtw"] = knob(
        "exact",
        "DTW inside nDTW/sDTW: exact, or fastdtw (PyPI fastdtw, radius 1, as VLN-CE computes it: compare with "
        "published numbers); summary.json names it under protocol.dtw",
    )


@dataclass(frozen=True)
class AblationConfig(_Validated):
    """Unimodal ablations: what the model is shown instead of the real frames or instruction.

    The simulator, the waypoints drawn from the real depth, the metrics, the records and the frames on disk are
    unchanged; only the view and the instruction handed to a model-driven agent change. Agents that call no model
    (baselines, oracles) accept it and record it as not applying.
    """

    vision: Literal["none", "blank", "shuffle", "noise"] = knob(
        "none",
        "what replaces the views: blank (every pixel 0), shuffle (a view of another episode of the same file, "
        "drawn per step from episode id, step and seed), noise (uniform random pixels)",
    )
    language: Literal["none", "empty", "shuffle"] = knob(
        "none", "what replaces the instruction: empty, or its words in an order drawn from episode id and seed"
    )
    seed: int = knob(0, "seeds every ablation draw", range=AT_LEAST_0)
    # Each donor costs one simulator reset (~0.45 s for an embedded house).
    pool: int = knob(
        16,
        "vision = shuffle: donor episodes whose views (4 headings from each start) are rendered once per process",
        range=(2, 1000),
    )


@dataclass(frozen=True)
class Config:
    """Every section; ``spec`` is the embodiment, :class:`plugnav.core.AgentSpec`."""

    spec: AgentSpec = field(default_factory=AgentSpec)
    sim: SimConfig = field(default_factory=SimConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    waypoints: WaypointsConfig = field(default_factory=WaypointsConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    vlm: VLMConfig = field(default_factory=VLMConfig)
    hf: HFConfig = field(default_factory=HFConfig)
    openai: OpenAIConfig = field(default_factory=OpenAIConfig)
    run: RunConfig = field(default_factory=RunConfig)
    ray: RayConfig = field(default_factory=RayConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    ablate: AblationConfig = field(default_factory=AblationConfig)


SECTIONS: dict[str, str] = {
    "SimConfig": "sim",
    "AgentConfig": "agent",
    "WaypointsConfig": "waypoints",
    "GraphConfig": "graph",
    "VLMConfig": "vlm",
    "HFConfig": "hf",
    "OpenAIConfig": "openai",
    "RunConfig": "run",
    "RayConfig": "ray",
    "MetricsConfig": "metrics",
    "AblationConfig": "ablate",
}
"""The ``--set`` section of each validated config class."""
