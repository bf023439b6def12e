"""Panoramic observations: the spec key, habitat-sim's extra sensors, the requirement check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plugnav.config import AgentConfig, Config, SimConfig, apply_overrides
from plugnav.core import AgentSpec, panorama_yaw_offsets
from plugnav.errors import ConfigError
from plugnav.eval.components import with_agent_requirements
from plugnav.sim.habitat_config import DEPTH_UUID, RGB_UUID, habitat_settings, panorama_from, panorama_uuid


def test_views_are_evenly_spaced_from_straight_ahead() -> None:
    offsets = panorama_yaw_offsets(12)
    assert offsets[0] == 0.0 and len(offsets) == 12
    assert offsets[1] == pytest.approx(math.radians(30.0)) and offsets[-1] == pytest.approx(math.radians(330.0))
    assert panorama_yaw_offsets(0) == ()


def test_the_spec_key_is_validated() -> None:
    assert apply_overrides(Config(), {"spec.panorama_views": "12"}).spec.panorama_views == 12
    with pytest.raises(ConfigError, match=r"spec\.panorama_views"):
        apply_overrides(Config(), {"spec.panorama_views": "-1"})


def test_habitat_gets_one_turned_sensor_per_view_and_depth_only_with_depth() -> None:
    spec = AgentSpec(panorama_views=4)
    sensors = habitat_settings(spec, SimConfig(backend="habitat"), "x.glb").agent.sensors
    assert [s.uuid for s in sensors] == [RGB_UUID, *(panorama_uuid(RGB_UUID, k) for k in range(4))]
    assert [s.orientation[1] for s in sensors[1:]] == pytest.approx([0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
    assert all(s.position == sensors[0].position and s.hfov_deg == spec.hfov_deg for s in sensors)
    with_depth = habitat_settings(spec, SimConfig(backend="habitat", depth=True), "x.glb").agent.sensors
    assert sum(s.sensor_type == "DEPTH" for s in with_depth) == 5
    assert len(habitat_settings(AgentSpec(), SimConfig(backend="habitat"), "x.glb").agent.sensors) == 1


def test_habitat_observations_become_panorama_views() -> None:
    observations = {panorama_uuid(RGB_UUID, k): np.full((4, 6, 4), k, np.uint8) for k in range(3)} | {
        panorama_uuid(DEPTH_UUID, k): np.full((4, 6, 1), float(k), np.float32) for k in range(3)
    }
    views = panorama_from(observations, 3, depth=True)
    assert [v.rgb.shape for v in views] == [(4, 6, 3)] * 3 and [int(v.rgb[0, 0, 0]) for v in views] == [0, 1, 2]
    assert views[2].depth.shape == (4, 6) and views[2].yaw_offset_rad == pytest.approx(4 * math.pi / 3)
    assert all(v.depth is None for v in panorama_from(observations, 3, depth=False))


class _NeedsPanorama:
    requires = frozenset({"rgb", "panorama"})


def test_an_agent_that_needs_a_panorama_refuses_to_start_without_one() -> None:
    config = Config(agent=AgentConfig(strategy="tests.unit.test_panorama:_NeedsPanorama"))
    with pytest.raises(ConfigError, match=r"spec\.panorama_views"):
        with_agent_requirements(config)
    with_agent_requirements(apply_overrides(config, {"spec.panorama_views": 12}))


def test_waypoints_turn_depth_on() -> None:
    config = with_agent_requirements(Config(agent=AgentConfig(strategy="waypoints")))
    assert config.sim.depth is True
