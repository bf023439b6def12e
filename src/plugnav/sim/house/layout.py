"""The procedural generation of house plans: ``make_plan(seed)`` and the ``house/<seed>`` scene ids.

A house is built from rows of rectangular rooms (two or three rows, or two rows on either side of a corridor),
so that neighbouring rooms share wall segments exactly, as MiniWorld's ``connect_rooms`` needs. Doorways form a
spanning tree of the room graph (plus at most one extra door); landmarks stand near walls and corners, never in
front of a doorway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from plugnav.errors import PlugnavError
from plugnav.sim.house.plan import SCENE_PREFIX, Doorway, HousePlan, Landmark, LandmarkKind, Room

# --- what a house is made of ------------------------------------------------------------------------

WALL_HEIGHT_M = 2.7  # MiniWorld's default is 2.74; ordinary ceilings
DOOR_HEIGHT_M = 2.1  # doorway opening height
ROOM_COUNT = (4, 9)  # rooms of kind "room" per house, inclusive (corridors come on top)
ROOM_SIDE_M = (3.0, 7.0)  # side of a room, inclusive
# Rows with more rooms get narrower rooms, so a row (and a corridor along it) stays under ~18 m.
ROW_ROOM_WIDTH_MAX_M = {1: 7.0, 2: 7.0, 3: 5.5, 4: 4.5}
CORRIDOR_WIDTH_M = (1.6, 2.2)
CORRIDOR_ROOMS = (6, 8)  # houses with this many rooms (inclusive) may be built around a corridor
CORRIDOR_PROBABILITY = 0.7
ROW_OFFSET_M = 1.4  # neighbouring rows start up to this far apart along the row
DOOR_WIDTH_M = (1.0, 1.4)
DOOR_END_MARGIN_M = 0.3  # a doorway keeps this far from both ends of the shared wall segment
EXTRA_DOOR_PROBABILITY = 0.5  # chance of one door beyond the spanning tree (a loop)
GRID_M = 0.1  # room corners are multiples of this, so shared walls compare exactly after rounding
_DECIMALS = 6  # coordinates are rounded to this many decimals, to kill float noise in sums

# Landmarks: count per room (0..3) with these probabilities; corridors get at most one small one.
LANDMARK_COUNT_PROBS = (0.15, 0.35, 0.35, 0.15)
CORRIDOR_LANDMARK_PROB = 0.4
CORRIDOR_LANDMARK_MAX_HALF_M = 0.26  # only objects this small stand in corridors
DOOR_CLEARANCE_M = 1.0  # nothing within this depth in front of a doorway, on both sides
DOOR_SIDE_CLEARANCE_M = 0.3  # ... nor this far beyond the opening's ends along the wall
LANDMARK_SPACING_M = 0.8  # gap kept between two landmark footprints (Chebyshev)
WALL_GAP_M = (0.05, 0.25)  # gap between a landmark's footprint and the wall it stands by
CORNER_PROBABILITY = 0.4  # a landmark stands in a corner (else along one wall)
PLACEMENT_TRIES = 40


MESH_LANDMARKS: tuple[LandmarkKind, ...] = (
    LandmarkKind("office_desk", 0.8, 0.43, "office desk"),
    LandmarkKind("office_chair", 0.9, 0.28, "office chair"),
    LandmarkKind("barrel", 0.9, 0.32, "barrel"),
    LandmarkKind("medkit", 0.4, 0.23, "first aid kit"),
    LandmarkKind("potion", 0.5, 0.13, "potion bottle"),
    LandmarkKind("cone", 0.6, 0.2, "traffic cone"),
    LandmarkKind("duckie", 0.5, 0.28, "rubber duck"),
    LandmarkKind("tree_pine", 1.6, 0.4, "small pine tree"),
)
BOX_LANDMARK = LandmarkKind("box", 0.6, 0.3, "box")  # MiniWorld Box(color, size=0.6)
BALL_LANDMARK = LandmarkKind("ball", 0.5, 0.25, "ball")  # MiniWorld Ball(color, size=0.5)
LANDMARK_COLORS = ("red", "green", "blue", "purple", "yellow", "grey")

# MiniWorld texture name -> how an instruction says it. All load as <name>_1.png from miniworld/textures.
WALL_TEXTURES: dict[str, str] = {
    "brick_wall": "brick walls",
    "wood_planks": "dark wooden walls",
    "drywall": "plain white walls",
    "stucco": "stucco walls",
    "cinder_blocks": "cinder block walls",
    "concrete": "grey concrete walls",
    "marble": "marble walls",
    "metal_grill": "metal grill walls",
}
FLOOR_TEXTURES: dict[str, str] = {
    "wood": "a wooden floor",
    "floor_tiles_bw": "a checkered floor",
    "marble": "a marble floor",
    "asphalt": "an asphalt floor",
    "concrete_tiles": "a grey tiled floor",
    "cardboard": "a cardboard floor",
}
CEILING_TEXTURES = ("ceiling_tiles", "ceiling_tile_noborder")
# How a room is named: by its walls, by its floor, or by both (weights; only unambiguous ones are used).
DESCRIPTION_WEIGHTS = {"walls": 0.6, "floor": 0.25, "both": 0.15}


def plan_from_scene_id(scene_id: str) -> HousePlan:
    """The house a ``house/<seed>`` scene id names (the same plan every time).

    Raises:
        PlugnavError: ``scene_id`` is not ``house/<seed>`` with a non-negative integer seed.
    """
    body = scene_id[len(SCENE_PREFIX) :] if scene_id.startswith(SCENE_PREFIX) else ""
    if not body.isdigit() or not body.isascii():
        raise PlugnavError(
            f"scene_id {scene_id!r} is not an embedded house: expected '{SCENE_PREFIX}<seed>' with a "
            "non-negative integer seed, e.g. 'house/12' (Matterport scenes need the habitat backend)"
        )
    return make_plan(int(body))


# --- generation ---------------------------------------------------------------------------------------

_Rect = tuple[float, float, float, float]  # min_x, max_x, min_z, max_z


@dataclass(frozen=True)
class _Wall:
    """A wall segment two spaces share: at constant ``axis`` = ``at``, from ``lo`` to ``hi``."""

    a: int
    b: int
    axis: Literal["x", "z"]
    at: float
    lo: float
    hi: float


def make_plan(seed: int) -> HousePlan:
    """A procedurally generated house; the same ``seed`` always gives the same plan.

    Raises:
        ValueError: ``seed`` is negative.
    """
    if seed < 0:
        raise ValueError(f"house seed must be >= 0, got {seed}")
    rng = np.random.default_rng(seed)
    rects, kinds = _layout(rng)
    doorways = _doorways(rng, rects, kinds)
    rooms = _dress(rng, rects, kinds)
    landmarks = _landmarks(rng, rooms, doorways)
    return HousePlan(seed=seed, rooms=rooms, doorways=doorways, landmarks=landmarks, wall_height=WALL_HEIGHT_M)


def _r(value: float) -> float:
    return round(float(value), _DECIMALS)


def _grid(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A multiple of GRID_M in ``[lo, hi]``."""
    steps = np.arange(math.ceil(lo / GRID_M - 1e-9), math.floor(hi / GRID_M + 1e-9) + 1)
    return _r(rng.choice(steps) * GRID_M)


def _row(rng: np.random.Generator, count: int, x0: float, z_wall: float, side: int, depth: float | None) -> list[_Rect]:
    """``count`` rooms side by side along x from ``x0``, against the line ``z = z_wall``.

    ``side`` +1 puts them at ``z >= z_wall``, -1 at ``z <= z_wall``; ``depth`` None draws one per room.
    """
    rects = []
    x = x0
    for _ in range(count):
        width = _grid(rng, ROOM_SIDE_M[0], ROW_ROOM_WIDTH_MAX_M[count])
        d = depth if depth is not None else _grid(rng, *ROOM_SIDE_M)
        z_far = _r(z_wall + side * d)
        rects.append((x, _r(x + width), min(z_wall, z_far), max(z_wall, z_far)))
        x = _r(x + width)
    return rects


def _split(rng: np.random.Generator, total: int, parts: int) -> list[int]:
    """``total`` rooms into ``parts`` rows of 1..4 rooms (at least 2 per row when possible)."""
    while True:
        sizes = rng.multinomial(total - parts, [1.0 / parts] * parts) + 1
        if sizes.max() <= 4 and (total < 2 * parts or sizes.min() >= 2):
            return [int(s) for s in sizes]


RoomKind = Literal["room", "corridor"]


def _layout(rng: np.random.Generator) -> tuple[list[_Rect], list[RoomKind]]:
    """Room rectangles and kinds, before any transform: rows along x, stacked along z."""
    count = int(rng.integers(ROOM_COUNT[0], ROOM_COUNT[1] + 1))
    corridor = CORRIDOR_ROOMS[0] <= count <= CORRIDOR_ROOMS[1] and rng.random() < CORRIDOR_PROBABILITY

    def offset() -> float:
        return _grid(rng, -ROW_OFFSET_M, ROW_OFFSET_M)

    if corridor:
        below, above = _split(rng, count, 2)
        width = _grid(rng, *CORRIDOR_WIDTH_M)
        rects = _row(rng, below, 0.0, 0.0, -1, None) + _row(rng, above, offset(), width, +1, None)
        x_lo, x_hi = min(r[0] for r in rects), max(r[1] for r in rects)
        rects.append((x_lo, x_hi, 0.0, width))
        kinds: list[RoomKind] = ["room"] * count + ["corridor"]
    elif count >= 7:
        below, middle, above = _split(rng, count, 3)
        depth = _grid(rng, ROOM_SIDE_M[0], 6.0)
        rects = (
            _row(rng, below, offset(), 0.0, -1, None)
            + _row(rng, middle, 0.0, 0.0, +1, depth)
            + _row(rng, above, offset(), depth, +1, None)
        )
        kinds = ["room"] * count
    else:
        below, above = _split(rng, count, 2)
        rects = _row(rng, below, 0.0, 0.0, -1, None) + _row(rng, above, offset(), 0.0, +1, None)
        kinds = ["room"] * count
    return _transform(rng, rects), kinds


def _transform(rng: np.random.Generator, rects: list[_Rect]) -> list[_Rect]:
    """Randomly transpose and mirror the house, then move its corner to the origin."""
    if rng.random() < 0.5:
        rects = [(z0, z1, x0, x1) for x0, x1, z0, z1 in rects]
    if rng.random() < 0.5:
        rects = [(-x1, -x0, z0, z1) for x0, x1, z0, z1 in rects]
    if rng.random() < 0.5:
        rects = [(x0, x1, -z1, -z0) for x0, x1, z0, z1 in rects]
    dx = min(r[0] for r in rects)
    dz = min(r[2] for r in rects)
    return [(_r(x0 - dx), _r(x1 - dx), _r(z0 - dz), _r(z1 - dz)) for x0, x1, z0, z1 in rects]


def _shared_walls(rects: list[_Rect], min_length: float) -> list[_Wall]:
    """Wall segments at least ``min_length`` long that two rectangles share exactly."""
    walls = []
    for a, ra in enumerate(rects):
        for b in range(a + 1, len(rects)):
            rb = rects[b]
            for axis, (a0, a1, alo, ahi), (b0, b1, blo, bhi) in (
                ("x", (ra[0], ra[1], ra[2], ra[3]), (rb[0], rb[1], rb[2], rb[3])),
                ("z", (ra[2], ra[3], ra[0], ra[1]), (rb[2], rb[3], rb[0], rb[1])),
            ):
                at = a1 if abs(a1 - b0) < 1e-9 else a0 if abs(a0 - b1) < 1e-9 else None
                lo, hi = max(alo, blo), min(ahi, bhi)
                if at is not None and hi - lo >= min_length - 1e-9:
                    walls.append(_Wall(a, b, axis, at, lo, hi))
    return walls


def _doorways(rng: np.random.Generator, rects: list[_Rect], kinds: list[RoomKind]) -> tuple[Doorway, ...]:
    """A random spanning tree of doorways (corridor doors first when there is a corridor), maybe one more."""
    walls = _shared_walls(rects, DOOR_WIDTH_M[0] + 2 * DOOR_END_MARGIN_M)
    order = rng.permutation(len(walls))
    if "corridor" in kinds and rng.random() < 0.8:
        order = sorted(order, key=lambda i: "corridor" not in (kinds[walls[i].a], kinds[walls[i].b]))
    parent = list(range(len(rects)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    chosen, spare = [], []
    for i in order:
        ra, rb = root(walls[i].a), root(walls[i].b)
        if ra != rb:
            parent[ra] = rb
            chosen.append(walls[i])
        else:
            spare.append(walls[i])
    if len({root(i) for i in range(len(rects))}) != 1:
        raise AssertionError("house layout is not connected")  # rows always touch; a bug if reached
    if spare and rng.random() < EXTRA_DOOR_PROBABILITY:
        chosen.append(spare[int(rng.integers(len(spare)))])
    return tuple(_door(rng, wall) for wall in chosen)


def _door(rng: np.random.Generator, wall: _Wall) -> Doorway:
    room_width = wall.hi - wall.lo - 2 * DOOR_END_MARGIN_M
    width = _r(rng.uniform(DOOR_WIDTH_M[0], max(DOOR_WIDTH_M[0], min(DOOR_WIDTH_M[1], room_width))))
    lo = _r(
        rng.uniform(wall.lo + DOOR_END_MARGIN_M, max(wall.lo + DOOR_END_MARGIN_M, wall.hi - DOOR_END_MARGIN_M - width))
    )
    return Doorway(wall.a, wall.b, wall.axis, wall.at, lo, _r(lo + width), DOOR_HEIGHT_M)


def _dress(rng: np.random.Generator, rects: list[_Rect], kinds: list[RoomKind]) -> tuple[Room, ...]:
    """Textures (a distinct wall/floor pair per space) and an unambiguous description per space."""
    walls = list(rng.permutation(list(WALL_TEXTURES)))
    floors = list(rng.permutation(list(FLOOR_TEXTURES)))
    # i % 8 and i % 6 repeat together only every 24 spaces: the pairs are distinct.
    looks = [(str(walls[i % len(walls)]), str(floors[i % len(floors)])) for i in range(len(rects))]
    rooms = []
    for i, ((x0, x1, z0, z1), kind) in enumerate(zip(rects, kinds, strict=True)):
        wall, floor = looks[i]
        options = {"both": f"{WALL_TEXTURES[wall]} and {FLOOR_TEXTURES[floor]}"}
        if sum(w == wall for w, _ in looks) == 1:
            options["walls"] = WALL_TEXTURES[wall]
        if sum(f == floor for _, f in looks) == 1:
            options["floor"] = FLOOR_TEXTURES[floor]
        names = sorted(options)
        weights = np.array([DESCRIPTION_WEIGHTS[n] for n in names])
        pick = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        ceiling = str(rng.choice(CEILING_TEXTURES))
        description = f"the {kind} with {options[pick]}"
        rooms.append(Room(x0, x1, z0, z1, wall, floor, ceiling, description, kind))
    return tuple(rooms)


def _landmark_pool(rng: np.random.Generator) -> list[tuple[LandmarkKind, str | None]]:
    """Every kind of object once (meshes, coloured boxes and balls), in random order."""
    pool: list[tuple[LandmarkKind, str | None]] = [(k, None) for k in MESH_LANDMARKS]
    pool += [(BOX_LANDMARK, c) for c in LANDMARK_COLORS] + [(BALL_LANDMARK, c) for c in LANDMARK_COLORS]
    return [pool[i] for i in rng.permutation(len(pool))]


def _keep_out_zones(room: Room, doorways: tuple[Doorway, ...]) -> list[_Rect]:
    """The floor in front of each doorway of ``room`` that must stay clear."""
    zones = []
    for door in doorways:
        lo, hi = door.lo - DOOR_SIDE_CLEARANCE_M, door.hi + DOOR_SIDE_CLEARANCE_M
        near, far = door.at - DOOR_CLEARANCE_M, door.at + DOOR_CLEARANCE_M
        on_wall = door.at in ((room.min_x, room.max_x) if door.axis == "x" else (room.min_z, room.max_z))
        if not on_wall:
            continue
        zones.append((near, far, lo, hi) if door.axis == "x" else (lo, hi, near, far))
    return zones


def _overlaps(a: _Rect, b: _Rect) -> bool:
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]


def _landmarks(
    rng: np.random.Generator, rooms: tuple[Room, ...], doorways: tuple[Doorway, ...]
) -> tuple[Landmark, ...]:
    pool = _landmark_pool(rng)
    placed: list[Landmark] = []
    for index, room in enumerate(rooms):
        if room.kind == "corridor":
            count = int(rng.random() < CORRIDOR_LANDMARK_PROB)
            candidates = [p for p in pool if p[0].half_extent <= CORRIDOR_LANDMARK_MAX_HALF_M]
        else:
            count = int(rng.choice(len(LANDMARK_COUNT_PROBS), p=LANDMARK_COUNT_PROBS))
            candidates = pool
        zones = _keep_out_zones(room, tuple(d for d in doorways if index in (d.room_a, d.room_b)))
        in_room: list[Landmark] = []
        for kind, color in candidates[:count]:
            landmark = _place(rng, index, room, kind, color, zones, in_room)
            if landmark is not None:
                pool.remove((kind, color))
                in_room.append(landmark)
        placed += in_room
    return tuple(placed)


def _place(
    rng: np.random.Generator,
    index: int,
    room: Room,
    kind: LandmarkKind,
    color: str | None,
    zones: list[_Rect],
    others: list[Landmark],
) -> Landmark | None:
    """A spot by a wall or in a corner of ``room`` that keeps doorways and other objects clear."""
    h = kind.half_extent
    for _ in range(PLACEMENT_TRIES):
        gap_x, gap_z = rng.uniform(*WALL_GAP_M, size=2)
        x_side = room.min_x + gap_x + h if rng.random() < 0.5 else room.max_x - gap_x - h
        z_side = room.min_z + gap_z + h if rng.random() < 0.5 else room.max_z - gap_z - h
        x_any = rng.uniform(room.min_x + WALL_GAP_M[0] + h, room.max_x - WALL_GAP_M[0] - h)
        z_any = rng.uniform(room.min_z + WALL_GAP_M[0] + h, room.max_z - WALL_GAP_M[0] - h)
        if rng.random() < CORNER_PROBABILITY:
            x, z = x_side, z_side
        elif rng.random() < 0.5:
            x, z = x_side, z_any
        else:
            x, z = x_any, z_side
        footprint = (x - h, x + h, z - h, z + h)
        if any(_overlaps(footprint, zone) for zone in zones):
            continue
        if any(max(abs(x - o.x), abs(z - o.z)) - h - o.half_extent < LANDMARK_SPACING_M for o in others):
            continue
        yaw = float(rng.integers(4)) * (math.pi / 2)
        noun = kind.noun if color is None else f"{color} {kind.noun}"
        return Landmark(kind.kind, color, index, _r(x), _r(z), h, kind.height, yaw, f"the {noun}")
    return None
