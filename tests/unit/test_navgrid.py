"""NavGrid: exact free space, and geodesics within 1 % or 5 cm of hand-computed shortest paths."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from plugnav.sim.house.layout import make_plan
from plugnav.sim.house.navgrid import NavGrid
from plugnav.sim.house.plan import Doorway, HousePlan, Landmark, Room

R = 0.1  # the default agent radius


def _room(x0: float, x1: float, z0: float, z1: float, name: str) -> Room:
    return Room(x0, x1, z0, z1, "brick_wall", "wood", "ceiling_tiles", f"the room with {name}")


def _box(x: float, z: float, half: float, room: int = 0) -> Landmark:
    return Landmark("box", "red", room, x, z, half, 0.6, 0.0, "the red box")


def _two_rooms(doors: bool = True, landmarks: tuple[Landmark, ...] = ()) -> HousePlan:
    """Rooms [0,4]x[0,4] and [4,8]x[0,4]; a doorway in the shared wall x = 4 from z = 1.5 to 2.5."""
    rooms = (_room(0, 4, 0, 4, "a"), _room(4, 8, 0, 4, "b"))
    door = Doorway(0, 1, "x", 4.0, 1.5, 2.5, 2.1)
    return HousePlan(seed=0, rooms=rooms, doorways=(door,) if doors else (), landmarks=landmarks)


def _tolerance(exact: float) -> float:
    return max(0.05, 0.01 * exact)


def _around_disc(a: tuple[float, float], b: tuple[float, float], centre: tuple[float, float], r: float) -> float:
    """Shortest length from a to b wrapping the far side of a disc (tangent, arc, tangent), for a blocked line."""
    va = np.subtract(a, centre)
    vb = np.subtract(b, centre)
    da, db = np.linalg.norm(va), np.linalg.norm(vb)
    sweep = 2 * math.pi - math.acos(np.dot(va, vb) / (da * db))  # the long way round: the wall blocks the short
    arc = sweep - math.acos(r / da) - math.acos(r / db)
    return math.sqrt(da * da - r * r) + math.sqrt(db * db - r * r) + r * arc


def test_straight_line_in_a_room_is_the_euclidean_distance() -> None:
    grid = NavGrid(_two_rooms())
    for a, b in [((0.5, 0, 0.5), (3.5, 0, 3.5)), ((1.0, 0, 3.8), (3.0, 0, 0.2)), ((0.2, 0, 2.0), (3.8, 0, 2.0))]:
        exact = math.dist((a[0], a[2]), (b[0], b[2]))
        assert grid.geodesic_distance(a, b) == pytest.approx(exact, abs=1e-9)
        assert grid.shortest_path(a, b) == [a, b]


def test_path_around_a_doorway_jamb_matches_the_exact_length() -> None:
    grid = NavGrid(_two_rooms())
    # Both points sit above the opening's top end (4, 2.5): the path dips under the jamb, hugging it.
    for a, b in [((3.0, 0, 3.5), (5.0, 0, 3.5)), ((2.0, 0, 3.0), (7.5, 0, 3.8)), ((3.7, 0, 3.9), (4.3, 0, 2.8))]:
        exact = _around_disc((a[0], a[2]), (b[0], b[2]), (4.0, 2.5), R)
        got = grid.geodesic_distance(a, b)
        assert got >= exact - 1e-9  # the octagon never cuts the corner
        assert got - exact <= _tolerance(exact)
        path = grid.shortest_path(a, b)
        assert sum(math.dist((p[0], p[2]), (q[0], q[2])) for p, q in pairwise(path)) == pytest.approx(got)


def test_straight_through_a_doorway() -> None:
    grid = NavGrid(_two_rooms())
    a, b = (1.0, 0, 2.2), (7.0, 0, 1.8)
    assert grid.geodesic_distance(a, b) == pytest.approx(math.dist((1.0, 2.2), (7.0, 1.8)), abs=1e-9)


def test_path_around_a_box_matches_the_exact_length() -> None:
    # A 0.6 m box in the middle of the room; going from one side to the other wraps two rounded corners.
    grid = NavGrid(_two_rooms(landmarks=(_box(2.0, 2.0, 0.3),)))
    a, b = (1.0, 0, 2.0), (3.0, 0, 2.0)
    to_corner = math.dist((1.0, 2.0), (1.7, 2.3))
    tangent = math.sqrt(to_corner**2 - R * R)
    arc = math.atan2(0.3, 0.7) + math.asin(R / to_corner)  # turn from the tangent onto the box's top face
    exact = 2 * (tangent + R * arc) + 0.6
    got = grid.geodesic_distance(a, b)
    assert exact - 1e-9 <= got <= exact + _tolerance(exact)


def test_unreachable_gives_inf_and_empty_path() -> None:
    grid = NavGrid(_two_rooms(doors=False))
    a, b = (1.0, 0, 1.0), (7.0, 0, 1.0)
    assert grid.geodesic_distance(a, b) == math.inf
    assert grid.shortest_path(a, b) == []
    outside = (20.0, 0, 20.0)  # nowhere near free space: not snapped
    assert NavGrid(_two_rooms()).geodesic_distance(a, outside) == math.inf


def test_a_point_inside_an_object_is_snapped_to_the_nearest_free_point() -> None:
    grid = NavGrid(_two_rooms(landmarks=(_box(2.0, 2.0, 0.2),)))
    inside = (2.0, 0, 2.25)  # in the box, 0.05 m from its top face: free space starts 0.15 m away
    snapped = grid.nearest_free(inside[0], inside[2])
    assert snapped is not None and snapped[1] == pytest.approx(2.3, abs=0.011) and snapped[0] == pytest.approx(2.0)
    path = grid.shortest_path((2.0, 0, 3.5), inside)
    assert path[-1] == (snapped[0], 0.0, snapped[1])
    assert grid.geodesic_distance((2.0, 0, 3.5), inside) == pytest.approx(3.5 - snapped[1], abs=1e-6)
    assert grid.nearest_free(2.0, 2.0, max_dist=0.2) is None


def test_is_free_near_walls_objects_doorways_and_outside() -> None:
    grid = NavGrid(_two_rooms(landmarks=(_box(2.0, 2.0, 0.3),)))
    assert grid.is_free(0.1 + 1e-6, 1.0) and not grid.is_free(0.1 - 1e-3, 1.0)  # west wall
    assert grid.is_free(3.9, 1.0) and not grid.is_free(3.95, 1.0)  # the shared wall beside the door
    assert grid.is_free(4.0, 2.0)  # in the doorway, on the wall line
    assert not grid.is_free(4.0, 2.45) and not grid.is_free(4.0, 1.55)  # too close to a jamb
    assert grid.is_free(2.0, 2.3 + R + 1e-6) and not grid.is_free(2.0, 2.3 + R - 1e-3)  # box face
    corner = 2.3 + R / math.sqrt(2)  # the inflated box corner is round
    assert grid.is_free(corner + 1e-3, corner + 1e-3) and not grid.is_free(corner - 1e-3, corner - 1e-3)
    assert grid.is_free(2.3 + R - 1e-3, 2.3 + R - 1e-3)  # inside the square grown by R, outside the rounded one
    assert not grid.is_free(-1.0, 1.0) and not grid.is_free(9.0, 1.0)  # outside the house
    mask = grid.free_mask(np.array([1.0, 2.0, -1.0]), np.array([1.0, 2.0, 1.0]))
    assert mask.tolist() == [True, False, False]


def test_segment_free() -> None:
    grid = NavGrid(_two_rooms())
    assert grid.segment_free(1.0, 2.0, 7.0, 2.0)  # through the doorway
    assert not grid.segment_free(1.0, 3.5, 7.0, 3.5)  # through the wall
    assert not grid.segment_free(3.5, 2.55, 4.5, 2.55)  # grazes the jamb closer than the radius


@pytest.mark.parametrize("seed", [0, 5, 11, 23])
def test_paths_in_generated_houses_are_free_and_consistent(seed: int) -> None:
    plan = make_plan(seed)
    grid = NavGrid(plan)
    rng = np.random.default_rng(seed)
    x0, x1, z0, z1 = plan.bounds()
    points = []
    while len(points) < 12:
        x, z = rng.uniform(x0, x1), rng.uniform(z0, z1)
        if grid.is_free(x, z):
            points.append((x, 0.0, z))
    goal = points[0]
    for start in points[1:]:
        path = grid.shortest_path(start, goal)
        distance = grid.geodesic_distance(start, goal)
        assert path[0] == start and path[-1] == goal
        assert all(p[1] == 0.0 for p in path)
        assert sum(math.dist((p[0], p[2]), (q[0], q[2])) for p, q in pairwise(path)) == pytest.approx(distance)
        assert distance >= math.dist((start[0], start[2]), (goal[0], goal[2])) - 1e-9
        assert grid.geodesic_distance(goal, start) == pytest.approx(distance, abs=1e-6)  # symmetric
        for p, q in pairwise(path):
            assert grid.is_free(p[0], p[2])
            assert grid.segment_free(p[0], p[2], q[0], q[2])
            t = np.linspace(0.0, 1.0, 50)
            assert grid.free_mask(p[0] + t * (q[0] - p[0]), p[2] + t * (q[2] - p[2])).all()


def test_radius_changes_free_space() -> None:
    wide = NavGrid(_two_rooms(), radius_m=0.4)
    assert not wide.is_free(0.3, 1.0) and wide.is_free(0.45, 1.0)
    with pytest.raises(ValueError, match="radius_m"):
        NavGrid(_two_rooms(), radius_m=0.0)
