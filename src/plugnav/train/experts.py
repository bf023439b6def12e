"""The experts that label an export: what the strategy's model should have answered at each call.

An expert answers in the strategy's own reply format. ``ActionExpert`` (seed strategy) is the shortest-path
follower, one primitive action per step. ``WaypointsExpert`` (waypoints strategy) is the waypoints oracle
chooser: among the proposals the agent offers at a decision, the waypoint nearest the goal (geodesic), or a
turn where none gets closer, or stop. Both answer a ``verify_stop`` call with the verdict their label implies:
reached when the label is stop, else not reached with the label as what to do instead.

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
from plugnav.agent.parsing import parse_reply
from plugnav.agent.prompt import PROMPT_ACTION_ORDER
from plugnav.agent.proposals import TURN_AROUND_RAD, WALK, Proposal, propose
from plugnav.agent.waypoints import WaypointsOracleAgent, observation_views
from plugnav.config import Config
from plugnav.core import MOVING_ACTIONS, Action, AgentSpec, Decision, Episode, Observation, Simulator
from plugnav.train.narration import narrate

REACHED = "reached"
NOT_REACHED = "not reached"


@dataclass(frozen=True)
class Label:
    """The expert's answer at one decision."""

    value: str  # in the reply's terms: an action name (seed), a waypoint number or "stop" (waypoints)
    action: Action  # the primitive action that answer begins with at this step
    reflection: str  # written from the expert's state (plugnav.train.narration)
    alternatives: tuple[str, ...]  # the answers a random DAgger step draws from (every offer but stop)


class Expert(Protocol):
    """Labels a strategy's calls; built by ``from_config(config, simulator)``."""

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None: ...

    def label(self, observation: Observation) -> Label:
        """The answer at ``observation``; asked once per decision, at its first call."""
        ...

    def reply(self, value: str, label: Label) -> str:
        """The reply text that answers ``value``, with ``label``'s reflection."""
        ...

    def read(self, text: str, label: Label) -> str | None:
        """The answer a model's reply names among ``label``'s offers, or ``None`` when it names none."""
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
        self.max_chars = max_chars
        self.fallback = fallback
        self._episode: Episode | None = None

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
        assert self._episode is not None, "reset() comes first"
        action = self.oracle.act(observation).action
        remaining = self.simulator.geodesic_distance(observation.position, self._episode.goal_position)
        reflection = narrate(self._episode, observation.position, remaining, action, max_chars=self.max_chars)
        return Label(action.value, action, reflection, tuple(a.value for a in MOVING_ACTIONS))

    def reply(self, value: str, label: Label) -> str:
        return json.dumps({"action": value, "reflection": label.reflection}, ensure_ascii=False)

    def read(self, text: str, label: Label) -> str | None:
        return parse_reply(text, fallback=self.fallback).action.value

    def verdict(self, label: Label) -> str:
        reached = label.action is Action.STOP
        moving = [a.value for a in PROMPT_ACTION_ORDER if a in MOVING_ACTIONS]
        return verdict_reply(reached, moving[0] if reached else label.value, label.reflection)

    def carried_out(self, observation: Observation, decision: Decision) -> None:
        self.oracle.overridden(decision.action)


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

    @classmethod
    def from_config(cls, config: Config, simulator: Simulator) -> WaypointsExpert:
        return cls(simulator, config)

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self._episode = episode
        self._spec = spec
        self.oracle.reset(episode, spec, max_steps)
        self._offered = {}

    def label(self, observation: Observation) -> Label:
        assert self._episode is not None, "reset() comes first"
        proposals = propose(observation_views(observation), self._spec, self.waypoints)
        self._offered = {str(p.number): p for p in proposals}
        chosen = self.oracle.choose(observation, proposals)
        action = Action.STOP if chosen.proposal is None else primitives(chosen.proposal, self._spec)[0]
        remaining = chosen.distance_m if math.isfinite(chosen.distance_m) else 0.0
        if chosen.proposal is None and remaining > self.waypoints.goal_stop_m:
            reflection = f"No offered waypoint gets closer and turning did not help; I stop {remaining:.1f} m short."
        else:
            doing = None if chosen.proposal is None else first_person(chosen.proposal)
            reflection = narrate(
                self._episode, observation.position, remaining, action, max_chars=self.max_chars, doing=doing
            )
        reflection = reflection[: self.max_chars]
        value = str(chosen.choice)
        return Label(value, action, reflection, tuple(self._offered))

    def reply(self, value: str, label: Label) -> str:
        return json.dumps({"choice": _choice(value), "reflection": label.reflection}, ensure_ascii=False)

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
