"""``plugnav data export --strategy graph``: the graph agent's own conversations, labelled by the graph oracle."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from plugnav.config import build_config
from plugnav.core import render_messages
from plugnav.eval.evaluation import DEFAULT_COMPONENTS, Components, evaluate
from plugnav.eval.run_folder import read_records
from plugnav.testing import PlaneSimulator, ScriptedModel
from plugnav.train.export import ExportSettings, export_dataset, read_manifest, shard_paths
from plugnav.train.rows import row_conversation

datasets = pytest.importorskip("datasets")

SOURCE = "embedded:val_unseen:2"
GRAPH = {
    "run.max_steps": 40,
    "spec.width": 32,
    "spec.height": 32,
    "agent.strategy": "graph",
    "agent.look_around": "never",
}


def _plane(config) -> PlaneSimulator:
    return PlaneSimulator(config.spec, depth=config.sim.depth)


def _export(out: Path, *, dagger: float = 0.0) -> None:
    config = build_config(overrides=GRAPH)
    export_dataset(ExportSettings(SOURCE, strategy="graph", dagger_rate=dagger), config, out, make_simulator=_plane)


def _rows(out: Path) -> list[dict]:
    table = datasets.Dataset.from_parquet([str(p) for p in shard_paths(out)], keep_in_memory=True)
    return [table[i] for i in range(len(table))]


def test_a_graph_export_replays_as_the_graph_agents_own_evaluation(tmp_path: Path) -> None:
    _export(tmp_path / "data")
    rows = _rows(tmp_path / "data")
    replies = [row["messages"][-1]["content"][0]["text"] for row in rows]
    config = build_config(overrides={**GRAPH, "run.episodes": SOURCE, "run.save_frames": "off"})
    components = Components(simulator=_plane, model=lambda c: ScriptedModel(replies), agent=DEFAULT_COMPONENTS.agent)
    evaluate(config, tmp_path / "run", components=components, progress=False)
    records = sorted(read_records(tmp_path / "run"), key=lambda r: r.index)
    traces = [(k, call) for r in records for k, d in enumerate(r.decisions, 1) for call in d.calls]
    assert len(traces) == len(rows) > 4
    for row, (step, trace) in zip(rows, traces, strict=True):
        messages, reply = row_conversation(row)
        assert render_messages(messages) == trace.prompt == row["prompt"]
        assert (row["step"], row["tag"], reply) == (step, trace.tag, trace.reply)
    assert read_manifest(tmp_path / "data")["strategy"] == "graph"


def test_under_dagger_the_expert_keeps_the_agents_map_and_labels_only_what_is_offered(tmp_path: Path) -> None:
    _export(tmp_path / "data", dagger=0.5)
    rows = _rows(tmp_path / "data")
    decide = [r for r in rows if r["tag"] == "decide"]
    assert any(r["label"] != r["executed_label"] for r in decide)
    frontier_offers = 0
    for row in decide:
        offered = [int(n) for n in re.findall(r"^- (\d+):", row["prompt"], re.M)]
        schema_choices = re.search(r'"choice": <one of ([\d, ]+), or "stop">', row["prompt"]).group(1)
        assert offered == [int(n) for n in schema_choices.split(", ")]  # the listed options are the offered ones
        reply = json.loads(row["messages"][-1]["content"][0]["text"])
        assert reply["choice"] == "stop" or reply["choice"] in offered
        assert row["executed_label"] == "stop" or int(row["executed_label"]) in offered
        frontier_offers += bool(re.search(r"^- \d+: go back to a place seen", row["prompt"], re.M))
    assert frontier_offers > 0
