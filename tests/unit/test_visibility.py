"""Portal culling: the rooms drawn include every room a camera ray can reach through doorways."""

from __future__ import annotations

import math
import random

from plugnav.sim.house.layout import make_plan
from plugnav.sim.house.plan import Doorway, HousePlan, Room
from plugnav.sim.house.visibility import visible_rooms

HALF_90 = math.radians(45.0)
EAST, NORTH, WEST = -math.pi / 2, 0.0, math.pi / 2  # Habitat yaws facing +x, -z, -x


def two_rooms() -> HousePlan:
    rooms = (
        Room(0.0, 4.0, 0.0, 4.0, "brick_wall", "wood", "ceiling_tiles", "the room with brick walls"),
        Room(4.0, 9.0, 0.0, 4.0, "drywall", "wood", "ceiling_tiles", "the room with white walls"),
    )
    return HousePlan(seed=0, rooms=rooms, doorways=(Doorway(0, 1, "x", 4.0, 1.5, 2.7, 2.1),), landmarks=())


def test_the_next_room_is_seen_only_through_its_doorway() -> None:
    plan = two_rooms()
    assert visible_rooms(plan, 2.0, 2.0, EAST, HALF_90) == [0, 1]
    assert visible_rooms(plan, 2.0, 2.0, WEST, HALF_90) == [0]
    assert visible_rooms(plan, 1.0, 3.5, NORTH, HALF_90) == [0]  # the door is 56-75 deg to the right
    assert visible_rooms(plan, 1.0, 3.5, NORTH, math.radians(80.0)) == [0, 1]


def test_a_camera_in_a_doorway_sees_both_rooms() -> None:
    assert visible_rooms(two_rooms(), 4.0, 2.0, NORTH, HALF_90) == [0, 1]


def test_outside_every_room_everything_is_drawn() -> None:
    assert visible_rooms(two_rooms(), -5.0, -5.0, NORTH, HALF_90) == [0, 1]


def rooms_hit_by_ray(plan: HousePlan, x: float, z: float, angle: float, step: float = 0.01) -> set[int]:
    """March a floor ray, passing from room to room only through doorway openings."""
    dx, dz = math.cos(angle), math.sin(angle)
    current = plan.room_at(x, z)
    hit = {current}
    for _ in range(4000):
        nx, nz = x + dx * step, z + dz * step
        r = plan.rooms[current]
        if not (r.min_x <= nx <= r.max_x and r.min_z <= nz <= r.max_z):
            for door in plan.doorways:
                if current not in (door.room_a, door.room_b):
                    continue
                along, across = (nz, nx) if door.axis == "x" else (nx, nz)
                if door.lo <= along <= door.hi and abs(across - door.at) <= step:
                    current = door.room_b if door.room_a == current else door.room_a
                    break
            else:
                return hit  # a wall
            hit.add(current)
        x, z = nx, nz
    return hit


def test_every_room_a_ray_reaches_is_drawn() -> None:
    rng = random.Random(0)
    for seed in range(6):
        plan = make_plan(seed)
        for _ in range(25):
            room = plan.rooms[rng.randrange(len(plan.rooms))]
            x = rng.uniform(room.min_x + 0.1, room.max_x - 0.1)
            z = rng.uniform(room.min_z + 0.1, room.max_z - 0.1)
            yaw = rng.uniform(-math.pi, math.pi)
            drawn = set(visible_rooms(plan, x, z, yaw, HALF_90))
            fx, fz = -math.sin(yaw), -math.cos(yaw)
            view = math.atan2(fz, fx)  # the view direction as an angle in the (x, z) plane
            for k in range(61):
                angle = view - HALF_90 + k * (2 * HALF_90 / 60)
                missing = rooms_hit_by_ray(plan, x, z, angle) - drawn
                assert not missing, f"house {seed}: rooms {missing} visible from ({x:.2f}, {z:.2f}) yaw {yaw:.2f}"
