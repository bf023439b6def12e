"""Timing the episode loop: per-step overhead around an instant model, and lockstep steps/s with a real one.

Both run the real runner (:func:`plugnav.eval.runner.run_lockstep`), real ``VLMAgent`` s, real house
simulators, the step driver, a ``RecordWriter`` and a ``FrameWriter`` into a scratch run folder,
so what is measured is what ``plugnav eval`` does per step.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

from plugnav.config import AgentConfig, Config, RunConfig
from plugnav.core import (
    Action,
    AgentSpec,
    Completion,
    Decision,
    Episode,
    GenerationSettings,
    Message,
    Observation,
    Point,
    PrefersVisualInput,
    Simulator,
    StepProgram,
    VisionLanguageModel,
)
from plugnav.errors import PlugnavError
from plugnav.eval.driver import Outcome
from plugnav.eval.run_folder import RecordWriter
from plugnav.eval.runner import Decide, Slot, model_driver, run_lockstep
from plugnav.eval.writers import FrameWriter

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


def warm_up_houses(episodes: Sequence[Episode], spec: AgentSpec) -> None:
    """Load every house of ``episodes`` once in this process, so that one-off costs (mesh files read, textures
    decoded and uploaded) are paid before timing starts rather than by whichever batch size is timed first."""
    from plugnav.eval.components import make_simulator

    simulator = make_simulator(Config(spec=spec))
    try:
        for episode in {e.scene_id: e for e in episodes}.values():
            simulator.reset(episode)
    finally:
        simulator.close()


class TimedModel:
    """Wraps a ``VisionLanguageModel`` and adds up the wall time of its ``generate`` calls."""

    def __init__(self, inner: VisionLanguageModel) -> None:
        self.inner = inner
        self.prefers_visual_input = inner.prefers_visual_input if isinstance(inner, PrefersVisualInput) else "video"
        self.seconds = 0.0

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        start = time.perf_counter()
        try:
            return self.inner.generate(batch, settings)
        finally:
            self.seconds += time.perf_counter() - start


class KeepGoing:
    """A driver whose ``stop`` decisions are carried out as ``turn_left``, so episodes last their step budget.

    The tiny random checkpoint (seed 0, the benchmark's) decodes greedily to the same reply for every
    prompt, and that reply says ``stop``: timed as it is, every episode would end at its first step and
    the measure would be one of resets into new houses (the ``sim`` section's business), not of steps.
    A real model stops once per episode, after tens of steps. Everything else about the decision
    (prompt, generation, parsing, history) is the agent's own.
    """

    def __init__(self, inner: Decide) -> None:
        self.inner = inner
        self.stops_replaced = 0

    def __call__(self, programs: Sequence[StepProgram]) -> list[Outcome]:
        outcomes = self.inner(programs)
        kept: list[Outcome] = []
        for outcome in outcomes:
            if isinstance(outcome, Decision) and outcome.action == Action.STOP:
                self.stops_replaced += 1
                outcome = replace(outcome, action=Action.TURN_LEFT)
            kept.append(outcome)
        return kept


def make_slots(
    model: VisionLanguageModel, k: int, spec: AgentSpec, agent_cfg: AgentConfig, visual_input: str
) -> list[Slot]:
    """``k`` slots, each a timed house simulator and a seed-strategy agent on the shared ``model``, built as a run
    builds them (:mod:`plugnav.eval.components`)."""
    from plugnav.eval.components import make_agent, make_simulator

    config = Config(spec=spec, agent=replace(agent_cfg, kind="vlm", strategy="seed", visual_input=visual_input))
    slots = []
    for _ in range(k):
        simulator = TimedSimulator(make_simulator(config))
        slots.append(Slot(simulator, make_agent(config, simulator, model)))
    return slots


@dataclass
class _StepClock:
    """Per lockstep step: wall time, simulator time and decisions made; ends the run after ``budget`` steps."""

    simulators: Sequence[TimedSimulator]
    budget: int  # lockstep steps to time
    model: TimedModel | None = None  # whose generate time to record per step, if any
    last: float = 0.0
    sim_seconds: float = 0.0
    model_seconds: float = 0.0
    walls_s: list[float] = field(default_factory=list)  # wall time of each lockstep step
    sims_s: list[float] = field(default_factory=list)  # simulator reset + step time inside it
    models_s: list[float] = field(default_factory=list)  # the model's generate time inside it
    active: list[int] = field(default_factory=list)  # decisions made in it (running slots)

    def start(self) -> None:
        self.last = time.perf_counter()
        self.sim_seconds = sum(s.seconds for s in self.simulators)
        self.model_seconds = self.model.seconds if self.model is not None else 0.0

    def __call__(self, active: int) -> None:
        now = time.perf_counter()
        sim_seconds = sum(s.seconds for s in self.simulators)
        model_seconds = self.model.seconds if self.model is not None else 0.0
        self.walls_s.append(now - self.last)
        self.sims_s.append(sim_seconds - self.sim_seconds)
        self.models_s.append(model_seconds - self.model_seconds)
        self.active.append(active)
        self.last, self.sim_seconds, self.model_seconds = now, sim_seconds, model_seconds
        if len(self.walls_s) >= self.budget:
            raise _BudgetSpent


class _BudgetSpent(Exception):
    """Raised by the step clock to end a timed run after its step budget (episodes are cut mid-way)."""


def _run_timed(
    slots: Sequence[Slot],
    episodes: Sequence[Episode],
    decide: Decide,
    steps: int,
    max_steps: int,
    model: TimedModel | None = None,
) -> _StepClock:
    """Run the slots in lockstep for ``steps`` lockstep steps, with records and frames written to a scratch folder."""
    simulators = [slot.simulator for slot in slots]
    clock = _StepClock(simulators, budget=steps, model=model)  # type: ignore[arg-type]
    run_cfg = RunConfig(max_steps=max_steps, batch=len(slots))
    with (
        tempfile.TemporaryDirectory(prefix="plugnav-bench-") as scratch,
        RecordWriter(scratch) as writer,
        FrameWriter(scratch) as frames,
    ):
        clock.start()
        records = run_lockstep(
            slots, list(enumerate(episodes)), run_cfg, decide=decide, frame_sink=frames, on_step=clock
        )
        errors: list[str] = []
        try:
            for record in records:
                writer.append(record)
                if record.error:
                    errors.append(f"episode {record.episode_id}: {record.error}")
        except _BudgetSpent:
            pass
    if errors:  # a model or server failure must show, not shorten the measurement
        raise PlugnavError(f"bench: {len(errors)} episode(s) ended in an error; the first: {errors[0]}")
    if len(clock.walls_s) < steps:
        raise PlugnavError(f"bench: the episodes ran out after {len(clock.walls_s)} of {steps} lockstep steps")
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
        decide = model_driver(model)
        _run_timed(slots, episodes[:1], decide, steps=min(5, episode_steps), max_steps=episode_steps)  # warm up
        clock = _run_timed(slots, episodes, decide, steps=steps, max_steps=episode_steps)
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

    Slots take the first ``k`` of ``episodes`` (each in its own house, as in an evaluation of the embedded
    splits) and step them for ``steps`` timed lockstep steps through :class:`KeepGoing`, so no episode ends
    while timed; call :func:`warm_up_houses` first.
    """
    timed_model = TimedModel(model)
    slots = make_slots(timed_model, k, spec, agent_cfg, visual_input)
    decider = KeepGoing(model_driver(timed_model))
    try:
        # Timing starts after the first lockstep step: the initial resets and the first call's warm-up are out.
        clock = _run_timed(
            slots, episodes, decider, steps=steps + 1, max_steps=RunConfig().max_steps, model=timed_model
        )
    finally:
        for slot in slots:
            slot.simulator.close()
    decisions = sum(clock.active[1:])
    return {
        "steps_per_s": decisions / sum(clock.walls_s[1:]),
        "model_ms_per_step": 1000.0 * sum(clock.models_s[1:]) / decisions,  # generate time per decision
        "lockstep_steps": float(steps),
        "k": float(k),
        "stops_replaced": float(decider.stops_replaced),
    }
