"""A whole evaluation into one run folder: episodes, simulators, agents, records, summary, resume.

:func:`evaluate` is what ``plugnav eval`` calls. It builds the pieces through :class:`Components`
(the real factories by default; tests pass doubles), skips episodes the folder already holds, runs
the rest in lockstep slots, appends one record per finished episode and writes ``summary.json``.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from plugnav.config import Config, apply_overrides, build_config
from plugnav.core import Agent, AgentContext, Closeable, Episode, PrefersVisualInput, Simulator, VisionLanguageModel
from plugnav.errors import ConfigError, PlugnavError, RunAborted
from plugnav.eval.checkpoint_note import checkpoint_warnings, record_warnings
from plugnav.eval.frames import FrameWriter, frames_enabled
from plugnav.eval.order import order_episodes
from plugnav.eval.progress import Progress, note_nothing_to_do
from plugnav.eval.records import END_ERROR, EpisodeRecord
from plugnav.eval.run_folder import (
    CONFIG_FILE,
    RecordWriter,
    RunLock,
    clear_frames,
    drop_error_records,
    drop_records,
    load_run_config,
    make_run_dir,
    prepare_run_folder,
    read_records,
    save_episode_map,
)
from plugnav.eval.runner import Slot, model_driver, run_lockstep
from plugnav.eval.shards import select_shard
from plugnav.eval.sources import load_episode_source
from plugnav.eval.summary import write_summary
from plugnav.eval.video import VideoWriter, videos_enabled
from plugnav.tables import AGENTS, STRATEGIES, resolve

log = logging.getLogger(__name__)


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
    agent = agent_class(config).from_config(config, AgentContext(model, simulator, visual_input))
    return ablated(config, agent, simulator)


def ablated(config: Config, agent: Agent, simulator: Simulator) -> Agent:
    """``agent`` behind ``config.ablate`` where it applies (an agent that calls a model), else ``agent`` itself."""
    from plugnav.agent.ablation import AblatedAgent

    if not ablation_applies(config):
        return agent
    bank = _frame_bank(config, simulator) if config.ablate.vision == "shuffle" else None
    return AblatedAgent(agent, config.ablate, bank)


def ablation_applies(config: Config) -> bool:
    """Whether ``config.ablate`` changes what is shown: it ablates something and the agent calls a model."""
    from plugnav.agent.ablation import ablation_active

    return ablation_active(config.ablate) and config.agent.kind == "vlm"


_BANKS: dict[tuple[object, ...], Any] = {}  # one bank per process and protocol: the lockstep slots share it


def _frame_bank(config: Config, simulator: Simulator) -> Any:
    from plugnav.agent.ablation import choose_donors, render_bank

    key = (config.run.episodes, config.run.gt_path, config.ablate.seed, config.ablate.pool, config.spec, config.sim)
    if key not in _BANKS:
        # Donors come from the whole file (not the run's limit or shard), so every shard shows the same views.
        donors = choose_donors(load_episode_source(config.run.episodes), config.ablate.pool, config.ablate.seed)
        _BANKS[key] = render_bank(simulator, donors, config.spec)
    return _BANKS[key]


def with_agent_requirements(config: Config) -> Config:
    """``config`` with the simulator settings the agent's ``requires`` implies (depth rendering).

    Raises:
        ConfigError: the simulator backend cannot provide what the agent requires.
    """
    from plugnav.sim.factory import check_provides

    requires = frozenset(agent_class(config).requires)
    check_provides(config.sim, requires)
    if "panorama" in requires and config.spec.panorama_views == 0:
        raise ConfigError("the agent needs panoramic views: set spec.panorama_views (12 = every 30 degrees)")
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


def check_episodes(config: Config, episodes: Sequence[Episode]) -> list[str]:
    """What must hold before a run starts and anything is written; the warnings to show.

    Raises:
        PlugnavError: no episodes; an instruction longer than ``agent.max_instruction_words``; a scene the
            simulator cannot load; a start or goal off the navigable floor (a warning with ``run.allow_off_map``).
    """
    from plugnav.sim.factory import check_backend_ready

    if not episodes:
        raise PlugnavError(f"{config.run.episodes}: no episodes to run (after run.limit, run.shard and any filter)")
    limit = config.agent.max_instruction_words
    for episode in episodes:
        words = len(episode.instruction_text.split())
        if words > limit:
            raise PlugnavError(
                f"episode {episode.episode_id}: its instruction has {words} words, more than "
                f"agent.max_instruction_words = {limit}"
            )
    warnings = check_backend_ready(config.sim, episodes, config.spec, allow_off_map=config.run.allow_off_map)
    if not any(e.gt_locations for e in episodes) and not config.run.episodes.startswith("embedded:"):
        warnings.append(
            f"{config.run.episodes}: no dense ground-truth paths (no *_gt file found): nDTW and sDTW are scored "
            "against the sparse reference path, which gives other values than VLN-CE's"
        )
    return warnings


def chosen_ids(text: str, episodes: Sequence[Episode]) -> set[str]:
    """The ids ``run.episode_ids`` names (empty: all); each must be one of the run's episodes."""
    ids = {part.strip() for part in text.split(",") if part.strip()}
    unknown = sorted(ids - {e.episode_id for e in episodes})
    if unknown:
        raise ConfigError(f"run.episode_ids: not in this run's episodes: {', '.join(unknown[:20])}")
    return ids


def load_run_episodes(config: Config) -> list[Episode]:
    """The run's episode list in ``run.order``, its first ``run.limit`` (only shard ``run.shard`` when set).

    Episode ids must be unique (resume is by id).
    """
    run = config.run
    limit = run.limit or None
    if run.order == "file":
        episodes = load_episode_source(run.episodes, gt_path=run.gt_path or None, limit=limit, language=run.language)
    else:  # the limit applies to the reordered list, as VLN-CE's "first N" do
        loaded = load_episode_source(run.episodes, gt_path=run.gt_path or None, language=run.language)
        episodes = order_episodes(loaded, run.order)[:limit]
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
    lock: RunLock  # held from the first look at the folder until the run ends: release it then


def open_run(
    config: Config,
    out_dir: str | Path,
    *,
    command: Sequence[str] | None = None,
    label: str = "",
    episodes: Sequence[Episode] | None = None,
) -> OpenedRun:
    """Load the episodes, check the backend can run them, then lock, check and repair the folder.

    Every executor starts here: a checkpoint trained otherwise is warned about (``warnings.json``) whichever
    runs the episodes. Nothing is written before the episodes loaded and the backend is ready, so
    a failed start does not pin its configuration on the folder; and nothing in the folder is touched
    before its lock is taken, so a second process on a folder being written is refused without harming it.
    The returned run holds the lock: release it (``opened.lock.release()``) when the run ends.
    """
    from plugnav.sim.process import worker_count

    run_dir = Path(out_dir)
    config = with_agent_requirements(config)
    episode_list = list(episodes) if episodes is not None else load_run_episodes(config)
    for warning in check_episodes(config, episode_list):
        log.warning("%s", warning)
    worker_count(config.sim, config.run.batch)  # refuses a batch the backend cannot host (Habitat: one per process)
    make_run_dir(run_dir)
    lock = RunLock(run_dir)
    try:
        prepare_run_folder(run_dir, config, command, label=label)
        record_warnings(run_dir, checkpoint_warnings(config))
        if config.run.retry_errors:
            drop_error_records(run_dir, lock=lock)
        chosen = chosen_ids(config.run.episode_ids, episode_list)
        if chosen:
            drop_records(run_dir, chosen, lock=lock)
        finished = read_records(run_dir, repair=True, lock=lock)
        done_ids = {r.episode_id for r in finished}
        todo = [(i, e) for i, e in enumerate(episode_list) if e.episode_id not in done_ids]
        if chosen:
            todo = [(i, e) for i, e in todo if e.episode_id in chosen]
        for _, episode in todo:  # frames of an attempt cut short by a crash
            clear_frames(run_dir, episode.episode_id)
    except BaseException:
        lock.release()
        raise
    return OpenedRun(run_dir, config, episode_list, finished, todo, lock)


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
    run_dir, episode_list, todo = opened.run_dir, opened.episodes, opened.todo
    ran = 0
    try:
        if not todo and progress is not False:
            note_nothing_to_do(len(episode_list), run_dir)
        if todo:
            try:
                ran = _run(opened, components, progress, label)
            except BaseException:
                with contextlib.suppress(Exception):  # keep summary.json in step with what is on disk
                    write_summary(run_dir)
                raise
        summary = write_summary(run_dir)
    finally:
        opened.lock.release()
    return RunResult(run_dir=run_dir, summary=summary, ran=ran, skipped=len(episode_list) - len(todo))


def _run(opened: OpenedRun, components: Components, show_progress: bool | None, label: str) -> int:
    config, run_dir, todo, finished = opened.config, opened.run_dir, opened.todo, opened.finished
    total = len(opened.episodes)
    breaker = ErrorBreaker(config.run.max_consecutive_errors, run_dir)
    slots: list[Slot] = []
    model: VisionLanguageModel | None = None
    pool = None  # worker processes (sim.workers; Habitat batches: one per simulator) host the simulators
    frames: FrameWriter | None = None
    progress: Progress | None = None
    video: VideoWriter | None = None
    ran = 0
    try:
        model = components.model(config)
        from plugnav.sim.process import SimulatorPool, worker_count

        workers = worker_count(config.sim, config.run.batch)
        if workers > 0:
            pool = SimulatorPool(config.sim, config.spec, workers)
        for _ in range(max(1, min(config.run.batch, len(todo)))):
            simulator = pool.simulator() if pool is not None else components.simulator(config)
            slots.append(Slot(simulator, components.agent(config, simulator, model)))
        # Videos are made from the saved frames: "auto" follows run.save_frames, "on" saves frames whatever it says.
        save_frames = frames_enabled(config.run.save_frames, total)
        wants_video = videos_enabled(config.run.video, total) and (save_frames or config.run.video == "on")
        video = VideoWriter(run_dir) if wants_video else None
        frames = FrameWriter(run_dir) if save_frames or video is not None else None
        progress = Progress(
            len(todo),
            done=len(finished),
            successes=sum(r.metrics.get("success", 0.0) > 0 for r in finished),
            enabled=show_progress,
            label=label,
            where=str(run_dir),
        )
        with RecordWriter(run_dir, lock=opened.lock) as writer:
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
                if video is not None and frames is not None:
                    video.put(record, frames.barrier())
                ran += 1
                progress.episode(record.metrics.get("success", 0.0) > 0)
                breaker.check(record)
    finally:
        if progress is not None:
            progress.close()
        for slot in slots:
            with contextlib.suppress(Exception):
                slot.simulator.close()
        if pool is not None:
            pool.close()
        if isinstance(model, Closeable):
            with contextlib.suppress(Exception):
                model.close()
        try:
            if frames is not None:
                frames.close()
        finally:
            if video is not None:
                video.close()
    return ran


class ErrorBreaker:
    """Stops a run once ``limit`` episodes in a row ended in an error (0 = never): raises ``RunAborted``."""

    def __init__(self, limit: int, run_dir: Path) -> None:
        self.limit = limit
        self.run_dir = run_dir
        self.in_a_row = 0

    def check(self, record: EpisodeRecord) -> None:
        self.in_a_row = self.in_a_row + 1 if record.end_reason == END_ERROR else 0
        if self.limit and self.in_a_row >= self.limit:
            raise RunAborted(
                f"stopped after {self.in_a_row} episodes in a row ended in an error; the last, "
                f"{record.episode_id}: {record.error}. Fix the cause, then resume with: "
                f"plugnav eval --resume --retry-errors --out {self.run_dir}"
            )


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
    (``ray.workers``) with ``run.executor = "ray"``, simulator processes (``sim.workers``) otherwise.

    Defaults, then the preset, the file and the explicit overrides — on top of the run folder's saved
    configuration when ``resume`` is set, so ``plugnav eval --resume --out RUN`` needs no other flag
    (and a flag that changes the saved configuration is refused by :func:`evaluate`).

    Raises:
        ConfigError: a bad preset, file or key; ``resume`` with no run in ``out_dir``.
    """
    cfg = _resolve(out_dir, preset, config_file, overrides, resume)
    if workers is None:
        return cfg
    key = "ray.workers" if cfg.run.executor == "ray" else "sim.workers"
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
