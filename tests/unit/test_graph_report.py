"""The report draws the graph strategy's remembered map over the episode's top-down map, from the records alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from plugnav.config import build_config
from plugnav.core import TopDownMap
from plugnav.eval.evaluation import evaluate
from plugnav.eval.run_folder import read_records, save_episode_map
from plugnav.report.graph_map import FRONTIER_RGB, VISITED_RGB, remembered_graph
from plugnav.report.html import write_episode_map
from plugnav.testing import PLANE_BACKEND

BLIND_GRAPH = {
    "sim.backend": PLANE_BACKEND,
    "run.episodes": "embedded:val_unseen:1",
    "run.max_steps": 60,
    "run.save_frames": "off",
    "spec.width": 32,
    "spec.height": 32,
    "agent.kind": "vlm",
    "agent.strategy": "graph",
    "agent.look_around": "never",
    "vlm.backend": "random",
}


def test_the_agents_graph_is_rebuilt_from_the_records_and_drawn_on_the_map(tmp_path: Path) -> None:
    run = tmp_path / "run"
    evaluate(build_config(overrides=BLIND_GRAPH), run, command=["test"], progress=False)
    (record,) = read_records(run)
    graph = remembered_graph(record)
    assert graph is not None
    decisions = [d for d in record.decisions if d.extras.get("decision")]
    last = decisions[-1].extras
    assert len(graph.nodes) == last["graph_nodes"] and len(graph.edges) == last["graph_edges"]
    assert sum(not visited for _, _, visited in graph.nodes.values()) == last["graph_frontiers"]
    xs = [p[0] for p in record.positions] + [x for x, _, _ in graph.nodes.values()]
    zs = [p[2] for p in record.positions] + [z for _, z, _ in graph.nodes.values()]
    scale = 20.0
    top_down = TopDownMap(np.full((400, 400, 3), 255, dtype=np.uint8), scale, min(xs) - 2.0, min(zs) - 2.0)
    save_episode_map(run, record.episode_id, top_down)
    with Image.open(write_episode_map(run, record, tmp_path)) as drawn:
        pixels = np.asarray(drawn.convert("RGB")).reshape(-1, 3)
    for color in (VISITED_RGB, FRONTIER_RGB):
        assert (pixels == np.array(color)).all(axis=1).any(), f"no {color} on the map"


def test_a_record_of_another_strategy_has_no_graph(tmp_path: Path) -> None:
    run = tmp_path / "run"
    evaluate(build_config(overrides={**BLIND_GRAPH, "agent.strategy": "waypoints"}), run, progress=False)
    (record,) = read_records(run)
    assert remembered_graph(record) is None
