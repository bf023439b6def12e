"""Proposals drawn on the frame (VLMnav's idea): a numbered circle at each waypoint, an arrow to it from the
bottom centre, so the model answers with a number instead of a geometric description.

Walking proposals sit where their waypoint on the floor projects into the image; one outside the view (a
panorama's direction behind the agent) sits at its side edge, above or below the quarter turn's circle.
Turning options sit at a side edge (turn left / right) or at the top centre (0, turning around). Sizes
scale with the frame, so the numbers stay legible from 224x224 to 640x480.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from plugnav.agent.proposals import TURN, TURN_AROUND_RAD, Proposal, focal_px
from plugnav.core import AgentSpec

ARROW_RGB = (230, 30, 30)
CIRCLE_FILL_RGB = (255, 255, 255)
CIRCLE_EDGE_RGB = (20, 20, 20)
TEXT_RGB = (0, 0, 0)
RADIUS_SHARE = 0.05  # circle radius as a share of the shorter image side
MIN_RADIUS_PX = 10


def circle_radius(width: int, height: int) -> int:
    """The circle radius in pixels for a frame of this size."""
    return max(MIN_RADIUS_PX, round(RADIUS_SHARE * min(width, height)))


def anchor(proposal: Proposal, spec: AgentSpec, width: int, height: int) -> tuple[float, float]:
    """Pixel (column, row) of a proposal's circle on a ``width`` x ``height`` frame."""
    r = circle_radius(width, height)
    pad = r + 2
    if proposal.kind == TURN and abs(abs(proposal.angle_rad) - TURN_AROUND_RAD) < 1e-6:
        return (width / 2, pad)
    if proposal.kind == TURN:
        return (pad if proposal.angle_rad > 0 else width - pad, height / 2)
    forward = proposal.distance_m * math.cos(proposal.angle_rad)
    left = proposal.distance_m * math.sin(proposal.angle_rad)
    f = focal_px(width, spec.hfov_deg)
    u = width / 2 - f * left / forward if forward > 1e-3 else math.inf
    if not pad <= u <= width - pad:
        return _outside(proposal.angle_rad, spec, width, height, pad)
    v = height / 2 + f * spec.camera_height_m / forward
    return (u, min(max(v, pad), height - pad))


def _outside(angle_rad: float, spec: AgentSpec, width: int, height: int, pad: float) -> tuple[float, float]:
    """A direction out of view (a panorama's): at its side edge, lower the nearer it is to the view, the
    top quarter for directions behind; the middle of the edge is left to the quarter turn."""
    half = math.radians(spec.hfov_deg) / 2
    share = min(1.0, max(0.0, (abs(angle_rad) - half) / max(math.pi - half, 1e-6)))  # 0 beside the view, 1 behind
    if share < 0.5:
        v = height - pad - share / 0.5 * (0.4 * height - pad)
    else:
        v = pad + (1.0 - share) / 0.5 * (0.4 * height - pad)
    return (pad if angle_rad > 0 else width - pad, v)


@functools.cache
def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def draw_proposals(rgb: np.ndarray, proposals: Sequence[Proposal], spec: AgentSpec) -> np.ndarray:
    """A copy of ``rgb`` ``(H, W, 3)`` uint8 with every proposal drawn on it."""
    image = Image.fromarray(np.asarray(rgb, dtype=np.uint8)).convert("RGB")
    width, height = image.size
    draw = ImageDraw.Draw(image)
    r = circle_radius(width, height)
    line = max(2, round(r / 5))
    font = _font(round(1.3 * r))
    origin = (width / 2, height - 1)
    anchors = [(p, anchor(p, spec, width, height)) for p in proposals]
    for proposal, (u, v) in anchors:
        if proposal.number == 0:
            continue
        _arrow(draw, origin, (u, v), r, line)
    for proposal, (u, v) in anchors:
        draw.ellipse((u - r, v - r, u + r, v + r), fill=CIRCLE_FILL_RGB, outline=CIRCLE_EDGE_RGB, width=line)
        draw.text((u, v), str(proposal.number), fill=TEXT_RGB, font=font, anchor="mm")
    return np.asarray(image)


def _arrow(draw: ImageDraw.ImageDraw, start: tuple[float, float], end: tuple[float, float], r: int, line: int) -> None:
    """A line from ``start`` to the circle at ``end`` with a head touching the circle."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    length = math.hypot(dx, dy)
    if length <= r + 1:
        return
    ux, uy = dx / length, dy / length
    tip = (end[0] - ux * r, end[1] - uy * r)
    draw.line((start, tip), fill=ARROW_RGB, width=line)
    head = 2.5 * line + 3
    back = (tip[0] - ux * head, tip[1] - uy * head)
    side = (-uy * head * 0.6, ux * head * 0.6)
    draw.polygon([tip, (back[0] + side[0], back[1] + side[1]), (back[0] - side[0], back[1] - side[1])], fill=ARROW_RGB)
