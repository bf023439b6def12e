"""Timing the episode loop: per-step overhead around an instant model, and lockstep steps/s with a real one.

Both run the real runner (:func:`plugnav.eval.runner.run_lockstep`), real ``VLMAgent`` s, real house
simulators, the ``BatchedDecider``, a ``RecordWriter`` and a ``FrameWriter`` into a scratch run folder,
so what is measured is what ``plugnav eval`` does per step.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from plugnav.config import AgentConfig, RunConfig
from plugnav.core import Action, AgentSpec, Episode, Observation, Point, Simulator, VisionLanguageModel
from plugnav.eval.batching import BatchedDecider
from plugnav.eval.frames import FrameWriter
from plugnav.eval.records import RecordWriter
from plugnav.eval.runner import Slot, run_lockstep

BENCH_SPLIT = "val_unseen"  # episodes come from the embedded houses of this split


class TimedSimulator:
    """Wraps a ``Simulator`` and adds up the wall time of its ``reset`` and ``step`` calls (render + motion).

    Geodesic distances and paths are passed through untimed: the runner asks for one per step to
    record the distance to the goal, which is the runner's work, not the simulator's stepping.
    """

    def __init__(self, inner: Simulator) -> None:
        self.inner = inner
        self.spec: AgentSpec = inner.spec
        self.seconds = 0.0

    def reset(self, episode: Episode) -> Observation:
        start = time.perf_counter()
        try:
            return self.inner.reset(episode)
        finally:
            self.seconds += time.perf_counter() - start

    def step(self, action: Action) -> Observation:
        start = time.perf_counter()
        try:
            return self.inner.step(action)
        finally:
            self.seconds += time.perf_counter() - start

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return self.inner.geodesic_distance(a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return self.inner.shortest_path(a, b)

    def close(self) -> None:
        self.inner.close()


def bench_episodes(count: int) -> list[Episode]:
    """The first ``count`` episodes of the embedded split (each in its house, houses cycling)."""
    from plugnav.sim.house.episodes import make_episodes

    return make_episodes(BENCH_SPLIT, count)


def make_slots(
    model: VisionLanguageModel, k: int, spec: AgentSpec, agent_cfg: AgentConfig, visual_input: str
) -> list[Slot]:
    """``k`` slots, each a timed house simulator and a ``VLMAgent`` on the shared ``model``."""
    from plugnav.agent.vlm_agent import VLMAgent
    from plugnav.sim.house.simulator import HouseSimulator

    return [
        Slot(TimedSimulator(HouseSimulator(spec)), VLMAgent(model, agent_cfg, visual_input=visual_input))
        for _ in range(k)
    ]


@dataclass
class _StepClock:
    """Per lockstep step: wall time, simulator time and decisions made; ends the run after ``budget`` steps."""

    simulators: Sequence[TimedSimulator]
    budget: int  # lockstep steps to time
    last: float = 0.0
    sim_seconds: float = 0.0
    walls_s: list[float] = field(default_factory=list)  # wall time of each lockstep step
    sims_s: list[float] = field(default_factory=list)  # simulator reset + step time inside it
    active: list[int] = field(default_factory=list)  # decisions made in it (running slots)

    def start(self) -> None:
        self.last = time.perf_counter()
        self.sim_seconds = sum(s.seconds for s in self.simulators)

    def __call__(self, active: int) -> None:
        now = time.perf_counter()
        sim_seconds = sum(s.seconds for s in self.simulators)
        self.walls_s.append(now - self.last)
        self.sims_s.append(sim_seconds - self.sim_seconds)
        self.active.append(active)
        self.last, self.sim_seconds = now, sim_seconds
        if len(self.walls_s) >= self.budget:
            raise _BudgetSpent


class _BudgetSpent(Exception):
    """Raised by the step clock to end a timed run after its step budget (episodes are cut mid-way)."""


def _run_timed(
    slots: Sequence[Slot],
    episodes: Sequence[Episode],
    model: VisionLanguageModel,
    steps: int,
    max_steps: int,
) -> _StepClock:
    """Run the slots in lockstep for ``steps`` lockstep steps, with records and frames written to a scratch folder."""
    simulators = [slot.simulator for slot in slots]
    clock = _StepClock(simulators, budget=steps)  # type: ignore[arg-type]
    run_cfg = RunConfig(max_steps=max_steps, batch=len(slots))
    with (
        tempfile.TemporaryDirectory(prefix="plugnav-bench-") as scratch,
        RecordWriter(scratch) as writer,
        FrameWriter(scratch) as frames,
    ):
        clock.start()
        records = run_lockstep(
            slots, list(enumerate(episodes)), run_cfg, decider=BatchedDecider(model), frame_sink=frames, on_step=clock
        )
        try:
            for record in records:
                writer.append(record)
        except _BudgetSpent:
            pass
    return clock


def measure_overhead(
    model: VisionLanguageModel,
    *,
    steps: int,
    episode_steps: int,
    spec: AgentSpec,
    agent_cfg: AgentConfig,
    visual_input: str,
) -> dict[str, float]:
    """Per-step time of agent + runner around an instant ``model`` with one slot, in milliseconds.

    Each step's wall time minus the simulator's reset/step time in it: prompt building, whatever the
    model's ``generate`` does (an instant model: nothing, or a backend's frame encoding), parsing,
    the distance to the goal, the record and handing the frame to the frame writer.
    """
    episodes = bench_episodes(max(1, steps // max(1, episode_steps) + 2))
    slots = make_slots(model, 1, spec, agent_cfg, visual_input)
    try:
        _run_timed(slots, episodes[:1], model, steps=min(5, episode_steps), max_steps=episode_steps)  # warm up
        clock = _run_timed(slots, episodes, model, steps=steps, max_steps=episode_steps)
    finally:
        for slot in slots:
            slot.simulator.close()
    overheads_ms = sorted(1000.0 * (wall - sim) for wall, sim in zip(clock.walls_s, clock.sims_s, strict=True))
    return {
        "median": statistics.median(overheads_ms),
        "p95": overheads_ms[min(len(overheads_ms) - 1, round(0.95 * (len(overheads_ms) - 1)))],
        "steps": float(len(overheads_ms)),
    }


def measure_lockstep(
    model: VisionLanguageModel,
    *,
    k: int,
    steps: int,
    spec: AgentSpec,
    agent_cfg: AgentConfig,
    visual_input: str,
    episodes: Sequence[Episode],
) -> dict[str, float]:
    """End-to-end steps/s of ``k`` slots in lockstep (simulators + agents + ``model``), after one warm-up step.

    Episodes that end are replaced at once from ``episodes``; ``steps`` lockstep steps are timed.
    """
    slots = make_slots(model, k, spec, agent_cfg, visual_input)
    try:
        # Timing starts after the first lockstep step: the initial resets and the first call's warm-up are out.
        clock = _run_timed(slots, episodes, model, steps=steps + 1, max_steps=RunConfig().max_steps)
    finally:
        for slot in slots:
            slot.simulator.close()
    timed_s = sum(clock.walls_s[1:])
    return {"steps_per_s": sum(clock.active[1:]) / timed_s, "lockstep_steps": float(steps), "k": float(k)}
