"""Depth -> navigable directions -> waypoints, on synthetic depth images."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from tests.unit.depth_scenes import corridor, dead_end, doorway, open_room, render_depth

from plugnav.agent.proposals import TURN, WALK, View, free_distances, propose, scan_points
from plugnav.config import WaypointsConfig
from plugnav.core import AgentSpec

SPEC = AgentSpec(width=128, height=128, hfov_deg=90.0)
CONFIG = WaypointsConfig()


def _walks(proposals):
    return [p for p in proposals if p.kind == WALK]


def test_a_wall_ahead_scans_as_points_at_its_distance() -> None:
    points = scan_points(render_depth(dead_end(2.0), SPEC), SPEC, CONFIG)
    assert len(points) == SPEC.width
    np.testing.assert_allclose(points[:, 0], 2.0, atol=1e-4)
    assert points[0, 1] > 1.9 and points[-1, 1] < -1.9  # the left image edge is to the agent's left


def test_a_disc_stops_its_radius_short_of_a_point() -> None:
    free = free_distances(np.array([[2.0, 0.0], [1.0, 0.5]]), np.array([0.0, math.atan2(0.5, 1.0)]), 0.1, 10.0)
    assert free[0] == pytest.approx(1.9)
    assert free[1] == pytest.approx(math.hypot(1.0, 0.5) - 0.1)


def test_a_wall_the_agent_touches_blocks_only_the_directions_into_it() -> None:
    wall = np.array([[0.09, y] for y in np.linspace(-2.0, 2.0, 81)])  # 9 cm ahead: inside the 10 cm disc
    angles = np.radians([0.0, 60.0, 120.0, 180.0, -120.0])
    free = free_distances(wall, angles, 0.1, 10.0)
    assert free[0] == 0.0 and free[1] == 0.0
    assert free[2] == free[3] == free[4] == 10.0


def test_a_corridor_offers_straight_ahead_and_turning_around() -> None:
    proposals = propose([View(render_depth(corridor(), SPEC))], SPEC, CONFIG)
    walks = _walks(proposals)
    assert len(walks) == 1
    assert abs(math.degrees(walks[0].angle_rad)) <= 5.0
    assert walks[0].distance_m == pytest.approx(CONFIG.max_waypoint_m)
    assert proposals[-1].number == 0 and proposals[-1].kind == TURN
    assert proposals[-1].angle_rad == pytest.approx(math.pi)


def test_a_doorway_is_offered_in_its_direction_and_the_wall_beside_it_is_not() -> None:
    proposals = propose([View(render_depth(doorway(distance=2.5, centre_left=1.0), SPEC))], SPEC, CONFIG)
    walks = _walks(proposals)
    assert len(walks) >= 1
    door_bearing = math.degrees(math.atan2(1.0, 2.5))
    through = [p for p in walks if p.free_m > 3.0]
    assert through and abs(math.degrees(through[0].angle_rad) - door_bearing) < 8.0
    for p in walks:  # the rest stop short of the wall by the margin
        assert p.distance_m <= p.free_m - CONFIG.obstacle_margin_m + 1e-9


def test_a_dead_end_leaves_only_turning_options() -> None:
    proposals = propose([View(render_depth(dead_end(0.5), SPEC))], SPEC, CONFIG)
    assert all(p.kind == TURN for p in proposals)
    assert sorted(round(math.degrees(p.angle_rad)) for p in proposals) == [-90, 90, 180]


def test_an_open_room_offers_several_spread_directions_up_to_the_cap() -> None:
    wide = AgentSpec(width=128, height=128, hfov_deg=120.0)
    proposals = propose([View(render_depth(open_room(), wide))], wide, CONFIG)
    walks = _walks(proposals)
    assert 3 <= len(walks) <= CONFIG.max_proposals
    angles = [math.degrees(p.angle_rad) for p in walks]
    assert angles == sorted(angles, reverse=True)  # numbered left to right
    assert [p.number for p in walks] == list(range(1, len(walks) + 1))
    assert min(abs(a - b) for a, b in itertools.pairwise(angles)) >= CONFIG.direction_step_deg
    capped = propose([View(render_depth(open_room(), wide))], wide, WaypointsConfig(max_proposals=2))
    assert len(_walks(capped)) == 2


def test_a_higher_threshold_removes_short_directions() -> None:
    depth = render_depth(dead_end(1.5), SPEC)
    assert _walks(propose([View(depth)], SPEC, WaypointsConfig(min_free_m=1.0)))
    assert not _walks(propose([View(depth)], SPEC, WaypointsConfig(min_free_m=2.0)))


def test_a_panorama_proposes_directions_behind_the_agent() -> None:
    # A dead end ahead, an open corridor behind: only the view turned around sees the way out.
    walls = [*dead_end(0.5), ((-8.0, 0.6), (0.5, 0.6)), ((-8.0, -0.6), (0.5, -0.6))]
    views = [View(render_depth(walls, SPEC, yaw), yaw) for yaw in (0.0, math.pi / 2, math.pi, -math.pi / 2)]
    walks = _walks(propose(views, SPEC, CONFIG))
    assert walks and all(abs(abs(p.angle_rad) - math.pi) < math.radians(10) for p in walks)
    assert not _walks(propose(views[:1], SPEC, CONFIG))


def test_invalid_depth_is_ignored() -> None:
    depth = render_depth(dead_end(0.5), SPEC)
    depth[:, : SPEC.width // 2] = 0.0
    assert len(scan_points(depth, SPEC, CONFIG)) == SPEC.width // 2
