"""The graph strategy and its oracle chooser: waypoints in view, plus the frontier places the agent saw earlier.

At each decision the waypoints proposals (:mod:`plugnav.agent.proposals`) are made from depth as for the waypoints
strategy and drawn on the frame; the agent's memory (:mod:`plugnav.agent.graph_memory`) adds the decision place and
the proposed waypoints to a topological map. The choice offered is the numbered proposals in view and up to
``graph.max_frontiers`` frontier nodes out of view (nearest along known edges first), numbered after them, each
described by what the agent can know: where it lies from here, how far along known edges, when it was seen. With
``graph.picture`` a picture of the map (:mod:`plugnav.agent.graph_picture`) goes with the view. Choosing a frontier
walks back along known edges with the local controller (:mod:`plugnav.agent.controller`), a leg per edge, with no
model call; a collision ends the walk and the frontier is forgotten.

Images per decision call: 1 (the annotated view) + 1 with ``graph.picture`` + 1 with ``waypoints.plain_frame``,
plus the look-around strip's views at the decision that follows a look-around.

Records: every decision's ``extras`` carry ``kind`` (``in_view``, ``backtrack``, ``stop``, ``fallback``), the
graph's size (``graph_nodes``, ``graph_edges``, ``graph_frontiers``) and what the decision added to it
(``graph_changes``), from which the report draws the agent's map.

``GraphOracleAgent`` chooses as the waypoints oracle does among the proposals in view; where that would turn for want
of a waypoint that gets closer, it walks back to an offered frontier that is closer to the goal (geodesic,
privileged); where it would stop short of the goal, to any offered frontier (shortest walk plus remaining distance
first).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from plugnav.agent.choice import STOP, Choice
from plugnav.agent.choosing import NumberChooser
from plugnav.agent.controller import primitives
from plugnav.agent.graph_offer import BACKTRACK, IN_VIEW, GraphTracker, Offer, Walker, describe_frontier
from plugnav.agent.graph_picture import draw_graph
from plugnav.agent.options import AroundView
from plugnav.agent.overlay import draw_proposals
from plugnav.agent.prompt import FRAMES_MARKER, PROMPTS_DIR
from plugnav.agent.waypoints import OPTION_BYTES, OVERLAY, describe
from plugnav.config import AgentConfig, Config, GraphConfig, WaypointsConfig
from plugnav.core import Action, CallBudget, Decision, ImagePart, Message, ModelCall, Observation, StepProgram

PROMPT_FOLDER = PROMPTS_DIR / "graph"
FRONTIER_BYTES = 120  # a frontier as listed: "6: go back to a place seen 3 decisions ago, 4.2 m along known paths, ..."
PICTURE = "graph"  # the picture name of the map in the run folder (frames/<episode>/<step>_graph.jpg)
MAP_MARKER = "\x1eplugnav-graph\x1e"  # what ``{{ map }}`` renders to: the graph picture goes there


def _planned(action: Action, walker: Walker) -> Decision:
    return Decision(action, extras={"decision": False, "plan_left": walker.left})


def _chosen_extras(choice: Choice | str, kind: str, offer: Offer, plan_steps: int) -> dict[str, Any]:
    extras = {"decision": True, "choice": choice, "kind": kind, **offer.extras()}
    return {**extras, "plan_steps": plan_steps, "overlay": OVERLAY}


class GraphAgent(NumberChooser):
    """``core.Agent``: the VLM chooses among waypoints in view and remembered frontiers (``--strategy graph``)."""

    prompt_folder = PROMPT_FOLDER
    strategy = "graph"

    @classmethod
    def _from_sections(cls, config: Config) -> GraphAgent:
        return cls(config.agent, config.waypoints, config.graph)

    @classmethod
    def call_budget(cls, config: Config) -> CallBudget:
        """``core.StatesCallBudget``: a decision (the look-around strip after a look-around, the annotated view, the
        graph picture with ``graph.picture``, the plain frame with ``waypoints.plain_frame``, the re-asks) and,
        with ``agent.stop_votes`` > 1, a stop check (the plain and the annotated frame)."""
        images = 1 + int(config.graph.picture) + int(config.waypoints.plain_frame)
        options = (config.waypoints.max_proposals + 3) * OPTION_BYTES + config.graph.max_frontiers * FRONTIER_BYTES
        return cls._budget(config, images, options)

    def __init__(self, config: AgentConfig, waypoints: WaypointsConfig, graph: GraphConfig) -> None:
        super().__init__(config, waypoints)
        self.graph = graph
        self._tracker = GraphTracker(graph, waypoints)
        self._walker = Walker()

    def _new_episode(self) -> None:
        self._tracker.reset()
        self._walker.reset(self._spec)

    def _follow_plan(self, observation: Observation) -> Decision | None:
        planned = self._walker.next(observation)
        return _planned(planned, self._walker) if planned is not None else None

    def _decide(self, observation: Observation, frame: int, views: Sequence[AroundView]) -> StepProgram:
        offer = self._tracker.update(observation, self._spec)
        annotated = draw_proposals(observation.rgb, offer.proposals, self._spec)
        pictures = {OVERLAY: annotated}
        if self.graph.picture:
            offered = {f.node: f.number for f in offer.frontiers}
            pictures[PICTURE] = draw_graph(
                self._tracker.memory,
                observation.position,
                observation.heading_rad,
                offered,
                observation.rgb.shape[1],
                observation.rgb.shape[0],
            )
        messages = self._messages(observation, frame, offer, pictures, views)
        answer = yield from self._ask(
            messages, offer.numbers, lambda: self._verify_call(observation, frame, annotated, offer)
        )
        action, chosen_extras, label = self._carry_out(answer.choice, offer, observation)
        answer.extras.update(chosen_extras)
        return self._decided(frame, action, label, answer, views, pictures)

    def _carry_out(self, choice: Choice | None, offer: Offer, observation: Observation) -> tuple[Action, dict, str]:
        frontier = offer.frontier(choice)
        self._tracker.walking_to(frontier)
        if choice is None:
            self._walker.clear()
            action = self.config.fallback_action
            extras = _chosen_extras("fallback", "fallback", offer, 1)
            return action, {**extras, "fallback": action.value}, "no choice"
        if choice == STOP:
            self._walker.clear()
            return Action.STOP, _chosen_extras(STOP, STOP, offer, 0), STOP
        if frontier is not None:
            first = self._walker.start_legs(self._tracker.legs(frontier), observation)
            action = first if first is not None else self.config.fallback_action
            extras = _chosen_extras(choice, BACKTRACK, offer, self._walker.left + 1)
            extras["route"] = list(frontier.route)
            return action, extras, describe_frontier(frontier, self._tracker.decisions)
        proposal = next(p for p in offer.proposals if p.number == choice)
        plan = primitives(proposal, self._spec)
        return self._walker.start(plan), _chosen_extras(choice, IN_VIEW, offer, len(plan)), describe(proposal)

    def _context(self, step: int, offer: Offer | None = None) -> dict[str, Any]:
        decision = self._tracker.decisions
        return {
            **self._history_context(step),
            "options": [describe(p) for p in offer.proposals] if offer else [],
            "frontiers": [describe_frontier(f, decision) for f in offer.frontiers] if offer else [],
            "choices": offer.numbers if offer else [],
            "picture": self.graph.picture,
            "graph_nodes": offer.nodes if offer else 0,
            "frames": FRAMES_MARKER,
            "map": MAP_MARKER,
        }

    def _messages(
        self,
        observation: Observation,
        frame: int,
        offer: Offer,
        pictures: dict[str, np.ndarray],
        views: Sequence[AroundView],
    ) -> tuple[Message, ...]:
        system, text = self._prompt(self._context(frame + 1, offer))
        plain = [ImagePart(observation.rgb, frame)] if self.waypoints.plain_frame else []
        images = {FRAMES_MARKER: [ImagePart(pictures[OVERLAY]), *plain], MAP_MARKER: []}
        if PICTURE in pictures:
            images[MAP_MARKER].append(ImagePart(pictures[PICTURE]))
        return (system, self._user_message(text, views, images))

    def _verify_call(self, observation: Observation, frame: int, annotated: np.ndarray, offer: Offer) -> ModelCall:
        decision = self._tracker.decisions
        listed = [describe(p) for p in offer.proposals] + [describe_frontier(f, decision) for f in offer.frontiers]
        where = "drawn on the view, or places seen earlier"
        return self._stop_check(observation, frame, annotated, offer.numbers, listed, where)
