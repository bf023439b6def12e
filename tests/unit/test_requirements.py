"""An agent's ``requires`` sets the simulator up (depth) or stops the run before anything is written."""

from __future__ import annotations

from pathlib import Path

import pytest

from plugnav.config import Config, apply_overrides
from plugnav.errors import ConfigError
from plugnav.eval.components import with_agent_requirements, with_rendering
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


def _run_config(agent: dict[str, str], **settings: str) -> Config:
    return apply_overrides(Config(), {**agent, **settings})


ORACLE = {"agent.kind": "oracle"}
LOOKING = {"agent.kind": "vlm", "agent.strategy": f"{__name__}:NeedsDepth"}


@pytest.mark.parametrize(
    ("agent", "frames_kept", "drawn"),
    [(ORACLE, False, "off"), (ORACLE, True, "on"), (LOOKING, False, "on"), (LOOKING, True, "on")],
    ids=["blind-no-frames", "blind-frames-kept", "looking-no-frames", "looking-frames-kept"],
)
def test_auto_draws_frames_only_for_an_agent_that_looks_or_frames_kept(
    agent: dict[str, str], frames_kept: bool, drawn: str
) -> None:
    assert with_rendering(_run_config(agent), frames_kept=frames_kept).sim.render == drawn


def test_render_on_is_kept_for_an_agent_that_does_not_look() -> None:
    assert with_rendering(_run_config(ORACLE, **{"sim.render": "on"}), frames_kept=False).sim.render == "on"


def test_render_off_for_an_agent_that_looks_stops_the_run_before_the_folder_is_made(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"sim\.render = off draws no frames, but the agent needs depth, rgb"):
        open_run(_run_config(LOOKING, **{"sim.render": "off"}), tmp_path / "run", episodes=[])
    assert not (tmp_path / "run").exists()


def test_render_off_where_frames_are_kept_stops_the_run_before_the_folder_is_made(tmp_path: Path) -> None:
    config = _run_config(
        ORACLE, **{"sim.render": "off", "run.save_frames": "on", "run.episodes": "embedded:val_seen:1"}
    )
    with pytest.raises(ConfigError, match=r"this run keeps frames or videos: set run\.save_frames = off"):
        open_run(config, tmp_path / "run")
    assert not (tmp_path / "run").exists()
