"""The graph strategy's map in the report: the nodes and edges the agent remembered, over the episode's map.

Read from the records alone: each decision's ``extras["graph_changes"]`` says which nodes (world ``x, z``
metres, from the agent's odometry) and edges it added, which frontiers it reached and which it dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

from PIL import Image, ImageDraw

from plugnav.core import TopDownMap
from plugnav.scoring.records import EpisodeRecord

EDGE_RGB = (90, 90, 200)
VISITED_RGB = (40, 40, 160)
FRONTIER_RGB = (0, 170, 170)


@dataclass(frozen=True)
class RememberedGraph:
    """The agent's graph at the end of an episode."""

    nodes: dict[int, tuple[float, float, bool]]  # id -> (x, z, visited)
    edges: tuple[tuple[int, int], ...]


def remembered_graph(record: EpisodeRecord) -> RememberedGraph | None:
    """The graph the record's decisions built, or ``None`` when no decision carries one (another strategy)."""
    nodes: dict[int, tuple[float, float, bool]] = {}
    edges: set[tuple[int, int]] = set()
    found = False
    for decision in record.decisions:
        changes = decision.extras.get("graph_changes")
        if not isinstance(changes, dict):
            continue
        found = True
        for node_id, x, z, visited in changes.get("nodes", []):
            nodes[int(node_id)] = (float(x), float(z), bool(visited))
        for a, b in changes.get("edges", []):
            edges.add((int(a), int(b)))
        for node_id in changes.get("visited", []):
            if node_id in nodes:
                x, z, _ = nodes[node_id]
                nodes[node_id] = (x, z, True)
        for node_id in changes.get("dropped", []):
            nodes.pop(int(node_id), None)
    if not found:
        return None
    kept = tuple(sorted((a, b) for a, b in edges if a in nodes and b in nodes))
    return RememberedGraph(nodes, kept)


def draw_remembered_graph(image: Image.Image, top_down: TopDownMap, graph: RememberedGraph) -> None:
    """Draw ``graph`` onto ``image`` (the episode's map) in place: edges, visited dots, frontier rings."""
    draw = ImageDraw.Draw(image)
    width = max(1, round(0.03 * top_down.scale))
    radius = max(2, round(0.08 * top_down.scale))

    def pixel(node_id: int) -> tuple[float, float]:
        x, z, _ = graph.nodes[node_id]
        return top_down.to_pixel((x, 0.0, z))

    for a, b in graph.edges:
        draw.line((pixel(a), pixel(b)), fill=EDGE_RGB, width=width)
    for node_id, (_, _, visited) in sorted(graph.nodes.items()):
        u, v = pixel(node_id)
        box = (u - radius, v - radius, u + radius, v + radius)
        if visited:
            draw.ellipse(box, fill=VISITED_RGB)
        else:
            draw.ellipse(box, outline=FRONTIER_RGB, width=max(1, radius // 2))
