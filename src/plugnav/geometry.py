"""Headings and rotations in Habitat's convention (y up, the agent looks along -Z, quaternions x, y, z, w)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from plugnav.core import Point, Quaternion


def yaw_to_quaternion(yaw_rad: float) -> Quaternion:
    """Rotation by ``yaw_rad`` about +y as ``(x, y, z, w)``."""
    half = 0.5 * yaw_rad
    return (0.0, math.sin(half), 0.0, math.cos(half))


def quaternion_to_yaw(q: Sequence[float]) -> float:
    """Yaw about +y of a ``(x, y, z, w)`` quaternion, in ``(-pi, pi]``.

    Any tilt is ignored: the heading is read off the rotated forward vector.
    """
    x, y, z, w = (float(v) for v in q)
    # Rotated -Z axis: third column of the rotation matrix, negated.
    fx = -(2.0 * (x * z + w * y))
    fz = -(1.0 - 2.0 * (x * x + y * y))
    return math.atan2(-fx, -fz)


def forward_vector(yaw_rad: float) -> Point:
    """Unit vector the agent looks along at ``yaw_rad`` (yaw 0 -> -Z)."""
    return (-math.sin(yaw_rad), 0.0, -math.cos(yaw_rad))


def wrap_angle(angle_rad: float) -> float:
    """The same angle in ``(-pi, pi]``."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def flat_distance(a: Point, b: Point) -> float:
    """Distance in the floor plane (x, z), metres."""
    return math.hypot(a[0] - b[0], a[2] - b[2])
