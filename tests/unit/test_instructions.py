"""Route instructions: turn directions in Habitat's convention, named landmarks near the route, length."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from plugnav.sim.house.instructions import (
    WORDS,
    door_crossings,
    landmark_distance,
    make_instruction,
    terse_room_name,
    turn_between,
)
from plugnav.sim.house.layout import make_plan
from plugnav.sim.house.navgrid import NavGrid
from plugnav.sim.house.plan import Doorway, HousePlan, Landmark, Room

MENTION_LIMIT_M = 1.5  # every landmark named (other than the goal) is this close to the path


@pytest.mark.parametrize(
    ("yaw_deg", "direction", "expected"),
    [
        (0, (1.0, 0.0), "right"),  # facing -Z, +X is on the right
        (0, (-1.0, 0.0), "left"),
        (0, (0.1, -1.0), "straight"),
        (0, (0.0, 1.0), "around"),
        (90, (0.0, -1.0), "right"),  # facing -X (a left turn from yaw 0), -Z is on the right
        (90, (0.0, 1.0), "left"),
        (-90, (0.0, 1.0), "right"),  # facing +X, +Z is on the right
        (180, (0.3, 1.0), "straight"),  # facing +Z
    ],
)
def test_turn_direction_follows_habitat_yaw(yaw_deg: float, direction: tuple[float, float], expected: str) -> None:
    yaw = math.radians(yaw_deg)
    heading = (-math.sin(yaw), -math.cos(yaw))
    assert turn_between(heading, direction) == expected


def test_a_left_turn_adds_yaw() -> None:
    """Turning left by 90 degrees from any heading makes the new heading "left" of the old one."""
    for yaw in np.linspace(-math.pi, math.pi, 13):
        old = (-math.sin(yaw), -math.cos(yaw))
        new = (-math.sin(yaw + math.pi / 2), -math.cos(yaw + math.pi / 2))
        assert turn_between(old, new) == "left" and turn_between(new, old) == "right"


def _l_house() -> HousePlan:
    """A [0,4]x[0,4] -> B [4,8]x[0,4] (door in x = 4) -> C [4,8]x[4,8] (door in z = 4 at x 6..7)."""

    def room(x0: float, x1: float, z0: float, z1: float, looks: str) -> Room:
        return Room(x0, x1, z0, z1, "brick_wall", "wood", "ceiling_tiles", f"the room with {looks}")

    rooms = (room(0, 4, 0, 4, "brick walls"), room(4, 8, 0, 4, "marble walls"), room(4, 8, 4, 8, "stucco walls"))
    doors = (Doorway(0, 1, "x", 4.0, 1.5, 2.5, 2.1), Doorway(1, 2, "z", 4.0, 6.0, 7.0, 2.1))
    marks = (
        Landmark("barrel", None, 2, 7.4, 7.4, 0.32, 0.9, 0.0, "the barrel"),
        Landmark("box", "red", 1, 5.0, 1.0, 0.3, 0.6, 0.0, "the red box"),
        Landmark("cone", None, 0, 0.5, 0.5, 0.2, 0.6, 0.0, "the traffic cone"),
    )
    return HousePlan(seed=0, rooms=rooms, doorways=doors, landmarks=marks)


def test_hand_made_route_turns_rooms_and_stop() -> None:
    plan = _l_house()
    path = NavGrid(plan).shortest_path((1.0, 0.0, 2.0), (7.4, 0.0, 6.7))
    facing_plus_x = -math.pi / 2
    for seed in range(20):
        instruction = make_instruction(plan, path, facing_plus_x, 0, seed)
        assert instruction.rooms == (0, 1, 2)
        # Straight to the first door; through it (+X) the next door lies ahead-right (+Z); then on ahead.
        assert instruction.turns == ("straight", "right", "straight")
        assert instruction.landmarks[-1] == 0
        text = instruction.text
        assert "the barrel" in text and "the traffic cone" not in text
        assert text.index("marble walls") < text.index("stucco walls")
        assert " left" not in text.lower()
        assert 15 <= len(text.split()) <= 60
    facing_minus_x = math.pi / 2
    assert make_instruction(plan, path, facing_minus_x, 0, 0).turns[0] == "around"
    facing_minus_z = 0.0
    assert make_instruction(plan, path, facing_minus_z, 0, 0).turns[0] == "right"


def test_phrasing_depends_on_the_seed_only() -> None:
    plan = _l_house()
    path = NavGrid(plan).shortest_path((1.0, 0.0, 2.0), (7.4, 0.0, 6.7))
    texts = {make_instruction(plan, path, 0.0, 0, seed).text for seed in range(30)}
    assert len(texts) > 5
    assert make_instruction(plan, path, 0.0, 0, 3) == make_instruction(plan, path, 0.0, 0, 3)


def test_door_crossings_in_order() -> None:
    plan = _l_house()
    path = NavGrid(plan).shortest_path((1.0, 0.0, 2.0), (7.4, 0.0, 6.7))
    crossings = door_crossings(plan, path)
    assert [c.door for c in crossings] == [0, 1]
    assert [(c.src, c.dst) for c in crossings] == [(0, 1), (1, 2)]
    assert crossings[0].normal == (1.0, 0.0) and crossings[1].normal == (0.0, 1.0)
    back = door_crossings(plan, path[::-1])
    assert [(c.src, c.dst) for c in back] == [(2, 1), (1, 0)]


def _routes(seeds: range) -> list[tuple[HousePlan, list, int, float, int]]:
    """Random routes in generated houses: (plan, path, goal landmark, start yaw, seed)."""
    out = []
    for seed in seeds:
        plan = make_plan(seed)
        grid = NavGrid(plan)
        rng = np.random.default_rng(seed)
        x0, x1, z0, z1 = plan.bounds()
        for _ in range(8):
            mark = int(rng.integers(len(plan.landmarks)))
            m = plan.landmarks[mark]
            goal = grid.nearest_free(m.x + m.half_extent + 0.4, m.z, 0.6) or grid.nearest_free(
                m.x - m.half_extent - 0.4, m.z, 0.6
            )
            x, z = rng.uniform(x0, x1), rng.uniform(z0, z1)
            if goal is None or not grid.is_free(x, z):
                continue
            path = grid.shortest_path((x, 0.0, z), (goal[0], 0.0, goal[1]))
            if path and len(door_crossings(plan, path)) <= 4:
                out.append((plan, path, mark, float(rng.uniform(-math.pi, math.pi)), seed))
    return out


def test_named_landmarks_are_near_the_route_and_lengths_fit() -> None:
    routes = _routes(range(30))
    assert len(routes) > 110
    passed = 0
    for plan, path, mark, yaw, seed in routes:
        instruction = make_instruction(plan, path, yaw, mark, seed)
        words = len(instruction.text.split())
        assert 15 <= words <= 60, instruction.text
        assert instruction.landmarks[-1] == mark
        dense = np.concatenate(
            [np.linspace((p[0], p[2]), (q[0], q[2]), 40) for p, q in pairwise(path)] + [[(path[0][0], path[0][2])]]
        )
        for index in instruction.landmarks[:-1]:
            passed += 1
            assert landmark_distance(plan, index, dense).min() <= MENTION_LIMIT_M
            assert plan.landmarks[index].description in instruction.text
        assert plan.landmarks[mark].description in instruction.text
        named = {m.description for m in plan.landmarks if m.description in instruction.text}
        assert named == {plan.landmarks[i].description for i in instruction.landmarks}
        for room in {instruction.rooms[1], instruction.rooms[-1]} if len(instruction.rooms) > 1 else ():
            # The first room entered and the goal's are always named; rooms between may go unnamed.
            names = (plan.rooms[room].description, terse_room_name(plan, room))
            assert any(name in instruction.text for name in names), instruction.text
    assert passed > 10  # the "passing" clauses do occur


def test_lengths_follow_r2rs_distribution() -> None:
    routes = _routes(range(30))
    words = sorted(
        len(make_instruction(plan, path, yaw, mark, seed).text.split()) for plan, path, mark, yaw, seed in routes
    )
    median, p90 = words[len(words) // 2], words[int(0.9 * len(words))]
    assert 14 <= median <= 32  # R2R val_unseen: median 24, most between 14 and 41
    assert p90 <= 45
    assert words[0] >= WORDS[0] and words[-1] <= WORDS[1]
