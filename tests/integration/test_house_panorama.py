"""The house simulator renders panorama views at the agent's pose: view k looks where k turns would."""

from __future__ import annotations

import numpy as np
import pytest

from plugnav.agent.proposals import WALK, View, propose
from plugnav.config import WaypointsConfig
from plugnav.core import Action, AgentSpec
from plugnav.sim.house.episodes import make_episodes
from plugnav.sim.house.simulator import HouseSimulator

pytestmark = [pytest.mark.miniworld]


def test_panorama_views_match_turning_on_the_spot() -> None:
    spec = AgentSpec(width=64, height=64, panorama_views=4)
    episode = make_episodes("val_unseen", 1)[0]
    sim = HouseSimulator(spec, depth=True)
    try:
        start = sim.reset(episode)
        assert len(start.panorama) == 4 and all(v.depth is not None for v in start.panorama)
        np.testing.assert_array_equal(start.panorama[0].rgb, start.rgb)
        observation = start
        for _ in range(6):  # 6 left turns of 15 degrees: a quarter turn, view 1
            observation = sim.step(Action.TURN_LEFT)
        assert np.abs(observation.rgb.astype(int) - start.panorama[1].rgb.astype(int)).mean() < 2.0
        np.testing.assert_allclose(observation.depth, start.panorama[1].depth, atol=1e-3)
        assert observation.position == start.position
        all_around = propose([View(v.depth, v.yaw_offset_rad) for v in start.panorama], spec, WaypointsConfig())
        ahead = propose([View(start.depth, 0.0)], spec, WaypointsConfig())
        widest = max(abs(p.angle_rad) for p in all_around if p.kind == WALK)
        assert widest >= max((abs(p.angle_rad) for p in ahead if p.kind == WALK), default=0.0)
    finally:
        sim.close()
