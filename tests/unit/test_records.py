"""Episode records and the run folder: JSON round trip, crash-cut lines, config checks, summary."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace

import pytest
from tests.old_configs import save_with_old_key_names
from tests.unit.runner_doubles import GoalSeekingAgent, PlaneSimulator, RaisingAgent, make_episode

from plugnav.config import AgentConfig, Config, OpenAIConfig, RayConfig, RunConfig, SimConfig, apply_overrides
from plugnav.core import Action, CallTrace
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.run_folder import (
    CONFIG_FILE,
    EPISODES_FILE,
    RecordWriter,
    config_document,
    load_run_config,
    prepare_run_folder,
    read_config_document,
    read_records,
    safe_name,
    scrub_secrets,
)
from plugnav.eval.run_summary import write_summary
from plugnav.eval.runner import run_episode
from plugnav.scoring.metrics import METRIC_KEYS, wilson_interval
from plugnav.scoring.records import RECORD_FORMAT, EpisodeRecord, StepDecision, compute_metrics
from plugnav.scoring.summary import summarize


def _record(i: int = 0, **changes) -> EpisodeRecord:
    record = run_episode(PlaneSimulator(), GoalSeekingAgent(), make_episode(i), RunConfig(max_steps=40), index=i)
    return EpisodeRecord.from_dict({**record.to_dict(), **changes})


def test_json_round_trip_is_exact() -> None:
    reply = '"><img src=x onerror=alert(1)> ü'
    trace = CallTrace("decide", "=== user ===\n<video frames 0,1>", reply, 10, 2, 0.5, parse_error=None)
    record = _record(0, decisions=[asdict(StepDecision(action="stop", calls=(trace,), extras={"choice": 2}))])
    line = record.to_json()
    assert "\n" not in line
    again = EpisodeRecord.from_json(line)
    assert again == record
    assert isinstance(again.positions[0], tuple) and isinstance(again.decisions[0], StepDecision)
    assert json.loads(line)["actions"] == ["stop"]


def test_non_finite_numbers_become_null() -> None:
    record = _record(0, distances=[None, math.inf], shortest_distance=math.nan)
    data = json.loads(record.to_json())
    assert data["distances"][:2] == [None, None] and data["shortest_distance"] is None


def test_metrics_are_recomputable_from_the_record_alone() -> None:
    record = _record(3)
    assert set(record.metrics) == set(METRIC_KEYS)
    assert compute_metrics(EpisodeRecord.from_json(record.to_json())) == record.metrics
    assert record.metrics["success"] == 1.0


def test_truncated_last_line_is_dropped_and_repaired(tmp_path) -> None:
    with RecordWriter(tmp_path) as writer:
        writer.append(_record(0))
        writer.append(_record(1))
    path = tmp_path / EPISODES_FILE
    intact = path.read_bytes()
    cut = _record(2).to_json().encode()[:57]
    path.write_bytes(intact + cut)  # a crash in the middle of a write
    assert [r.episode_id for r in read_records(tmp_path)] == ["ep0", "ep1"]
    assert path.read_bytes() == intact + cut  # reading alone does not rewrite
    assert [r.episode_id for r in read_records(tmp_path, repair=True)] == ["ep0", "ep1"]
    assert path.read_bytes() == intact
    with RecordWriter(tmp_path) as writer:
        writer.append(_record(2))
    assert [r.episode_id for r in read_records(tmp_path)] == ["ep0", "ep1", "ep2"]


def test_broken_line_in_the_middle_is_an_error(tmp_path) -> None:
    (tmp_path / EPISODES_FILE).write_text(_record(0).to_json() + "\n{oops\n" + _record(1).to_json() + "\n")
    with pytest.raises(PlugnavError, match="line 2 is not a valid episode record"):
        read_records(tmp_path)


def test_duplicate_episode_is_an_error(tmp_path) -> None:
    line = _record(0).to_json() + "\n"
    (tmp_path / EPISODES_FILE).write_text(line + line)
    with pytest.raises(PlugnavError, match="more than once: ep0"):
        read_records(tmp_path)


def test_config_mismatch_names_the_keys(tmp_path) -> None:
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=50)), ["plugnav", "eval"])
    (tmp_path / EPISODES_FILE).write_text(_record(0).to_json() + "\n")
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=50)), ["plugnav", "eval", "--resume"])  # same: fine
    with pytest.raises(ConfigError) as info:
        prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=500, limit=4)), None)
    message = str(info.value)
    assert "run.max_steps: 50 in the folder, 500 now" in message
    assert "run.limit" in message and "2 key(s) differ" in message
    assert load_run_config(tmp_path).run.max_steps == 50


def test_a_folder_without_finished_episodes_takes_a_new_configuration(tmp_path) -> None:
    prepare_run_folder(tmp_path, Config(agent=AgentConfig(prompt="nope")), None)  # that start then failed
    prepare_run_folder(tmp_path, Config(agent=AgentConfig(prompt="compact")), None)
    assert load_run_config(tmp_path).agent.prompt == "compact"


def test_a_run_resumes_with_other_execution_settings(tmp_path) -> None:
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=50)), None)
    (tmp_path / EPISODES_FILE).write_text(_record(0).to_json() + "\n")
    faster = Config(
        run=RunConfig(max_steps=50, batch=8, executor="ray"), ray=RayConfig(workers=4), sim=SimConfig(workers=2)
    )
    prepare_run_folder(tmp_path, faster, None)  # how episodes run is not what is evaluated
    assert load_run_config(tmp_path).run.batch == 1  # config.json keeps the first session's values


def test_a_folder_saved_with_the_old_key_names_loads_and_resumes(tmp_path) -> None:
    config = Config(
        run=RunConfig(max_steps=50), openai=OpenAIConfig(base_url="http://gpu1:8000/v1"), ray=RayConfig(workers=2)
    )
    prepare_run_folder(tmp_path, config, None)
    (tmp_path / EPISODES_FILE).write_text(_record(0).to_json() + "\n")
    old = save_with_old_key_names(tmp_path)
    assert old["vlm"]["base_url"] == "http://gpu1:8000/v1" and old["run"]["ray_workers"] == 2

    assert load_run_config(tmp_path) == config
    assert read_config_document(tmp_path)["config"]["openai"]["base_url"] == "http://gpu1:8000/v1"
    # Other execution settings (under their new names) are still no change to what is evaluated.
    prepare_run_folder(tmp_path, replace(config, ray=RayConfig(workers=4), sim=SimConfig(workers=2)), None)
    assert json.loads((tmp_path / CONFIG_FILE).read_text())["config"] == old  # the folder keeps what it was made with
    with pytest.raises(ConfigError) as info:
        prepare_run_folder(tmp_path, replace(config, openai=OpenAIConfig(base_url="http://gpu2:8000/v1")), None)
    assert "1 key(s) differ: openai.base_url: 'http://gpu1:8000/v1' in the folder" in str(info.value)


def test_secrets_are_scrubbed() -> None:
    doc = config_document(
        Config(openai=OpenAIConfig(base_url="https://bob:hunter2@example.com/v1")),
        ["plugnav", "eval", "--base-url", "http://u:p@10.0.0.1:8000/v1"],
    )
    text = json.dumps(doc)
    assert "hunter2" not in text and "u:p@" not in text
    assert doc["config"]["openai"]["api_key_env"] == "OPENAI_API_KEY"  # a variable's name, not a secret
    assert doc["config"]["agent"]["max_new_tokens"] == 128
    assert scrub_secrets({"api_key": "sk-123", "hf_token": "hf_x", "n": {"secret": "s"}}) == {
        "api_key": "<redacted>",
        "hf_token": "<redacted>",
        "n": {"secret": "<redacted>"},
    }


def test_summary_keys_and_values(tmp_path) -> None:
    good = [_record(i) for i in range(3)]
    failed = run_episode(PlaneSimulator(), RaisingAgent([Action.MOVE_FORWARD], fail_at=3), make_episode(9), RunConfig())
    summary = summarize([*good, failed], {"run": {"episodes": "x.json", "max_steps": 40}})
    for key in (*METRIC_KEYS, "episodes", "sr_ci95", "end_reasons", "mean_steps", "parse_error_share"):
        assert key in summary
    for key in ("tokens_per_step", "s_per_step", "episodes_per_hour", "stop_on_success", "protocol"):
        assert key in summary
    assert summary["episodes"] == 4
    assert (summary["errors"], summary["scored_episodes"], summary["score_errors"]) == (1, 3, False)
    assert summary["success"] == pytest.approx(1.0)  # the errored episode is counted, not scored
    assert summary["end_reasons"] == {"stopped": 3, "error": 1}
    assert summary["sr_ci95"] == list(wilson_interval(3, 3))
    scored = summarize([*good, failed], {"run": {"episodes": "x.json", "max_steps": 40, "score_errors": True}})
    assert scored["success"] == pytest.approx(0.75) and scored["scored_episodes"] == 4
    assert scored["sr_ci95"] == list(wilson_interval(3, 4))
    assert summary["mean_steps"] == pytest.approx(sum(r.steps for r in [*good, failed]) / 4)
    assert summary["stop_on_success"] is False and "privileged" not in summary
    assert summary["protocol"]["max_steps"] == 40


def test_episodes_per_hour_counts_overlapping_time_once() -> None:
    a = _record(0, started_at=100.0, wall_time_s=10.0)
    b = _record(1, started_at=105.0, wall_time_s=10.0)  # overlaps a (lockstep)
    c = _record(2, started_at=1000.0, wall_time_s=5.0)  # after a pause (resumed)
    summary = summarize([a, b, c])
    assert summary["wall_time_s"] == pytest.approx(20.0)
    assert summary["episodes_per_hour"] == pytest.approx(3 * 3600 / 20.0)


def test_write_summary_reads_the_folder(tmp_path) -> None:
    prepare_run_folder(tmp_path, Config(run=RunConfig(stop_on_success=True)), [])
    with RecordWriter(tmp_path) as writer:
        writer.append(_record(0))
    summary = write_summary(tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    assert summary["stop_on_success"] is True and "privileged" in summary


def test_safe_name() -> None:
    assert safe_name("12") == "12"
    assert safe_name("../etc/passwd") == "_etc_passwd"
    assert safe_name("") == "_"


def test_two_writers_never_share_a_run_folder(tmp_path) -> None:
    from plugnav.eval.run_folder import RecordWriter

    with RecordWriter(tmp_path) as writer:
        writer.append(_record(0))
        with pytest.raises(PlugnavError, match="another plugnav process is writing this run folder"):
            RecordWriter(tmp_path)
    with RecordWriter(tmp_path) as writer:  # released on close
        writer.append(_record(1))
    assert [r.episode_id for r in read_records(tmp_path)] == [_record(0).episode_id, _record(1).episode_id]


def test_a_format_1_record_is_read_as_one_trace_per_decision() -> None:
    current = _record(0).to_dict()
    old_decision = {
        "action": "turn_left",
        "reflection": "a wall",
        "raw_text": "no json",
        "parse_error": "the reply is not a JSON object",
        "retries": 1,
        "prompt_tokens": 900,
        "completion_tokens": 30,
        "latency_s": 0.4,
        "collided": False,
    }
    old = {**current, "format": 1, "decisions": [old_decision, {"action": "stop", "collided": False}]}
    record = EpisodeRecord.from_json(json.dumps(old))
    assert record.format == RECORD_FORMAT
    first, second = record.decisions
    assert (first.raw_text, first.parse_error, first.retries) == ("no json", "the reply is not a JSON object", 1)
    assert (first.prompt_tokens, first.completion_tokens, first.latency_s) == (900, 30, 0.4)
    assert [c.tag for c in first.calls] == ["decide"]
    assert second.calls == () and second.prompt_tokens is None and second.retries == 0
    assert EpisodeRecord.from_json(record.to_json()) == record  # written again in the current format


def test_a_record_of_an_unknown_format_is_refused() -> None:
    with pytest.raises(ValueError, match="record format 9"):
        EpisodeRecord.from_dict({**_record(0).to_dict(), "format": 9})


def test_a_folder_from_before_a_new_key_resumes_when_the_key_is_at_its_default(tmp_path) -> None:
    config = Config(run=RunConfig(max_steps=40))
    prepare_run_folder(tmp_path, config, ["t"])
    with RecordWriter(tmp_path) as writer:
        writer.append(_record(0))
    document = json.loads((tmp_path / "config.json").read_text())
    del document["config"]["metrics"]  # as written by a plugnav without metrics.dtw
    del document["config"]["run"]["order"]
    (tmp_path / "config.json").write_text(json.dumps(document))
    prepare_run_folder(tmp_path, config, ["t"])  # no error: the defaults are what the old version did
    changed = apply_overrides(config, {"run.order": "habitat"})
    with pytest.raises(ConfigError, match=r"run\.order"):
        prepare_run_folder(tmp_path, changed, ["t"])
