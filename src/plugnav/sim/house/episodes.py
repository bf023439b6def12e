"""Episode sets in the embedded houses, in the R2R VLN-CE mould (pure numpy).

Each split draws its houses from a fixed pool, as R2R draws from fixed Matterport scans:
``train`` and ``val_seen`` share the seen pool, ``val_unseen`` has its own, disjoint pool.
Episode ``i`` of a split lives in house ``pool[i % len(pool)]`` and is drawn with its own random
generator seeded by ``(split, seed, i)``, so the same arguments always give the same episodes and
the first N of a longer list equal a list of N (``embedded:val_unseen:20`` is a prefix of
``embedded:val_unseen``).

An episode starts at a random free point and heading in one room and ends next to a landmark in
another room (a free point ``GOAL_GAP_M`` from its footprint); the start-to-goal geodesic lies in
``GEODESIC_M`` and the start is never within ``success_distance`` (3 m) of the goal.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from plugnav.core import AgentSpec, Episode, Point
from plugnav.errors import ConfigError
from plugnav.geometry import yaw_to_quaternion
from plugnav.sim.house.instructions import WORDS, door_crossings, make_instruction
from plugnav.sim.house.layout import make_plan
from plugnav.sim.house.navgrid import NavGrid
from plugnav.sim.house.plan import HousePlan

# House seeds per split: seen houses (train, val_seen) and unseen houses never overlap.
SEEN_HOUSES = range(0, 60)  # R2R train has 61 scans
UNSEEN_HOUSES = range(100_000, 100_011)  # R2R val_unseen has 11
HOUSES = {"train": SEEN_HOUSES, "val_seen": SEEN_HOUSES, "val_unseen": UNSEEN_HOUSES}
# How many episodes a split has when no count is given (``embedded:<split>``).
DEFAULT_COUNTS = {"train": 1000, "val_seen": 100, "val_unseen": 100}
_SPLIT_CODES = {"train": 0, "val_seen": 1, "val_unseen": 2}  # mixed into each episode's random seed

SUCCESS_DISTANCE_M = 3.0  # VLN-CE's goal radius
GEODESIC_M = (5.0, 20.0)  # start-to-goal geodesic, inclusive
GOAL_GAP_M = (0.3, 0.6)  # the goal stands this far from the goal landmark's footprint
START_WALL_MARGIN_M = 0.3  # starts are drawn this far inside their room's walls
MAX_DOORWAYS = 5  # routes through more doorways than this are redrawn (their instructions run long)
GT_SPACING_M = 0.25  # spacing of gt_locations, VLN-CE's forward step
GOAL_TRIES = 40  # goals drawn per episode before giving up (then a failure is raised)
STARTS_PER_GOAL = 25  # starts tried against one goal


def make_episodes(split: str, count: int, seed: int = 0) -> list[Episode]:
    """``count`` episodes of ``split`` (``train``, ``val_seen`` or ``val_unseen``), in a fixed order.

    Raises:
        ConfigError: unknown split, or a negative count.
    """
    if split not in HOUSES:
        raise ConfigError(f"unknown embedded split {split!r}: expected one of {', '.join(HOUSES)}")
    if count < 0:
        raise ConfigError(f"embedded {split}: the episode count must be >= 0, got {count}")
    pool = HOUSES[split]
    return [_episode(split, seed, i, pool[i % len(pool)]) for i in range(count)]


@lru_cache(maxsize=128)  # NavGrids of ~200 nodes are ~0.3 MB each
def _house(house_seed: int) -> tuple[HousePlan, NavGrid]:
    plan = make_plan(house_seed)
    return plan, NavGrid(plan, AgentSpec.radius_m)


def _episode(split: str, seed: int, index: int, house_seed: int) -> Episode:
    plan, grid = _house(house_seed)
    rng = np.random.default_rng((_SPLIT_CODES[split], seed, index))
    goal_marks = [i for i, m in enumerate(plan.landmarks) if plan.rooms[m.room].kind == "room"]
    for _ in range(GOAL_TRIES):
        mark = goal_marks[int(rng.integers(len(goal_marks)))]
        goal = _goal_point(rng, plan, grid, mark)
        if goal is None:
            continue
        for _ in range(STARTS_PER_GOAL):
            episode = _try_start(rng, plan, grid, mark, goal, split, seed, index)
            if episode is not None:
                return episode
    raise RuntimeError(f"no valid episode found in {plan.scene_id} for {split}/{seed}/{index}")


def _goal_point(rng: np.random.Generator, plan: HousePlan, grid: NavGrid, mark: int) -> Point | None:
    m = plan.landmarks[mark]
    for _ in range(20):
        angle = rng.uniform(-math.pi, math.pi)
        gap = rng.uniform(*GOAL_GAP_M)
        # Leave the square along the ray, then step out by `gap` from the nearest face.
        c, s = math.cos(angle), math.sin(angle)
        scale = m.half_extent / max(abs(c), abs(s))
        x, z = m.x + c * (scale + gap), m.z + s * (scale + gap)
        dx = max(abs(x - m.x) - m.half_extent, 0.0)
        dz = max(abs(z - m.z) - m.half_extent, 0.0)
        if not GOAL_GAP_M[0] <= math.hypot(dx, dz) <= GOAL_GAP_M[1] + 1e-9:
            continue
        if plan.room_at(x, z) == m.room and grid.is_free(x, z):
            return (x, 0.0, z)
    return None


def _try_start(
    rng: np.random.Generator,
    plan: HousePlan,
    grid: NavGrid,
    mark: int,
    goal: Point,
    split: str,
    seed: int,
    index: int,
) -> Episode | None:
    goal_room = plan.landmarks[mark].room
    room_index = int(rng.integers(len(plan.rooms)))
    room = plan.rooms[room_index]
    if room_index == goal_room:
        return None
    lo_x, hi_x = room.min_x + START_WALL_MARGIN_M, room.max_x - START_WALL_MARGIN_M
    lo_z, hi_z = room.min_z + START_WALL_MARGIN_M, room.max_z - START_WALL_MARGIN_M
    x, z = rng.uniform(lo_x, hi_x), rng.uniform(lo_z, hi_z)
    yaw = float(rng.uniform(-math.pi, math.pi))
    if not grid.is_free(x, z) or math.hypot(x - goal[0], z - goal[2]) <= SUCCESS_DISTANCE_M:
        return None
    start = (float(x), 0.0, float(z))
    distance = grid.geodesic_distance(start, goal)
    if not GEODESIC_M[0] <= distance <= GEODESIC_M[1]:
        return None
    path = grid.shortest_path(start, goal)
    if len(door_crossings(plan, path)) > MAX_DOORWAYS:
        return None
    instruction = make_instruction(plan, path, yaw, mark, (_SPLIT_CODES[split], seed, index))
    if not WORDS[0] <= len(instruction.text.split()) <= WORDS[1]:
        return None
    return Episode(
        episode_id=str(index),
        scene_id=plan.scene_id,
        instruction_text=instruction.text,
        start_position=start,
        start_rotation=yaw_to_quaternion(yaw),
        goal_position=path[-1],
        success_distance=SUCCESS_DISTANCE_M,
        reference_path=tuple(path),
        gt_locations=resample(path, GT_SPACING_M),
        geodesic_distance=distance,
        trajectory_id=index,
    )


def resample(path: list[Point], spacing_m: float) -> tuple[Point, ...]:
    """Points every ``spacing_m`` metres along the polyline ``path``, its first and last point included."""
    points = np.array([(p[0], p[2]) for p in path], dtype=float)
    steps = np.hypot(*np.diff(points, axis=0).T)
    along = np.concatenate([[0.0], np.cumsum(steps)])
    stations = np.append(np.arange(0.0, along[-1], spacing_m), along[-1])
    if len(stations) > 1 and along[-1] - stations[-2] < 1e-9:
        stations = np.delete(stations, -2)  # float noise put a station on the end already
    xs = np.interp(stations, along, points[:, 0])
    zs = np.interp(stations, along, points[:, 1])
    y = float(path[0][1])
    return tuple((float(x), y, float(z)) for x, z in zip(xs, zs, strict=True))
