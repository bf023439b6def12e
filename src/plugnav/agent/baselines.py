"""Baseline agents: zero movement, random, always-forward, and the shortest-path oracle.

They need no model. ``zero`` is the "Zero movement" row of Duan and Tang (arXiv:2506.10172); ``oracle`` is an upper
bound and a check of the simulator and the metrics (it must reach SR >= 95 % on the embedded
houses).
"""

from __future__ import annotations

import abc
import math
import random

from plugnav.config import Config
from plugnav.core import (
    MOVING_ACTIONS,
    Action,
    AgentContext,
    AgentSpec,
    Decision,
    Episode,
    Observation,
    Point,
    Simulator,
    StepProgram,
    decided,
)
from plugnav.errors import ConfigError
from plugnav.geometry import flat_distance, wrap_angle

WALK_TOLERANCE = 0.75
"""While walking, the oracle turns once its bearing error exceeds this many turn angles."""

STALL_PROGRESS = 0.2
"""A forward step that brings the oracle less than this fraction of a step closer to the goal (geodesic) stalled."""


class _Baseline(abc.ABC):
    """A model-free agent: each step is one decision made at once (a step program that yields nothing)."""

    requires: frozenset[str] = frozenset()

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> _Baseline:
        del config, context
        return cls()

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        del episode, spec, max_steps  # nothing to remember

    def plan_step(self, observation: Observation) -> StepProgram:
        return decided(self.act(observation))

    @abc.abstractmethod
    def act(self, observation: Observation) -> Decision:
        """This step's decision."""


class ZeroAgent(_Baseline):
    """Stops at once."""

    def act(self, observation: Observation) -> Decision:
        return Decision(Action.STOP)


class ForwardAgent(_Baseline):
    """Always walks forward (the runner ends the episode at the step limit)."""

    def act(self, observation: Observation) -> Decision:
        return Decision(Action.MOVE_FORWARD)


class RandomAgent(_Baseline):
    """Stops with probability ``stop_prob`` at each step, else moves uniformly at random.

    The generator is reseeded from ``(seed, episode_id)`` at every reset, so an episode's actions
    do not depend on which episodes ran before it, nor on batching or resuming.
    """

    def __init__(self, seed: int = 0, stop_prob: float = 0.02) -> None:
        if not 0.0 <= stop_prob <= 1.0:
            raise ValueError(f"stop_prob must be within [0, 1]; got {stop_prob}")
        self.seed = seed
        self.stop_prob = stop_prob
        self._rng = random.Random(seed)

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> RandomAgent:
        return cls(seed=config.agent.random_seed, stop_prob=config.agent.random_stop_prob)

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        # A str seed is hashed with SHA-512 by `random`, so this is stable across processes and runs.
        self._rng = random.Random(f"{self.seed}:{episode.episode_id}")

    def act(self, observation: Observation) -> Decision:
        if self._rng.random() < self.stop_prob:
            return Decision(Action.STOP)
        return Decision(self._rng.choice(MOVING_ACTIONS))


class OracleAgent(_Baseline):
    """Follows the simulator's shortest path with the four actions; stops within ``stop_m`` of the goal.

    Re-plans from the current position at every step (so drift and slides are corrected) and aims at
    the first waypoint farther than half a forward step. Turning on the spot goes on while the
    bearing error exceeds half a turn; once walking, it turns again only when the error exceeds
    ``WALK_TOLERANCE`` turns. That band keeps it from zig-zagging when the bearing lies between two
    reachable headings. It never undoes its previous turn unless the error exceeds a whole turn.

    Progress is judged by the geodesic distance, not by collisions (a slide along a wall that gets
    closer is fine): a forward step that gains less than ``STALL_PROGRESS`` of a step marks its
    heading as failed at that spot. Until the agent has moved a forward step away from where it
    first stalled, it walks the heading nearest the bearing that has not failed there, so it never
    repeats a step that gained nothing (the shortest path hugs corners at exactly the agent's radius,
    and a quantised heading can clip them).

    Args:
        simulator: the episode's simulator; only ``geodesic_distance`` and ``shortest_path`` are used.
        stop_m: stop once the geodesic distance to the goal is at most this (metres).
    """

    def __init__(self, simulator: Simulator, stop_m: float = 0.5) -> None:
        self.simulator = simulator
        self.stop_m = stop_m
        self._goal: Point = (0.0, 0.0, 0.0)
        self._spec = AgentSpec()
        self._last_action: Action | None = None
        self._last_distance = math.inf  # geodesic distance to the goal at the previous observation
        self._last_heading = 0.0  # heading at the previous observation (rad)
        self._stall_at: Point | None = None  # where the first stalled forward step of the current stall began
        self._failed: list[float] = []  # headings (rad) whose forward step stalled near ``_stall_at``

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> OracleAgent:
        if context.simulator is None:
            raise ConfigError("agent.kind = oracle needs the simulator (it follows the simulator's shortest path)")
        return cls(context.simulator, stop_m=config.agent.oracle_stop_m)

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._goal = episode.goal_position
        self._spec = spec
        self._last_action = None
        self._last_distance = math.inf
        self._last_heading = 0.0
        self._stall_at = None
        self._failed = []

    def act(self, observation: Observation) -> Decision:
        decision = self._decide(observation)
        self._last_action = decision.action
        self._last_heading = observation.heading_rad
        return decision

    def overridden(self, action: Action) -> None:
        """The step just decided was carried out as ``action`` instead (a DAgger rollout): judge progress by it."""
        self._last_action = action

    def _decide(self, observation: Observation) -> Decision:
        position = observation.position
        distance = self.simulator.geodesic_distance(position, self._goal)
        if not math.isfinite(distance):
            return Decision(Action.STOP, reflection="the goal is unreachable from here")
        if distance <= self.stop_m:
            return Decision(Action.STOP, reflection=f"{distance:.2f} m from the goal")
        self._note_progress(position, distance)
        target = self._target(self.simulator.shortest_path(position, self._goal), position)
        if target is None:
            return Decision(Action.STOP, reflection="no path to the goal")
        bearing = math.atan2(-(target[0] - position[0]), -(target[2] - position[2]))  # yaw that faces the target
        if self._failed:
            return self._avoid_failed(bearing, observation.heading_rad, distance)
        error = wrap_angle(bearing - observation.heading_rad)
        turn = math.radians(self._spec.turn_deg)
        wanted = Action.TURN_LEFT if error >= 0 else Action.TURN_RIGHT  # a left turn adds to the yaw
        tolerance = turn * (WALK_TOLERANCE if self._last_action == Action.MOVE_FORWARD else 0.5)
        if abs(error) > tolerance and not (_undoes(wanted, self._last_action) and abs(error) <= turn):
            return Decision(wanted, reflection=f"bearing error {math.degrees(error):.1f} deg")
        return Decision(Action.MOVE_FORWARD, reflection=f"{distance:.2f} m to go")

    def _note_progress(self, position: Point, distance: float) -> None:
        """Record a stalled forward step; forget the failed headings once a step away from the stall."""
        stalled = self._last_distance - distance < STALL_PROGRESS * self._spec.forward_step_m
        if self._last_action == Action.MOVE_FORWARD and stalled:
            if self._stall_at is None:
                self._stall_at = position
            self._failed.append(self._last_heading)
        elif self._stall_at is not None and flat_distance(position, self._stall_at) > self._spec.forward_step_m:
            self._stall_at = None
            self._failed = []
        self._last_distance = distance

    def _avoid_failed(self, bearing: float, heading: float, distance: float) -> Decision:
        """Walk, or turn toward, the reachable heading nearest ``bearing`` that has not stalled here."""
        turn = math.radians(self._spec.turn_deg)
        reach = math.ceil(math.pi / turn)  # turns that reach every heading one way or the other
        candidates = sorted(range(-reach, reach + 1), key=lambda k: (abs(wrap_angle(heading + k * turn - bearing)), -k))
        for k in candidates:
            if all(abs(wrap_angle(heading + k * turn - failed)) > turn / 2 for failed in self._failed):
                break
        else:
            self._stall_at, self._failed = None, []  # every heading stalled: start afresh
            k = candidates[0]
        if k == 0:
            return Decision(Action.MOVE_FORWARD, reflection=f"{distance:.2f} m to go; avoiding stalled headings")
        action = Action.TURN_LEFT if k > 0 else Action.TURN_RIGHT
        return Decision(action, reflection=f"stalled; turning to a heading {math.degrees(k * turn):.0f} deg away")

    def _target(self, path: list[Point], position: Point) -> Point | None:
        """The first waypoint farther than half a forward step."""
        if not path:
            return None
        near = self._spec.forward_step_m / 2
        for waypoint in path:
            if flat_distance(waypoint, position) > near:
                return waypoint
        return path[-1]


def _undoes(action: Action, previous: Action | None) -> bool:
    return {action, previous} == {Action.TURN_LEFT, Action.TURN_RIGHT}
