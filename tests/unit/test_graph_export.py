"""``plugnav data export --strategy graph``: the graph agent's own conversations, labelled by the graph oracle."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from tests.unit.export_replay import assert_replays
from tests.unit.export_replay import export_rows as _rows
from tests.unit.export_replay import plane as _plane

from plugnav.config import build_config
from plugnav.train.export import ExportSettings, export_dataset, read_manifest

datasets = pytest.importorskip("datasets")

SOURCE = "embedded:val_unseen:2"
GRAPH = {
    "run.max_steps": 40,
    "spec.width": 32,
    "spec.height": 32,
    "agent.strategy": "graph",
    "agent.look_around": "never",
}


def _export(out: Path, *, dagger: float = 0.0) -> None:
    config = build_config(overrides=GRAPH)
    export_dataset(ExportSettings(SOURCE, strategy="graph", dagger_rate=dagger), config, out, make_simulator=_plane)


def test_a_graph_export_replays_as_the_graph_agents_own_evaluation(tmp_path: Path) -> None:
    _export(tmp_path / "data")
    rows = _rows(tmp_path / "data")
    config = build_config(overrides={**GRAPH, "run.episodes": SOURCE, "run.save_frames": "off"})
    assert_replays(rows, config, tmp_path / "run")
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
