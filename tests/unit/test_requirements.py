"""An agent's ``requires`` sets the simulator up (depth) or stops the run before anything is written."""

from __future__ import annotations

from pathlib import Path

import pytest

from plugnav.config import Config, apply_overrides
from plugnav.errors import ConfigError
from plugnav.eval.components import with_agent_requirements
from plugnav.eval.evaluation import open_run


class NeedsDepth:
    requires = frozenset({"rgb", "depth"})


class NeedsSonar:
    requires = frozenset({"rgb", "sonar"})


def _config(strategy: str) -> Config:
    return apply_overrides(Config(), {"agent.kind": "vlm", "agent.strategy": f"{__name__}:{strategy}"})


def test_an_agent_that_requires_depth_turns_depth_rendering_on() -> None:
    config = _config("NeedsDepth")
    assert config.sim.depth is False
    assert with_agent_requirements(config).sim.depth is True


def test_what_no_simulator_provides_stops_the_run_before_the_folder_is_made(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"sim\.backend = house cannot provide sonar, which the agent needs"):
        open_run(_config("NeedsSonar"), tmp_path / "run", episodes=[])
    assert not (tmp_path / "run").exists()
