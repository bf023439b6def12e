"""What the graph strategy offers at a decision and how it walks back: the frontiers out of view, the tracker that
keeps the episode's graph memory, and the walker that follows known edges without model calls.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from plugnav.agent.choice import Choice
from plugnav.agent.controller import Plan, primitives
from plugnav.agent.graph_memory import GraphMemory
from plugnav.agent.graph_picture import egocentric
from plugnav.agent.proposals import WALK, Proposal, propose
from plugnav.agent.waypoints import observation_views, waypoint_position
from plugnav.config import GraphConfig, WaypointsConfig
from plugnav.core import Action, AgentSpec, Observation, Point

IN_VIEW = "in_view"


BACKTRACK = "backtrack"


@dataclass(frozen=True)
class Frontier:
    """A frontier node offered at a decision: a place seen earlier, not reached, out of the current view."""

    number: int  # the choice that names it
    node: int  # its id in the memory
    point: Point  # world position (odometry), y the agent's
    route: tuple[int, ...]  # nodes to walk through, the frontier last
    path_m: float  # length of that walk along known edges
    straight_m: float  # straight-line distance from here
    angle_rad: float  # bearing from the heading, left adds
    seen: int  # the decision at which it was first seen

    def to_json(self) -> dict[str, Any]:
        return {
            "number": self.number,
            "node": self.node,
            "path_m": round(self.path_m, 3),
            "angle_deg": round(math.degrees(self.angle_rad), 1),
            "seen": self.seen,
        }


def describe_frontier(frontier: Frontier, decision: int) -> str:
    """The option as the prompt lists it: ``6: go back to a place seen 3 decisions ago, 4.2 m along ...``."""
    degrees = round(math.degrees(frontier.angle_rad))
    if abs(degrees) <= 10:
        side = "ahead"
    elif abs(degrees) >= 170:
        side = "behind you"
    else:
        side = f"{abs(degrees)} deg to your {'left' if degrees > 0 else 'right'}"
    ago = decision - frontier.seen
    when = "at this decision" if ago == 0 else f"{ago} decision{'s' if ago != 1 else ''} ago"
    return (
        f"{frontier.number}: go back to a place seen {when}, {frontier.path_m:.1f} m along the way you know "
        f"({frontier.straight_m:.1f} m straight, {side})"
    )


@dataclass(frozen=True)
class Offer:
    """What one decision offers: the proposals in view, the frontiers out of view, and the map's size."""

    proposals: tuple[Proposal, ...]
    frontiers: tuple[Frontier, ...]
    in_view: dict[int, int]  # proposal number -> the node its waypoint is
    nodes: int
    edges: int
    open_frontiers: int  # frontier nodes in the memory, offered or not
    changes: dict[str, Any]  # what this decision added to the memory (graph_memory.Changes as JSON)

    @property
    def numbers(self) -> list[int]:
        return [p.number for p in self.proposals] + [f.number for f in self.frontiers]

    def frontier(self, number: Choice | None) -> Frontier | None:
        return next((f for f in self.frontiers if f.number == number), None)

    def extras(self) -> dict[str, Any]:
        return {
            "proposals": [p.to_json() for p in self.proposals],
            "frontiers": [f.to_json() for f in self.frontiers],
            "graph_nodes": self.nodes,
            "graph_edges": self.edges,
            "graph_frontiers": self.open_frontiers,
            "graph_changes": self.changes,
        }


class GraphTracker:
    """The memory and the offers made from it: one per agent, oracle or expert, updated at every decision.

    Its state depends only on the observations at decisions and on which node each decision walked to, so an
    expert that sees the same decisions builds the same map as the agent.
    """

    def __init__(self, graph: GraphConfig, waypoints: WaypointsConfig) -> None:
        self.graph = graph
        self.waypoints = waypoints
        self.memory = GraphMemory(graph.merge_radius_m)
        self.decisions = 0
        self._target: int | None = None  # the frontier the last decision walked to

    def reset(self) -> None:
        self.memory.reset()
        self.decisions = 0
        self._target = None

    def update(self, observation: Observation, spec: AgentSpec) -> Offer:
        """Add this decision's place and proposals to the memory; the offer made here."""
        proposals = propose(observation_views(observation), spec, self.waypoints)
        self.decisions += 1
        memory = self.memory
        if observation.collided and self._target is not None:
            memory.drop(self._target)  # the way to it was not free after all
        self._target = None
        position, heading = observation.position, observation.heading_rad
        here = memory.visit(position, self.decisions)
        in_view: dict[int, int] = {}
        for proposal in proposals:
            if proposal.kind == WALK:
                node = memory.see(waypoint_position(position, heading, proposal), self.decisions)
                if node is not None:
                    in_view[proposal.number] = node
        first = max(p.number for p in proposals) + 1
        candidates = []
        for node in memory.frontiers():
            if node.id in in_view.values():
                continue
            found = memory.route(here, node.id)
            if found is not None:
                candidates.append((found[1], node.id, found[0]))
        candidates.sort()
        frontiers = []
        for k, (path_m, node_id, route) in enumerate(candidates[: self.graph.max_frontiers]):
            node = memory.nodes[node_id]
            forward, left = egocentric(position, heading, node.x, node.z)
            frontiers.append(
                Frontier(
                    number=first + k,
                    node=node_id,
                    point=(node.x, position[1], node.z),
                    route=tuple(route),
                    path_m=path_m,
                    straight_m=math.hypot(forward, left),
                    angle_rad=math.atan2(left, forward),
                    seen=node.seen,
                )
            )
        return Offer(
            proposals,
            tuple(frontiers),
            in_view,
            len(memory.nodes),
            memory.edge_count,
            len(memory.frontiers()),
            memory.take_changes().to_json(),
        )

    def walking_to(self, frontier: Frontier | None) -> None:
        """The decision just made walks to ``frontier`` (None: a move in view, a turn or a stop)."""
        self._target = None if frontier is None else frontier.node

    def legs(self, frontier: Frontier) -> list[Point]:
        """The places to walk through to ``frontier``, in order."""
        y = frontier.point[1]
        return [(self.memory.nodes[n].x, y, self.memory.nodes[n].z) for n in frontier.route]


class Walker:
    """Carries out a choice over the following steps: one proposal's primitives, or legs along known edges.

    Each leg's primitives are computed from the pose reached when it begins (turn to face the place, then walk),
    so errors of earlier legs do not add up. A forward step that collides ends the walk.
    """

    def __init__(self) -> None:
        self._plan = Plan()
        self._legs: deque[Point] = deque()
        self._spec = AgentSpec()

    def reset(self, spec: AgentSpec) -> None:
        self._spec = spec
        self.clear()

    def clear(self) -> None:
        self._plan.clear()
        self._legs.clear()

    def start(self, actions: tuple[Action, ...]) -> Action:
        self._legs.clear()
        return self._plan.start(actions)

    def start_legs(self, legs: Sequence[Point], observation: Observation) -> Action | None:
        """Walk through ``legs``; the first primitive, or None when every place is already here."""
        self._plan.clear()
        self._legs = deque(legs)
        return self.next(observation)

    def next(self, observation: Observation) -> Action | None:
        """The next primitive, or None when the walk is over (done, or cut by a collision)."""
        if self._plan.pending(observation.collided):
            return self._plan.next()
        if observation.collided:
            self._legs.clear()
            return None
        while self._legs:
            x, _, z = self._legs.popleft()
            forward, left = egocentric(observation.position, observation.heading_rad, x, z)
            distance = math.hypot(forward, left)
            if distance < self._spec.forward_step_m / 2:
                continue
            leg = Proposal(-1, math.atan2(left, forward), distance, WALK)
            return self._plan.start(primitives(leg, self._spec))
        return None

    @property
    def left(self) -> int:
        return self._plan.left + len(self._legs)
