"""Synthetic planar depth images of rooms made of vertical walls, for the proposal and overlay tests."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from plugnav.core import AgentSpec

Segment = tuple[tuple[float, float], tuple[float, float]]  # ((forward, left), (forward, left)) metres
WALL_HEIGHT_M = 2.5


def render_depth(walls: Sequence[Segment], spec: AgentSpec, yaw_offset_rad: float = 0.0) -> np.ndarray:
    """Planar depth (metres) seen from the origin turned ``yaw_offset_rad``: walls from the floor to 2.5 m, a floor."""
    f = (spec.width / 2.0) / math.tan(math.radians(spec.hfov_deg) / 2.0)
    depth = np.zeros((spec.height, spec.width), dtype=np.float32)
    rows = np.arange(spec.height) + 0.5 - spec.height / 2.0
    for col in range(spec.width):
        x = (col + 0.5 - spec.width / 2.0) / f  # right per unit forward
        bearing = yaw_offset_rad + math.atan2(-x, 1.0)
        ray = (math.cos(bearing), math.sin(bearing))
        hit = min((t for wall in walls if (t := _hit(ray, wall)) is not None), default=math.inf)
        z_wall = hit * math.cos(math.atan(x))
        for row, offset in enumerate(rows):
            height_at_wall = spec.camera_height_m - offset / f * z_wall
            if 0.0 <= height_at_wall <= WALL_HEIGHT_M:
                depth[row, col] = z_wall
            elif offset > 0:
                depth[row, col] = spec.camera_height_m * f / offset  # the floor
            else:
                depth[row, col] = (WALL_HEIGHT_M - spec.camera_height_m) * f / -offset  # the ceiling
    return depth


def _hit(ray: tuple[float, float], wall: Segment) -> float | None:
    (ax, ay), (bx, by) = wall
    dx, dy = bx - ax, by - ay
    denom = ray[0] * dy - ray[1] * dx
    if abs(denom) < 1e-12:
        return None
    t = (ax * dy - ay * dx) / denom
    s = (ax * ray[1] - ay * ray[0]) / denom
    return t if t > 0 and 0.0 <= s <= 1.0 else None


def corridor(half_width: float = 0.6, length: float = 8.0) -> list[Segment]:
    return [((-1.0, half_width), (length, half_width)), ((-1.0, -half_width), (length, -half_width))]


def dead_end(distance: float = 0.5) -> list[Segment]:
    return [((distance, -20.0), (distance, 20.0))]


def doorway(distance: float = 2.5, centre_left: float = 1.0, width: float = 1.0) -> list[Segment]:
    """A wall ahead with one opening; a far wall behind the opening."""
    low, high = centre_left - width / 2, centre_left + width / 2
    return [((distance, -20.0), (distance, low)), ((distance, high), (distance, 20.0)), ((9.0, -20.0), (9.0, 20.0))]


def open_room(size: float = 6.0) -> list[Segment]:
    return [((size, -size), (size, size)), ((-size, size), (size, size)), ((-size, -size), (size, -size))]
