"""Where an agent of a given radius can stand in a house plan, and how far it is to walk (pure numpy).

Free space is exact: the agent's centre is free when it lies inside a room (doorway openings are on
the shared wall, so inside both rooms) and at least ``radius_m`` from every wall segment and every
landmark footprint square. Every obstacle is an axis-aligned box: a wall is a box of zero
thickness, a landmark a square.

Shortest paths use a visibility graph. Its nodes sit on each obstacle corner's rounded inflation,
approximated by the circumscribed regular octagon of radius ``radius_m + NODE_MARGIN_M`` (so the
graph never cuts the true rounded corner); two points see each other when the segment between
them stays at least ``radius_m`` from every obstacle (an exact segment-to-box distance test). The
octagon makes a path that bends by ``theta`` around a corner at most ``r * theta * (tan(pi/8) / (pi/8) - 1)``
longer than the exact arc: 0.086 r per quarter turn, 8.6 mm at r = 0.1 m. All node-to-node routes
are found once (Floyd-Warshall) and each goal's distance table is cached, so a query costs one
visibility test from the start point to every node.

The class is named for its role (the occupancy/geodesic model of a house), not its method.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from plugnav.core import AgentSpec, Point
from plugnav.sim.house.plan import HousePlan

NODE_MARGIN_M = 1e-4  # graph nodes sit this much beyond the inflated corner, so tangent edges stay free
SNAP_M = 0.3  # geodesic_distance / shortest_path move a point that is not free this far at most
NEAREST_FREE_STEP_M = 0.01  # nearest_free searches a grid of this spacing
GOAL_CACHE_SIZE = 64  # per-goal distance tables kept (least recently used goes first)
FLOOR_Y = 0.0  # height of the floor: the y of every returned point
_TAN = math.tan(math.pi / 8)  # an octagon with flat sides on the axes has vertices at (1, tan(pi/8)) * apothem
_CHUNK = 4096  # segment-box tests are done this many segments at a time (memory: chunk x boxes x ~20 floats)


class NavGrid:
    """Free space, geodesic distances and shortest paths of one house plan for one agent radius.

    Points passed in are Habitat ``(x, y, z)`` tuples; ``y`` is ignored. A point that is not free
    (e.g. a goal drawn inside an object) is first moved to the nearest free point within ``SNAP_M``;
    distances and paths are then measured from that snapped point, with no extra length added, and
    a point with no free space that close gives ``inf`` and ``[]``.
    """

    def __init__(self, plan: HousePlan, radius_m: float = AgentSpec.radius_m) -> None:
        if radius_m <= 0:
            raise ValueError(f"radius_m must be > 0, got {radius_m}")
        self.plan = plan
        self.radius_m = float(radius_m)
        self._rooms = np.array([(r.min_x, r.max_x, r.min_z, r.max_z) for r in plan.rooms], dtype=float)
        wall_boxes = _wall_boxes(plan)
        self._boxes = np.array(wall_boxes + _landmark_boxes(plan), dtype=float).reshape(-1, 4)
        self._corners = _box_corners(self._boxes)  # (K, 4, 2)
        self._box_lo = self._boxes[:, [0, 2]]  # (K, 2) min x, min z
        self._box_hi = self._boxes[:, [1, 3]]
        walls = self._boxes[: len(wall_boxes)]
        thin_x = walls[:, 0] == walls[:, 1]  # walls at constant x
        self._x_walls = walls[thin_x][:, [0, 2, 3]]  # (Kx, 3): x, min z, max z
        self._z_walls = walls[~thin_x][:, [2, 0, 1]]  # (Kz, 3): z, min x, max x
        self._grown = self._boxes + self.radius_m * np.array([-1.0, 1.0, -1.0, 1.0])  # for a cheap reject
        nodes = _octagon_nodes(self._boxes, self.radius_m + NODE_MARGIN_M)
        self.nodes = nodes[self.free_mask(nodes[:, 0], nodes[:, 1])]  # (N, 2) graph nodes, metres
        self._between, self._next_hop = self._all_pairs(self._node_edges())  # (N, N) node-to-node routes
        self._goals: OrderedDict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = OrderedDict()

    # --- free space -----------------------------------------------------------------------------

    def free_mask(self, xs: np.ndarray, zs: np.ndarray) -> np.ndarray:
        """``is_free`` for many points at once: a bool array of the broadcast shape of ``xs`` and ``zs``."""
        x, z = np.broadcast_arrays(np.asarray(xs, dtype=float), np.asarray(zs, dtype=float))
        px, pz = x.reshape(-1, 1), z.reshape(-1, 1)
        r = self._rooms
        inside = ((px >= r[:, 0]) & (px <= r[:, 1]) & (pz >= r[:, 2]) & (pz <= r[:, 3])).any(axis=1)
        b = self._boxes
        dx = np.maximum(np.maximum(b[:, 0] - px, px - b[:, 1]), 0.0)
        dz = np.maximum(np.maximum(b[:, 2] - pz, pz - b[:, 3]), 0.0)
        clear = (dx * dx + dz * dz >= self.radius_m * self.radius_m).all(axis=1)
        return (inside & clear).reshape(x.shape)

    def is_free(self, x: float, z: float) -> bool:
        """The agent's centre may be at ``(x, z)``: inside the house, ``radius_m`` from walls and objects."""
        return bool(self.free_mask(np.array([x]), np.array([z]))[0])

    def segment_free(self, x0: float, z0: float, x1: float, z1: float) -> bool:
        """The agent can slide its centre along the straight segment between two free points."""
        return bool(self._segments_free(np.array([[x0, z0]]), np.array([[x1, z1]]))[0])

    def nearest_free(self, x: float, z: float, max_dist: float = 0.5) -> tuple[float, float] | None:
        """The free point nearest to ``(x, z)`` (to ``NEAREST_FREE_STEP_M``), or ``None`` beyond ``max_dist``."""
        if self.is_free(x, z):
            return (float(x), float(z))
        offsets = _disc_offsets(max_dist)
        for start in range(0, len(offsets), _CHUNK):
            chunk = offsets[start : start + _CHUNK]
            free = self.free_mask(x + chunk[:, 0], z + chunk[:, 1])
            if free.any():
                dx, dz = chunk[int(np.argmax(free))]
                return (float(x + dx), float(z + dz))
        return None

    # --- distances and paths ------------------------------------------------------------------------

    def geodesic_distance(self, a: Point, b: Point) -> float:
        """Shortest walkable distance in metres from ``a`` to ``b``; ``inf`` when unreachable."""
        route = self._route(a, b)
        return math.inf if route is None else route[0]

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        """Waypoints from ``a`` to ``b`` (both included, as snapped), y = floor; ``[]`` when unreachable."""
        route = self._route(a, b)
        if route is None:
            return []
        return [(float(x), FLOOR_Y, float(z)) for x, z in route[1]]

    def _route(self, a: Point, b: Point) -> tuple[float, list[tuple[float, float]]] | None:
        start = self._snap(a)
        goal = self._snap(b)
        if start is None or goal is None:
            return None
        to_goal, exit_node = self._goal_tables(goal)
        p = np.array([start])
        sees = self._segments_free(np.repeat(p, len(self.nodes), axis=0), self.nodes, ends_free=True)
        via = np.where(sees, np.hypot(*(self.nodes - p).T) + to_goal, math.inf)
        best = int(np.argmin(via)) if len(via) else -1
        direct = math.hypot(goal[0] - start[0], goal[1] - start[1])
        if self._segments_free(p, np.array([goal]), ends_free=True)[0] and (best < 0 or direct <= via[best]):
            return direct, [start, goal]
        if best < 0 or not math.isfinite(via[best]):
            return None
        points = [start]
        node, last = best, int(exit_node[best])
        points.append((float(self.nodes[node, 0]), float(self.nodes[node, 1])))
        while node != last:
            node = int(self._next_hop[node, last])
            points.append((float(self.nodes[node, 0]), float(self.nodes[node, 1])))
        points.append(goal)
        return float(via[best]), points

    def _snap(self, p: Point) -> tuple[float, float] | None:
        return self.nearest_free(float(p[0]), float(p[2]), SNAP_M)

    def _goal_tables(self, goal: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Per node: distance to ``goal``, and the last node before it (-1: none). Cached per goal."""
        if goal in self._goals:
            self._goals.move_to_end(goal)
            return self._goals[goal]
        g = np.array([goal])
        sees = self._segments_free(self.nodes, np.repeat(g, len(self.nodes), axis=0), ends_free=True)
        last_leg = np.where(sees, np.hypot(*(self.nodes - g).T), math.inf)  # (N,) node -> goal, straight
        total = self._between + last_leg[None, :]  # (N, N): node v -> node w -> goal
        exit_node = np.argmin(total, axis=1) if len(self.nodes) else np.zeros(0, dtype=int)
        to_goal = total[np.arange(len(self.nodes)), exit_node]
        self._goals[goal] = (to_goal, np.where(np.isfinite(to_goal), exit_node, -1))
        if len(self._goals) > GOAL_CACHE_SIZE:
            self._goals.popitem(last=False)
        return self._goals[goal]

    def _all_pairs(self, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Floyd-Warshall over the node graph: (N, N) distances and next hops (-1: unreachable)."""
        n = len(edges)
        between = edges.copy()
        np.fill_diagonal(between, 0.0)
        next_hop = np.where(np.isfinite(between), np.arange(n)[None, :], -1)
        for k in range(n):
            through = between[:, k, None] + between[None, k, :]
            better = through < between
            np.copyto(between, through, where=better)
            np.copyto(next_hop, np.broadcast_to(next_hop[:, k, None], (n, n)), where=better)
        return between, next_hop

    def _node_edges(self) -> np.ndarray:
        """(N, N) edge lengths between mutually visible nodes, ``inf`` elsewhere."""
        n = len(self.nodes)
        edges = np.full((n, n), math.inf)
        i, j = np.triu_indices(n, k=1)
        free = self._segments_free(self.nodes[i], self.nodes[j], ends_free=True)
        i, j = i[free], j[free]
        lengths = np.hypot(*(self.nodes[i] - self.nodes[j]).T)
        edges[i, j] = lengths
        edges[j, i] = lengths
        return edges

    def _segments_free(self, p: np.ndarray, q: np.ndarray, *, ends_free: bool = False) -> np.ndarray:
        """For segments ``p[k] -> q[k]`` ((S, 2) arrays): stays ``radius_m`` clear of every obstacle.

        ``ends_free=True`` promises that both ends are free points, which skips testing them.
        """
        out = np.empty(len(p), dtype=bool)
        for start in range(0, len(p), _CHUNK):
            stop = start + _CHUNK
            pc, qc = p[start:stop], q[start:stop]
            # Most blocked segments cross a wall outright; that test is cheap, so the exact one runs on the rest.
            crossing = self._crosses_wall(pc, qc)
            free = ~crossing
            rest = np.flatnonzero(free)
            free[rest] = self._segments_free_chunk(pc[rest], qc[rest], ends_free)
            out[start:stop] = free
        return out

    def _crosses_wall(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Whether each segment crosses a wall line strictly between its ends, inside the wall's span."""
        crossing = np.zeros(len(p), dtype=bool)
        for axis, walls in ((0, self._x_walls), (1, self._z_walls)):
            if len(walls) == 0:
                continue
            a, b = p[:, axis : axis + 1], q[:, axis : axis + 1]
            other_a, other_b = p[:, 1 - axis : 2 - axis], q[:, 1 - axis : 2 - axis]
            at = walls[:, 0]
            sides = (a - at) * (b - at) < 0
            with np.errstate(divide="ignore", invalid="ignore"):
                along = other_a + (at - a) / (b - a) * (other_b - other_a)
            crossing |= (sides & (along >= walls[:, 1]) & (along <= walls[:, 2])).any(axis=1)
        return crossing

    def _segments_free_chunk(self, p: np.ndarray, q: np.ndarray, ends_free: bool) -> np.ndarray:
        r2 = self.radius_m * self.radius_m
        lo, hi = np.minimum(p, q), np.maximum(p, q)
        # Cheap reject: the segment's bounding box misses the obstacle grown by r.
        g = self._grown
        near = (lo[:, :1] < g[:, 1]) & (hi[:, :1] > g[:, 0]) & (lo[:, 1:] < g[:, 3]) & (hi[:, 1:] > g[:, 2])
        s, k = np.nonzero(near)
        if len(s) == 0:
            return np.ones(len(p), dtype=bool)
        p0 = p[s]
        d = q[s] - p0
        # Slab test: does the segment cross the box itself? (An axis with d = 0 gives +-inf, or NaN when
        # the segment runs along the box's edge line, which then touches a corner: caught below.)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            ta = (self._box_lo[k] - p0) * inv
            tb = (self._box_hi[k] - p0) * inv
        enter = np.minimum(ta, tb).max(axis=1)
        leave = np.maximum(ta, tb).min(axis=1)
        hit = (enter <= leave) & (leave >= 0.0) & (enter <= 1.0)
        # Not crossing: the closest pair is a box corner to the segment, or an end of it to the box.
        corners = self._corners[k] - p0[:, None, :]  # (M, 4, 2), relative to the segment's start
        length2 = np.maximum((d * d).sum(axis=1), 1e-18)
        t = np.clip((corners[:, :, 0] * d[:, None, 0] + corners[:, :, 1] * d[:, None, 1]) / length2[:, None], 0, 1)
        ex = corners[:, :, 0] - t * d[:, None, 0]
        ez = corners[:, :, 1] - t * d[:, None, 1]
        hit |= (ex * ex + ez * ez < r2).any(axis=1)
        if not ends_free:
            box = self._boxes[k]
            for end in (p0, q[s]):
                dx = np.maximum(np.maximum(box[:, 0] - end[:, 0], end[:, 0] - box[:, 1]), 0.0)
                dz = np.maximum(np.maximum(box[:, 2] - end[:, 1], end[:, 1] - box[:, 3]), 0.0)
                hit |= dx * dx + dz * dz < r2
        return np.bincount(s[hit], minlength=len(p)) == 0


def _wall_boxes(plan: HousePlan) -> list[tuple[float, float, float, float]]:
    """Every wall segment, doorway openings cut out, merged per wall line; as zero-thickness boxes."""
    lines: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for index, room in enumerate(plan.rooms):
        doors = plan.doorways_of(index)
        for axis, at, lo, hi in (
            ("x", room.min_x, room.min_z, room.max_z),
            ("x", room.max_x, room.min_z, room.max_z),
            ("z", room.min_z, room.min_x, room.max_x),
            ("z", room.max_z, room.min_x, room.max_x),
        ):
            gaps = sorted((d.lo, d.hi) for d in doors if d.axis == axis and abs(d.at - at) < 1e-9)
            cursor = lo
            for g_lo, g_hi in gaps:
                if g_lo > cursor:
                    lines.setdefault((axis, at), []).append((cursor, g_lo))
                cursor = max(cursor, g_hi)
            if hi > cursor:
                lines.setdefault((axis, at), []).append((cursor, hi))
    boxes = []
    for (axis, at), spans in lines.items():
        merged: list[list[float]] = []
        for lo, hi in sorted(spans):
            if merged and lo <= merged[-1][1] + 1e-9:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        for lo, hi in merged:
            boxes.append((at, at, lo, hi) if axis == "x" else (lo, hi, at, at))
    return boxes


def _landmark_boxes(plan: HousePlan) -> list[tuple[float, float, float, float]]:
    return [
        (m.x - m.half_extent, m.x + m.half_extent, m.z - m.half_extent, m.z + m.half_extent) for m in plan.landmarks
    ]


def _box_corners(boxes: np.ndarray) -> np.ndarray:
    """(K, 4, 2) corners of each box."""
    x0, x1, z0, z1 = boxes.T
    return np.stack([np.stack([x0, z0], 1), np.stack([x0, z1], 1), np.stack([x1, z0], 1), np.stack([x1, z1], 1)], 1)


def _octagon_nodes(boxes: np.ndarray, apothem: float) -> np.ndarray:
    """Vertices of each box grown by an axis-aligned octagon of this apothem, deduplicated, (N, 2)."""
    corners = _box_corners(boxes)  # (K, 4, 2)
    signs = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], dtype=float)  # outward quadrant of each corner
    offsets = []
    for a, c in ((1.0, _TAN), (_TAN, 1.0)):
        offsets.append(signs * np.array([a, c]) * apothem)
    points = np.concatenate([corners + o[None, :, :] for o in offsets], axis=1).reshape(-1, 2)
    return np.unique(np.round(points, 9), axis=0)


_DISC_CACHE: dict[float, np.ndarray] = {}


def _disc_offsets(max_dist: float) -> np.ndarray:
    """Grid offsets within ``max_dist``, nearest first, (M, 2)."""
    if max_dist not in _DISC_CACHE:
        n = math.ceil(max_dist / NEAREST_FREE_STEP_M)
        axis = np.arange(-n, n + 1) * NEAREST_FREE_STEP_M
        gx, gz = np.meshgrid(axis, axis, indexing="ij")
        offsets = np.stack([gx.ravel(), gz.ravel()], axis=1)
        d = np.hypot(offsets[:, 0], offsets[:, 1])
        keep = d <= max_dist
        _DISC_CACHE[max_dist] = offsets[keep][np.argsort(d[keep], kind="stable")]
    return _DISC_CACHE[max_dist]
