"""draw_map: rooms, doorways, the episode's start, goal and success circle, and extra paths land where they should."""

from __future__ import annotations

import math

import numpy as np

from plugnav.core import Episode
from plugnav.geometry import yaw_to_quaternion
from plugnav.sim.house.drawing import GOAL, MARGIN_M, PATH_COLORS, ROOM_FILLS, START, WALL, MapPath, draw_map
from plugnav.sim.house.plan import Doorway, HousePlan, Landmark, Room

PLAN = HousePlan(
    seed=0,
    rooms=(
        Room(0.0, 4.0, 0.0, 4.0, "brick_wall", "wood", "ceiling_tiles", "the room with brick walls"),
        Room(4.0, 9.0, 0.0, 4.0, "drywall", "marble", "ceiling_tiles", "the room with white walls"),
    ),
    doorways=(Doorway(0, 1, "x", 4.0, 1.5, 2.7, 2.1),),
    landmarks=(Landmark("box", "red", 0, 1.0, 3.0, 0.25, 0.5, 0.0, "the red box"),),
)
EPISODE = Episode("0", PLAN.scene_id, "go", (2.0, 0.0, 2.0), yaw_to_quaternion(-math.pi / 2), (7.0, 0.0, 1.0))
SIZE = 600


def pixel(image: np.ndarray, x: float, z: float) -> tuple[int, int, int]:
    scale = SIZE / (9.0 + 2 * MARGIN_M)
    return tuple(image[round((z + MARGIN_M) * scale), round((x + MARGIN_M) * scale)])


def test_map_shows_rooms_walls_and_doorway() -> None:
    image = np.asarray(draw_map(PLAN, size=SIZE))
    assert pixel(image, 0.5, 0.5) == ROOM_FILLS[0]
    assert pixel(image, 8.5, 0.5) == ROOM_FILLS[1]
    assert pixel(image, 4.0, 0.5) == WALL  # the shared wall ...
    assert pixel(image, 4.0, 2.1) != WALL  # ... open at the doorway
    assert pixel(image, 1.0, 3.0) == (220, 40, 40)  # the red box


def test_map_shows_the_episode_and_paths() -> None:
    path = MapPath(((2.0, 0.0, 3.5), (8.0, 0.0, 3.5)))
    image = np.asarray(draw_map(PLAN, episode=EPISODE, paths=(path,), size=SIZE))
    assert pixel(image, 2.0, 2.0) == START
    assert pixel(image, 2.5, 2.0) == START  # the heading arrow points along +x (yaw -pi/2)
    assert pixel(image, 1.5, 2.0) != START
    assert pixel(image, 7.0, 1.0) == GOAL
    assert pixel(image, 4.0, 1.0) == GOAL  # on the 3 m success circle
    assert pixel(image, 5.0, 3.5) == PATH_COLORS[0]
