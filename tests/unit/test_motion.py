"""The embedded simulator's motion model: exact steps and turns, sliding along blocking surfaces."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.hypothesis_profiles import examples

from plugnav.sim.house.motion import Heading, forward_delta, slide_move

RADIUS = 0.1
ROOM = (0.0, 4.0, 0.0, 3.0)  # min_x, max_x, min_z, max_z of a room with a 0.6 m box at (2, 1.5)
BOX = (2.0, 1.5, 0.3)


def room_with_box(x: float, z: float) -> bool:
    """Free space of ROOM inflated by RADIUS, minus the inflated box footprint."""
    min_x, max_x, min_z, max_z = ROOM
    inside = min_x + RADIUS <= x <= max_x - RADIUS and min_z + RADIUS <= z <= max_z - RADIUS
    bx, bz, half = BOX
    in_box = abs(x - bx) < half + RADIUS and abs(z - bz) < half + RADIUS
    return inside and not in_box


def test_free_move_is_exact() -> None:
    dx, dz = forward_delta(math.radians(30.0), 0.25)
    result = slide_move(room_with_box, 1.0, 2.5, dx, dz)
    assert not result.collided
    assert math.hypot(result.x - 1.0, result.z - 2.5) == pytest.approx(0.25, abs=1e-12)
    assert result.x == pytest.approx(1.0 - 0.25 * math.sin(math.radians(30.0)), abs=1e-12)


def test_forward_delta_follows_habitat_yaw() -> None:
    assert forward_delta(0.0, 1.0) == pytest.approx((0.0, -1.0))  # yaw 0 looks along -Z
    assert forward_delta(math.pi / 2, 1.0) == pytest.approx((-1.0, 0.0))  # a left turn faces -X


def test_step_into_wall_at_30_degrees_slides_along_it() -> None:
    # Heading 30 degrees off the wall z = 0 (free space starts at z = RADIUS), moving toward -z and +x.
    angle = math.radians(30.0)
    dx, dz = 0.25 * math.cos(angle), -0.25 * math.sin(angle)
    start = (1.0, RADIUS + 0.05)
    result = slide_move(room_with_box, *start, dx, dz)
    assert result.collided
    assert room_with_box(result.x, result.z)
    assert result.z >= RADIUS  # never through the wall
    assert result.x - start[0] == pytest.approx(dx, abs=1e-9)  # the along-wall component is kept in full
    assert result.z < start[1]  # it got closer before sliding


def test_head_on_into_wall_stops_at_it() -> None:
    result = slide_move(room_with_box, 1.0, RADIUS + 0.05, 0.0, -0.25)
    assert result.collided
    assert room_with_box(result.x, result.z)
    assert result.x == 1.0
    assert RADIUS <= result.z <= RADIUS + 0.02 + 1e-9  # within a sub-step of the boundary


def test_never_enters_an_object() -> None:
    bx, bz, half = BOX
    start = (bx - half - RADIUS - 0.01, bz + 0.05)
    angle = math.radians(20.0)  # toward +x, mostly into the box face at x = bx - half
    result = slide_move(room_with_box, *start, 0.5 * math.cos(angle), 0.5 * math.sin(angle))
    assert result.collided
    assert room_with_box(result.x, result.z)
    assert result.x < bx - half - RADIUS + 1e-9
    assert result.z > start[1]  # slid along the face


def test_thin_wall_is_not_tunnelled() -> None:
    def with_thin_wall(x: float, z: float) -> bool:
        return abs(x - 1.0) > 0.025  # a 5 cm band of blocked space

    result = slide_move(with_thin_wall, 0.9, 0.0, 0.25, 0.0)
    assert result.collided
    assert result.x < 1.0


def test_no_free_neighbour_means_no_move() -> None:
    result = slide_move(lambda x, z: x == 0.0 and z == 0.0, 0.0, 0.0, 0.1, 0.1)
    assert result.collided
    assert (result.x, result.z) == (0.0, 0.0)


@settings(max_examples=examples(200), deadline=None)
@given(
    x=st.floats(0.0, 4.0),
    z=st.floats(0.0, 3.0),
    yaw=st.floats(-math.pi, math.pi),
    distance=st.floats(0.0, 1.0),
)
def test_moves_end_in_free_space_and_never_go_further(x: float, z: float, yaw: float, distance: float) -> None:
    if not room_with_box(x, z):
        return
    dx, dz = forward_delta(yaw, distance)
    result = slide_move(room_with_box, x, z, dx, dz)
    assert room_with_box(result.x, result.z)
    assert math.hypot(result.x - x, result.z - z) <= distance + 1e-9
    if not result.collided:
        assert (result.x, result.z) == pytest.approx((x + dx, z + dz), abs=1e-9)
    assert slide_move(room_with_box, x, z, dx, dz) == result  # deterministic


def test_full_circle_of_turns_returns_exactly() -> None:
    start = 0.3
    heading = Heading(start, 15.0)
    for _ in range(24):
        heading = heading.turned(1)
    assert heading.index == 0
    assert heading.yaw_rad == start
    for _ in range(24):
        heading = heading.turned(-1)
    assert heading.yaw_rad == start


def test_turns_add_the_turn_angle() -> None:
    heading = Heading(0.0, 15.0).turned(1)
    assert heading.yaw_rad == pytest.approx(math.radians(15.0), abs=1e-15)
    assert Heading(0.0, 15.0).turned(-2).yaw_rad == pytest.approx(math.radians(330.0), abs=1e-12)


def test_turn_angle_that_does_not_divide_a_circle_keeps_counting() -> None:
    heading = Heading(0.0, 7.0)
    assert heading.turns_per_circle is None
    assert heading.turned(60).yaw_rad == pytest.approx(math.radians(420.0))


def test_slides_around_a_rounded_corner() -> None:
    def outside_disc(x: float, z: float) -> bool:  # an obstacle corner inflated by the radius: a disc
        return math.hypot(x, z) >= 0.5

    # Moving along +x, a little off the disc's top: the step hits the curved surface and follows it.
    x, z = -0.4, -0.32
    result = slide_move(outside_disc, x, z, 0.25, 0.0)
    assert result.collided
    assert outside_disc(result.x, result.z)
    assert result.x - x > 0.1  # it went on around the corner instead of stopping
    assert math.hypot(result.x, result.z) < 0.55  # hugging the surface, not bouncing off it


def test_a_free_segment_is_one_exact_move() -> None:
    calls = []

    def segment_free(x0: float, z0: float, x1: float, z1: float) -> bool:
        calls.append((x0, z0, x1, z1))
        return True

    result = slide_move(room_with_box, 0.5, 0.5, 0.1, 0.2, segment_free=segment_free)
    assert (result.x, result.z, result.collided) == (0.6, 0.7, False)
    assert calls == [(0.5, 0.5, 0.6, 0.7)]


def test_a_blocked_segment_falls_back_to_sliding_sub_steps() -> None:
    result = slide_move(room_with_box, 1.0, RADIUS + 0.05, 0.0, -0.25, segment_free=lambda *_: False)
    assert result.collided and result.x == 1.0 and RADIUS <= result.z <= RADIUS + 0.02 + 1e-9
