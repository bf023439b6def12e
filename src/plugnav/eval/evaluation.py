"""A whole evaluation into one run folder: episodes, simulators, agents, records, summary, resume.

:func:`evaluate` is what ``plugnav eval`` calls, whatever the executor. :func:`open_run` is where every
executor starts (episodes loaded and checked, the folder locked and repaired). :class:`LocalExecutor` builds
the pieces through :class:`~plugnav.eval.components.Components` (the real factories by default; tests pass
doubles), skips episodes the folder already holds, runs the rest in lockstep slots, appends one record per
finished episode and writes ``summary.json``.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plugnav.config import Config, apply_overrides, build_config
from plugnav.core import Closeable, Episode, VisionLanguageModel
from plugnav.errors import ConfigError, PlugnavError, RunAborted
from plugnav.eval.components import (
    DEFAULT_COMPONENTS,
    Components,
    checkpoint_warnings,
    with_agent_requirements,
    with_rendering,
)
from plugnav.eval.executors import RunRequest, RunResult, executor_for
from plugnav.eval.progress import Progress, note_nothing_to_do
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
from plugnav.eval.run_summary import record_warnings, write_summary
from plugnav.eval.runner import Slot, model_driver, run_lockstep
from plugnav.eval.selection import load_episode_source, order_episodes, select_shard
from plugnav.eval.writers import FrameWriter, VideoWriter, frame_outputs
from plugnav.scoring.records import END_ERROR, EpisodeRecord

log = logging.getLogger(__name__)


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
    config: Config  # the configuration the run goes on with: the agent's requirements applied, sim.render resolved
    episodes: list[Episode]  # the whole episode list of the run, in order
    finished: list[EpisodeRecord]  # records already in episodes.jsonl (a cut-short last line dropped)
    todo: list[tuple[int, Episode]]  # (position in the list, episode) still to run
    lock: RunLock  # held from the first look at the folder until the run ends: release it then
    keep_frames: bool  # frames are saved (run.save_frames, or for the videos)
    videos: bool  # an MP4 is made per episode (run.video)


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
    keep_frames, videos = frame_outputs(config.run.save_frames, config.run.video, len(episode_list))
    drawing = with_rendering(config, frames_kept=keep_frames)  # how it runs, not what: config.json keeps auto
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
    return OpenedRun(run_dir, drawing, episode_list, finished, todo, lock, keep_frames, videos)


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
    """Evaluate ``config`` into the run folder ``out_dir`` on the executor ``run.executor`` names, resuming.

    Args:
        config: the resolved configuration (``config.run`` says which episodes, steps, batch, executor).
        out_dir: the run folder; created if absent.
        command: the command line to store in ``config.json`` (default: ``sys.argv``).
        progress: draw the progress bar on stderr; ``None`` = only when stderr is a terminal.
        components: how simulators, the model and agents are made.
        episodes: the episodes to run instead of loading ``config.run.episodes``.
        label: the run's name in tables and reports (stored in ``config.json``) and the progress line.

    Raises:
        ConfigError: an unknown executor; the folder holds a run with another configuration.
        KeyboardInterrupt: after the line being written is on disk and the summary is updated.
    """
    request = RunRequest(config, Path(out_dir), command, progress, components, episodes, label)
    return executor_for(config).run(request)


class LocalExecutor:
    """``run.executor = local``: the episodes run in this process, in ``run.batch`` lockstep slots whose
    simulators may live in worker processes (``sim.workers``)."""

    @classmethod
    def from_config(cls, config: Config) -> LocalExecutor:
        return cls()

    def run(self, request: RunRequest) -> RunResult:
        """:class:`~plugnav.eval.executors.Executor`: run what the folder lacks, then write ``summary.json``."""
        opened = open_run(
            request.config, request.out_dir, command=request.command, label=request.label, episodes=request.episodes
        )
        run_dir, episode_list, todo = opened.run_dir, opened.episodes, opened.todo
        ran = 0
        try:
            if not todo and request.progress is not False:
                note_nothing_to_do(len(episode_list), run_dir)
            if todo:
                try:
                    ran = _run(opened, request.components, request.progress, request.label)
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
        video = VideoWriter(run_dir) if opened.videos else None
        frames = FrameWriter(run_dir) if opened.keep_frames else None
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
