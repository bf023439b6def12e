"""Breakdowns per scene, instruction length and path length, and the failure taxonomy."""

from __future__ import annotations

from dataclasses import replace

from tests.unit.runner_doubles import GoalSeekingAgent, PlaneSimulator, ScriptedAgent, make_episode

from plugnav.config import Config, RunConfig, SimConfig
from plugnav.core import Action
from plugnav.eval.components import Components
from plugnav.eval.evaluation import evaluate
from plugnav.scoring.breakdowns import bucket_label, failure_class
from plugnav.scoring.records import END_MAX_STEPS, END_STOPPED, EpisodeRecord, compute_metrics
from plugnav.testing import PLANE_BACKEND


def _record(positions, *, stopped: bool, end_reason: str = END_STOPPED) -> EpisodeRecord:
    goal = (10.0, 0.0, 0.0)
    record = EpisodeRecord(
        episode_id="e",
        scene_id="s",
        instruction="go",
        goal_position=goal,
        end_reason=end_reason,
        stop_called=stopped,
        steps=len(positions),
        positions=tuple(positions),
        distances=tuple(abs(goal[0] - p[0]) for p in positions),
        reference_path=((0.0, 0.0, 0.0), goal),
    )
    return replace(record, metrics=compute_metrics(record))


def test_each_failure_lands_in_one_class() -> None:
    origin = (0.0, 0.0, 0.0)
    assert failure_class(_record([origin], stopped=True)) == "never_moved"
    assert failure_class(_record([origin, (8.0, 0, 0), (4.0, 0, 0)], stopped=True)) == "missed_stop"
    assert failure_class(_record([origin, (3.0, 0, 0)], stopped=False, end_reason=END_MAX_STEPS)) == "ran_out_of_steps"
    assert failure_class(_record([origin, (-2.0, 0, 0)], stopped=True)) == "wrong_direction"
    assert failure_class(_record([origin, (5.0, 0, 0)], stopped=True)) == "stopped_early"
    assert failure_class(_record([origin, (8.0, 0, 0)], stopped=True)) is None  # a success


def test_bucket_labels() -> None:
    edges = (15, 30, 50)
    assert [bucket_label(v, edges, "words") for v in (3, 15, 29, 30, 80)] == [
        "<15 words",
        "15-30 words",
        "15-30 words",
        "30-50 words",
        ">=50 words",
    ]


def test_summary_holds_breakdowns_with_counts(tmp_path) -> None:
    agents = iter([GoalSeekingAgent(), ScriptedAgent([Action.STOP])])
    components = Components(
        simulator=lambda c: PlaneSimulator(), model=lambda c: None, agent=lambda c, s, m: next(agents)
    )
    episodes = [make_episode(0), replace(make_episode(1), scene_id="plane/1")]
    config = Config(
        sim=SimConfig(backend=PLANE_BACKEND), run=RunConfig(max_steps=40, batch=2, save_frames="off", video="off")
    )
    summary = evaluate(config, tmp_path / "run", episodes=episodes, components=components).summary
    b = summary["breakdowns"]
    assert {name: g["episodes"] for name, g in b["scene"].items()} == {"plane/0": 1, "plane/1": 1}
    assert b["instruction_words"]["<15 words"]["episodes"] == 2
    assert b["path_length"]["<5 m"]["episodes"] == 2
    failures = b["failures"]
    assert failures["episodes"] == 2 and failures["successes"] + failures["never_moved"] == 2


def test_the_report_shows_the_breakdowns_and_the_failures(tmp_path) -> None:
    from plugnav.report.html import write_report

    components = Components(
        simulator=lambda c: PlaneSimulator(), model=lambda c: None, agent=lambda c, s, m: ScriptedAgent([Action.STOP])
    )
    config = Config(sim=SimConfig(backend=PLANE_BACKEND), run=RunConfig(max_steps=10, save_frames="off", video="off"))
    evaluate(config, tmp_path / "run", episodes=[make_episode(0), make_episode(1)], components=components)
    page = write_report(tmp_path / "run").read_text(encoding="utf-8")
    assert 'id="breakdowns"' in page and '<td>plane/0</td><td class="num">2</td>' in page
    assert '<tr><td>never moved</td><td class="num">2</td></tr>' in page
    assert 'src="report_files/charts/ep0.svg"' in page and 'src="report_files/histogram.svg"' in page
    assert (tmp_path / "run" / "report_files" / "charts" / "ep0.svg").read_text().startswith("<svg")
