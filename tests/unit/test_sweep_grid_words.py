"""--grid speaks as --set does, and a cell's setting its agent does not read is accepted and recorded as such."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from plugnav.errors import ConfigError
from plugnav.runs.sweep import parse_axis, plan_sweep


def test_a_grid_key_that_does_not_apply_to_a_cells_agent_is_recorded_as_not_applying(tmp_path: Path) -> None:
    axes = [parse_axis("agent.kind=zero,vlm"), parse_axis("agent.strategy=seed,waypoints")]
    plan_sweep(tmp_path / "s", axes)
    cells = json.loads((tmp_path / "s" / "sweep.json").read_text())["cells"]
    ignored = {tuple(c["settings"].values()): c.get("not_applying", []) for c in cells}
    assert ignored == {
        ("zero", "seed"): ["agent.strategy"],
        ("zero", "waypoints"): ["agent.strategy"],
        ("vlm", "seed"): [],
        ("vlm", "waypoints"): [],
    }


def test_grid_errors_name_renamed_keys_and_begin_with_grid() -> None:
    with pytest.raises(ConfigError, match=r"^--grid: 'vlm\.min_pixels' is now 'hf\.min_pixels'$"):
        parse_axis("vlm.min_pixels=1,2")
    with pytest.raises(ConfigError, match=r"^--grid: unknown key 'run.batchh'\. Did you mean 'run\.batch'"):
        parse_axis("run.batchh=1,2")


def test_a_bad_grid_value_is_a_grid_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^--grid: 'agent\.frames' must be an integer"):
        plan_sweep(tmp_path / "s", [parse_axis("agent.frames=1,x")])
    assert not (tmp_path / "s").exists()
