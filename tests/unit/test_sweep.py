"""Sweeps: grids, cell names, the sweep file, resuming, and the combined table and plots."""

from __future__ import annotations

import json

import pytest
from PIL import Image
from tests.unit.runner_doubles import GoalSeekingAgent, PlaneSimulator, ScriptedAgent, make_episode

from plugnav.core import Action
from plugnav.errors import ConfigError
from plugnav.eval.components import Components
from plugnav.eval.run_folder import read_records
from plugnav.report.sweep_page import write_sweep_report
from plugnav.runs.sweep import cells, parse_axis, plan_sweep, run_sweep
from plugnav.testing import PLANE_BACKEND


def test_axes_and_cells() -> None:
    axes = [parse_axis("agent.history_window=0,2,5"), parse_axis("agent.frames=1,2")]
    grid = cells(axes)
    assert len(grid) == 6
    assert grid[0].name == "history_window-0__frames-1" and grid[-1].name == "history_window-5__frames-2"
    assert dict(grid[1].settings) == {"agent.history_window": "0", "agent.frames": "2"}


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("agent.frames", "KEY=V1,V2"),
        ("agent.nope=1,2", "unknown key 'agent.nope'"),
        ("agent.frames=1,,2", "none empty"),
        ("agent.frames=1,1", "repeated"),
    ],
)
def test_bad_axes_are_refused(item: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_axis(item)


def test_a_bad_value_in_any_cell_fails_before_anything_runs(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"agent\.frames"):
        plan_sweep(tmp_path / "s", [parse_axis("agent.frames=1,0")])
    assert not (tmp_path / "s").exists()


def test_a_cell_whose_agent_cannot_run_fails_before_anything_runs(tmp_path) -> None:
    axes = [parse_axis("agent.kind=zero,vlm")]
    with pytest.raises(ConfigError, match=r"^sweep cell .*vlm.*: sim\.render = off draws no frames"):
        plan_sweep(tmp_path / "s", axes, overrides={"sim.render": "off", "run.save_frames": "off"})
    assert not (tmp_path / "s").exists()


def _components(config):
    return ScriptedAgent([Action.STOP]) if config.agent.kind == "zero" else GoalSeekingAgent()


COMPONENTS = Components(
    simulator=lambda c: PlaneSimulator(), model=lambda c: None, agent=lambda c, s, m: _components(c)
)


def test_sweep_runs_every_cell_resumes_and_reports(tmp_path) -> None:
    out = tmp_path / "sweep"
    axes = [parse_axis("agent.kind=zero,oracle"), parse_axis("run.max_steps=20,40")]
    overrides = {"run.save_frames": "off", "run.video": "off", "sim.backend": PLANE_BACKEND}
    episodes = [make_episode(i) for i in range(3)]
    plan = plan_sweep(out, axes, overrides=overrides)
    results = run_sweep(plan, components=COMPONENTS, episodes=episodes)
    assert [r.ran for r in results] == [3, 3, 3, 3]
    assert json.loads((out / "sweep.json").read_text())["axes"][0] == {
        "key": "agent.kind",
        "values": ["zero", "oracle"],
    }
    again = run_sweep(plan_sweep(out, axes, overrides=overrides), components=COMPONENTS, episodes=episodes)
    assert [(r.ran, r.skipped) for r in again] == [(0, 3)] * 4
    with pytest.raises(ConfigError, match="another grid"):
        plan_sweep(out, [parse_axis("agent.kind=zero,random")], overrides=overrides)

    report = write_sweep_report(out)
    page = report.read_text(encoding="utf-8")
    assert page.count('class="cell-row"') == 4
    markdown = (out / "sweep.md").read_text(encoding="utf-8").splitlines()
    assert markdown[0].startswith("| agent.kind | run.max_steps | episodes | SR (%) | 95% CI |")
    zero_row = next(line for line in markdown if line.startswith("| zero | 20 |"))
    assert "| 3 | 0.0 | [0.0, 56.1] |" in zero_row  # Wilson interval of 0 successes in 3
    for metric in ("success", "spl", "ndtw", "distance_to_goal"):
        for key in ("agent.kind", "run.max_steps"):
            with Image.open(out / "plots" / f"{metric}__{key}.png") as plot:
                assert plot.width > 200 and plot.height > 150
            assert f"plots/{metric}__{key}.png" in page
    assert all(len(read_records(out / c.name)) == 3 for c in plan.cells)


def test_a_setting_a_cells_agent_does_not_read_is_marked_in_the_table(tmp_path) -> None:
    out = tmp_path / "sweep"
    axes = [parse_axis("agent.kind=zero,vlm"), parse_axis("agent.strategy=seed")]
    overrides = {"run.save_frames": "off", "run.video": "off", "sim.backend": PLANE_BACKEND}
    run_sweep(plan_sweep(out, axes, overrides=overrides), components=COMPONENTS, episodes=[make_episode(0)])
    page = write_sweep_report(out).read_text(encoding="utf-8")
    markdown = (out / "sweep.md").read_text(encoding="utf-8")
    assert markdown.count("| zero | seed (not read) | 1 |") == 1 and markdown.count("| vlm | seed | 1 |") == 1
    assert "(not read): the cell's agent does not read this setting" in markdown
    assert "<td>seed (not read)</td>" in page and "the cell&#39;s agent does not read" in page
    (out / "sweep.md").unlink()
    write_sweep_report(out)  # each call writes the files again
    assert (out / "sweep.md").read_text(encoding="utf-8") == markdown
