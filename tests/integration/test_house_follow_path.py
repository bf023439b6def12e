"""Following ``shortest_path`` with the four actions reaches every generated goal (motion only, no rendering).

The first 10 episodes of each split by default, the first 25 under ``make test-thorough``.
"""

from __future__ import annotations

import math

import pytest

from plugnav.core import Action, Observation, Point
from plugnav.geometry import wrap_angle
from plugnav.sim.house.episodes import make_episodes
from plugnav.sim.house.simulator import HouseSimulator

REACHED_M = 0.5  # the bar for a simulator that follows paths: within 0.5 m
WAYPOINT_REACHED_M = 0.1  # a waypoint this close is passed; steer to the next one
MAX_STEPS = 500  # VLN-CE's step limit


def next_action(obs: Observation, path: list[Point], turn_rad: float) -> Action:
    """Turn toward the first waypoint that is not underfoot while it is more than half a turn off, else step."""
    x, _, z = obs.position
    target = next((p for p in path[1:] if math.hypot(p[0] - x, p[2] - z) > WAYPOINT_REACHED_M), path[-1])
    desired = math.atan2(-(target[0] - x), -(target[2] - z))  # Habitat yaw facing the target
    off = wrap_angle(desired - obs.heading_rad)
    if abs(off) > turn_rad / 2:
        return Action.TURN_LEFT if off > 0 else Action.TURN_RIGHT
    return Action.MOVE_FORWARD


@pytest.mark.slow
@pytest.mark.parametrize("per_split", [10, pytest.param(25, marks=pytest.mark.thorough)], ids=["10", "25"])
def test_following_the_shortest_path_reaches_every_goal(per_split: int) -> None:
    sim = HouseSimulator(render=False)
    turn = math.radians(sim.spec.turn_deg)
    failures = []
    for episode in make_episodes("val_unseen", per_split) + make_episodes("train", per_split):
        obs = sim.reset(episode)
        for _ in range(MAX_STEPS):
            remaining = sim.geodesic_distance(obs.position, episode.goal_position)
            if remaining < REACHED_M:
                break
            obs = sim.step(next_action(obs, sim.shortest_path(obs.position, episode.goal_position), turn))
            assert sim.navgrid.is_free(obs.position[0], obs.position[2])
        else:
            failures.append((episode.scene_id, episode.episode_id, round(remaining, 2)))
    assert not failures, f"goal not reached within {MAX_STEPS} steps: {failures}"
