"""The results table, published reference rows, and the progress line."""

from __future__ import annotations

import io

import pytest
from tests.unit.runner_doubles import GoalSeekingAgent, PlaneSimulator, make_episode

from plugnav.config import AgentConfig, Config, RunConfig, SimConfig
from plugnav.eval.components import Components
from plugnav.eval.evaluation import evaluate
from plugnav.eval.progress import Progress
from plugnav.report.table import COLUMNS, compare, published_rows, run_protocol
from plugnav.testing import PLANE_BACKEND

PLANE = SimConfig(backend=PLANE_BACKEND)  # the plane's scenes are no embedded houses


def test_columns_start_with_the_papers() -> None:
    headers = [c.header for c in COLUMNS]
    assert headers[:3] == ["DTG (m)", "SR (%)", "SPL (%)"]
    assert headers[3:8] == ["TL (m)", "NE (m)", "OS (%)", "nDTW (%)", "sDTW (%)"]
    assert headers[8:] == [
        "steps",
        "decisions",
        "calls",
        "SR 95% CI",
        "parse err (%)",
        "tokens/step",
        "s/step",
        "episodes/h",
        "errors",
    ]


def test_published_rows_hold_the_cited_numbers() -> None:
    rows = {r.name: r for r in published_rows()}
    assert rows["CMA"].values == {"distance_to_goal": 7.60, "oracle_success": 0.36, "success": 0.29, "spl": 0.27}
    assert rows["ETPNav"].values["success"] == 0.57 and rows["ETPNav"].values["distance_to_goal"] == 4.71
    assert rows["BEVBert (continuous)"].values["spl"] == 0.50
    assert rows["NaVid"].values["spl"] == pytest.approx(0.359)
    seed = rows["Duan and Tang 2025 (frozen VLM)"]
    assert seed.values["distance_to_goal"] == 7.748 and seed.protocol.episodes == 20 and seed.protocol.max_steps == 50
    assert all(r.published and r.source for r in rows.values())


def test_protocol_of_a_run() -> None:
    embedded = run_protocol({"run": {"episodes": "embedded:val_unseen:20", "max_steps": 50}}, 20)
    assert (embedded.split, embedded.scenes, embedded.max_steps) == ("val_unseen", "embedded houses", 50)
    on_file = run_protocol({"run": {"episodes": "data/R2R_VLNCE_v1-3/val_seen/val_seen.json.gz"}}, 778)
    assert on_file.split == "val_seen"


def test_compare_marks_published_rows_and_warns(tmp_path) -> None:
    components = Components(
        simulator=lambda c: PlaneSimulator(), model=lambda c: None, agent=lambda c, s, m: GoalSeekingAgent()
    )
    config = Config(sim=PLANE, run=RunConfig(max_steps=50, save_frames="off"))
    evaluate(config, tmp_path / "mine", episodes=[make_episode(i) for i in range(2)], components=components)
    text = compare([tmp_path / "mine"], published=True)
    lines = text.splitlines()
    assert lines[0].startswith("| run | episodes | DTG (m) | SR (%) | SPL (%) |")
    mine = next(line for line in lines if line.startswith("| mine |"))
    assert "| 2 |" in mine and "| 100.0 |" in mine
    assert "| CMA (published, not measured) | 1839 | 7.60 | 29.0 | 27.0 |" in text
    assert (
        "warning: CMA is not directly comparable: scenes embedded houses here vs Matterport3D (R2R-CE); "
        "episodes 2 here vs 1839; steps 50 here vs 500." in text
    )
    plain = compare([tmp_path / "mine"])
    assert "published" not in plain and len(plain.splitlines()) == 3


def test_off_a_terminal_a_line_comes_every_ten_episodes() -> None:
    stream = io.StringIO()
    progress = Progress(25, stream=stream)
    for _ in range(25):
        progress.episode(False)
    assert ["10/25" in line for line in stream.getvalue().splitlines()].count(True) == 1
    assert any(line.startswith("plugnav: 20/25 episodes") for line in stream.getvalue().splitlines())


def test_progress_line_and_log_lines_off_a_terminal() -> None:
    stream = io.StringIO()
    progress = Progress(4, done=1, successes=1, stream=stream, where="runs/x")
    assert progress.enabled is False and progress.logging is True  # StringIO is not a terminal
    progress.step(10)
    progress.episode(True)
    progress.close()
    lines = stream.getvalue().splitlines()
    assert lines[0] == "plugnav: starting: 4 episode(s) to run, 1 already done, in runs/x"
    assert lines[-1].startswith("plugnav: finished this session: 1 episode(s) in ") and "2/5 episodes" in lines[-1]
    assert "\r" not in stream.getvalue()  # no bar
    quiet = io.StringIO()
    silent = Progress(3, stream=quiet, enabled=False)
    silent.episode(True)
    silent.close()
    assert quiet.getvalue() == ""
    line = progress.line()
    assert "2/5" in line and "SR 100.0%" in line and "steps/s" in line and "ETA" in line
    loud = Progress(2, stream=stream, enabled=True)
    loud.episode(False)
    loud.close()
    assert "1/2" in stream.getvalue() and stream.getvalue().endswith("\n")


def _run_folder(path, config: Config, label: str = "") -> None:
    from runner_doubles import GoalSeekingAgent, make_episode

    from plugnav.eval.run_folder import RecordWriter, prepare_run_folder
    from plugnav.eval.run_summary import write_summary
    from plugnav.eval.runner import run_episode
    from plugnav.testing import PlaneSimulator

    prepare_run_folder(path, config, ["t"], label=label)
    with RecordWriter(path) as writer:
        for i in range(2):
            writer.append(run_episode(PlaneSimulator(), GoalSeekingAgent(), make_episode(i), config.run, index=i))
    write_summary(path)


def test_compare_warns_when_runs_differ_in_protocol(tmp_path) -> None:
    _run_folder(tmp_path / "a", Config(run=RunConfig(max_steps=50)), label="short")
    _run_folder(tmp_path / "b", Config(run=RunConfig(max_steps=500)), label="long")
    _run_folder(tmp_path / "c", Config(run=RunConfig(max_steps=500)), label="same")
    text = compare([tmp_path / "a", tmp_path / "b"])
    assert "warning: the runs differ in max steps" in text and "short: run.max_steps=50" in text
    assert "differ in" not in compare([tmp_path / "b", tmp_path / "c"])


def test_compare_recomputes_a_stale_summary(tmp_path) -> None:
    import os

    from runner_doubles import GoalSeekingAgent, make_episode

    from plugnav.eval.run_folder import RecordWriter
    from plugnav.eval.runner import run_episode
    from plugnav.testing import PlaneSimulator

    config = Config(run=RunConfig(max_steps=50))
    _run_folder(tmp_path, config)
    summary = tmp_path / "summary.json"
    os.utime(summary, (1, 1))  # older than episodes.jsonl from now on
    with RecordWriter(tmp_path) as writer:
        writer.append(run_episode(PlaneSimulator(), GoalSeekingAgent(), make_episode(7), config.run, index=2))
    assert "| 3 |" in compare([tmp_path])  # three episodes, though summary.json still says two


def test_compare_takes_different_agents_as_the_point_but_warns_on_different_vlm_strategies(tmp_path) -> None:
    _run_folder(tmp_path / "zero", Config(agent=AgentConfig(kind="zero"), run=RunConfig(max_steps=50)))
    _run_folder(tmp_path / "seed", Config(run=RunConfig(max_steps=50)))
    _run_folder(tmp_path / "other", Config(agent=AgentConfig(strategy="waypoints"), run=RunConfig(max_steps=50)))
    assert "differ in" not in compare([tmp_path / "zero", tmp_path / "seed"])
    assert "warning: the runs differ in VLM strategy" in compare([tmp_path / "seed", tmp_path / "other"])
