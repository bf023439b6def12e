"""make_simulator picks the backend named by SimConfig.backend."""

from __future__ import annotations

import pytest

from plugnav.config import SimConfig
from plugnav.core import AgentSpec
from plugnav.errors import ConfigError
from plugnav.sim.factory import make_simulator


def test_unknown_backend_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"sim\.backend"):
        make_simulator(SimConfig(backend="unreal"), AgentSpec())  # type: ignore[arg-type]


@pytest.mark.miniworld
def test_house_backend_is_the_house_simulator() -> None:
    from plugnav.sim.house.simulator import HouseSimulator

    spec = AgentSpec(width=64, height=48)
    sim = make_simulator(SimConfig(backend="house", depth=True), spec)
    assert isinstance(sim, HouseSimulator) and sim.spec == spec
