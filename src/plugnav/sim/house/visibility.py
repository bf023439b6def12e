"""Which rooms of a house a camera can see: 2D portal culling through doorways (pure geometry).

Rooms are convex and their walls are opaque up to the ceiling except at doorways, so another room
is visible only through a chain of doorways, each seen inside the horizontal view wedge narrowed by
the doorways before it. The renderer draws just those rooms, nearest first. Every approximation
here errs towards drawing more (a small margin widens the wedge; a camera within a few centimetres
of a room counts as inside it), so culling never removes a visible pixel.
"""

from __future__ import annotations

import math

from plugnav.sim.house.plan import HousePlan

INSIDE_TOLERANCE_M = 0.05  # a camera this close to a room counts as inside it (doorway crossings)
WEDGE_MARGIN_RAD = math.radians(1.0)  # widens the view wedge, against rounding at its edges


def _relative_angle(cx: float, cz: float, fx: float, fz: float, px: float, pz: float) -> float:
    """Angle of floor point ``p`` seen from ``c`` relative to the view direction ``f``, left positive."""
    dx, dz = px - cx, pz - cz
    # Left of a view direction (fx, fz) is (fz, -fx) in (x, z) with y up: yaw 0 looks along -z, left is -x.
    return math.atan2(dx * fz - dz * fx, dx * fx + dz * fz)


def visible_rooms(plan: HousePlan, x: float, z: float, yaw_rad: float, half_fov_rad: float) -> list[int]:
    """Indices of the rooms a camera at ``(x, z)`` looking along Habitat yaw ``yaw_rad`` may see.

    Args:
        plan: the house.
        x, z: the camera's floor position (metres).
        yaw_rad: Habitat yaw (0 looks along -Z).
        half_fov_rad: half the horizontal field of view.

    Returns:
        Room indices, the camera's own room(s) first and the others in the order their doorways
        were reached (near to far). Every room, in plan order, when the camera is in none.
    """
    fx, fz = -math.sin(yaw_rad), -math.cos(yaw_rad)
    half = half_fov_rad + WEDGE_MARGIN_RAD
    tol = INSIDE_TOLERANCE_M
    start = [
        index
        for index, r in enumerate(plan.rooms)
        if r.min_x - tol <= x <= r.max_x + tol and r.min_z - tol <= z <= r.max_z + tol
    ]
    if not start:
        return list(range(len(plan.rooms)))
    doors_of: dict[int, list[int]] = {}
    for index, door in enumerate(plan.doorways):
        doors_of.setdefault(door.room_a, []).append(index)
        doors_of.setdefault(door.room_b, []).append(index)

    order: list[int] = []
    # Breadth first: (room, wedge low, wedge high, doorways already passed on the way here).
    queue: list[tuple[int, float, float, frozenset[int]]] = [(room, -half, half, frozenset()) for room in start]
    while queue:
        room, lo, hi, passed = queue.pop(0)
        if room not in order:
            order.append(room)
        for door_index in doors_of.get(room, []):
            if door_index in passed:
                continue
            door = plan.doorways[door_index]
            if door.axis == "x":
                ends = ((door.at, door.lo), (door.at, door.hi))
            else:
                ends = ((door.lo, door.at), (door.hi, door.at))
            a, b = sorted(_relative_angle(x, z, fx, fz, px, pz) for px, pz in ends)
            # A doorway subtends less than pi (the camera is not on its line): the short way between
            # its ends' angles, which runs through the back of the view (+-pi) when they differ by more.
            spans = [(a, b)] if b - a <= math.pi else [(b, math.pi), (-math.pi, a)]
            other = door.room_b if door.room_a == room else door.room_a
            for span_lo, span_hi in spans:
                new_lo, new_hi = max(lo, span_lo), min(hi, span_hi)
                if new_lo < new_hi:
                    queue.append((other, new_lo, new_hi, passed | {door_index}))
    return order
