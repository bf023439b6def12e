"""The experts that label an export: what the strategy's model should have answered at each call.

An expert answers in the strategy's own reply format. ``ActionExpert`` (seed strategy) is the shortest-path
follower, one primitive action per step. ``WaypointsExpert`` (waypoints strategy) is the waypoints oracle
chooser: among the proposals the agent offers at a decision, the waypoint nearest the goal (geodesic), or a
turn where none gets closer, or stop. ``GraphExpert`` (graph strategy) is the graph oracle chooser over the same
map the agent builds: the waypoints oracle's answer, or a frontier walked back to where that would turn or stop.
All three answer a ``verify_stop`` call with the verdict their label implies:
reached when the label is stop, else not reached with the label as what to do instead. A stop the expert makes
for want of a way on (not at the goal) is carried out, but its stop check is not a row: no verdict is right.

:data:`plugnav.tables.EXPERTS` names an expert per strategy; ``plugnav data export --strategy`` picks one.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Protocol

from plugnav.agent.baselines import OracleAgent
from plugnav.agent.choice import STOP, parse_choice
from plugnav.agent.controller import primitives
from plugnav.agent.graph_offer import Offer, Walker
from plugnav.agent.graph_oracle import GraphOracleAgent
from plugnav.agent.parsing import parse_reply
from plugnav.agent.proposals import TURN_AROUND_RAD, WALK, Proposal, propose
from plugnav.agent.vlm_agent import VERIFY_ALTERNATIVES
from plugnav.agent.waypoints import observation_views
from plugnav.agent.waypoints_oracle import WaypointsOracleAgent
from plugnav.config import Config
from plugnav.core import MOVING_ACTIONS, Action, AgentSpec, Decision, Episode, Observation, Point, Simulator
from plugnav.errors import PlugnavError
from plugnav.train.narration import narrate

MOVING_VALUES = tuple(a.value for a in MOVING_ACTIONS)  # what a random DAgger step of the seed strategy draws from
REACHED = "reached"
NOT_REACHED = "not reached"


@dataclass(frozen=True)
class Label:
    """The expert's answer at one decision."""

    value: str  # in the reply's terms: an action name (seed), a waypoint number or "stop" (waypoints)
    action: Action  # the primitive action that answer begins with at this step
    reflection: str  # written from the expert's state (plugnav.train.narration)
    alternatives: tuple[str, ...]  # the answers a random DAgger step draws from (every offer but stop)
    reached: bool = False  # a stop at the goal (False for a stop for want of a way on, and for every other answer)


class Expert(Protocol):
    """Labels a strategy's calls; built by ``from_config(config, simulator)``."""

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None: ...

    def label(self, observation: Observation) -> Label:
        """The answer at ``observation``; asked once per decision, at its first call."""
        ...

    def reply(self, value: str, label: Label) -> str:
        """The reply text that answers ``value`` at ``label``'s decision, with a reflection written for ``value``."""
        ...

    def read(self, text: str, label: Label) -> str | None:
        """The answer a model's reply names among ``label``'s offers, or ``None`` when it names none usable."""
        ...

    def verdict(self, label: Label) -> str:
        """The ``verify_stop`` reply that ``label`` implies."""
        ...

    def carried_out(self, observation: Observation, decision: Decision) -> None:
        """The rollout did ``decision`` at ``observation`` (the expert's answer or another)."""
        ...


def verdict_reply(reached: bool, alternative: str | int, reflection: str) -> str:
    """A ``verify_stop`` reply in its schema's key order."""
    return json.dumps({"reached": reached, "alternative": alternative, "reflection": reflection}, ensure_ascii=False)


def verdict_value(reached: bool) -> str:
    return REACHED if reached else NOT_REACHED


class ActionExpert:
    """The seed strategy's expert: the shortest-path follower, answering ``{"action", "reflection"}``."""

    def __init__(self, simulator: Simulator, *, stop_m: float, max_chars: int, fallback: Action) -> None:
        self.simulator = simulator
        self.oracle = OracleAgent(simulator, stop_m=stop_m)
        self.stop_m = stop_m
        self.max_chars = max_chars
        self.fallback = fallback
        self._episode: Episode | None = None
        self._where: tuple[Point, float] = ((0.0, 0.0, 0.0), 0.0)  # position and distance to go at the decision

    @classmethod
    def from_config(cls, config: Config, simulator: Simulator) -> ActionExpert:
        agent = config.agent
        return cls(
            simulator,
            stop_m=agent.oracle_stop_m,
            max_chars=agent.reflection_max_chars,
            fallback=agent.fallback_action,
        )

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._episode = episode
        self.oracle.reset(episode, spec, max_steps)

    def label(self, observation: Observation) -> Label:
        action = self.oracle.act(observation).action
        remaining = self.simulator.geodesic_distance(observation.position, _started(self._episode).goal_position)
        self._where = (observation.position, remaining)
        reached = action is Action.STOP and remaining <= self.stop_m
        return Label(action.value, action, self._narrate(action), MOVING_VALUES, reached)

    def reply(self, value: str, label: Label) -> str:
        reflection = label.reflection if value == label.value else self._narrate(Action(value))
        return json.dumps({"action": value, "reflection": reflection}, ensure_ascii=False)

    def read(self, text: str, label: Label) -> str | None:
        parsed = parse_reply(text, fallback=self.fallback)
        return parsed.action.value if parsed.parse_error is None else None

    def verdict(self, label: Label) -> str:
        reached = label.action is Action.STOP
        return verdict_reply(reached, VERIFY_ALTERNATIVES[0] if reached else label.value, label.reflection)

    def carried_out(self, observation: Observation, decision: Decision) -> None:
        self.oracle.overridden(decision.action)

    def _narrate(self, action: Action) -> str:
        position, remaining = self._where
        remaining = remaining if math.isfinite(remaining) else 0.0
        return narrate(_started(self._episode), position, remaining, action, max_chars=self.max_chars)


class WaypointsExpert:
    """The waypoints strategy's expert: the oracle chooser, answering ``{"choice", "reflection"}``.

    It sees the proposals the agent offers, computed from the same observation with the same settings.
    """

    def __init__(self, simulator: Simulator, config: Config) -> None:
        self.simulator = simulator
        self.waypoints = config.waypoints
        self.max_chars = config.agent.reflection_max_chars
        self.oracle = WaypointsOracleAgent(simulator, config.waypoints)
        self._episode: Episode | None = None
        self._spec = AgentSpec()
        self._offered: dict[str, Proposal] = {}
        self._where: tuple[Point, float] = ((0.0, 0.0, 0.0), 0.0)  # position and distance to go at the decision

    @classmethod
    def from_config(cls, config: Config, simulator: Simulator) -> WaypointsExpert:
        return cls(simulator, config)

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._episode = episode
        self._spec = spec
        self.oracle.reset(episode, spec, max_steps)
        self._offered = {}

    def label(self, observation: Observation) -> Label:
        proposals = propose(observation_views(observation), self._spec, self.waypoints)
        self._offered = {str(p.number): p for p in proposals}
        chosen = self.oracle.choose(observation, proposals)
        remaining = chosen.distance_m if math.isfinite(chosen.distance_m) else 0.0
        self._where = (observation.position, remaining)
        reached = chosen.reached(self.waypoints.goal_stop_m)
        value = str(chosen.choice)
        return Label(value, self._action(value), self._reflection(value, reached), tuple(self._offered), reached)

    def reply(self, value: str, label: Label) -> str:
        reflection = label.reflection if value == label.value else self._reflection(value, reached=False)
        return json.dumps({"choice": _choice(value), "reflection": reflection}, ensure_ascii=False)

    def read(self, text: str, label: Label) -> str | None:
        choice = parse_choice(text, [int(k) for k in self._offered]).choice
        return None if choice is None else str(choice)

    def verdict(self, label: Label) -> str:
        reached = label.value == STOP
        alternative = _choice(next(iter(self._offered), "0") if reached else label.value)
        return verdict_reply(reached, alternative, label.reflection)

    def carried_out(self, observation: Observation, decision: Decision) -> None:
        proposal = self._offered.get(str(decision.extras.get("choice")))
        if proposal is not None:
            self.oracle.carried_out(observation, proposal)

    def _action(self, value: str) -> Action:
        return Action.STOP if value == STOP else primitives(self._offered[value], self._spec)[0]

    def _reflection(self, value: str, reached: bool) -> str:
        position, remaining = self._where
        if value == STOP and not reached:
            text = f"No offered waypoint gets me closer and turning did not help; I stop {remaining:.1f} m short."
            return text[: self.max_chars]
        doing = None if value == STOP else first_person(self._offered[value])
        action = self._action(value)
        return narrate(_started(self._episode), position, remaining, action, max_chars=self.max_chars, doing=doing)


class GraphExpert:
    """The graph strategy's expert: the graph oracle chooser, answering ``{"choice", "reflection"}``.

    It keeps its own copy of the agent's map, built from the same decisions' observations and told which node each
    decision walked to (``carried_out``), so it offers exactly what the agent offers.
    """

    def __init__(self, simulator: Simulator, config: Config) -> None:
        self.simulator = simulator
        self.waypoints = config.waypoints
        self.max_chars = config.agent.reflection_max_chars
        self.oracle = GraphOracleAgent(simulator, config.waypoints, config.graph)
        self._episode: Episode | None = None
        self._spec = AgentSpec()
        self._offer: Offer | None = None
        self._observation: Observation | None = None
        self._where: tuple[Point, float] = ((0.0, 0.0, 0.0), 0.0)

    @classmethod
    def from_config(cls, config: Config, simulator: Simulator) -> GraphExpert:
        return cls(simulator, config)

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._episode = episode
        self._spec = spec
        self.oracle.reset(episode, spec, max_steps)
        self._offer = None

    def label(self, observation: Observation) -> Label:
        offer = self.oracle.tracker.update(observation, self._spec)
        self._offer, self._observation = offer, observation
        chosen = self.oracle.choose(observation, offer)
        remaining = chosen.inner.distance_m if math.isfinite(chosen.inner.distance_m) else 0.0
        self._where = (observation.position, remaining)
        reached = chosen.reached(self.waypoints.goal_stop_m)
        value = str(chosen.choice)
        offered = tuple(str(n) for n in offer.numbers)
        return Label(value, self._action(value), self._reflection(value, reached), offered, reached)

    def reply(self, value: str, label: Label) -> str:
        reflection = label.reflection if value == label.value else self._reflection(value, reached=False)
        return json.dumps({"choice": _choice(value), "reflection": reflection}, ensure_ascii=False)

    def read(self, text: str, label: Label) -> str | None:
        choice = parse_choice(text, self._started_offer().numbers).choice
        return None if choice is None else str(choice)

    def verdict(self, label: Label) -> str:
        reached = label.value == STOP
        alternative = _choice(next(iter(label.alternatives), "0") if reached else label.value)
        return verdict_reply(reached, alternative, label.reflection)

    def carried_out(self, observation: Observation, decision: Decision) -> None:
        self.oracle.carried_out(observation, self._started_offer(), decision.extras.get("choice"))

    def _started_offer(self) -> Offer:
        if self._offer is None:
            raise PlugnavError("an expert labels only after reset()")
        return self._offer

    def _action(self, value: str) -> Action:
        if value == STOP:
            return Action.STOP
        offer = self._started_offer()
        frontier = offer.frontier(int(value))
        if frontier is not None and self._observation is not None:
            walker = Walker()
            walker.reset(self._spec)
            first = walker.start_legs(self.oracle.tracker.legs(frontier), self._observation)
            return first if first is not None else Action.TURN_LEFT
        proposal = next(p for p in offer.proposals if p.number == int(value))
        return primitives(proposal, self._spec)[0]

    def _reflection(self, value: str, reached: bool) -> str:
        position, remaining = self._where
        if value == STOP and not reached:
            text = f"No way in view or known gets me closer and turning did not help; I stop {remaining:.1f} m short."
            return text[: self.max_chars]
        doing = None
        if value != STOP:
            offer = self._started_offer()
            frontier = offer.frontier(int(value))
            if frontier is not None:
                doing = f"I go back to place {frontier.number}, seen earlier, {frontier.path_m:.1f} m along known ways"
            else:
                doing = first_person(next(p for p in offer.proposals if p.number == int(value)))
        action = self._action(value)
        return narrate(_started(self._episode), position, remaining, action, max_chars=self.max_chars, doing=doing)


def _started(episode: Episode | None) -> Episode:
    if episode is None:
        raise PlugnavError("an expert labels only after reset()")
    return episode


def first_person(proposal: Proposal) -> str:
    """A chosen proposal in the expert's words: ``I take waypoint 2, 1.5 m away, 30 deg to my left``."""
    degrees = round(math.degrees(proposal.angle_rad))
    side = "ahead" if degrees == 0 else f"{abs(degrees)} deg to my {'left' if degrees > 0 else 'right'}"
    if proposal.kind == WALK:
        return f"I take waypoint {proposal.number}, {proposal.distance_m:.1f} m away, {side}"
    if abs(abs(proposal.angle_rad) - TURN_AROUND_RAD) < 1e-6:
        return f"I choose {proposal.number} and turn around to look behind me"
    return f"I choose {proposal.number} and turn {side.replace(' to my', '')} to look that way"


def _choice(value: str) -> int | str:
    return STOP if value == STOP else int(value)
