"""Running episodes: one episode-running state machine shared by every executor.

:class:`EpisodeRun` is one episode in progress (reset, then one :meth:`EpisodeRun.apply` per decision);
:func:`run_episode` drives one to the end; :func:`run_lockstep` keeps K slots busy, running the K step
programs of a step through :func:`plugnav.eval.driver.drive` (their model calls batched), and refills a
slot with the next episode as soon as its episode ends. A remote executor (Ray) runs
:func:`run_episode` inside its workers, so every executor ends episodes for the same reasons and
writes the same records.

End reasons: ``stopped`` (the agent called stop), ``max_steps`` (the budget ran out, no stop, as in
VLN-CE), ``error`` (the simulator or the model raised; the message is kept and the run goes on), and
``reached_goal`` (``run.stop_on_success``: the runner ended the episode within the success distance,
which uses privileged information).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

from plugnav.config import RunConfig
from plugnav.core import (
    Action,
    Agent,
    Decision,
    DrawsTopDownMap,
    Episode,
    Observation,
    Point,
    ReportsBackendMetrics,
    Simulator,
    StepProgram,
    TopDownMap,
    VisionLanguageModel,
)
from plugnav.eval.driver import TRANSIENT_ERRORS, Outcome, drive
from plugnav.eval.writers import FrameSink
from plugnav.scoring.records import (
    END_ERROR,
    END_MAX_STEPS,
    END_REACHED_GOAL,
    END_STOPPED,
    EpisodeRecord,
    StepDecision,
    compute_metrics,
)

MapSink = Callable[[str, TopDownMap], None]
"""Takes an episode's top-down map (episode id, map) for the run folder."""

MAP_PX = 560  # longer side of the top-down map of an episode, pixels
log = logging.getLogger(__name__)

SIMULATOR_ERRORS: tuple[type[BaseException], ...] = (*TRANSIENT_ERRORS, RuntimeError, ValueError)
"""Simulator failures that end one episode as an error and let the run go on: the above, and what a
backend raises for a scene or a pose it cannot handle (habitat-sim's C++ errors arrive as ``RuntimeError``)."""


@dataclass
class Slot:
    """What one lockstep slot owns and reuses from episode to episode."""

    simulator: Simulator
    agent: Agent


class EpisodeRun:
    """One episode in progress. Construction resets the simulator and the agent.

    After construction either :attr:`done` is true (the reset failed) or :attr:`observation` is what
    the agent must decide on next; feed each decision to :meth:`apply` (or an exception to
    :meth:`fail`) until :attr:`done`, then take :meth:`record`.
    """

    def __init__(
        self,
        slot: Slot,
        episode: Episode,
        run_cfg: RunConfig,
        *,
        index: int = 0,
        frame_sink: FrameSink | None = None,
        map_sink: MapSink | None = None,
    ) -> None:
        self.slot = slot
        self.episode = episode
        self.index = index
        self.max_steps = run_cfg.max_steps
        self.stop_on_success = run_cfg.stop_on_success
        self.frame_sink = frame_sink
        self.observation: Observation | None = None
        self.done = False
        self.end_reason = ""
        self.error: str | None = None
        self.backend_metrics: dict[str, float | str] = {}
        self.positions: list[Point] = []
        self.headings: list[float] = []
        self.distances: list[float | None] = []
        self.decisions: list[StepDecision] = []
        self.shortest_distance: float | None = None
        self.started_at = time.time()
        self._clock = time.perf_counter()
        self._wall_time_s = 0.0
        try:
            observation = slot.simulator.reset(episode)
            slot.agent.reset(episode, slot.simulator.spec, self.max_steps)
        except SIMULATOR_ERRORS as exc:
            self.fail(exc, where="reset")
            return
        if self._observe(observation, step=0):
            self.shortest_distance = self.distances[0]
        if map_sink is not None and isinstance(slot.simulator, DrawsTopDownMap):
            try:
                map_sink(episode.episode_id, slot.simulator.top_down_map(episode, MAP_PX))
            except SIMULATOR_ERRORS as exc:  # a missing picture must not cost the episode
                log.warning("no top-down map for episode %s: %s", episode.episode_id, exc)

    @property
    def steps(self) -> int:
        return len(self.decisions)

    def apply(self, decision: Decision) -> None:
        """Record the agent's decision and carry it out."""
        if self.done:
            raise RuntimeError(f"episode {self.episode.episode_id} has already ended ({self.end_reason})")
        try:
            action = Action(decision.action)
        except ValueError:
            self.fail(ValueError(f"agent returned {decision.action!r}, not an Action"), where="agent")
            return
        collided = False
        if action is not Action.STOP:
            try:
                observation = self.slot.simulator.step(action)
            except SIMULATOR_ERRORS as exc:
                self.decisions.append(_step_decision(decision, action, collided=False))
                self.fail(exc, where="simulator step")
                return
            collided = observation.collided
        self.decisions.append(_step_decision(decision, action, collided=collided))
        if self.frame_sink is not None:
            for name, picture in decision.pictures.items():
                self.frame_sink.put(self.episode.episode_id, f"{self.steps - 1}_{name}", picture)
        if action is Action.STOP:
            self._end(END_STOPPED)
            return
        if not self._observe(observation, step=self.steps):
            return
        distance = self.distances[-1]
        if self.stop_on_success and distance is not None and distance < self.episode.success_distance:
            self._end(END_REACHED_GOAL)
        elif self.steps >= self.max_steps:
            self._end(END_MAX_STEPS)

    def fail(self, exc: BaseException, *, where: str = "agent") -> None:
        """End the episode as ``error`` with the exception's message."""
        self.error = f"{where}: {type(exc).__name__}: {exc}"
        self._end(END_ERROR)

    def record(self) -> EpisodeRecord:
        if not self.done:
            raise RuntimeError(f"episode {self.episode.episode_id} is still running")
        record = EpisodeRecord(
            episode_id=self.episode.episode_id,
            scene_id=self.episode.scene_id,
            instruction=self.episode.instruction_text,
            goal_position=self.episode.goal_position,
            end_reason=self.end_reason,
            stop_called=self.end_reason in (END_STOPPED, END_REACHED_GOAL),
            steps=self.steps,
            positions=tuple(self.positions) or (self.episode.start_position,),
            headings=tuple(self.headings),
            distances=tuple(self.distances),
            decisions=tuple(self.decisions),
            success_distance=self.episode.success_distance,
            shortest_distance=self.shortest_distance
            if self.shortest_distance is not None
            else self.episode.geodesic_distance,
            reference_path=self.episode.reference_path,
            gt_locations=self.episode.gt_locations,
            error=self.error,
            backend_metrics=self.backend_metrics,
            index=self.index,
            has_goal=self.episode.has_goal,
            instruction_id=self.episode.instruction_id,
            language=self.episode.language,
            started_at=self.started_at,
            wall_time_s=self._wall_time_s,
        )
        return _with_metrics(record)

    def _observe(self, observation: Observation, *, step: int) -> bool:
        """Keep the pose, its distance to the goal and the frame; False if measuring failed."""
        self.observation = observation
        self.positions.append(tuple(float(v) for v in observation.position))  # type: ignore[arg-type]
        self.headings.append(float(observation.heading_rad))
        if not self.episode.has_goal:  # a test split: nothing to measure against
            self.distances.append(None)
        else:
            try:
                distance = float(
                    self.slot.simulator.geodesic_distance(observation.position, self.episode.goal_position)
                )
            except SIMULATOR_ERRORS as exc:
                self.distances.append(None)
                self.fail(exc, where="geodesic distance")
                return False
            self.distances.append(distance if math.isfinite(distance) else None)
        if self.frame_sink is not None:
            self.frame_sink.put(self.episode.episode_id, step, observation.rgb)
        return True

    def _end(self, reason: str) -> None:
        self.done = True
        self.end_reason = reason
        self.observation = None
        self._wall_time_s = time.perf_counter() - self._clock
        simulator = self.slot.simulator
        if reason != END_ERROR and isinstance(simulator, ReportsBackendMetrics):
            try:
                stopped = reason in (END_STOPPED, END_REACHED_GOAL)
                self.backend_metrics = dict(simulator.backend_metrics(stopped=stopped))
            except SIMULATOR_ERRORS as exc:  # the backend's own scoring must never cost the episode's record
                self.backend_metrics = {"error": f"{type(exc).__name__}: {exc}"}


def _step_decision(decision: Decision, action: Action, *, collided: bool) -> StepDecision:
    return StepDecision(
        action=action.value,
        reflection=decision.reflection,
        collided=collided,
        calls=tuple(decision.calls),
        extras=dict(decision.extras),
    )


def _with_metrics(record: EpisodeRecord) -> EpisodeRecord:
    return replace(record, metrics=compute_metrics(record))


Decide = Callable[[Sequence[StepProgram]], list[Outcome]]
"""Runs the step programs of one lockstep step to their outcomes: :func:`plugnav.eval.driver.drive` with the
run's model, or a wrapper of it (the benchmark times it)."""


def model_driver(model: VisionLanguageModel | None) -> Decide:
    """The driver of a run whose agents call ``model`` (``None``: no agent calls a model)."""
    return lambda programs: drive(model, programs)


def run_episode(
    simulator: Simulator,
    agent: Agent,
    episode: Episode,
    run_cfg: RunConfig,
    *,
    model: VisionLanguageModel | None = None,
    index: int = 0,
    frame_sink: FrameSink | None = None,
    map_sink: MapSink | None = None,
) -> EpisodeRecord:
    """Run one episode to its end and return its record; never raises for simulator or model errors."""
    run = EpisodeRun(Slot(simulator, agent), episode, run_cfg, index=index, frame_sink=frame_sink, map_sink=map_sink)
    decide = model_driver(model)
    while not run.done:
        _carry_out(run, _decide(decide, [run])[0])
    return run.record()


def _decide(decide: Decide, runs: Sequence[EpisodeRun]) -> list[Outcome]:
    """One outcome per running episode: its agent's decision, or why it could not decide."""
    programs: list[StepProgram] = []
    for run in runs:
        try:
            programs.append(run.slot.agent.plan_step(run.observation))  # type: ignore[arg-type]
        except TRANSIENT_ERRORS as exc:
            programs.append(_failed(exc))
    return decide(programs)


def _failed(exc: BaseException) -> StepProgram:
    raise exc
    yield []  # unreachable; makes this function a generator


def _carry_out(run: EpisodeRun, outcome: Outcome) -> None:
    if isinstance(outcome, Decision):
        run.apply(outcome)
    else:
        run.fail(outcome)


def run_lockstep(
    slots: Sequence[Slot],
    episodes: Iterable[tuple[int, Episode]],
    run_cfg: RunConfig,
    *,
    decide: Decide | None = None,
    frame_sink: FrameSink | None = None,
    map_sink: MapSink | None = None,
    on_step: Callable[[int], None] | None = None,
    parallel: bool = False,
) -> Iterator[EpisodeRecord]:
    """Run ``(index, episode)`` pairs on ``len(slots)`` slots in lockstep, yielding records as episodes end.

    At every step the step programs of the episodes still running go through ``decide`` together (default:
    the driver without a model), so their model calls share batches; a slot whose episode ends takes the
    next episode before the next step. With one slot this is exactly :func:`run_episode` applied to each
    episode in turn. ``parallel`` steps the slots' simulators from one thread each: only for simulators in
    their own processes (``sim.workers``), since an in-process renderer's GL context belongs to one thread.
    """
    with ThreadPoolExecutor(max_workers=len(slots) if parallel else 1, thread_name_prefix="plugnav-step") as pool:
        pool_or_none = pool if parallel else None
        yield from _lockstep(slots, episodes, run_cfg, decide, frame_sink, map_sink, on_step, pool_or_none)


def _lockstep(
    slots: Sequence[Slot],
    episodes: Iterable[tuple[int, Episode]],
    run_cfg: RunConfig,
    decide: Decide | None,
    frame_sink: FrameSink | None,
    map_sink: MapSink | None,
    on_step: Callable[[int], None] | None,
    pool: ThreadPoolExecutor | None,
) -> Iterator[EpisodeRecord]:
    decide = decide if decide is not None else model_driver(None)
    pending = iter(episodes)
    running: list[EpisodeRun | None] = [None] * len(slots)

    def start(slot: Slot) -> tuple[EpisodeRun | None, list[EpisodeRecord]]:
        # Episodes that fail at reset end at once; keep starting until one runs or none are left.
        failed: list[EpisodeRecord] = []
        for index, episode in pending:
            run = EpisodeRun(slot, episode, run_cfg, index=index, frame_sink=frame_sink, map_sink=map_sink)
            if not run.done:
                return run, failed
            failed.append(run.record())
        return None, failed

    for i, slot in enumerate(slots):
        running[i], finished = start(slot)
        yield from finished
    while any(run is not None for run in running):
        active = [run for run in running if run is not None]
        outcomes = _decide(decide, active)
        if pool is None:
            for run, outcome in zip(active, outcomes, strict=True):
                _carry_out(run, outcome)
        else:
            list(pool.map(_carry_out, active, outcomes))
        if on_step is not None:
            on_step(len(active))
        for i, run in enumerate(running):
            if run is not None and run.done:
                yield run.record()
                running[i], finished = start(slots[i])
                yield from finished
