"""Simulators in spawned worker processes, so that CPU-bound renderers of a lockstep batch step in parallel.

A :class:`SimulatorPool` starts ``workers`` child processes; each :meth:`SimulatorPool.simulator` call
builds one more simulator (with ``make_simulator``) in the next worker, round-robin, and returns a
:class:`ProcessSimulator`: a ``core.Simulator`` proxy whose calls go over that worker's pipe. Calls to
one worker take turns; calls to different workers run at once (a call blocks in ``recv`` without
holding the GIL, so the runner steps K proxies from K threads). Children are started with ``spawn``:
a child forked after the parent imported pyglet's GL hangs (FACTS: MiniWorld).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import threading
import traceback
from dataclasses import replace
from multiprocessing.connection import Connection
from typing import Any

from plugnav.config import SimConfig
from plugnav.core import Action, AgentSpec, Episode, Observation, Point
from plugnav.errors import ConfigError, PlugnavError

START_METHOD = "spawn"  # never fork: GL state inherited from the parent hangs the child
ONE_PER_PROCESS = ("habitat", "habitat-lab")  # backends whose simulators must not share a process (GL contexts)
CLOSE_TIMEOUT_S = 10.0  # how long closing waits for a worker before terminating it


def worker_count(sim_cfg: SimConfig, batch: int) -> int:
    """How many worker processes host a run's ``batch`` lockstep simulators (0: they live in this process).

    The house backend takes ``sim.workers`` as it is. habitat-sim supports one ``Simulator`` per process
    (a second one borrows the first one's GL context, and closing the first destroys it), so a Habitat
    batch of K > 1 needs K processes: ``sim.workers = 0`` means K, and 0 < ``sim.workers`` < K is refused.
    habitat-lab's envs stay in this process (their own scores, ``backend_metrics``, do not cross a pipe),
    so ``habitat-lab`` runs one episode at a time.

    Raises:
        ConfigError: the numbers cannot keep one Habitat simulator per process (the key is named).
    """
    if sim_cfg.backend == "habitat-lab" and batch > 1:
        raise ConfigError(
            f"run.batch = {batch}: --sim habitat-lab runs one episode at a time (habitat-sim allows one simulator per "
            "process, and habitat-lab's own scores are read in this process); set run.batch = 1, or use --sim habitat "
            "for lockstep batches"
        )
    if sim_cfg.backend not in ONE_PER_PROCESS or batch <= 1:
        return sim_cfg.workers
    if sim_cfg.workers == 0:
        return batch
    if sim_cfg.workers < batch:
        raise ConfigError(
            f"sim.workers = {sim_cfg.workers} with run.batch = {batch}: habitat-sim allows one simulator per process, "
            f"so a batch of {batch} needs {batch} worker processes; set sim.workers = 0 (one per simulator) or {batch}"
        )
    return sim_cfg.workers


class SimulatorProcessError(PlugnavError):
    """A simulator in a worker process raised; the message carries its type, text and traceback."""


class _Worker:
    """One spawned process hosting simulators by index."""

    def __init__(self, sim_cfg: SimConfig, spec: AgentSpec) -> None:
        context = multiprocessing.get_context(START_METHOD)
        self._conn, child_conn = context.Pipe()
        self._lock = threading.Lock()
        self._process = context.Process(
            target=_serve, args=(child_conn, replace(sim_cfg, workers=0), spec), name="plugnav-simulator", daemon=True
        )
        self._process.start()
        child_conn.close()

    def call(self, index: int, method: str, *args: Any) -> Any:
        with self._lock:
            try:
                self._conn.send((index, method, args))
                status, payload = self._conn.recv()
            except (EOFError, OSError) as exc:
                raise SimulatorProcessError(
                    f"the simulator process (pid {self._process.pid}) is gone during {method}"
                    f" (exit code {self._process.exitcode}): {type(exc).__name__}"
                ) from None
        if status == "error":
            raise SimulatorProcessError(f"simulator process, {method}: {payload}")
        return payload

    def close(self) -> None:
        if self._process.is_alive():
            with contextlib.suppress(PlugnavError):
                self.call(-1, "shutdown")
            self._process.join(CLOSE_TIMEOUT_S)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(CLOSE_TIMEOUT_S)
        self._conn.close()


class SimulatorPool:
    """``workers`` spawned processes that host the simulators of one run, assigned round-robin."""

    def __init__(self, sim_cfg: SimConfig, spec: AgentSpec, workers: int) -> None:
        if workers < 1:
            raise ConfigError(f"sim.workers: a pool needs at least 1 worker process; got {workers}")
        if sim_cfg.backend == "habitat-lab":
            # habitat-lab's own scores (backend_metrics) would not cross the process boundary.
            raise ConfigError("sim.workers: not available with sim.backend=habitat-lab; set it to 0")
        self.spec = spec
        self._workers = [_Worker(sim_cfg, spec) for _ in range(workers)]
        self._count = 0

    def simulator(self) -> ProcessSimulator:
        """One more simulator, built in the next worker; a failed build raises here, not at the first step."""
        worker = self._workers[self._count % len(self._workers)]
        index = self._count
        self._count += 1
        worker.call(index, "create")
        return ProcessSimulator(worker, index, self.spec)

    def close(self) -> None:
        for worker in self._workers:
            worker.close()

    def __enter__(self) -> SimulatorPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ProcessSimulator:
    """A simulator living in a worker process of a :class:`SimulatorPool`."""

    def __init__(self, worker: _Worker, index: int, spec: AgentSpec) -> None:
        self.spec = spec
        self._worker = worker
        self._index = index

    def reset(self, episode: Episode) -> Observation:
        return self._worker.call(self._index, "reset", episode)

    def step(self, action: Action) -> Observation:
        return self._worker.call(self._index, "step", action)

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return self._worker.call(self._index, "geodesic_distance", a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return self._worker.call(self._index, "shortest_path", a, b)

    def close(self) -> None:
        with contextlib.suppress(PlugnavError):
            self._worker.call(self._index, "close")


def _serve(conn: Connection, sim_cfg: SimConfig, spec: AgentSpec) -> None:
    from plugnav.sim.factory import make_simulator

    simulators: dict[int, Any] = {}
    while True:
        try:
            index, method, args = conn.recv()
        except (EOFError, OSError):
            break
        if method == "shutdown":
            conn.send(("ok", None))
            break
        try:
            if method == "create":
                simulators[index] = make_simulator(sim_cfg, spec)
                result = None
            elif method == "close":
                simulator = simulators.pop(index, None)
                result = simulator.close() if simulator is not None else None
            else:
                result = getattr(simulators[index], method)(*args)
        except BaseException as exc:
            prefix = "could not build the simulator: " if method == "create" else ""
            conn.send(("error", prefix + _describe(exc)))
            continue
        conn.send(("ok", result))
    for simulator in simulators.values():
        with contextlib.suppress(Exception):
            simulator.close()
    conn.close()


def _describe(exc: BaseException) -> str:
    tail = "".join(traceback.format_exception(exc)[-3:]).strip()
    return f"{type(exc).__name__}: {exc}\n{tail}"
