"""House plans: determinism, serialisation, geometry MiniWorld can build, looks and landmarks."""

from __future__ import annotations

import itertools
import json
import math

import pytest

from plugnav.errors import PlugnavError
from plugnav.sim.house.layout import (
    CEILING_TEXTURES,
    DOOR_CLEARANCE_M,
    FLOOR_TEXTURES,
    WALL_TEXTURES,
    make_plan,
    plan_from_scene_id,
)
from plugnav.sim.house.navgrid import NavGrid
from plugnav.sim.house.plan import HousePlan

SEEDS = range(60)


@pytest.fixture(scope="module")
def plans() -> list[HousePlan]:
    return [make_plan(seed) for seed in SEEDS]


def test_same_seed_same_plan_and_different_seeds_differ() -> None:
    assert make_plan(7) == make_plan(7)
    assert make_plan(7) != make_plan(8)


def test_json_round_trip(plans: list[HousePlan]) -> None:
    for plan in plans:
        assert HousePlan.from_dict(json.loads(json.dumps(plan.to_dict()))) == plan


def test_scene_id_resolves_back_to_the_plan() -> None:
    plan = make_plan(42)
    assert plan.scene_id == "house/42"
    assert plan_from_scene_id(plan.scene_id) == plan


@pytest.mark.parametrize("bad", ["mp3d/abc/abc.glb", "house/", "house/-1", "house/1.5", "house/x", "house/١"])
def test_scene_id_of_another_kind_is_a_clear_error(bad: str) -> None:
    with pytest.raises(PlugnavError, match="house/<seed>"):
        plan_from_scene_id(bad)


def test_room_counts_sizes_and_corridors(plans: list[HousePlan]) -> None:
    corridors = 0
    for plan in plans:
        rooms = [r for r in plan.rooms if r.kind == "room"]
        assert 4 <= len(rooms) <= 9
        for room in rooms:
            assert 3.0 - 1e-9 <= room.max_x - room.min_x <= 7.0 + 1e-9
            assert 3.0 - 1e-9 <= room.max_z - room.min_z <= 7.0 + 1e-9
        for room in plan.rooms:
            if room.kind == "corridor":
                corridors += 1
                assert 1.6 - 1e-9 <= min(room.max_x - room.min_x, room.max_z - room.min_z) <= 2.2 + 1e-9
        assert math.isclose(plan.wall_height, 2.7)
    assert corridors > 0


def test_rooms_do_not_overlap(plans: list[HousePlan]) -> None:
    for plan in plans:
        for a, b in itertools.combinations(plan.rooms, 2):
            overlap_x = min(a.max_x, b.max_x) - max(a.min_x, b.min_x)
            overlap_z = min(a.max_z, b.max_z) - max(a.min_z, b.min_z)
            assert overlap_x <= 1e-9 or overlap_z <= 1e-9


def test_doorways_lie_inside_a_wall_both_rooms_share(plans: list[HousePlan]) -> None:
    for plan in plans:
        for door in plan.doorways:
            assert 1.0 - 1e-6 <= door.hi - door.lo <= 1.4 + 1e-6
            a, b = plan.rooms[door.room_a], plan.rooms[door.room_b]
            if door.axis == "x":
                assert door.at in (a.min_x, a.max_x) and door.at in (b.min_x, b.max_x)
                spans = [(a.min_z, a.max_z), (b.min_z, b.max_z)]
            else:
                assert door.at in (a.min_z, a.max_z) and door.at in (b.min_z, b.max_z)
                spans = [(a.min_x, a.max_x), (b.min_x, b.max_x)]
            for lo, hi in spans:
                assert door.lo >= lo + 0.3 - 1e-6 and door.hi <= hi - 0.3 + 1e-6


def test_room_graph_is_connected(plans: list[HousePlan]) -> None:
    for plan in plans:
        reached, frontier = {0}, [0]
        while frontier:
            room = frontier.pop()
            for door in plan.doorways_of(room):
                other = door.room_b if door.room_a == room else door.room_a
                if other not in reached:
                    reached.add(other)
                    frontier.append(other)
        assert reached == set(range(len(plan.rooms)))
        assert len(plan.rooms) - 1 <= len(plan.doorways) <= len(plan.rooms)


def test_every_room_has_a_distinct_look_and_a_unique_description(plans: list[HousePlan]) -> None:
    for plan in plans:
        looks = [(r.wall_texture, r.floor_texture) for r in plan.rooms]
        assert len(set(looks)) == len(looks)
        descriptions = [r.description for r in plan.rooms]
        assert len(set(descriptions)) == len(descriptions)
        for room in plan.rooms:
            assert room.wall_texture in WALL_TEXTURES and room.floor_texture in FLOOR_TEXTURES
            assert room.ceil_texture in CEILING_TEXTURES
            assert room.description.startswith(f"the {room.kind} with ")
            # A description that names only the walls (or only the floor) must be unambiguous.
            others = [r for r in plan.rooms if r is not room]
            if WALL_TEXTURES[room.wall_texture] in room.description and " and " not in room.description:
                assert all(r.wall_texture != room.wall_texture for r in others)
            if FLOOR_TEXTURES[room.floor_texture] in room.description and " and " not in room.description:
                assert all(r.floor_texture != room.floor_texture for r in others)


def test_landmarks_stand_inside_their_room_clear_of_doorways_and_each_other(plans: list[HousePlan]) -> None:
    for plan in plans:
        assert len({m.description for m in plan.landmarks}) == len(plan.landmarks)
        for index, room in enumerate(plan.rooms):
            marks = [plan.landmarks[i] for i in plan.landmarks_in(index)]
            assert len(marks) <= (3 if room.kind == "room" else 1)
            for m in marks:
                h = m.half_extent
                assert room.min_x < m.x - h and m.x + h < room.max_x
                assert room.min_z < m.z - h and m.z + h < room.max_z
                for door in plan.doorways_of(index):
                    cx, cz = door.center
                    half_w = 0.5 * (door.hi - door.lo)
                    along = abs((m.z if door.axis == "x" else m.x) - (cz if door.axis == "x" else cx)) - h
                    across = abs((m.x if door.axis == "x" else m.z) - door.at) - h
                    assert along >= half_w + 0.3 - 1e-6 or across >= DOOR_CLEARANCE_M - 1e-6
            for a, b in itertools.combinations(marks, 2):
                gap = max(abs(a.x - b.x), abs(a.z - b.z)) - a.half_extent - b.half_extent
                assert gap >= 0.8 - 1e-6
    assert sum(len(p.landmarks) for p in plans) > 4 * len(plans)


def test_every_doorway_is_reachable_from_every_other(plans: list[HousePlan]) -> None:
    """Landmarks never cut a room: the agent can walk between all doorways (and so through every room)."""
    for plan in plans:
        grid = NavGrid(plan)
        centres = [(d.center[0], 0.0, d.center[1]) for d in plan.doorways]
        for centre in centres:
            assert grid.is_free(centre[0], centre[2])
        for centre in centres[1:]:
            assert math.isfinite(grid.geodesic_distance(centres[0], centre))
