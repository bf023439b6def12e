"""``plugnav data export``: the exported conversations are the agent's own, the labels the expert's."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import pytest
from tests.unit.export_replay import assert_replays
from tests.unit.export_replay import export_rows as _rows
from tests.unit.export_replay import plane as _plane

from plugnav.config import build_config
from plugnav.core import Action, AgentSpec, render_messages
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.evaluation import DEFAULT_COMPONENTS, Components, evaluate
from plugnav.eval.run_folder import read_records
from plugnav.testing import PlaneSimulator, ScriptedModel
from plugnav.train.export import MANIFEST, ExportSettings, export_dataset, read_manifest, shard_paths
from plugnav.train.rows import quiet_datasets, row_conversation

datasets = pytest.importorskip("datasets")

SOURCE = "embedded:val_unseen:2"
SPEC = AgentSpec(width=16, height=16)
OVERRIDES = {"run.max_steps": 12, "agent.visual_input": "images", "spec.width": 16, "spec.height": 16}


def _export(out: Path, *, dagger: float = 0.0, seed: int = 0, overrides: dict | None = None):
    config = build_config(overrides={**OVERRIDES, **(overrides or {})})
    settings = ExportSettings(SOURCE, dagger_rate=dagger, seed=seed)
    return export_dataset(settings, config, out, make_simulator=_plane)


def test_an_evaluation_step_and_an_exported_step_render_the_same_prompt(tmp_path: Path) -> None:
    _export(tmp_path / "data")
    rows = _rows(tmp_path / "data")
    replies = [row["messages"][-1]["content"][0]["text"] for row in rows]
    config = build_config(overrides={**OVERRIDES, "run.episodes": SOURCE, "run.save_frames": "off"})
    components = Components(
        simulator=_plane,
        model=lambda c: ScriptedModel(replies),
        agent=DEFAULT_COMPONENTS.agent,
    )
    evaluate(config, tmp_path / "run", components=components, progress=False)
    traces = [d.calls[0] for r in sorted(read_records(tmp_path / "run"), key=lambda r: r.index) for d in r.decisions]
    assert len(traces) == len(rows) > 10
    for row, trace in zip(rows, traces, strict=True):
        messages, reply = row_conversation(row)
        assert render_messages(messages) == trace.prompt == row["prompt"]
        assert reply == trace.reply
    assert "<image frame 1>" in rows[1]["prompt"]  # frames carry their episode indices


def test_labels_are_the_experts_and_the_reply_is_in_the_agents_format(tmp_path: Path) -> None:
    _export(tmp_path / "data")
    rows = _rows(tmp_path / "data")
    for row in rows:
        reply = json.loads(row["messages"][-1]["content"][0]["text"])
        assert list(reply) == ["action", "reflection"]
        assert reply["action"] == row["action"] == row["executed_action"]
        assert 0 < len(reply["reflection"]) <= 300
    assert {row["action"] for row in rows} >= {Action.MOVE_FORWARD.value}
    assert [r["messages"][0]["role"] for r in rows[:1]] == ["system"]
    assert [m["role"] for m in rows[0]["messages"]] == ["system", "user", "assistant"]


def test_dagger_steps_follow_another_action_and_the_agent_is_told_so(tmp_path: Path) -> None:
    _export(tmp_path / "data", dagger=0.5)
    rows = _rows(tmp_path / "data")
    off = [i for i, r in enumerate(rows) if r["action"] != r["executed_action"]]
    assert off, "a 0.5 DAgger rate left every step to the expert"
    for i in off:
        nxt = rows[i + 1] if i + 1 < len(rows) and rows[i + 1]["episode_id"] == rows[i]["episode_id"] else None
        if nxt is not None:
            assert f"({rows[i]['executed_action']})" in nxt["prompt"]  # the history shows what was carried out
    assert read_manifest(tmp_path / "data")["dagger_steps"] == len(off)


def test_dagger_steps_can_follow_the_current_model(tmp_path: Path) -> None:
    model = ScriptedModel([json.dumps({"action": "turn_right", "reflection": "model"})])
    config = build_config(overrides=OVERRIDES)
    settings = ExportSettings(SOURCE, dagger_rate=0.5, dagger_model="scripted")
    export_dataset(settings, config, tmp_path / "data", make_simulator=_plane, dagger_model=model)
    rows = _rows(tmp_path / "data")
    driven = [r for r in rows if r["action"] != r["executed_action"]]
    assert driven and all(r["executed_action"] == "turn_right" for r in driven)
    assert len(model.conversations) >= len(driven)  # asked on every DAgger step, even where it agreed
    assert render_messages(model.conversations[0]) in {r["prompt"] for r in rows}
    with pytest.raises(ConfigError, match="dagger_rate above 0"):
        ExportSettings(SOURCE, dagger_model="scripted")


def test_the_same_seed_gives_the_same_rows_and_a_rerun_resumes(tmp_path: Path) -> None:
    _export(tmp_path / "a", dagger=0.3, seed=4)
    _export(tmp_path / "b", dagger=0.3, seed=4)
    first = [(r["prompt"], r["messages"][-1]["content"][0]["text"]) for r in _rows(tmp_path / "a")]
    assert first == [(r["prompt"], r["messages"][-1]["content"][0]["text"]) for r in _rows(tmp_path / "b")]
    shard_paths(tmp_path / "a")[1].unlink()
    result = _export(tmp_path / "a", dagger=0.3, seed=4)
    assert (result.exported, result.episodes) == (1, 2)
    assert first == [(r["prompt"], r["messages"][-1]["content"][0]["text"]) for r in _rows(tmp_path / "a")]
    with pytest.raises(ConfigError, match="other settings"):
        _export(tmp_path / "a", dagger=0.3, seed=5)


def test_an_export_resumes_across_execution_keys_and_keys_added_since(tmp_path: Path) -> None:
    _export(tmp_path / "a")
    shard_paths(tmp_path / "a")[1].unlink()
    path = tmp_path / "a" / MANIFEST
    manifest = json.loads(path.read_text())
    del manifest["config"]["sim"]["render"]  # made by a plugnav without the key
    path.write_text(json.dumps(manifest))
    result = _export(tmp_path / "a", overrides={"sim.workers": "2"})
    assert (result.exported, result.episodes) == (1, 2)
    with pytest.raises(ConfigError, match=r"1 differ: config\.sim\.depth: False in the folder, True now"):
        _export(tmp_path / "a", overrides={"sim.depth": "true"})


def test_a_broken_export_folder_is_refused_with_one_line_that_says_why(tmp_path: Path) -> None:
    with pytest.raises(PlugnavError, match="no such export folder"):
        read_manifest(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(PlugnavError, match="not a plugnav export"):
        read_manifest(tmp_path / "empty")
    _export(tmp_path / "data")
    manifest = json.loads((tmp_path / "data" / MANIFEST).read_text())
    (tmp_path / "data" / MANIFEST).write_text(json.dumps({**manifest, "complete": False}))
    with pytest.raises(PlugnavError, match=r"half-written export \(2 of 2 episodes\)"):
        read_manifest(tmp_path / "data")
    (tmp_path / "data" / MANIFEST).write_text(json.dumps({**manifest, "format_version": 99}))
    with pytest.raises(PlugnavError, match="format version 99"):
        read_manifest(tmp_path / "data")
    (tmp_path / "data" / MANIFEST).write_text(json.dumps(manifest))
    for shard in shard_paths(tmp_path / "data"):
        shard.unlink()
    with pytest.raises(PlugnavError, match="empty export"):
        read_manifest(tmp_path / "data")


def test_the_manifest_records_strategy_template_hash_and_counts(tmp_path: Path) -> None:
    from plugnav.agent.prompt import template_hash

    result = _export(tmp_path / "data")
    manifest = read_manifest(tmp_path / "data")
    assert manifest["strategy"] == "seed"
    assert manifest["prompt_template_hash"] == template_hash(build_config().agent)
    assert manifest["examples"] == result.examples == sum(manifest["label_actions"].values())
    assert manifest["settings"]["episodes"] == SOURCE
    assert "prompt template hash" in (tmp_path / "data" / "README.md").read_text()


def test_a_strategy_without_an_expert_and_a_bad_rate_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"'two-call' has no expert to label it; known: seed, waypoints"):
        ExportSettings(SOURCE, strategy="two-call")
    with pytest.raises(ConfigError, match="dagger_rate"):
        ExportSettings(SOURCE, dagger_rate=1.0)


def test_a_folder_holding_something_else_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "other.txt").write_text("mine")
    with pytest.raises(
        PlugnavError, match=r"holds files plugnav did not write \(other.txt\); refusing to write an export"
    ):
        _export(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.txt"]


WAYPOINTS = {
    "run.max_steps": 40,
    "spec.width": 32,
    "spec.height": 32,
    "agent.strategy": "waypoints",
    "agent.look_around": "never",
    "agent.stop_votes": 2,
}


def _waypoints_export(out: Path, *, dagger: float = 0.0, model=None, overrides: dict | None = None):
    config = build_config(overrides={**WAYPOINTS, **(overrides or {})})
    settings = ExportSettings(
        SOURCE, strategy="waypoints", dagger_rate=dagger, dagger_model="scripted" if model else ""
    )
    return export_dataset(settings, config, out, make_simulator=_plane, dagger_model=model)


def _reply(row: dict) -> dict:
    return json.loads(row["messages"][-1]["content"][0]["text"])


def test_a_waypoints_export_is_the_waypoint_agents_own_conversation(tmp_path: Path) -> None:
    _waypoints_export(tmp_path / "data")
    rows = _rows(tmp_path / "data")
    config = build_config(overrides={**WAYPOINTS, "run.episodes": SOURCE, "run.save_frames": "off"})
    records = assert_replays(rows, config, tmp_path / "run")
    assert [r.metrics["success"] for r in records] == [1.0, 0.0]  # the second runs out of its 40 steps


def test_waypoint_labels_are_the_oracle_choosers_among_the_offered_numbers(tmp_path: Path) -> None:
    _waypoints_export(tmp_path / "data")
    rows = _rows(tmp_path / "data")
    config = build_config(
        overrides={**WAYPOINTS, "agent.kind": "waypoints-oracle", "run.episodes": SOURCE, "run.save_frames": "off"}
    )
    evaluate(config, tmp_path / "oracle", components=replace(DEFAULT_COMPONENTS, simulator=_plane), progress=False)
    oracle = [
        (r.episode_id, k, str(d.extras["choice"]))
        for r in sorted(read_records(tmp_path / "oracle"), key=lambda r: r.index)
        for k, d in enumerate(r.decisions, 1)
        if d.extras.get("decision")
    ]
    decide = [r for r in rows if r["tag"] == "decide"]
    assert [(r["episode_id"], r["step"], r["label"]) for r in decide] == oracle
    for row in decide:
        reply = _reply(row)
        assert list(reply) == ["choice", "reflection"]
        assert str(reply["choice"]) == row["label"] == row["executed_label"]
        offered = [int(n) for n in re.findall(r"^- (\d+):", row["prompt"], re.M)]
        assert reply["choice"] == "stop" or reply["choice"] in offered
        assert 0 < len(reply["reflection"]) <= 300
    walks = [r for r in decide if re.search(rf"^- {r['label']}: walk", r["prompt"], re.M)]
    assert walks and all(f"I take waypoint {r['label']}," in _reply(r)["reflection"] for r in walks)


def test_a_stop_check_is_answered_with_the_verdict_the_label_implies(tmp_path: Path) -> None:
    _waypoints_export(tmp_path / "data")
    rows = _rows(tmp_path / "data")
    checks = [r for r in rows if r["tag"] == "verify_stop"]
    assert len(checks) == 1  # the first episode's stop, confirmed
    reply = _reply(checks[0])
    assert list(reply) == ["reached", "alternative", "reflection"]
    assert reply["reached"] is True and checks[0]["label"] == "reached"
    assert "Has the end of the instruction been reached" in checks[0]["prompt"]
    manifest = read_manifest(tmp_path / "data")
    assert manifest["calls_by_tag"] == {"decide": len(rows) - 1, "verify_stop": 1}
    assert manifest["rollouts_succeeded"] == 1 and manifest["outcomes"]["0"]["success"] is True
    ended = manifest["outcomes"]["1"]
    assert (ended["steps"], ended["stopped"], ended["success"]) == (40, False, False) and ended["distance_m"] > 3.0


def test_waypoint_dagger_decisions_take_another_offered_number_and_the_history_shows_it(tmp_path: Path) -> None:
    _waypoints_export(tmp_path / "data", dagger=0.5)
    rows = _rows(tmp_path / "data")
    off = [i for i, r in enumerate(rows) if r["label"] != r["executed_label"]]
    assert off, "a 0.5 DAgger rate left every decision to the expert"
    for i in off:
        row = rows[i]
        assert row["executed_label"] != "stop"
        assert _reply(row)["choice"] == _choice(row["label"])  # the target stays the expert's
        nxt = rows[i + 1] if i + 1 < len(rows) and rows[i + 1]["episode_id"] == row["episode_id"] else None
        if nxt is not None:
            history = nxt["prompt"].split("# Part 4 - History", 1)[1]
            latest = history.split("\n- step ")[-1]
            assert f"chose {row['executed_label']}: " in latest
            executed = row["executed_label"]
            assert f"waypoint {executed}," in latest or f"I choose {executed} " in latest  # its reflection, too
    assert read_manifest(tmp_path / "data")["dagger_steps"] == len(off)


def test_a_dagger_model_answers_its_whole_decision_and_the_rows_keep_the_experts_answers(tmp_path: Path) -> None:
    model = ScriptedModel([json.dumps({"choice": "stop", "reflection": "model"})])
    _waypoints_export(tmp_path / "data", dagger=0.5, model=model)
    rows = _rows(tmp_path / "data")
    early = [i for i, r in enumerate(rows) if r["executed_label"] == "stop" and r["label"] != "stop"]
    assert early
    for i in early:
        check = rows[i + 1]
        assert (check["tag"], check["step"], check["episode_id"]) == (
            "verify_stop",
            rows[i]["step"],
            rows[i]["episode_id"],
        )
        reply = _reply(check)
        assert reply["reached"] is False and reply["alternative"] == _choice(rows[i]["label"])
        assert check["executed_label"] == "reached"  # the model's own check (unreadable: the stop stands)
        assert check["executed_action"] == "stop"
        assert i + 2 == len(rows) or rows[i + 2]["episode_id"] != check["episode_id"]  # the episode ended there
    assert len(model.conversations) == 2 * len(early)  # each DAgger decision: the choice, then the stop check
    assert "Has the end of the instruction been reached" in render_messages(model.conversations[1])


def test_a_dagger_models_unusable_reply_is_retried_as_at_test_time(tmp_path: Path) -> None:
    model = ScriptedModel(["I would rather not say."])
    _waypoints_export(tmp_path / "data", dagger=0.5, model=model)
    rows = _rows(tmp_path / "data")
    retries = [r for r in rows if r["tag"] == "retry"]
    assert retries, "an unusable reply was not asked again"
    for row in retries:
        assert row["executed_label"] == "unreadable" and row["label"] != "unreadable"
        assert "I would rather not say." in row["prompt"]  # the agent's retry shows the model's own reply
        assert str(_reply(row)["choice"]) == row["label"]  # the target is still the expert's
    assert read_manifest(tmp_path / "data")["calls_by_tag"]["retry"] == len(retries)


def test_each_strategy_exports_under_its_own_prompt_template_hash(tmp_path: Path) -> None:
    from plugnav.agent.waypoints import WaypointsAgent

    _waypoints_export(tmp_path / "data")
    manifest = read_manifest(tmp_path / "data")
    assert manifest["strategy"] == manifest["config"]["agent"]["strategy"] == "waypoints"
    assert manifest["prompt_template_hash"] == WaypointsAgent.template_hash(build_config(overrides=WAYPOINTS))
    _export(tmp_path / "seed")
    assert read_manifest(tmp_path / "seed")["prompt_template_hash"] != manifest["prompt_template_hash"]


def test_an_older_export_trains_but_does_not_resume(tmp_path: Path) -> None:
    _export(tmp_path / "data")
    manifest = json.loads((tmp_path / "data" / MANIFEST).read_text())
    (tmp_path / "data" / MANIFEST).write_text(json.dumps({**manifest, "format_version": 1}))
    assert read_manifest(tmp_path / "data")["format_version"] == 1
    with pytest.raises(ConfigError, match=r"format version 1 .* only version 2 exports resume"):
        _export(tmp_path / "data")


def _choice(value: str) -> int | str:
    return value if value == "stop" else int(value)


class _CountingExpert:
    """An expert whose answers name the call they answer; counts how often it is asked to label."""

    def __init__(self) -> None:
        self.labels = 0
        self.carried: list[Action] = []

    def reset(self, episode, spec, max_steps) -> None:
        self.labels = 0

    def label(self, observation):
        from plugnav.train.experts import Label

        self.labels += 1
        return Label("turn_left", Action.TURN_LEFT, "a reflection", ("move_forward",))

    def reply(self, value: str, label) -> str:
        return f"reply {value}"

    def read(self, text: str, label) -> str | None:
        return None

    def verdict(self, label) -> str:
        return "verdict not reached"

    def carried_out(self, observation, decision) -> None:
        self.carried.append(decision.action)


def test_the_expert_answers_through_the_evaluation_driver_seeing_each_calls_tag() -> None:
    from plugnav.agent.options import VERIFY_TAG
    from plugnav.core import Decision, GenerationSettings, Message, ModelCall
    from plugnav.eval.driver import drive_one
    from plugnav.train.expert_answers import ExpertAnswers

    def step():  # one round of two calls with other settings: a decision and its stop check
        decide = ModelCall((Message("user", ("decide",)),), GenerationSettings(8, 0.0), "decide")
        check = ModelCall((Message("user", ("check",)),), GenerationSettings(64, 0.0), VERIFY_TAG)
        replies = yield [decide, check]
        return Decision(Action.TURN_LEFT, "|".join(r.text for r in replies))

    expert = _CountingExpert()
    answers = ExpertAnswers(expert, 0.0, None)
    simulator, episode = PlaneSimulator(), _plane_episode()
    answers.reset(episode, simulator.spec, 10, seed=0)
    observation = simulator.reset(episode)
    answers.start_step(observation)
    decision = drive_one(answers, step())
    assert decision.reflection == "reply turn_left|verdict not reached"
    assert [(call.tag, answer.target) for call, answer in answers.answered] == [
        ("decide", "reply turn_left"),
        (VERIFY_TAG, "verdict not reached"),
    ]
    assert expert.labels == 1  # labelled once per decision, at its first call
    answers.carried_out(observation, decision)
    assert expert.carried == [Action.TURN_LEFT]
    with pytest.raises(PlugnavError, match="answers whole calls"):
        answers.generate([], GenerationSettings(8, 0.0))


def _plane_episode():
    from plugnav.core import Episode
    from plugnav.geometry import yaw_to_quaternion

    return Episode("e0", "plane/0", "walk", (0.0, 0.0, 0.0), yaw_to_quaternion(0.0), (2.0, 0.0, 0.0))


def test_datasets_progress_bars_are_off_only_inside_and_a_callers_choice_is_kept() -> None:
    import datasets

    @quiet_datasets()
    def bars_off_inside() -> bool:
        return datasets.are_progress_bars_disabled()

    datasets.enable_progress_bars()
    assert bars_off_inside()
    assert not datasets.are_progress_bars_disabled()
    datasets.disable_progress_bars()
    try:
        assert bars_off_inside()
        assert datasets.are_progress_bars_disabled()
    finally:
        datasets.enable_progress_bars()
