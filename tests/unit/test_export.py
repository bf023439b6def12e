"""Leaderboard predictions in VLN-CE's inference formats, and test-split runs without goals."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
from tests.unit.runner_doubles import PlaneSimulator, ScriptedAgent, make_episode

from plugnav.config import Config, RunConfig, SimConfig
from plugnav.core import Action
from plugnav.errors import PlugnavError
from plugnav.eval.components import Components
from plugnav.eval.evaluation import evaluate
from plugnav.runs.predictions import export_predictions, r2r_predictions, rxr_predictions
from plugnav.scoring.records import END_MAX_STEPS, END_STOPPED, EpisodeRecord, StepDecision
from plugnav.testing import PLANE_BACKEND

GOLDEN = Path(__file__).parent / "golden"


def _records() -> list[EpisodeRecord]:
    turn_then_walk = EpisodeRecord(
        episode_id="12",
        scene_id="s",
        instruction="turn left, walk one step, stop",
        goal_position=(0.0, 0.0, 0.0),
        end_reason=END_STOPPED,
        stop_called=True,
        steps=3,
        positions=((1.0, 0.1, 2.0), (1.0, 0.1, 2.0), (0.75, 0.1, 2.0)),
        headings=(0.0, math.pi / 2, math.pi / 2),
        decisions=(StepDecision("turn_left"), StepDecision("move_forward"), StepDecision("stop")),
        instruction_id="12",
        index=0,
    )
    out_of_steps = EpisodeRecord(
        episode_id="3",
        scene_id="s",
        instruction="walk",
        goal_position=(0.0, 0.0, 0.0),
        end_reason=END_MAX_STEPS,
        stop_called=False,
        steps=2,
        positions=((0.0, 0.0, 0.0), (0.25, 0.0, 0.0), (0.5, 0.0, 0.0)),
        headings=(3 * math.pi / 2,) * 3,  # unwrapped, as MiniWorld keeps it
        decisions=(StepDecision("move_forward"), StepDecision("move_forward")),
        instruction_id="3",
        index=1,
    )
    return [turn_then_walk, out_of_steps]


def test_r2r_predictions_match_vlnce_inference_output() -> None:
    expected = json.loads((GOLDEN / "predictions_r2r.json").read_text(encoding="utf-8"))
    got = r2r_predictions(_records())
    assert got == expected
    assert list(got) == list(expected)  # the run's episode order, as VLN-CE's dict keeps insertion order


def test_rxr_predictions_match_vlnce_inference_output() -> None:
    lines = (GOLDEN / "predictions_rxr.jsonl").read_text(encoding="utf-8").splitlines()
    assert rxr_predictions(_records()) == [json.loads(line) for line in lines]


def test_rxr_format_needs_instruction_ids() -> None:
    with pytest.raises(PlugnavError, match="instruction_id"):
        rxr_predictions([replace(_records()[0], instruction_id=None)])


def test_a_test_split_run_has_no_metrics_and_exports(tmp_path) -> None:
    episodes = [replace(make_episode(i), has_goal=False, reference_path=(), geodesic_distance=None) for i in range(2)]
    plan = [Action.TURN_LEFT, Action.MOVE_FORWARD, Action.STOP]
    sim = PlaneSimulator()
    calls: list[object] = []
    original = sim.geodesic_distance
    sim.geodesic_distance = lambda a, b: calls.append((a, b)) or original(a, b)  # type: ignore[method-assign]
    components = Components(simulator=lambda c: sim, model=lambda c: None, agent=lambda c, s, m: ScriptedAgent(plan))
    config = Config(sim=SimConfig(backend=PLANE_BACKEND), run=RunConfig(max_steps=10, save_frames="off", video="off"))
    summary = evaluate(config, tmp_path / "test", episodes=episodes, components=components).summary
    assert calls == []  # no goal: nothing is measured against one
    assert summary["episodes"] == 2 and summary["scored_episodes"] == 0
    assert summary["success"] is None and "no goal" in summary["unscored"]
    result = export_predictions(tmp_path / "test", tmp_path / "predictions.json")
    assert result.format == "r2r" and result.episodes == 2 and result.warnings == ()
    predictions = json.loads(result.path.read_text(encoding="utf-8"))
    assert list(predictions) == ["ep0", "ep1"]
    assert [s["stop"] for s in predictions["ep0"]] == [False, False, False, True]
    with pytest.raises(PlugnavError, match="pass --force"):
        export_predictions(tmp_path / "test", result.path)
    assert export_predictions(tmp_path / "test", result.path, overwrite=True).episodes == 2
