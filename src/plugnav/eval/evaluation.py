"""A whole evaluation into one run folder: episodes, simulators, agents, records, summary, resume.

:func:`evaluate` is what ``plugnav eval`` calls. It builds the pieces through :class:`Components`
(the real factories by default; tests pass doubles), skips episodes the folder already holds, runs
the rest in lockstep slots, appends one record per finished episode and writes ``summary.json``.
"""

from __future__ import annotations

import contextlib
import functools
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from plugnav.config import Config, apply_overrides, build_config
from plugnav.core import Agent, AgentContext, Closeable, Episode, PrefersVisualInput, Simulator, VisionLanguageModel
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.checkpoint_note import checkpoint_warnings, record_warnings
from plugnav.eval.frames import FrameWriter, frames_enabled
from plugnav.eval.progress import Progress
from plugnav.eval.records import EpisodeRecord
from plugnav.eval.run_folder import (
    CONFIG_FILE,
    RecordWriter,
    clear_frames,
    drop_error_records,
    load_run_config,
    prepare_run_folder,
    read_records,
    save_episode_map,
)
from plugnav.eval.runner import Slot, model_driver, run_lockstep
from plugnav.eval.shards import select_shard
from plugnav.eval.sources import load_episode_source
from plugnav.eval.summary import write_summary
from plugnav.tables import AGENTS, STRATEGIES, resolve


@dataclass(frozen=True)
class Components:
    """Factories for the pieces of a run; one simulator and one agent per lockstep slot, one model."""

    simulator: Callable[[Config], Simulator]
    model: Callable[[Config], VisionLanguageModel | None]
    agent: Callable[[Config, Simulator, VisionLanguageModel | None], Agent]


def _make_simulator(config: Config) -> Simulator:
    from plugnav.sim.factory import make_simulator

    return make_simulator(config.sim, config.spec)


def _make_model(config: Config) -> VisionLanguageModel | None:
    if config.agent.kind != "vlm":
        return None
    from plugnav.vlm import make_vlm

    return make_vlm(config)


def agent_class(config: Config) -> Any:
    """The class that acts: a strategy's for ``agent.kind = vlm``, else the baseline's (imported, not built)."""
    if config.agent.kind == "vlm":
        return resolve(STRATEGIES, config.agent.strategy, key="agent.strategy")
    return resolve(AGENTS, config.agent.kind, key="agent.kind")


def _make_agent(config: Config, simulator: Simulator, model: VisionLanguageModel | None) -> Agent:
    from plugnav.agent.prompt import resolve_visual_input

    # "auto" follows the backend: video for transformers (two frames cost one image), images for servers.
    fallback = "video" if config.vlm.backend == "hf" else "images"
    preferred = model.prefers_visual_input if isinstance(model, PrefersVisualInput) else fallback
    visual_input = resolve_visual_input(config.agent.visual_input, preferred)
    return agent_class(config).from_config(config, AgentContext(model, simulator, visual_input))


def with_agent_requirements(config: Config) -> Config:
    """``config`` with the simulator settings the agent's ``requires`` implies (depth rendering).

    Raises:
        ConfigError: the simulator backend cannot provide what the agent requires.
    """
    from plugnav.sim.factory import check_provides

    requires = frozenset(agent_class(config).requires)
    check_provides(config.sim, requires)
    if "depth" in requires and not config.sim.depth:
        return replace(config, sim=replace(config.sim, depth=True))
    return config


DEFAULT_COMPONENTS = Components(simulator=_make_simulator, model=_make_model, agent=_make_agent)


@dataclass(frozen=True)
class RunResult:
    run_dir: Path
    summary: dict[str, Any]
    ran: int  # episodes run by this call
    skipped: int  # episodes the folder already held (resumed)


def load_run_episodes(config: Config) -> list[Episode]:
    """The run's episode list, in order (only shard ``run.shard`` when set); ids must be unique (resume is by id)."""
    run = config.run
    episodes = load_episode_source(run.episodes, gt_path=run.gt_path or None, limit=run.limit or None)
    repeated = sorted(k for k, n in Counter(e.episode_id for e in episodes).items() if n > 1)
    if repeated:
        raise PlugnavError(f"{run.episodes}: episode id(s) appear more than once: {', '.join(repeated[:20])}")
    return select_shard(episodes, run.shard)


@dataclass(frozen=True)
class OpenedRun:
    """A run folder ready to (re)start: what is done, what is left."""

    run_dir: Path
    config: Config  # the configuration the run goes on with (with the agent's requirements applied)
    episodes: list[Episode]  # the whole episode list of the run, in order
    finished: list[EpisodeRecord]  # records already in episodes.jsonl (a cut-short last line dropped)
    todo: list[tuple[int, Episode]]  # (position in the list, episode) still to run


def open_run(
    config: Config,
    out_dir: str | Path,
    *,
    command: Sequence[str] | None = None,
    label: str = "",
    episodes: Sequence[Episode] | None = None,
) -> OpenedRun:
    """Load the episodes, check the backend can run them, then create or check the folder; every executor's start.

    Nothing is written before the episodes loaded and the backend is ready, so a failed start does not
    pin its configuration on the folder.
    """
    from plugnav.sim.factory import check_backend_ready

    run_dir = Path(out_dir)
    config = with_agent_requirements(config)
    episode_list = list(episodes) if episodes is not None else load_run_episodes(config)
    check_backend_ready(config.sim, episode_list)
    prepare_run_folder(run_dir, config, command, label=label)
    if config.run.retry_errors:
        drop_error_records(run_dir)
    finished = read_records(run_dir, repair=True)
    done_ids = {r.episode_id for r in finished}
    todo = [(i, e) for i, e in enumerate(episode_list) if e.episode_id not in done_ids]
    for _, episode in todo:  # frames of an attempt cut short by a crash
        clear_frames(run_dir, episode.episode_id)
    return OpenedRun(run_dir, config, episode_list, finished, todo)


def evaluate(
    config: Config,
    out_dir: str | Path,
    *,
    command: Sequence[str] | None = None,
    progress: bool | None = None,
    components: Components = DEFAULT_COMPONENTS,
    episodes: Sequence[Episode] | None = None,
    label: str = "",
) -> RunResult:
    """Evaluate ``config`` into the run folder ``out_dir``, resuming what is already there.

    Args:
        config: the resolved configuration (``config.run`` says which episodes, steps, batch).
        out_dir: the run folder; created if absent.
        command: the command line to store in ``config.json`` (default: ``sys.argv``).
        progress: draw the progress bar on stderr; ``None`` = only when stderr is a terminal.
        components: how simulators, the model and agents are made.
        episodes: the episodes to run instead of loading ``config.run.episodes``.
        label: the run's name in tables and reports (stored in ``config.json``) and the progress line.

    Raises:
        ConfigError: the folder holds a run with another configuration.
        KeyboardInterrupt: after the line being written is on disk and the summary is updated.
    """
    opened = open_run(config, out_dir, command=command, label=label, episodes=episodes)
    config = opened.config
    record_warnings(opened.run_dir, checkpoint_warnings(config))
    run_dir, episode_list, finished, todo = opened.run_dir, opened.episodes, opened.finished, opened.todo
    ran = 0
    if todo:
        try:
            ran = _run(config, run_dir, todo, len(episode_list), finished, components, progress, label)
        except BaseException:
            with contextlib.suppress(Exception):  # keep summary.json in step with what is on disk
                write_summary(run_dir)
            raise
    summary = write_summary(run_dir)
    return RunResult(run_dir=run_dir, summary=summary, ran=ran, skipped=len(episode_list) - len(todo))


def _run(
    config: Config,
    run_dir: Path,
    todo: list[tuple[int, Episode]],
    total: int,
    finished: Sequence[Any],
    components: Components,
    show_progress: bool | None,
    label: str,
) -> int:
    slots: list[Slot] = []
    model: VisionLanguageModel | None = None
    pool = None  # sim.workers > 0: the simulators live in spawned worker processes
    frames = FrameWriter(run_dir) if frames_enabled(config.run.save_frames, total) else None
    progress = Progress(
        len(todo),
        done=len(finished),
        successes=sum(r.metrics.get("success", 0.0) > 0 for r in finished),
        enabled=show_progress,
        label=label,
    )
    ran = 0
    try:
        model = components.model(config)
        if config.sim.workers > 0:
            from plugnav.sim.process import SimulatorPool

            pool = SimulatorPool(config.sim, config.spec, config.sim.workers)
        for _ in range(max(1, min(config.run.batch, len(todo)))):
            simulator = pool.simulator() if pool is not None else components.simulator(config)
            slots.append(Slot(simulator, components.agent(config, simulator, model)))
        with RecordWriter(run_dir) as writer:
            for record in run_lockstep(
                slots,
                todo,
                config.run,
                decide=model_driver(model),
                map_sink=functools.partial(save_episode_map, run_dir),
                frame_sink=frames,
                on_step=progress.step,
                parallel=pool is not None and len(slots) > 1,
            ):
                writer.append(record)
                ran += 1
                progress.episode(record.metrics.get("success", 0.0) > 0)
    finally:
        progress.close()
        for slot in slots:
            with contextlib.suppress(Exception):
                slot.simulator.close()
        if pool is not None:
            pool.close()
        if isinstance(model, Closeable):
            with contextlib.suppress(Exception):
                model.close()
        if frames is not None:
            frames.close()
    return ran


def resume_hint(run_dir: str | Path) -> str:
    """What to tell a user whose run stopped early."""
    done = len(read_records(run_dir)) if (Path(run_dir) / "episodes.jsonl").exists() else 0
    return f"{done} episode(s) are saved in {run_dir}. Resume with: plugnav eval --resume --out {run_dir}"


def resolve_run_config(
    out_dir: str | Path,
    *,
    preset: str | None = None,
    config_file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    resume: bool = False,
    workers: int | None = None,
) -> Config:
    """The configuration ``plugnav eval`` runs with.

    ``workers`` (``--workers N``) counts worker processes of the resolved executor: Ray actors
    (``run.ray_workers``) with ``run.executor = "ray"``, simulator processes (``sim.workers``) otherwise.

    Defaults, then the preset, the file and the explicit overrides — on top of the run folder's saved
    configuration when ``resume`` is set, so ``plugnav eval --resume --out RUN`` needs no other flag
    (and a flag that changes the saved configuration is refused by :func:`evaluate`).

    Raises:
        ConfigError: a bad preset, file or key; ``resume`` with no run in ``out_dir``.
    """
    cfg = _resolve(out_dir, preset, config_file, overrides, resume)
    if workers is None:
        return cfg
    key = "run.ray_workers" if cfg.run.executor == "ray" else "sim.workers"
    return apply_overrides(cfg, {key: workers}, source="--workers")


def _resolve(
    out_dir: str | Path,
    preset: str | None,
    config_file: str | Path | None,
    overrides: Mapping[str, Any] | None,
    resume: bool,
) -> Config:
    if not resume:
        return build_config(preset=preset, config_file=config_file, overrides=overrides)
    if not (Path(out_dir) / CONFIG_FILE).exists():
        raise ConfigError(f"--resume: {out_dir} holds no run to resume (no {CONFIG_FILE}); drop --resume to start one")
    return build_config(preset=preset, config_file=config_file, overrides=overrides, base=load_run_config(out_dir))
