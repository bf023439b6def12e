"""A simulator in its own spawned process, so that CPU-bound renderers of a lockstep batch step in parallel.

``ProcessSimulator`` is a ``core.Simulator`` proxy: every call is sent over a pipe to a child
process that owns the real simulator (built there by ``make_simulator``). The child is started with
the ``spawn`` method: a child forked after the parent imported pyglet's GL hangs (FACTS: MiniWorld).
A call blocks in ``recv`` without holding the GIL, so a thread per proxy steps K simulators at once.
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
from plugnav.errors import PlugnavError

START_METHOD = "spawn"  # never fork: GL state inherited from the parent hangs the child
CLOSE_TIMEOUT_S = 10.0  # how long close() waits for the child before terminating it


class SimulatorProcessError(PlugnavError):
    """The simulator in the child process raised; the message carries its type, text and traceback."""


class ProcessSimulator:
    """The simulator ``make_simulator(sim_cfg, spec)`` would build, running in a spawned child process."""

    def __init__(self, sim_cfg: SimConfig, spec: AgentSpec) -> None:
        self.spec = spec
        context = multiprocessing.get_context(START_METHOD)
        self._conn, child_conn = context.Pipe()
        self._lock = threading.Lock()
        self._process = context.Process(
            target=_serve,
            args=(child_conn, replace(sim_cfg, processes=False), spec),
            name="plugnav-simulator",
            daemon=True,
        )
        self._process.start()
        child_conn.close()
        self._call("ping")  # surfaces a failed start (missing EGL, bad config) here, not at the first step

    def reset(self, episode: Episode) -> Observation:
        return self._call("reset", episode)

    def step(self, action: Action) -> Observation:
        return self._call("step", action)

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return self._call("geodesic_distance", a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return self._call("shortest_path", a, b)

    def close(self) -> None:
        if not self._process.is_alive():
            return
        with contextlib.suppress(PlugnavError, OSError, EOFError):
            self._call("close")
        self._process.join(CLOSE_TIMEOUT_S)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(CLOSE_TIMEOUT_S)
        self._conn.close()

    def _call(self, method: str, *args: Any) -> Any:
        with self._lock:
            try:
                self._conn.send((method, args))
                status, payload = self._conn.recv()
            except (EOFError, OSError, BrokenPipeError) as exc:
                code = self._process.exitcode
                raise SimulatorProcessError(
                    f"the simulator process (pid {self._process.pid}) is gone during {method}"
                    f" (exit code {code}): {type(exc).__name__}"
                ) from None
        if status == "error":
            raise SimulatorProcessError(f"simulator process, {method}: {payload}")
        return payload


def _serve(conn: Connection, sim_cfg: SimConfig, spec: AgentSpec) -> None:
    from plugnav.sim.factory import make_simulator

    try:
        simulator = make_simulator(sim_cfg, spec)
    except BaseException as exc:
        _serve_failure(conn, exc)
        return
    while True:
        try:
            method, args = conn.recv()
        except (EOFError, OSError):
            break
        try:
            result = None if method == "ping" else getattr(simulator, method)(*args)
        except BaseException as exc:
            conn.send(("error", _describe(exc)))
            continue
        conn.send(("ok", result))
        if method == "close":
            break
    conn.close()


def _serve_failure(conn: Connection, exc: BaseException) -> None:
    """Answer every request with the start-up error, so the parent reports it instead of hanging."""
    message = f"could not build the simulator: {_describe(exc)}"
    while True:
        try:
            method, _ = conn.recv()
        except (EOFError, OSError):
            break
        conn.send(("ok", None) if method == "close" else ("error", message))
        if method == "close":
            break
    conn.close()


def _describe(exc: BaseException) -> str:
    tail = "".join(traceback.format_exception(exc)[-3:]).strip()
    return f"{type(exc).__name__}: {exc}\n{tail}"
