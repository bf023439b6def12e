"""summary.json: every figure recomputed from hand-made records, and the folder it is written to."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from plugnav.core import CallTrace
from plugnav.errors import PlugnavError
from plugnav.eval.run_folder import CONFIG_FILE, EPISODES_FILE, SUMMARY_FILE, RecordWriter
from plugnav.eval.run_summary import read_summary, write_summary
from plugnav.scoring.metrics import METRIC_KEYS, ndtw, wilson_interval
from plugnav.scoring.records import EpisodeRecord, StepDecision
from plugnav.scoring.summary import summarize

GOAL = (0.0, 0.0, -1.0)


def _record(episode_id: str, decisions=(), *, scene: str = "house/1", stop: bool = True, **changes) -> EpisodeRecord:
    return EpisodeRecord(
        episode_id=episode_id,
        scene_id=scene,
        instruction="go",
        goal_position=GOAL,
        end_reason="stopped" if stop else "max_steps",
        stop_called=stop,
        steps=len(decisions),
        positions=((0.0, 0.0, 0.0),),
        headings=(0.0,),
        distances=(1.0,),
        decisions=tuple(decisions),
        reference_path=((0.0, 0.0, 0.0), GOAL),
        **changes,
    )


def _call(prompt: int | None, completion: int | None, latency: float, error: str | None = None) -> CallTrace:
    return CallTrace("decide", "p", "r", prompt, completion, latency, parse_error=error)


def _two_runs() -> list[EpisodeRecord]:
    a = _record(
        "a",
        [
            StepDecision("turn_left", calls=(_call(100, 10, 0.5, "no JSON"),)),
            StepDecision("move_forward", calls=(_call(200, None, 0.25),)),
            StepDecision("stop"),  # no model call: a baseline's or a strategy's own stop
        ],
        started_at=100.0,
        wall_time_s=10.0,
    )
    b = _record("b", [StepDecision("stop", calls=(_call(40, 20, 1.0),))], scene="house/2", stop=False)
    return [a, replace(b, started_at=200.0, wall_time_s=30.0)]


def test_timing_and_token_figures() -> None:
    summary = summarize(_two_runs())
    assert summary["mean_steps"] == 2.0 and summary["total_steps"] == 4
    assert summary["parse_error_share"] == 1 / 3  # of the three steps that asked the model, one could not use it
    assert summary["prompt_tokens_per_step"] == (100 + 200 + 40) / 3  # steps whose backend reported prompt tokens
    assert summary["completion_tokens_per_step"] == 15.0
    assert summary["tokens_per_step"] == (110 + 60) / 2  # steps that reported both
    assert summary["model_s_per_step"] == pytest.approx((0.5 + 0.25 + 1.0) / 4)
    assert summary["wall_time_s"] == 40.0
    assert summary["s_per_step"] == 10.0
    assert summary["episodes_per_hour"] == 3600.0 * 2 / 40.0


def test_metrics_counts_and_protocol() -> None:
    summary = summarize(_two_runs(), {"run": {"episodes": "x.json", "max_steps": 40}})
    assert summary["success"] == 0.5  # a stopped 1 m from the goal; b ran out of steps there
    assert summary["sr_ci95"] == list(wilson_interval(1, 2))
    assert summary["episodes"] == 2
    assert summary["end_reasons"] == {"stopped": 1, "max_steps": 1}
    assert (summary["errors"], summary["scored_episodes"], summary["score_errors"]) == (0, 2, False)
    protocol = {"episodes_source": "x.json", "episodes": 2, "max_steps": 40, "scenes": 2}
    assert summary["protocol"] == {**protocol, "order": "file", "dtw": "exact"}
    assert summary["stop_on_success"] is False and "privileged" not in summary
    timing = {"mean_steps", "total_steps", "parse_error_share", "prompt_tokens_per_step"}
    timing |= {"completion_tokens_per_step", "tokens_per_step", "model_s_per_step", "wall_time_s", "s_per_step"}
    expected = {*METRIC_KEYS, "episodes", "sr_ci95", "end_reasons", "stop_on_success", "protocol", "episodes_per_hour"}
    expected |= {"errors", "scored_episodes", "score_errors", "breakdowns", "ablation"}
    expected |= {"decisions", "model_calls", "model_calls_per_m", "vetoed_stops"}
    assert set(summary) == expected | timing


def test_a_privileged_run_says_so() -> None:
    summary = summarize(_two_runs(), {"run": {"stop_on_success": True}})
    assert summary["stop_on_success"] is True
    assert summary["privileged"] == (
        "stop_on_success: episodes were ended by the runner once within the success distance"
    )


def test_no_steps_or_no_reported_tokens_give_none_not_zero() -> None:
    summary = summarize([_record("a", [StepDecision("stop")])])  # a step, no model call
    assert summary["parse_error_share"] == 0.0 and summary["model_s_per_step"] == 0.0
    assert (summary["prompt_tokens_per_step"], summary["completion_tokens_per_step"]) == (None, None)
    assert summary["tokens_per_step"] is None
    empty = summarize([_record("a")])  # an episode that failed before its first decision
    assert (empty["mean_steps"], empty["total_steps"]) == (0.0, 0)
    for key in ("parse_error_share", "model_s_per_step", "s_per_step", "episodes_per_hour"):
        assert empty[key] is None, key
    assert summarize([])["mean_steps"] is None


def test_a_run_shorter_than_a_second_still_has_a_rate() -> None:
    summary = summarize([_record("a", [StepDecision("stop")], wall_time_s=0.5)])
    assert summary["episodes_per_hour"] == 7200.0


def test_wall_time_counts_overlaps_once_and_nested_episodes_not_at_all() -> None:
    spans = [(0.0, 10.0), (2.0, 3.0), (5.0, 10.0), (20.0, 25.0)]  # nested, ending together, after a pause
    records = [_record(str(i), started_at=lo, wall_time_s=hi - lo) for i, (lo, hi) in enumerate(spans)]
    assert summarize(records)["wall_time_s"] == 15.0


# --- the folder ----------------------------------------------------------------------------------


def test_write_summary_needs_records_or_a_configuration(tmp_path: Path) -> None:
    with pytest.raises(PlugnavError) as caught:
        write_summary(tmp_path)
    assert str(caught.value) == f"{tmp_path}: not a run folder (it has neither {CONFIG_FILE} nor {EPISODES_FILE})"
    with RecordWriter(tmp_path) as writer:  # records without config.json (copied by hand): still summarized
        writer.append(_two_runs()[0])
    summary = write_summary(tmp_path)
    assert summary["episodes"] == 1 and summary["protocol"]["max_steps"] is None
    text = (tmp_path / SUMMARY_FILE).read_text()
    assert text.startswith('{\n  "') and text.endswith("}\n")  # indented for people to read
    assert json.loads(text) == summary == read_summary(tmp_path)


def test_a_configuration_without_records_gives_an_empty_summary(tmp_path: Path) -> None:
    (tmp_path / CONFIG_FILE).write_text(json.dumps({"config": {"run": {"max_steps": 7}}}))
    summary = write_summary(tmp_path)
    assert summary["episodes"] == 0 and summary["protocol"]["max_steps"] == 7


def test_read_summary_says_what_is_wrong(tmp_path: Path) -> None:
    path = tmp_path / SUMMARY_FILE
    with pytest.raises(PlugnavError) as caught:
        read_summary(tmp_path)
    assert str(caught.value) == f"{path}: no summary; run `plugnav report {tmp_path}` to write it"
    path.write_text("{oops")
    with pytest.raises(PlugnavError) as caught:
        read_summary(tmp_path)
    assert str(caught.value).startswith(f"{path}: not valid JSON (")


def test_the_protocol_names_the_episode_order_and_the_dtw_used() -> None:
    zigzag = [
        (float(x), 0.0, float(z)) for x, z in [(4, 7), (7, 5), (7, 6), (2, 0), (8, 1), (3, 6), (0, 0), (4, 3), (6, 1)]
    ]
    reference = [
        (float(x), 0.0, float(z)) for x, z in [(0, 0), (0, 8), (6, 8), (0, 7), (1, 6), (0, 5), (5, 6), (6, 6), (3, 3)]
    ]
    record = replace(_record("z"), positions=tuple(zigzag), reference_path=tuple(reference), distances=())
    exact = summarize([record])
    approx = summarize([record], {"run": {"order": "habitat"}, "metrics": {"dtw": "fastdtw"}})
    assert (exact["protocol"]["order"], exact["protocol"]["dtw"]) == ("file", "exact")
    assert (approx["protocol"]["order"], approx["protocol"]["dtw"]) == ("habitat", "fastdtw")
    assert approx["ndtw"] == ndtw(zigzag, reference, dtw="fastdtw") < exact["ndtw"] == ndtw(zigzag, reference)


def test_languages_are_counted_only_for_a_run_that_has_them() -> None:
    english, hindi = _record("a", language="en-US"), _record("b", language="hi-IN")
    summary = summarize([english, hindi, replace(english, episode_id="c")])
    assert summary["languages"] == {"en-US": 2, "hi-IN": 1}
    assert "languages" not in summarize(_two_runs())


def test_episodes_without_a_goal_are_named_and_left_out_of_the_means() -> None:
    goal_free = replace(_record("t"), has_goal=False)
    summary = summarize([_record("a"), goal_free, replace(goal_free, episode_id="u")])
    assert summary["unscored"] == (
        "2 episode(s) have no goal (a test split): they have no metrics, "
        "and the metric means cover the other episodes only"
    )
    assert (summary["episodes"], summary["scored_episodes"]) == (3, 1)
    assert "unscored" not in summarize(_two_runs())


def test_the_breakdowns_and_call_figures_are_those_of_their_own_functions() -> None:
    from plugnav.scoring.breakdowns import breakdowns
    from plugnav.scoring.calls import call_efficiency

    records = _two_runs()
    summary = summarize(records)
    assert summary["breakdowns"] == breakdowns(records) and "scene" in summary["breakdowns"]
    for key, value in call_efficiency(records).items():
        assert summary[key] == value, key
    assert summary["model_calls"] == 1.5 and summary["decisions"] == 2.0


@pytest.mark.parametrize(
    ("config", "expected"),
    [
        ({}, {"vision": "none", "language": "none", "seed": 0, "applies": False}),
        (
            {"ablate": {"vision": "shuffle", "language": "none", "seed": 3}, "agent": {"kind": "vlm"}},
            {"vision": "shuffle", "language": "none", "seed": 3, "applies": True},
        ),
        (
            {"ablate": {"language": "empty"}},  # the agent's kind defaults to vlm
            {"vision": "none", "language": "empty", "seed": 0, "applies": True},
        ),
        (
            {"ablate": {"vision": "blank"}, "agent": {"kind": "oracle"}},
            {
                "vision": "blank",
                "language": "none",
                "seed": 0,
                "applies": False,
                "note": "agent.kind = oracle calls no model: the ablation does not apply and changed nothing",
            },
        ),
        (
            {"ablate": {"vision": "none"}, "agent": {"kind": "zero"}},
            {"vision": "none", "language": "none", "seed": 0, "applies": False},
        ),
    ],
)
def test_the_ablation_is_recorded_with_whether_it_applied(config: dict, expected: dict) -> None:
    assert summarize([_record("a")], config)["ablation"] == expected
