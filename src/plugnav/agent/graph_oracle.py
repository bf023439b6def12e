"""The graph strategy's oracle chooser (``--agent graph-oracle``): the waypoints oracle's choice, plus walking back
to a remembered frontier where that would turn around or stop short of the goal (privileged: an upper bound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plugnav.agent.choice import STOP, Choice
from plugnav.agent.controller import primitives
from plugnav.agent.graph import _chosen_extras, _planned
from plugnav.agent.graph_offer import BACKTRACK, IN_VIEW, Frontier, GraphTracker, Offer, Walker
from plugnav.agent.overlay import draw_proposals
from plugnav.agent.proposals import WALK, Proposal
from plugnav.agent.waypoints import OVERLAY
from plugnav.agent.waypoints_oracle import PROGRESS_M, OracleChoice, WaypointsOracleAgent
from plugnav.config import Config, GraphConfig, WaypointsConfig
from plugnav.core import Action, AgentContext, AgentSpec, Decision, Episode, Observation, Point, Simulator, StepProgram
from plugnav.errors import ConfigError


@dataclass(frozen=True)
class GraphChoice:
    """The graph oracle's answer at one decision: a proposal in view, a frontier, or stop."""

    inner: OracleChoice  # the waypoints oracle's answer among the proposals in view
    frontier: Frontier | None  # the frontier walked back to instead, if any
    reason: str

    @property
    def choice(self) -> Choice:
        return self.frontier.number if self.frontier is not None else self.inner.choice

    @property
    def proposal(self) -> Proposal | None:
        return None if self.frontier is not None else self.inner.proposal

    def reached(self, goal_stop_m: float) -> bool:
        return self.frontier is None and self.inner.reached(goal_stop_m)


class GraphOracleAgent:
    """The graph's choices with a privileged chooser (upper bound): the waypoints oracle, plus backtracking.

    In view it answers as the waypoints oracle. Where that finds no waypoint at least ``PROGRESS_M`` closer to the
    goal and would turn, it walks back to the offered frontier that is at least that much closer than here; where
    it would stop short of the goal (turning did not help), to any offered frontier. Among those, the one with the
    least walk plus remaining geodesic distance.
    """

    requires = frozenset({"depth"})

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> GraphOracleAgent:
        if context.simulator is None:
            raise ConfigError("agent.kind = graph-oracle needs the simulator (it reads geodesic distances)")
        return cls(context.simulator, config.waypoints, config.graph)

    def __init__(self, simulator: Simulator, waypoints: WaypointsConfig, graph: GraphConfig) -> None:
        self.simulator = simulator
        self.waypoints = waypoints
        self.inner = WaypointsOracleAgent(simulator, waypoints)
        self.tracker = GraphTracker(graph, waypoints)
        self._walker = Walker()
        self._spec = AgentSpec()
        self._goal: Point = (0.0, 0.0, 0.0)

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._spec = spec
        self._goal = episode.goal_position
        self.inner.reset(episode, spec, max_steps)
        self.tracker.reset()
        self._walker.reset(spec)

    def plan_step(self, observation: Observation) -> StepProgram:
        planned = self._walker.next(observation)
        if planned is not None:
            return _planned(planned, self._walker)
        return self._decide(observation)
        yield []  # unreachable; makes this method a generator

    def _decide(self, observation: Observation) -> Decision:
        offer = self.tracker.update(observation, self._spec)
        pictures = {OVERLAY: draw_proposals(observation.rgb, offer.proposals, self._spec)}
        chosen = self.choose(observation, offer)
        self.carried_out(observation, offer, chosen.choice)
        if chosen.frontier is not None:
            first = self._walker.start_legs(self.tracker.legs(chosen.frontier), observation)
            extras = _chosen_extras(chosen.choice, BACKTRACK, offer, self._walker.left + 1)
            extras["route"] = list(chosen.frontier.route)
            # No leg only when the frontier is within half a step of here (a merge radius that small): turn instead.
            return Decision(first or Action.TURN_LEFT, chosen.reason, extras=extras, pictures=pictures)
        if chosen.proposal is None:
            return Decision(Action.STOP, chosen.reason, extras=_chosen_extras(STOP, STOP, offer, 0), pictures=pictures)
        plan = primitives(chosen.proposal, self._spec)
        action = self._walker.start(plan)
        extras = _chosen_extras(chosen.choice, IN_VIEW, offer, len(plan))
        return Decision(action, chosen.reason, extras=extras, pictures=pictures)

    def choose(self, observation: Observation, offer: Offer) -> GraphChoice:
        """The oracle's answer to ``offer`` at ``observation``; tell it what was taken (``carried_out``)."""
        inner = self.inner.choose(observation, offer.proposals)
        here = inner.distance_m
        moves_closer = inner.proposal is not None and inner.proposal.kind == WALK
        if moves_closer or not math.isfinite(here) or inner.reached(self.waypoints.goal_stop_m):
            return GraphChoice(inner, None, inner.reason)
        # Stuck (the waypoints oracle would stop short): any frontier is a way on; else only one that gets closer.
        stuck = inner.proposal is None
        best: tuple[float, Frontier, float] | None = None
        for frontier in offer.frontiers:
            remaining = self.simulator.geodesic_distance(frontier.point, self._goal)
            if not math.isfinite(remaining) or (remaining > here - PROGRESS_M and not stuck):
                continue
            total = frontier.path_m + remaining
            if best is None or total < best[0]:
                best = (total, frontier, remaining)
        if best is None:
            return GraphChoice(inner, None, inner.reason)
        _, frontier, remaining = best
        why = f"frontier {frontier.number} is {remaining:.2f} m from the goal ({here:.2f} m here)"
        why += f", {frontier.path_m:.1f} m back" + ("; no way in view gets closer" if stuck else "")
        return GraphChoice(inner, frontier, why)

    def carried_out(self, observation: Observation, offer: Offer, choice: Choice | None) -> None:
        """``choice`` was taken at ``observation`` (the oracle's, or under DAgger another)."""
        frontier = offer.frontier(choice)
        self.tracker.walking_to(frontier)
        proposal = next((p for p in offer.proposals if p.number == choice), None)
        if proposal is not None:
            self.inner.carried_out(observation, proposal)
