"""EpisodeRecord and StepDecision: metrics from the recorded geodesics, defaults, the JSON line, format 1."""

from __future__ import annotations

import json
import math
from dataclasses import fields, replace

import pytest

from plugnav.core import CallTrace
from plugnav.scoring.metrics import ndtw
from plugnav.scoring.records import FORMAT1_RETRIES, RECORD_FORMAT, EpisodeRecord, StepDecision, compute_metrics

START, MIDDLE, END = (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.0, -2.0)
GOAL = (0.0, 0.0, -4.0)  # 2 m in a straight line from END


def _walk(distances, **changes) -> EpisodeRecord:
    """Two moves along -Z and a stop; ``distances`` are the geodesics the simulator measured (a wall in between)."""
    record = EpisodeRecord(
        episode_id="w",
        scene_id="mp3d/x/x.glb",
        instruction="walk",
        goal_position=GOAL,
        end_reason="stopped",
        stop_called=True,
        steps=3,
        positions=(START, MIDDLE, END),
        headings=(0.0, 0.0, 0.0),
        distances=tuple(distances),
        decisions=(StepDecision("move_forward"), StepDecision("move_forward"), StepDecision("stop")),
        shortest_distance=6.0,
        reference_path=(START, GOAL),
    )
    return replace(record, **changes)


# --- metrics from what was recorded --------------------------------------------------------------


def test_metrics_use_the_recorded_geodesics_not_the_straight_line() -> None:
    metrics = compute_metrics(_walk((6.0, 5.0, 3.5)))  # 2 m away in a straight line, 3.5 m around the wall
    assert metrics["distance_to_goal"] == 3.5
    assert (metrics["success"], metrics["oracle_success"], metrics["spl"]) == (0.0, 0.0, 0.0)
    near = compute_metrics(_walk((6.0, 2.9, 3.5)))
    assert (near["success"], near["oracle_success"]) == (0.0, 1.0)


def test_spl_divides_by_the_shortest_distance_measured_at_reset() -> None:
    metrics = compute_metrics(_walk((6.0, 4.0, 2.5), shortest_distance=1.5))
    assert metrics["success"] == 1.0
    assert metrics["spl"] == pytest.approx(1.5 / 2.0)  # the path is 2 m long


def test_a_recorded_start_distance_is_kept_the_shortest_only_fills_a_missing_one() -> None:
    metrics = compute_metrics(_walk((6.0, 5.0, 3.5), shortest_distance=1.0))
    assert metrics["oracle_success"] == 0.0  # the start is 6 m away as measured, not 1 m


def test_an_unreachable_position_is_a_failure_even_next_to_the_goal() -> None:
    metrics = compute_metrics(_walk((None, None, None), goal_position=(0.0, 0.0, -2.5)))
    assert (metrics["success"], metrics["oracle_success"], metrics["spl"]) == (0.0, 0.0, 0.0)
    assert metrics["distance_to_goal"] == 0.5  # the straight line stands in for the missing geodesic


def test_a_failed_reset_scores_the_files_start_to_goal_geodesic() -> None:
    record = _walk((), positions=(START,), headings=(0.0,), steps=0, decisions=(), end_reason="error")
    record = replace(record, stop_called=False, shortest_distance=7.5)
    assert compute_metrics(record)["distance_to_goal"] == 7.5
    assert compute_metrics(replace(record, shortest_distance=None))["distance_to_goal"] == 4.0  # straight line


def test_a_position_the_run_never_measured_falls_back_to_the_straight_line() -> None:
    record = _walk((6.0, 5.0))  # the simulator failed after the last move, before measuring it
    assert compute_metrics(record)["distance_to_goal"] == 2.0


def test_ndtw_compares_with_the_dense_path_then_the_reference_then_the_goal() -> None:
    dense = (START, MIDDLE, END, (0.0, 0.0, -3.0), GOAL)
    path = [START, MIDDLE, END]
    assert compute_metrics(_walk((6.0, 5.0, 3.5), gt_locations=dense))["ndtw"] == ndtw(path, dense)
    assert compute_metrics(_walk((6.0, 5.0, 3.5)))["ndtw"] == ndtw(path, [START, GOAL])
    assert compute_metrics(_walk((6.0, 5.0, 3.5), reference_path=()))["ndtw"] == ndtw(path, [GOAL])


# --- the JSON line -------------------------------------------------------------------------------


def _rich() -> EpisodeRecord:
    calls = (
        CallTrace("decide", "prompt ü", "not json", 900, 30, 0.4, parse_error="the reply is empty"),
        CallTrace("retry", "prompt ü", '{"action": "stop"}', 950, 5, 0.3),
    )
    decisions = (
        StepDecision("move_forward", reflection="a door", collided=True, extras={"waypoint": 2}),
        StepDecision("stop", reflection="here", calls=calls),
    )
    return _walk(
        (6.0, 5.0, math.inf),
        decisions=decisions,
        metrics={"success": 1.0},
        backend_metrics={"spl": 0.5, "error": "none"},
        gt_locations=(START, GOAL),
        error="sim: no",
        index=4,
        started_at=10.5,
        wall_time_s=2.25,
    )


def test_a_line_holds_exactly_the_fields_and_the_actions() -> None:
    data = json.loads(_rich().to_json())
    assert set(data) == {f.name for f in fields(EpisodeRecord)} | {"actions"}
    assert data["actions"] == ["move_forward", "stop"]
    assert data["metrics"] == {"success": 1.0} and data["backend_metrics"] == {"spl": 0.5, "error": "none"}


def test_a_line_keeps_non_ascii_text_readable_and_has_no_infinity() -> None:
    line = _rich().to_json()
    assert "prompt ü" in line
    assert json.loads(line)["distances"] == [6.0, 5.0, None]


def test_a_record_read_back_equals_the_one_written() -> None:
    record = _rich()
    again = EpisodeRecord.from_json(record.to_json())
    assert again == replace(record, distances=(6.0, 5.0, None))  # JSON has no inf: unreachable is null
    assert again.decisions[0].collided is True and again.decisions[1].calls == record.decisions[1].calls


def test_missing_optional_fields_take_their_defaults() -> None:
    minimal = {
        "episode_id": "m",
        "scene_id": "house/1",
        "instruction": "go",
        "goal_position": [1, 2, 3],
        "end_reason": "max_steps",
        "stop_called": False,
        "steps": 0,
    }
    record = EpisodeRecord.from_dict(minimal)  # no "format": a format-1 record
    assert record == EpisodeRecord("m", "house/1", "go", (1.0, 2.0, 3.0), "max_steps", False, 0)
    assert record.format == RECORD_FORMAT
    with pytest.raises(ValueError, match=r"^record format 3; this plugnav reads formats \(1, 2\)$"):
        EpisodeRecord.from_dict({**minimal, "format": 3})


def test_a_decision_without_optional_fields() -> None:
    assert StepDecision.from_dict({"action": "stop", "calls": []}) == StepDecision("stop")
    given = {"action": "move_forward", "reflection": "r", "collided": True, "calls": [], "extras": {"k": 1}}
    assert StepDecision.from_dict(given) == StepDecision("move_forward", "r", True, (), {"k": 1})


# --- format 1: one reply per decision ------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "trace"),
    [
        ({"raw_text": "hi"}, CallTrace("decide", "", "hi", None, None, 0.0, None)),
        ({"prompt_tokens": 12}, CallTrace("decide", "", "", 12, None, 0.0, None)),
        ({"parse_error": "why", "latency_s": 0.5}, CallTrace("decide", "", "", None, None, 0.5, "why")),
    ],
)
def test_a_format_1_decision_with_any_model_output_becomes_one_trace(old: dict, trace: CallTrace) -> None:
    decision = StepDecision.from_dict({"action": "turn_left", "reflection": "a wall", "collided": True, **old})
    assert decision == StepDecision("turn_left", "a wall", True, (trace,), {})


def test_a_format_1_decision_without_model_output_has_no_trace() -> None:
    assert StepDecision.from_dict({"action": "stop", "raw_text": "", "retries": 0}) == StepDecision("stop")
    retried = StepDecision.from_dict({"action": "stop", "retries": 2})
    assert retried.extras == {FORMAT1_RETRIES: 2} and retried.retries == 2


def test_success_uses_the_records_own_success_distance() -> None:
    record = _walk((6.0, 4.0, 2.5), success_distance=1.0)  # a stricter goal radius than VLN-CE's 3 m
    assert compute_metrics(record)["success"] == 0.0
    assert compute_metrics(replace(record, success_distance=3.0))["success"] == 1.0


def test_ndtw_of_a_record_with_fastdtw() -> None:
    # A zig-zag where fastdtw's radius-1 window misses the best warping: the two nDTW differ.
    zigzag = [
        (float(x), 0.0, float(z)) for x, z in [(4, 7), (7, 5), (7, 6), (2, 0), (8, 1), (3, 6), (0, 0), (4, 3), (6, 1)]
    ]
    reference = [
        (float(x), 0.0, float(z)) for x, z in [(0, 0), (0, 8), (6, 8), (0, 7), (1, 6), (0, 5), (5, 6), (6, 6), (3, 3)]
    ]
    record = _walk((), positions=tuple(zigzag), headings=(0.0,) * 9, reference_path=tuple(reference))
    exact, approx = compute_metrics(record)["ndtw"], compute_metrics(record, dtw="fastdtw")["ndtw"]
    assert (exact, approx) == (ndtw(zigzag, reference), ndtw(zigzag, reference, dtw="fastdtw"))
    assert approx < exact
