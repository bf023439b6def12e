"""A small world of vertical walls for the graph strategy's tests: real depth, collisions and geodesic distances.

Walls are segments on the floor in world ``(x, z)`` metres (Habitat convention: yaw 0 looks along -Z, a left turn
adds). Depth is rendered with :func:`tests.unit.depth_scenes.render_depth` from the walls seen in the agent's
frame; a forward step whose body (a disc of ``spec.radius_m``) would touch a wall does not move (collided);
geodesic distances come from a Dijkstra over a 5 cm grid of the places the body fits (8 neighbours).
"""

from __future__ import annotations

import functools
import heapq
import math
from collections.abc import Sequence

import numpy as np
from tests.unit.depth_scenes import render_depth

from plugnav.core import Action, AgentSpec, Episode, Observation, Point
from plugnav.geometry import forward_vector, quaternion_to_yaw, wrap_angle

Wall = tuple[tuple[float, float], tuple[float, float]]  # ((x, z), (x, z)) metres
CELL_M = 0.05


def _segment_distance(px: float, pz: float, wall: Wall) -> float:
    (ax, az), (bx, bz) = wall
    dx, dz = bx - ax, bz - az
    t = max(0.0, min(1.0, ((px - ax) * dx + (pz - az) * dz) / (dx * dx + dz * dz)))
    return math.hypot(px - ax - t * dx, pz - az - t * dz)


def yaw_rotation(yaw_rad: float) -> tuple[float, float, float, float]:
    """The ``(x, y, z, w)`` quaternion of a yaw about +y."""
    return (0.0, math.sin(yaw_rad / 2), 0.0, math.cos(yaw_rad / 2))


class WallWorld:
    """``core.Simulator`` over ``walls`` inside the box ``bounds = (min_x, max_x, min_z, max_z)``."""

    provides = frozenset({"rgb", "depth"})

    def __init__(self, walls: Sequence[Wall], bounds: tuple[float, float, float, float], spec: AgentSpec) -> None:
        self.walls = tuple(walls)
        self.bounds = bounds
        self.spec = spec
        self.position: Point = (0.0, 0.0, 0.0)
        self.heading = 0.0
        self.steps = 0

    def reset(self, episode: Episode) -> Observation:
        self.position = episode.start_position
        self.heading = quaternion_to_yaw(episode.start_rotation)
        self.steps = 0
        return self._observe()

    def step(self, action: Action) -> Observation:
        self.steps += 1
        collided = False
        if action is Action.MOVE_FORWARD:
            fx, _, fz = forward_vector(self.heading)
            x, y, z = self.position
            nx, nz = round(x + self.spec.forward_step_m * fx, 9), round(z + self.spec.forward_step_m * fz, 9)
            if self._fits(nx, nz):
                self.position = (nx, y, nz)
            else:
                collided = True
        elif action is Action.TURN_LEFT:
            self.heading = wrap_angle(self.heading + math.radians(self.spec.turn_deg))
        elif action is Action.TURN_RIGHT:
            self.heading = wrap_angle(self.heading - math.radians(self.spec.turn_deg))
        return self._observe(collided)

    def geodesic_distance(self, a: Point, b: Point) -> float:
        field = _field(self.walls, self.bounds, self.spec.radius_m, self._cell(b[0], b[2]))
        i, j = self._cell(a[0], a[2])
        if not (0 <= i < field.shape[0] and 0 <= j < field.shape[1]):
            return math.inf
        return float(field[i, j])

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return [a, b]

    def close(self) -> None:
        pass

    def _fits(self, x: float, z: float) -> bool:
        return _fits(self.walls, self.spec.radius_m, x, z)

    def _observe(self, collided: bool = False) -> Observation:
        x, _, z = self.position
        c, s = math.cos(self.heading), math.sin(self.heading)

        def local(px: float, pz: float) -> tuple[float, float]:
            dx, dz = px - x, pz - z
            return (-s * dx - c * dz, -c * dx + s * dz)

        walls = [(local(*a), local(*b)) for a, b in self.walls]
        depth = render_depth(walls, self.spec)
        rgb = np.full((self.spec.height, self.spec.width, 3), 80 + self.steps % 100, dtype=np.uint8)
        return Observation(rgb, self.position, self.heading, depth, collided=collided)

    def _cell(self, x: float, z: float) -> tuple[int, int]:
        return (round((x - self.bounds[0]) / CELL_M), round((z - self.bounds[2]) / CELL_M))


def _fits(walls: tuple[Wall, ...], radius_m: float, x: float, z: float) -> bool:
    return all(_segment_distance(x, z, wall) >= radius_m for wall in walls)


@functools.cache  # one grid per world, shared by the tests (module level: no instance is kept alive)
def _free(walls: tuple[Wall, ...], bounds: tuple[float, float, float, float], radius_m: float) -> np.ndarray:
    nx = round((bounds[1] - bounds[0]) / CELL_M) + 1
    nz = round((bounds[3] - bounds[2]) / CELL_M) + 1
    free = np.zeros((nx, nz), dtype=bool)
    for i in range(nx):
        for j in range(nz):
            free[i, j] = _fits(walls, radius_m, bounds[0] + i * CELL_M, bounds[2] + j * CELL_M)
    return free


@functools.cache
def _field(
    walls: tuple[Wall, ...], bounds: tuple[float, float, float, float], radius_m: float, goal: tuple[int, int]
) -> np.ndarray:
    """Geodesic metres from every grid cell to ``goal`` (inf where blocked or cut off)."""
    free = _free(walls, bounds, radius_m)
    field = np.full(free.shape, math.inf)
    if not (0 <= goal[0] < free.shape[0] and 0 <= goal[1] < free.shape[1]) or not free[goal]:
        return field
    field[goal] = 0.0
    queue = [(0.0, goal)]
    moves = [(di, dj, CELL_M * math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
    while queue:
        cost, (i, j) = heapq.heappop(queue)
        if cost > field[i, j]:
            continue
        for di, dj, step in moves:
            a, b = i + di, j + dj
            if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and cost + step < field[a, b]:
                field[a, b] = cost + step
                heapq.heappush(queue, (cost + step, (a, b)))
    return field


# A corridor along -Z with a dead end at z = -5 and, on its west side (the left of an agent walking it),
# an opening at z in [-2, -1] into a room where the goal is.
DEAD_END_WALLS: tuple[Wall, ...] = (
    ((0.6, 1.0), (0.6, -5.0)),  # east wall of the corridor
    ((-0.6, 1.0), (-0.6, -1.0)),  # west wall, up to the opening
    ((-0.6, -2.0), (-0.6, -5.0)),  # west wall, after the opening
    ((-0.6, 1.0), (0.6, 1.0)),  # the corridor's south end
    ((-0.6, -5.0), (0.6, -5.0)),  # the dead end
    ((-4.0, 0.0), (-0.6, 0.0)),  # the room's south wall
    ((-4.0, -3.0), (-0.6, -3.0)),  # the room's north wall
    ((-4.0, 0.0), (-4.0, -3.0)),  # the room's west wall
)
DEAD_END_BOUNDS = (-4.2, 0.8, -5.2, 1.2)
