"""The embedded simulator's motion model: exact steps and turns, Habitat-style sliding on collisions.

Pure geometry on a free-space predicate (``NavGrid.is_free``): no rendering, no MiniWorld.

A forward step is cut into sub-steps of at most ``SUBSTEP_M`` so that no step tunnels through a
thin wall. Each sub-step tries the full move; when that lands outside free space it slides, like
habitat-sim's ``allow_sliding=True``: it keeps the component of the move along the blocking
surface. House walls and landmark footprints are axis-aligned, so along them that component is
the x-only or the z-only part of the move (the longer one when both are free); around the rounded
inflation of a corner the move is projected onto the tangent of an estimated normal (see ``_slide``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

FreeSpace = Callable[[float, float], bool]
"""``is_free(x, z)``: may the agent's centre stand at floor point ``(x, z)`` (metres)?"""

SegmentFree = Callable[[float, float, float, float], bool]
"""``segment_free(x0, z0, x1, z1)``: may the centre move straight from one free point to another?"""

SUBSTEP_M = 0.02  # longest sub-step of a forward move; well below the thinnest obstacle an agent sees
EPS = 1e-12  # components shorter than this (metres) count as zero
NORMAL_PROBES = 32  # directions probed to find a blocking surface's normal (a multiple of 4: axes exact)
NORMAL_RETRIES = 3  # halvings of a projected sub-step tried when the estimated normal is slightly off


@dataclass(frozen=True)
class StepResult:
    x: float  # where the agent ends (metres, Habitat floor coordinates)
    z: float
    collided: bool  # part of the move was blocked (the agent slid or stopped)


def slide_move(
    is_free: FreeSpace,
    x: float,
    z: float,
    dx: float,
    dz: float,
    substep_m: float = SUBSTEP_M,
    segment_free: SegmentFree | None = None,
) -> StepResult:
    """Move from ``(x, z)`` by ``(dx, dz)`` metres, sliding along whatever blocks the way.

    The result is always a free point, or the start when nothing was free. Deterministic: the same
    inputs give bit-identical outputs. ``segment_free`` (optional, e.g. ``NavGrid.segment_free``)
    lets an unobstructed move be checked in one exact test instead of sub-step by sub-step.
    """
    length = math.hypot(dx, dz)
    if length <= EPS:
        return StepResult(x, z, False)
    if segment_free is not None and is_free(x, z) and segment_free(x, z, x + dx, z + dz):
        return StepResult(x + dx, z + dz, False)  # nothing in the way: one exact test, no sub-steps
    count = max(1, math.ceil(length / substep_m - 1e-9))
    sx, sz = dx / count, dz / count
    collided = False
    for _ in range(count):
        if is_free(x + sx, z + sz):
            x, z = x + sx, z + sz
            continue
        collided = True
        moved = _slide(is_free, x, z, sx, sz)
        if moved is None:
            break  # blocked head-on: every later sub-step would be blocked the same way
        x, z = moved
    return StepResult(x, z, collided)


def _slide(is_free: FreeSpace, x: float, z: float, sx: float, sz: float) -> tuple[float, float] | None:
    """The part of a blocked sub-step that runs along the blocking surface; ``None`` when there is none.

    Flat walls and landmark faces are axis-aligned, so the x-only or z-only part of the sub-step is
    the exact projection onto them (the longer one first). When neither is free (head-on, or at the
    rounded inflation of a corner) the surface normal is estimated and the sub-step projected.
    """
    options = [(x + sx, z, abs(sx)), (x, z + sz, abs(sz))]
    options.sort(key=lambda option: -option[2])  # stable: x first on ties
    for nx, nz, size in options:
        if size > EPS and is_free(nx, nz):
            return nx, nz
    normal = _blocking_normal(is_free, x, z, sx, sz)
    if normal is None:
        return None
    nx, nz = normal
    into = sx * nx + sz * nz
    tx, tz = sx - into * nx, sz - into * nz  # the sub-step minus its part into the obstacle
    for _ in range(NORMAL_RETRIES):
        if math.hypot(tx, tz) <= EPS:
            return None
        if is_free(x + tx, z + tz):
            return x + tx, z + tz
        tx, tz = tx / 2, tz / 2  # the estimated normal is off by up to half a probe spacing
    return None


def _blocking_normal(is_free: FreeSpace, x: float, z: float, sx: float, sz: float) -> tuple[float, float] | None:
    """Unit vector from ``(x, z)`` toward the obstacle blocking the sub-step ``(sx, sz)``.

    Probes ``NORMAL_PROBES`` points on the circle of the sub-step's length: the blocked arc that
    contains the sub-step's direction is centred on the nearest obstacle point (for a flat wall,
    on its normal; probes on the axes make axis-aligned walls exact).
    """
    radius = math.hypot(sx, sz)
    count = NORMAL_PROBES
    step = 2.0 * math.pi / count
    blocked = [not is_free(x + radius * math.cos(k * step), z + radius * math.sin(k * step)) for k in range(count)]
    if all(blocked):
        return None
    k0 = round(math.atan2(sz, sx) / step) % count
    if not blocked[k0]:
        return None  # the probes see no obstacle where the sub-step went: no reliable normal
    left = right = k0
    while blocked[(left - 1) % count]:
        left -= 1
    while blocked[(right + 1) % count]:
        right += 1
    angle = 0.5 * (left + right) * step
    return math.cos(angle), math.sin(angle)


def forward_delta(yaw_rad: float, distance_m: float) -> tuple[float, float]:
    """Floor displacement ``(dx, dz)`` of moving ``distance_m`` at Habitat yaw ``yaw_rad``."""
    return -math.sin(yaw_rad) * distance_m, -math.cos(yaw_rad) * distance_m


@dataclass(frozen=True)
class Heading:
    """A heading kept as an integer number of turns from a start yaw, so turns never drift.

    With ``turn_deg`` dividing 360, the index is kept modulo a full circle: ``360 / turn_deg``
    left turns give back the start yaw exactly.
    """

    start_yaw_rad: float
    turn_deg: float
    index: int = 0

    @property
    def turns_per_circle(self) -> int | None:
        count = 360.0 / self.turn_deg
        return round(count) if abs(count - round(count)) < 1e-9 else None

    def turned(self, turns: int) -> Heading:
        """This heading after ``turns`` left turns (negative: right turns)."""
        index = self.index + turns
        circle = self.turns_per_circle
        if circle is not None:
            index %= circle
        return Heading(self.start_yaw_rad, self.turn_deg, index)

    @property
    def yaw_rad(self) -> float:
        """Unwrapped yaw: the start yaw plus the turns (exactly the start yaw at index 0)."""
        if self.index == 0:
            return self.start_yaw_rad
        return self.start_yaw_rad + math.radians(self.turn_deg) * self.index
