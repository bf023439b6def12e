"""The Ray executor (``run.executor = "ray"``): episodes run on Ray actors, records land in one run folder.

Each actor (:class:`EpisodeWorker`) owns one simulator, one agent and — for the transformers
backend — the VLM, built once and reused for every episode it is given; with the OpenAI-compatible
backend the actors share servers (``openai.base_url`` lists them; actor ``k`` starts its round-robin at
the ``k``-th). An actor runs :func:`plugnav.eval.runner.run_episode`, the function the local runner
uses, and returns the record; the driver takes records as they complete (``ray.wait``) and appends
them to the folder's ``episodes.jsonl``, so progress, resume (finished ids are skipped) and the
report work as for a local run.

Lost actors: an actor that dies (``RayActorError``: a crash, ``os._exit``, its node going away) is
killed for good and replaced, and its episode is queued again, up to ``ray.episode_retries``
times; after that the episode is recorded with ``end_reason = "error"``. An actor that dies while
starting is not replaced, and one that cannot be placed within :data:`ACTOR_START_TIMEOUT_S` is
given up; when no actor is left the run stops with an error (resume it later) instead of waiting.
Every actor is killed when the run ends, fails or is interrupted (actors hold their CPUs and GPUs
until killed), and a Ray instance started here is shut down.

Frames: actors write JPEGs straight into the run folder, so on a multi-machine cluster the folder
must be on a file system every node mounts at the same path (as must the episode files and models).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import logging
import math
import os
import re
import socket
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from plugnav._optional import require
from plugnav.config import Config
from plugnav.core import Episode
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.components import Components
from plugnav.eval.evaluation import ErrorBreaker, OpenedRun, open_run
from plugnav.eval.executors import RunRequest, RunResult
from plugnav.eval.progress import Progress
from plugnav.eval.run_folder import RecordWriter, RunLock, clear_frames, save_episode_map
from plugnav.eval.run_summary import write_summary
from plugnav.eval.runner import run_episode
from plugnav.eval.writers import FRAMES_ON_DISK, FrameWriter, VideoWriter
from plugnav.geometry import quaternion_to_yaw
from plugnav.scoring.records import END_ERROR, EpisodeRecord, compute_metrics

log = logging.getLogger(__name__)
_ANSI = re.compile(r"\x1b\[[0-9;]*m")  # Ray colours actor names in its error texts

FEATURE = "the Ray executor (--executor ray)"
ACTOR_START_TIMEOUT_S = 600.0  # an actor not set up by then (unplaceable, or a model that never loads) is given up
WAIT_POLL_S = 1.0  # ray.wait timeout: how often the driver checks start deadlines (and notices Ctrl-C)
LOG_TO_DRIVER = False  # actors' stdout/stderr stay in Ray's session logs; their errors come back as exceptions
ACTOR_NAME_PREFIX = "plugnav-worker"  # `ray list actors` shows plugnav-worker-<run>-<n>


class EpisodeWorker:
    """A Ray actor's state: one simulator and one agent (and model) reused across episodes.

    Plain class; the driver wraps it with ``ray.remote`` so that this module imports without Ray.
    """

    def __init__(self, config: Config, run_dir: str, components: Components, save_frames: bool) -> None:
        self.config = config
        self.run_dir = run_dir
        self.components = components
        self.save_frames = save_frames
        self.simulator: Any = None
        self.agent: Any = None
        self.model: Any = None

    def setup(self) -> dict[str, Any]:
        """Build the model, the simulator and the agent; return where and how fast that happened."""
        start = time.perf_counter()
        self.model = self.components.model(self.config)
        self.simulator = self.components.simulator(self.config)
        self.agent = self.components.agent(self.config, self.simulator, self.model)
        return {"pid": os.getpid(), "host": socket.gethostname(), "setup_s": time.perf_counter() - start}

    def run(self, index: int, episode: Episode) -> dict[str, Any]:
        """Run one episode with the local runner's :func:`run_episode`.

        Returns:
            ``{"record": EpisodeRecord.to_dict(), "frames_error": None or why its frames were not saved}``.
        """
        frames = None
        if self.save_frames:
            # A retried episode starts from clean frames: a dead actor may have left some of its own.
            clear_frames(self.run_dir, episode.episode_id)
            frames = FrameWriter(self.run_dir)
        frames_error = None
        try:
            record = run_episode(
                self.simulator,
                self.agent,
                episode,
                self.config.run,
                model=self.model,
                index=index,
                frame_sink=frames,
                map_sink=functools.partial(save_episode_map, self.run_dir),
            )
        finally:
            if frames is not None:
                try:
                    frames.close()  # the frames are on disk before the record is
                except OSError as exc:  # frames only feed the report: keep the record, tell the driver
                    frames_error = str(exc)
        return {"record": record.to_dict(), "frames_error": frames_error}


@dataclass
class _Task:
    index: int  # position in the run's episode list
    episode: Episode
    lost: int = 0  # attempts whose actor died


@dataclass
class _Worker:
    name: str
    handle: Any  # ray.actor.ActorHandle
    started: float  # time.monotonic() when it was created
    ready: bool = False
    task: _Task | None = None


class RayExecutor:
    """``run.executor = ray``: the episodes run on Ray actors, one episode at a time per actor.

    Connects to ``ray.address`` (or the Ray this process already initialised); ``""`` starts a private Ray on
    this machine and shuts it down at the end. A request's ``components`` are sent to the actors, so they must be
    picklable (module-level functions).
    """

    @classmethod
    def from_config(cls, config: Config) -> RayExecutor:
        return cls()

    def run(self, request: RunRequest) -> RunResult:
        """:class:`~plugnav.eval.executors.Executor`: the run's remaining episodes on actors, then the summary.

        Raises:
            MissingDependency: Ray is not installed.
            ConfigError: ``run.batch`` > 1, or another configuration in the folder.
            PlugnavError: an actor failed to set up, or no actor is left to run the remaining episodes.
            KeyboardInterrupt: after the actors are killed and the summary is updated.
        """
        _check_settings(request.config)
        ray = require("ray", feature=FEATURE)
        opened = open_run(
            request.config, request.out_dir, command=request.command, label=request.label, episodes=request.episodes
        )
        config, run_dir, episode_list = opened.config, opened.run_dir, opened.episodes
        todo = [_Task(i, e) for i, e in opened.todo]
        ran = 0
        try:
            if todo:
                started_here = _init_ray(ray, config.ray.address)
                try:
                    driver = _Driver(ray, request, opened)
                    ran = driver.run(todo, opened.lock)
                except BaseException:
                    with contextlib.suppress(Exception):  # keep summary.json in step with what is on disk
                        write_summary(run_dir)
                    raise
                finally:
                    if started_here:
                        ray.shutdown()
            summary = write_summary(run_dir)
        finally:
            opened.lock.release()
        return RunResult(run_dir=run_dir, summary=summary, ran=ran, skipped=len(episode_list) - len(todo))

    def session(self, config: Config) -> contextlib.AbstractContextManager[None]:
        """:class:`~plugnav.eval.executors.HoldsSession`: one Ray for several runs in a row (a sweep's cells)."""
        return ray_session(config.ray.address)


def _check_settings(config: Config) -> None:
    run = config.run
    if run.batch != 1:
        raise ConfigError(
            f"run.batch = {run.batch}: lockstep batching is for the local executor; with run.executor = ray each "
            "actor runs one episode at a time, so set run.batch = 1 and scale with ray.workers"
        )
    if config.sim.backend in ("habitat", "habitat-lab") and config.ray.actor_gpus <= 0:
        # Ray sets CUDA_VISIBLE_DEVICES="" for an actor without GPUs, so habitat-sim finds no CUDA device for EGL.
        raise ConfigError(
            f"ray.actor_gpus = {config.ray.actor_gpus:g}: --sim {config.sim.backend} renders on a GPU, and Ray hides "
            "every GPU from an actor that reserves none; set ray.actor_gpus to the share of a GPU each actor "
            "gets (e.g. 0.25 for four actors per GPU)"
        )


@contextlib.contextmanager
def ray_session(address: str) -> Iterator[None]:
    """One Ray for several runs in a row (a sweep's cells): started here unless this process already has one.

    Raises:
        MissingDependency: Ray is not installed.
        ConfigError: ``address`` cannot be reached.
    """
    ray = require("ray", feature=FEATURE)
    started = _init_ray(ray, address)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


def _init_ray(ray: Any, address: str) -> bool:
    """Connect to (or start) Ray unless this process already did; True when it is ours to shut down."""
    if ray.is_initialized():
        return False
    start = time.perf_counter()
    try:
        ray.init(address=address or None, include_dashboard=False, log_to_driver=LOG_TO_DRIVER, logging_level="WARNING")
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ConfigError(f"ray.address = {address!r}: cannot connect to Ray ({exc})") from None
    log.info("ray.init(address=%r) took %.2f s", address or None, time.perf_counter() - start)
    return True


class _Driver:
    """Keeps the actors busy, writes the records they return, replaces the ones that die."""

    def __init__(
        self,
        ray: Any,
        request: RunRequest,
        opened: OpenedRun,
    ) -> None:
        self.ray = ray
        self.config, self.run_dir, self.finished = opened.config, opened.run_dir, opened.finished
        self.components = request.components
        self.save_frames = opened.keep_frames
        self.videos = opened.videos  # as in a local run: from the frames the actors write, once a record arrives
        self.show_progress = request.progress
        self.label = request.label
        self.run_id = uuid.uuid4().hex[:8]
        self.spawned = 0
        self.workers: list[_Worker] = []
        self.refs: dict[Any, _Worker] = {}  # pending ObjectRef -> the worker computing it
        self.actor_class = ray.remote(EpisodeWorker)
        self.last_loss = ""

    def run(self, todo: list[_Task], lock: RunLock) -> int:
        """Run ``todo`` on the actors and append their records under the folder's ``lock``; the count written."""
        queue = collections.deque(todo)
        breaker = ErrorBreaker(self.config.run.max_consecutive_errors, self.run_dir)
        progress = Progress(
            len(todo),
            done=len(self.finished),
            successes=sum(r.metrics.get("success", 0.0) > 0 for r in self.finished),
            enabled=self.show_progress,
            label=self.label,
        )
        ran = 0
        videos = VideoWriter(self.run_dir) if self.videos else None
        try:
            for _ in range(self._actor_count(len(todo))):
                self._spawn()
            with RecordWriter(self.run_dir, lock=lock) as writer:
                while queue or any(w.task is not None for w in self.workers):
                    for worker in self.workers:
                        if worker.ready and worker.task is None and queue:
                            self._submit(worker, queue.popleft())
                    if not self.refs:
                        raise PlugnavError(
                            f"no Ray worker is left to run the {len(queue)} remaining episode(s)"
                            + (f" (last loss: {self.last_loss})" if self.last_loss else "")
                            + f"; resume later with: plugnav eval --resume --out {self.run_dir}"
                        )
                    ready, _ = self.ray.wait(list(self.refs), num_returns=1, timeout=WAIT_POLL_S)
                    self._give_up_unstarted()
                    if not ready or ready[0] not in self.refs:
                        continue
                    for record in self._collect(ready[0], queue):
                        writer.append(record)
                        if videos is not None:
                            videos.put(record, FRAMES_ON_DISK)  # an actor closes its frame writer first
                        ran += 1
                        progress.step(record.steps)
                        breaker.check(record)
                        progress.episode(record.metrics.get("success", 0.0) > 0)
        finally:
            progress.close()
            for worker in self.workers:
                self._kill(worker)
            if videos is not None:
                videos.close()
        return ran

    def _actor_count(self, episodes: int) -> int:
        ray = self.config.ray
        if ray.workers > 0:
            return min(ray.workers, episodes)
        available = self.ray.available_resources()
        fit = []
        if ray.actor_cpus > 0:
            fit.append(math.floor(available.get("CPU", 0.0) / ray.actor_cpus + 1e-9))
        if ray.actor_gpus > 0:
            fit.append(math.floor(available.get("GPU", 0.0) / ray.actor_gpus + 1e-9))
        count = max(1, min(fit)) if fit else 1
        log.info("ray: %d actor(s) fit the available resources %s", count, available)
        return min(count, episodes)

    def _spawn(self) -> _Worker:
        number = self.spawned
        self.spawned += 1
        name = f"{ACTOR_NAME_PREFIX}-{self.run_id}-{number}"
        handle = self.actor_class.options(
            name=name,
            num_cpus=self.config.ray.actor_cpus,
            num_gpus=self.config.ray.actor_gpus,
            max_restarts=0,  # a dead actor is replaced by the driver, with a fresh setup
        ).remote(_actor_config(self.config, number), str(self.run_dir), self.components, self.save_frames)
        worker = _Worker(name=name, handle=handle, started=time.monotonic())
        self.workers.append(worker)
        self.refs[handle.setup.remote()] = worker
        return worker

    def _submit(self, worker: _Worker, task: _Task) -> None:
        worker.task = task
        self.refs[worker.handle.run.remote(task.index, task.episode)] = worker

    def _collect(self, ref: Any, queue: collections.deque[_Task]) -> list[EpisodeRecord]:
        """Handle one finished call: a setup, a record, or the loss of its actor."""
        worker = self.refs.pop(ref)
        exceptions = self.ray.exceptions
        try:
            value = self.ray.get(ref)
        except exceptions.RayTaskError as exc:  # the actor lives, but our code raised in it
            cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else exc
            stage = "setting up" if not worker.ready else f"running episode {worker.task.episode.episode_id}"  # type: ignore[union-attr]
            if isinstance(cause, PlugnavError):
                raise type(cause)(f"Ray worker {worker.name} failed {stage}: {cause}") from None
            raise PlugnavError(f"Ray worker {worker.name} failed {stage}: {type(cause).__name__}: {cause}") from exc
        except exceptions.RayError as exc:  # the actor (or its node) is gone
            return self._lost(worker, exc, queue)
        if not worker.ready:
            worker.ready = True
            log.info(
                "ray: %s ready on %s (pid %s) after %.2f s", worker.name, value["host"], value["pid"], value["setup_s"]
            )
            return []
        worker.task = None
        if value["frames_error"]:
            log.warning("ray: %s: %s", worker.name, value["frames_error"])
        return [EpisodeRecord.from_dict(value["record"])]

    def _lost(self, worker: _Worker, exc: BaseException, queue: collections.deque[_Task]) -> list[EpisodeRecord]:
        reason = f"{type(exc).__name__}: {_brief(exc)}"
        self.last_loss = f"{worker.name}: {reason}"
        log.warning("ray: lost %s (%s)", worker.name, reason)
        self._drop(worker)
        if not worker.ready:
            return []  # died while starting: not replaced (it would likely die again)
        self._spawn()
        task = worker.task
        if task is None:
            return []
        task.lost += 1
        if task.lost <= self.config.ray.episode_retries:
            queue.appendleft(task)
            return []
        return [_lost_record(task, f"ray worker: {task.lost} actor(s) died running this episode; last: {reason}")]

    def _give_up_unstarted(self) -> None:
        now = time.monotonic()
        for worker in list(self.workers):
            if not worker.ready and now - worker.started > ACTOR_START_TIMEOUT_S:
                self.last_loss = f"{worker.name}: not started after {ACTOR_START_TIMEOUT_S:g} s"
                log.warning("ray: giving up %s: not started after %g s", worker.name, ACTOR_START_TIMEOUT_S)
                self._drop(worker)

    def _drop(self, worker: _Worker) -> None:
        self._kill(worker)
        self.workers.remove(worker)
        for ref in [r for r, w in self.refs.items() if w is worker]:
            del self.refs[ref]

    def _kill(self, worker: _Worker) -> None:
        with contextlib.suppress(Exception):  # already dead, or Ray is shutting down
            self.ray.kill(worker.handle, no_restart=True)


def _actor_config(config: Config, number: int) -> Config:
    """Actor ``number``'s configuration: its round-robin over several servers starts at server ``number``."""
    urls = [u.strip() for u in config.openai.base_url.split(",") if u.strip()]
    if config.vlm.backend != "openai" or len(urls) < 2:
        return config
    shift = number % len(urls)
    rotated = ",".join(urls[shift:] + urls[:shift])
    return dataclasses.replace(config, openai=dataclasses.replace(config.openai, base_url=rotated))


def _lost_record(task: _Task, message: str) -> EpisodeRecord:
    """An ``error`` record for an episode no actor survived: the agent never left the start."""
    episode = task.episode
    record = EpisodeRecord(
        episode_id=episode.episode_id,
        scene_id=episode.scene_id,
        instruction=episode.instruction_text,
        goal_position=episode.goal_position,
        end_reason=END_ERROR,
        stop_called=False,
        steps=0,
        positions=(episode.start_position,),
        headings=(quaternion_to_yaw(episode.start_rotation),),
        success_distance=episode.success_distance,
        shortest_distance=episode.geodesic_distance,
        reference_path=episode.reference_path,
        gt_locations=episode.gt_locations,
        error=message,
        index=task.index,
        has_goal=episode.has_goal,
        instruction_id=episode.instruction_id,
        language=episode.language,
        started_at=time.time(),
    )
    return dataclasses.replace(record, metrics=compute_metrics(record))


def _brief(exc: BaseException) -> str:
    """Ray's error text in one line: its first line (what died) and its last (the cause, e.g. an import error)."""
    lines = [line.strip() for line in _ANSI.sub("", str(exc)).splitlines() if line.strip()]
    if not lines:
        return "(no message)"
    return lines[0] if len(lines) == 1 else f"{lines[0]} … {lines[-1]}"
