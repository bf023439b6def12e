"""Navigable directions from depth: depth images -> a floor-plane scan -> free distance per direction -> waypoints.

Pure functions on arrays. Directions and waypoints are in the agent's frame: ``angle_rad`` 0 is straight ahead
and a left turn adds (as Habitat's yaw); distances are metres on the floor.

1. :func:`scan_points` turns one planar depth image into obstacle points on the floor plane: per image column the
   nearest point between ``obstacle_min_height_m`` above the floor and the top of the agent.
2. :func:`free_distances` measures, per direction, how far the agent's body (a disc of ``radius_m``) can slide
   along it before touching one of those points.
3. :func:`propose` keeps the directions that are free for at least ``min_free_m``, merges neighbours (within a
   run of navigable directions, the freest ones at least ``merge_deg`` apart), keeps the ``max_proposals``
   freest, places each waypoint ``obstacle_margin_m`` short of the obstacle (at most ``max_waypoint_m``), and
   always adds turning
   around (number 0) and, with ``side_turns`` (or when no direction is navigable, when only turning options
   remain), turning 90 degrees left and right.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from plugnav.config import WaypointsConfig
from plugnav.core import AgentSpec
from plugnav.geometry import wrap_angle

WALK = "walk"  # a proposal that turns to face a direction, then walks to its waypoint
TURN = "turn"  # a proposal that only turns (turning around, or left/right when nothing is navigable)
TURN_AROUND_RAD = math.pi
SIDE_TURN_RAD = math.pi / 2  # what the turning options turn by when no direction is navigable


@dataclass(frozen=True)
class Proposal:
    """One option offered to the chooser."""

    number: int  # the label drawn on the frame and named in the reply; 0 is turning around
    angle_rad: float  # direction relative to the heading, left adds, in (-pi, pi]
    distance_m: float  # waypoint distance along it (0 for a turn)
    kind: str  # WALK or TURN
    free_m: float = 0.0  # how far the body could walk that way (metres), for the record

    def to_json(self) -> dict[str, float | int | str]:
        return {
            "number": self.number,
            "angle_deg": round(math.degrees(self.angle_rad), 1),
            "distance_m": round(self.distance_m, 3),
            "kind": self.kind,
            "free_m": round(self.free_m, 3),
        }


@dataclass(frozen=True, eq=False)
class View:
    """One depth image and where its camera looks, relative to the agent's heading."""

    depth: np.ndarray  # (H, W) float32 metres, planar (z) distance as Habitat's and MiniWorld's depth
    yaw_offset_rad: float = 0.0  # left adds


def focal_px(width: int, hfov_deg: float) -> float:
    """Focal length in pixels of a pinhole camera ``width`` pixels wide with horizontal FOV ``hfov_deg``."""
    return (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)


def scan_points(depth: np.ndarray, spec: AgentSpec, config: WaypointsConfig, yaw_offset_rad: float = 0.0) -> np.ndarray:
    """Obstacle points ``(N, 2)`` as (forward, left) metres on the floor plane, one per column that shows one.

    Pixels with no valid depth (0, negative, not finite) are ignored; a column that sees only floor (or
    ceiling) gives no point. ``yaw_offset_rad`` rotates the points of a view turned away from the heading.
    """
    depth = np.asarray(depth, dtype=np.float64)
    height, width = depth.shape
    f = focal_px(width, spec.hfov_deg)
    rows = (np.arange(height) + 0.5 - height / 2.0)[:, None]
    cols = (np.arange(width) + 0.5 - width / 2.0)[None, :]
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, np.inf)
    point_height = spec.camera_height_m - rows / f * z  # image rows grow downwards
    top = max(spec.agent_height_m, spec.camera_height_m)
    obstacle = valid & (point_height >= config.obstacle_min_height_m) & (point_height <= top)
    ranged = np.where(obstacle, z, np.inf)
    nearest_row = np.argmin(ranged, axis=0)
    forward = ranged[nearest_row, np.arange(width)]
    seen = np.isfinite(forward)
    forward = forward[seen]
    left = -(cols[0, seen] / f) * forward
    if yaw_offset_rad:
        c, s = math.cos(yaw_offset_rad), math.sin(yaw_offset_rad)
        forward, left = c * forward - s * left, s * forward + c * left
    return np.stack([forward, left], axis=1)


def free_distances(points: np.ndarray, angles_rad: np.ndarray, radius_m: float, max_range_m: float) -> np.ndarray:
    """How far a disc of ``radius_m`` moves from the origin along each angle before it touches a point.

    Args:
        points: ``(N, 2)`` obstacle points (forward, left), metres.
        angles_rad: ``(D,)`` directions, left adds.
        radius_m: the agent's radius.
        max_range_m: the distance given to a direction no point blocks.
    """
    angles = np.asarray(angles_rad, dtype=np.float64)
    if len(points) == 0:
        return np.full(angles.shape, max_range_m)
    ux, uy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    px, py = points[None, :, 0], points[None, :, 1]
    along = px * ux + py * uy
    lateral = np.abs(-px * uy + py * ux)
    # Only points ahead of the centre can be hit: moving away from one (a wall the agent slid along) never is.
    touching = (lateral < radius_m) & (along > 0)
    contact = along - np.sqrt(np.clip(radius_m**2 - lateral**2, 0.0, None))
    contact = np.where(touching, np.clip(contact, 0.0, None), np.inf)
    return np.minimum(contact.min(axis=1), max_range_m)


def direction_grid(spec: AgentSpec, config: WaypointsConfig, views: Sequence[float]) -> np.ndarray:
    """The directions to measure (radians, left adds): every ``direction_step_deg`` inside the views' fields of view,
    ``edge_margin_deg`` away from each view's edges; all around when the views cover the whole circle."""
    step = math.radians(config.direction_step_deg)
    half = math.radians(spec.hfov_deg) / 2.0 - math.radians(config.edge_margin_deg)
    candidates = np.arange(-math.pi, math.pi, step)
    candidates = np.concatenate([candidates, -candidates, [0.0]])
    keep = np.zeros(candidates.shape, dtype=bool)
    for offset in views:
        keep |= np.abs(np.vectorize(wrap_angle)(candidates - offset)) <= half + 1e-9
    return np.unique(np.round(np.vectorize(wrap_angle)(candidates[keep]), 9))


def propose(views: Sequence[View], spec: AgentSpec, config: WaypointsConfig) -> tuple[Proposal, ...]:
    """The options at one pose: walks numbered left to right from 1, then the side turns, turning around (0) last.

    Args:
        views: the forward view (offset 0) and any panorama views at the same pose.
        spec: the camera (HFOV, camera height) and the body (radius, height).
        config: thresholds and limits.
    """
    if not views:
        raise ValueError("propose needs at least one depth view")
    points = np.concatenate([scan_points(v.depth, spec, config, v.yaw_offset_rad) for v in views])
    angles = direction_grid(spec, config, [v.yaw_offset_rad for v in views])
    free = free_distances(points, angles, spec.radius_m, config.max_range_m)
    chosen = _merge(angles, free, config)[: config.max_proposals]
    walks = [(float(angles[k]), float(free[k])) for k in sorted(chosen, key=lambda k: -angles[k])]
    proposals = [
        Proposal(n, angle, min(config.max_waypoint_m, free_m - config.obstacle_margin_m), WALK, free_m)
        for n, (angle, free_m) in enumerate(walks, start=1)
    ]
    if not proposals or config.side_turns:
        first = len(proposals) + 1
        proposals += [Proposal(first, SIDE_TURN_RAD, 0.0, TURN), Proposal(first + 1, -SIDE_TURN_RAD, 0.0, TURN)]
    proposals.append(Proposal(0, TURN_AROUND_RAD, 0.0, TURN))
    return tuple(proposals)


def _merge(angles: np.ndarray, free: np.ndarray, config: WaypointsConfig) -> list[int]:
    """Indices of the directions to offer: within each run of navigable neighbours, the freest ones at least
    ``merge_deg`` apart (free distance counted up to a full waypoint plus its margin, then the raw distance)."""
    navigable = (free >= config.min_free_m) & (free - config.obstacle_margin_m > 0)
    step = math.radians(config.direction_step_deg)
    separation = math.radians(config.merge_deg) - 1e-9
    enough = config.max_waypoint_m + config.obstacle_margin_m
    runs: list[list[int]] = []
    for k in range(len(angles)):
        if not navigable[k]:
            continue
        if runs and runs[-1][-1] == k - 1 and angles[k] - angles[k - 1] <= step * 1.5:
            runs[-1].append(k)
        else:
            runs.append([k])
    wraps = len(runs) > 1 and runs[0][0] == 0 and runs[-1][-1] == len(angles) - 1
    if wraps and angles[0] + 2 * math.pi - angles[-1] <= step * 1.5:
        runs[0] = runs.pop() + runs[0]  # the run that crosses the back of the agent
    capped = np.minimum(free, enough)
    picks: list[int] = []
    for run in runs:
        # A direction is offered only where no neighbour within half the span is clearly freer: a corridor's
        # diagonals into its walls are navigable for a metre, but never better than its axis.
        peaks = [
            k
            for k in run
            if all(
                capped[k] >= capped[j] - 1e-6 for j in run if abs(wrap_angle(angles[k] - angles[j])) < separation / 2
            )
        ]
        ranked = sorted(peaks, key=lambda k: (-capped[k], -free[k], abs(angles[k])))
        kept: list[int] = []
        for k in ranked:
            if all(abs(wrap_angle(angles[k] - angles[j])) >= separation for j in kept):
                kept.append(k)
        picks.extend(kept)
    return sorted(picks, key=lambda k: (-min(free[k], enough), -free[k], abs(angles[k])))
