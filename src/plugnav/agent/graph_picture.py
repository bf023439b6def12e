"""The graph strategy's picture of its memory: the known places seen from above, the agent at the centre facing up.

Drawn only from :class:`~plugnav.agent.graph_memory.GraphMemory` (never from the simulator's map): edges as grey
lines, visited places as dark dots, frontiers as small orange rings, the frontiers offered at this decision as
numbered circles in the style of the view's overlay, and the agent as a red triangle. The scale fits every
node, at most ``MAX_PX_PER_M``; a bar in the corner says how long a metre is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from PIL import Image, ImageDraw

from plugnav.agent.graph_memory import GraphMemory
from plugnav.agent.overlay import CIRCLE_EDGE_RGB, CIRCLE_FILL_RGB, TEXT_RGB, _font, circle_radius
from plugnav.core import Point

BACKGROUND_RGB = (245, 245, 240)
EDGE_RGB = (150, 150, 150)
VISITED_RGB = (60, 60, 60)
FRONTIER_RGB = (235, 130, 20)
AGENT_RGB = (220, 30, 30)
MAX_PX_PER_M = 60.0  # a graph of one or two nodes is not blown up past this


def egocentric(position: Point, heading_rad: float, x: float, z: float) -> tuple[float, float]:
    """``(forward, left)`` metres of world point ``(x, z)`` from an agent at ``position`` facing ``heading_rad``."""
    dx, dz = x - position[0], z - position[2]
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return (-s * dx - c * dz, -c * dx + s * dz)


def draw_graph(
    memory: GraphMemory,
    position: Point,
    heading_rad: float,
    offered: Mapping[int, int],
    width: int,
    height: int,
) -> np.ndarray:
    """The picture ``(height, width, 3)`` uint8 of ``memory`` around the agent; ``offered`` maps node id -> number."""
    image = Image.new("RGB", (width, height), BACKGROUND_RGB)
    draw = ImageDraw.Draw(image)
    r = circle_radius(width, height)
    cx, cy = width / 2, height / 2
    local = {n.id: egocentric(position, heading_rad, n.x, n.z) for n in memory.nodes.values()}
    extent = max([max(abs(f), abs(left)) for f, left in local.values()] + [0.5])
    scale = min(MAX_PX_PER_M, (min(width, height) / 2 - r - 2) / extent)

    def pixel(node_id: int) -> tuple[float, float]:
        forward, left = local[node_id]
        return (cx - left * scale, cy - forward * scale)

    line = max(1, round(r / 6))
    for a, others in sorted(memory.edges.items()):
        for b in sorted(others):
            if a < b:
                draw.line((pixel(a), pixel(b)), fill=EDGE_RGB, width=line)
    dot = max(2, round(r / 3))
    for node in memory.nodes.values():
        u, v = pixel(node.id)
        if node.visited:
            draw.ellipse((u - dot, v - dot, u + dot, v + dot), fill=VISITED_RGB)
        elif node.id not in offered:
            draw.ellipse((u - dot, v - dot, u + dot, v + dot), outline=FRONTIER_RGB, width=max(1, dot // 2))
    font = _font(round(1.3 * r))
    for node_id, number in sorted(offered.items(), key=lambda item: item[1]):
        u, v = pixel(node_id)
        draw.ellipse((u - r, v - r, u + r, v + r), fill=CIRCLE_FILL_RGB, outline=FRONTIER_RGB, width=line + 1)
        draw.text((u, v), str(number), fill=TEXT_RGB, font=font, anchor="mm")
    tip = r * 0.9
    draw.polygon([(cx, cy - tip), (cx - tip * 0.6, cy + tip * 0.6), (cx + tip * 0.6, cy + tip * 0.6)], fill=AGENT_RGB)
    bar = scale  # one metre
    y = height - r / 2 - 2
    draw.line(((4, y), (4 + bar, y)), fill=CIRCLE_EDGE_RGB, width=line)
    return np.asarray(image)
