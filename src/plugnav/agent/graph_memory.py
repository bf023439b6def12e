"""The graph strategy's memory: a topological map of one episode, built only from what the agent observed.

Nodes are places on the floor in world coordinates from the agent's own pose (odometry, as ETPNav and SmartWay
keep it): the places where it decided (visited) and the waypoints proposed from its depth there but not yet
reached (frontiers). A place within ``merge_radius_m`` of a known node is that node. Edges join consecutive
decision places (moves taken) and a decision place to each waypoint proposed there (seen to be free). Routes
follow known edges (Dijkstra on straight-line edge lengths).

Every change is also kept as a delta (:meth:`GraphMemory.take_changes`) so that a record can carry the graph
as it grew, and the report can draw it without the agent.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field, replace
from typing import Any

from plugnav.core import Point


@dataclass(frozen=True)
class Node:
    """One place in the agent's memory."""

    id: int  # 0, 1, ... in order of first sight
    x: float  # world x, metres (Habitat convention)
    z: float  # world z, metres
    visited: bool  # the agent decided here (False: a frontier, seen but not reached)
    seen: int  # the decision (1-based) at which it was first seen


@dataclass
class Changes:
    """What one update added: nodes ``[id, x, z, visited]``, edges ``[a, b]``, frontiers reached or dropped."""

    nodes: list[list[float | int]] = field(default_factory=list)
    edges: list[list[int]] = field(default_factory=list)
    visited: list[int] = field(default_factory=list)
    dropped: list[int] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"nodes": self.nodes, "edges": self.edges, "visited": self.visited, "dropped": self.dropped}


class GraphMemory:
    """The nodes and edges of one episode; :meth:`reset` between episodes."""

    def __init__(self, merge_radius_m: float) -> None:
        self.merge_radius_m = merge_radius_m
        self.nodes: dict[int, Node] = {}
        self.edges: dict[int, set[int]] = {}
        self.here: int | None = None  # the node of the last decision
        self._next_id = 0
        self._changes = Changes()

    def reset(self) -> None:
        self.nodes, self.edges, self.here, self._next_id, self._changes = {}, {}, None, 0, Changes()

    @property
    def edge_count(self) -> int:
        return sum(len(n) for n in self.edges.values()) // 2

    def frontiers(self) -> list[Node]:
        """The nodes seen but not reached, in id order."""
        return [n for n in self.nodes.values() if not n.visited]

    def visit(self, position: Point, decision: int) -> int:
        """The agent decides at ``position``: its node (merged or new) becomes visited and the current one."""
        node = self._nearest(position[0], position[2])
        if node is None:
            node_id = self._add(position[0], position[2], visited=True, seen=decision)
        else:
            node_id = node.id
            if not node.visited:
                self.nodes[node_id] = replace(node, visited=True)
                self._changes.visited.append(node_id)
        if self.here is not None and self.here != node_id:
            self._link(self.here, node_id)
        self.here = node_id
        return node_id

    def see(self, point: Point, decision: int) -> int | None:
        """A waypoint proposed from the current node: its node (merged or a new frontier), linked to the current one.

        Returns ``None`` when it falls on the current node itself.
        """
        if self.here is None:
            raise ValueError("see() needs a visit() first")
        node = self._nearest(point[0], point[2])
        node_id = node.id if node is not None else self._add(point[0], point[2], visited=False, seen=decision)
        if node_id == self.here:
            return None
        self._link(self.here, node_id)
        return node_id

    def drop(self, node_id: int) -> None:
        """Forget a frontier that could not be reached (the walk to it collided); a visited node stays."""
        node = self.nodes.get(node_id)
        if node is None or node.visited:
            return
        del self.nodes[node_id]
        for other in self.edges.pop(node_id, set()):
            self.edges[other].discard(node_id)
        self._changes.dropped.append(node_id)

    def route(self, start: int, goal: int) -> tuple[list[int], float] | None:
        """The nodes after ``start`` on the shortest known way to ``goal``, and its length (metres); None if none."""
        best = {start: 0.0}
        before: dict[int, int] = {}
        queue = [(0.0, start)]
        while queue:
            cost, node = heapq.heappop(queue)
            if node == goal:
                path = [goal]
                while path[-1] != start:
                    path.append(before[path[-1]])
                return path[-2::-1], cost
            if cost > best[node]:
                continue
            for other in sorted(self.edges.get(node, ())):
                # Only visited places are passed through: a frontier is an end, its onward edges are not known free.
                if other != goal and not self.nodes[other].visited:
                    continue
                step = cost + self.distance(node, other)
                if step < best.get(other, math.inf) - 1e-12:
                    best[other], before[other] = step, node
                    heapq.heappush(queue, (step, other))
        return None

    def distance(self, a: int, b: int) -> float:
        na, nb = self.nodes[a], self.nodes[b]
        return math.hypot(na.x - nb.x, na.z - nb.z)

    def take_changes(self) -> Changes:
        """What changed since the last call."""
        changes, self._changes = self._changes, Changes()
        return changes

    def _nearest(self, x: float, z: float) -> Node | None:
        best: tuple[float, int] | None = None
        for node in self.nodes.values():
            d = math.hypot(node.x - x, node.z - z)
            if d <= self.merge_radius_m and (best is None or d < best[0]):
                best = (d, node.id)
        return None if best is None else self.nodes[best[1]]

    def _add(self, x: float, z: float, *, visited: bool, seen: int) -> int:
        node_id = self._next_id
        self._next_id += 1
        x, z = round(x, 3), round(z, 3)  # millimetres: the record keeps the same numbers the memory uses
        self.nodes[node_id] = Node(node_id, x, z, visited, seen)
        self.edges[node_id] = set()
        self._changes.nodes.append([node_id, x, z, int(visited)])
        return node_id

    def _link(self, a: int, b: int) -> None:
        if b in self.edges[a]:
            return
        self.edges[a].add(b)
        self.edges[b].add(a)
        self._changes.edges.append([min(a, b), max(a, b)])
