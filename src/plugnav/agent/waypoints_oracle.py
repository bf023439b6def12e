"""The waypoints strategy's oracle chooser (``--agent waypoints-oracle``): among the waypoints the agent is offered, the
one nearest the goal by the simulator's geodesic distance (privileged: an upper bound).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from plugnav.agent.choice import STOP, Choice
from plugnav.agent.controller import Plan, primitives
from plugnav.agent.overlay import draw_proposals
from plugnav.agent.proposals import SIDE_TURN_RAD, TURN, TURN_AROUND_RAD, WALK, Proposal, propose
from plugnav.agent.waypoints import OVERLAY, _chosen_extras, _planned, describe, observation_views, waypoint_position
from plugnav.config import Config, WaypointsConfig
from plugnav.core import Action, AgentContext, AgentSpec, Decision, Episode, Observation, Point, Simulator, StepProgram
from plugnav.errors import ConfigError
from plugnav.geometry import flat_distance, wrap_angle

PROGRESS_M = 0.1  # the oracle takes a waypoint only if it is at least this much closer to the goal (geodesic)


@dataclass(frozen=True)
class OracleChoice:
    """The waypoints oracle's answer at one decision."""

    proposal: Proposal | None  # the chosen walk or turn; None = stop
    reason: str  # why, in the oracle's words
    distance_m: float  # geodesic distance to the goal where it was asked

    @property
    def choice(self) -> Choice:
        return STOP if self.proposal is None else self.proposal.number

    def reached(self, goal_stop_m: float) -> bool:
        """A stop at the goal, not one for want of a way on."""
        return self.proposal is None and self.distance_m <= goal_stop_m


class WaypointsOracleAgent:
    """The waypoints proposals with a privileged chooser (upper bound): the waypoint nearest the goal (geodesic).

    Stops within ``waypoints.goal_stop_m`` of the goal, or when no proposal gets at least ``PROGRESS_M`` closer
    and turning (around, a quarter turn left, around again, where offered) did not help either. A waypoint whose walk
    ended without progress (a collision) is not chosen again from the same spot.
    """

    requires = frozenset({"depth"})

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> WaypointsOracleAgent:
        if context.simulator is None:
            raise ConfigError("agent.kind = waypoints-oracle needs the simulator (it reads geodesic distances)")
        return cls(context.simulator, config.waypoints)

    def __init__(self, simulator: Simulator, waypoints: WaypointsConfig) -> None:
        self.simulator = simulator
        self.waypoints = waypoints
        self._spec = AgentSpec()
        self._goal: Point = (0.0, 0.0, 0.0)
        self._plan = Plan()
        self._turn_spot: Point | None = None  # where the oracle turned because no waypoint got closer
        self._turns_here = 0  # turns made at that spot
        self._tried: list[tuple[Point, float]] = []  # (spot, world yaw) of walks chosen from near that spot

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._spec = spec
        self._goal = episode.goal_position
        self._plan.clear()
        self._turn_spot, self._turns_here = None, 0
        self._tried = []

    def plan_step(self, observation: Observation) -> StepProgram:
        if self._plan.pending(observation.collided):
            return _planned(self._plan.next(), self._plan)
        return self._decide(observation)
        yield []  # unreachable; makes this method a generator

    def _decide(self, observation: Observation) -> Decision:
        proposals = propose(observation_views(observation), self._spec, self.waypoints)
        pictures = {OVERLAY: draw_proposals(observation.rgb, proposals, self._spec)}
        chosen = self.choose(observation, proposals)
        if chosen.proposal is None:
            return Decision(Action.STOP, chosen.reason, extras=_chosen_extras(STOP, proposals, 0), pictures=pictures)
        self.carried_out(observation, chosen.proposal)
        plan = primitives(chosen.proposal, self._spec)
        action = self._plan.start(plan)
        extras = _chosen_extras(chosen.proposal.number, proposals, len(plan))
        return Decision(action, chosen.reason, extras=extras, pictures=pictures)

    def choose(self, observation: Observation, proposals: Sequence[Proposal]) -> OracleChoice:
        """The oracle's answer among ``proposals`` at ``observation``; tell it what was taken (``carried_out``)."""
        position = observation.position
        distance = self.simulator.geodesic_distance(position, self._goal)
        if not math.isfinite(distance) or distance <= self.waypoints.goal_stop_m:
            why = "the goal is unreachable" if not math.isfinite(distance) else f"{distance:.2f} m from the goal"
            return OracleChoice(None, why, distance)
        best: tuple[float, Proposal] | None = None
        for proposal in proposals:
            if proposal.kind != WALK or self._was_tried(position, observation.heading_rad + proposal.angle_rad):
                continue
            target = self.simulator.geodesic_distance(
                waypoint_position(position, observation.heading_rad, proposal), self._goal
            )
            if math.isfinite(target) and target <= distance - PROGRESS_M and (best is None or target < best[0]):
                best = (target, proposal)
        if best is not None:
            why = f"waypoint {best[1].number} is {best[0]:.2f} m from the goal ({distance:.2f} m here)"
            return OracleChoice(best[1], why, distance)
        if self._turn_spot is None or flat_distance(self._turn_spot, position) >= self._spec.forward_step_m:
            self._turn_spot, self._turns_here = position, 0
        # Around, a quarter left, around again: all four sides seen before giving up.
        sequence = (TURN_AROUND_RAD, SIDE_TURN_RAD, TURN_AROUND_RAD)
        wanted = sequence[self._turns_here] if self._turns_here < len(sequence) else None
        turns = [p for p in proposals if p.kind == TURN and wanted is not None and abs(p.angle_rad - wanted) < 1e-6]
        if not turns:
            return OracleChoice(None, "no proposal gets closer", distance)
        return OracleChoice(turns[0], f"no waypoint gets closer than {distance:.2f} m; {describe(turns[0])}", distance)

    def carried_out(self, observation: Observation, proposal: Proposal) -> None:
        """``proposal`` was taken at ``observation``: a walk is not chosen again from this spot; a turn counts.

        Only what was carried out counts, so under DAgger a turn the oracle chose but the rollout did not take is
        not counted as a side seen.
        """
        if proposal.kind == WALK:
            self._tried.append((observation.position, observation.heading_rad + proposal.angle_rad))
        elif (
            self._turn_spot is not None
            and flat_distance(self._turn_spot, observation.position) < self._spec.forward_step_m
        ):
            self._turns_here += 1

    def _was_tried(self, position: Point, yaw: float) -> bool:
        near = self._spec.forward_step_m
        return any(
            flat_distance(spot, position) < near
            and abs(wrap_angle(yaw - tried)) < math.radians(self.waypoints.merge_deg) / 2
            for spot, tried in self._tried
        )
