"""``plugnav data export``: the exported conversations are the agent's own, the labels the expert's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from plugnav.config import build_config
from plugnav.core import Action, AgentSpec, render_messages
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.evaluation import DEFAULT_COMPONENTS, Components, evaluate
from plugnav.eval.run_folder import read_records
from plugnav.testing import PlaneSimulator, ScriptedModel
from plugnav.train.export import MANIFEST, ExportSettings, export_dataset, read_manifest, shard_paths
from plugnav.train.rows import row_conversation

datasets = pytest.importorskip("datasets")

SOURCE = "embedded:val_unseen:2"
SPEC = AgentSpec(width=16, height=16)
OVERRIDES = {"run.max_steps": 12, "agent.visual_input": "images", "spec.width": 16, "spec.height": 16}


def _plane(config) -> PlaneSimulator:
    return PlaneSimulator(config.spec)


def _export(out: Path, *, dagger: float = 0.0, seed: int = 0, overrides: dict | None = None):
    config = build_config(overrides={**OVERRIDES, **(overrides or {})})
    settings = ExportSettings(SOURCE, dagger_rate=dagger, seed=seed)
    return export_dataset(settings, config, out, make_simulator=_plane)


def _rows(out: Path) -> list[dict]:
    table = datasets.Dataset.from_parquet([str(p) for p in shard_paths(out)], keep_in_memory=True)
    return [table[i] for i in range(len(table))]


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
    with pytest.raises(ConfigError, match="waypoints"):
        ExportSettings(SOURCE, strategy="waypoints")
    with pytest.raises(ConfigError, match="dagger_rate"):
        ExportSettings(SOURCE, dagger_rate=1.0)


def test_a_folder_holding_something_else_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "other.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not an export folder"):
        _export(tmp_path)
