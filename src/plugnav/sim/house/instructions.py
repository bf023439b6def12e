"""R2R-style route instructions for the embedded houses, from a shortest path through a plan.

An instruction names the rooms the route passes through by their looks, says which way to turn
at the start and after each doorway, mentions a landmark passed on the way now and then, and
ends with where to stop ("stop next to the barrel in the room with a marble floor").

Turns follow Habitat's convention: yaw 0 looks along -Z, a left turn adds yaw, so the forward
vector is ``(-sin yaw, -cos yaw)`` on the floor plane ``(x, z)`` and "left of" ``(fx, fz)`` is
``(fz, -fx)``. At the start the turn is taken from the agent's heading to the direction of the
first doorway; after a doorway, from the direction through it to the direction of the next
doorway (or the goal).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from plugnav.core import Point
from plugnav.geometry import forward_vector, wrap_angle
from plugnav.sim.house.plan import HousePlan

STRAIGHT_MAX_DEG = 30.0  # a change of direction up to this is "straight"
AROUND_MIN_DEG = 150.0  # ... from this on it is "turn around"
PASS_DISTANCE_M = 1.0  # a landmark this close to the route (footprint to path) may be mentioned as passed
WORDS = (10, 60)  # instruction length in words, inclusive
# Each instruction gets a word budget drawn from a log-normal with R2R val_unseen's spread (whitespace words:
# median 24, 10th-90th percentile 14-41); the first rendering within it is kept, shortening as needed. The median
# sits below R2R's because long routes cannot shrink below their shortest wording: with it, 200 val_unseen
# episodes came out at mean 28.0, median 27, 10th-90th percentile 18-37 words (before: mean 45.9, median 47.5).
BUDGET_MEDIAN_WORDS = 20.0
BUDGET_SIGMA = 0.418  # ln(41 / 24) / 1.2816: the 90th percentile at 41 words
_SAMPLE_M = 0.05  # spacing at which a route is sampled to measure its distance to landmarks

Turn = str  # "left", "right", "straight" or "around"

_START = {
    "left": ("Turn left", "Turn to your left", "Make a left turn"),
    "right": ("Turn right", "Turn to your right", "Make a right turn"),
    "straight": ("Walk straight ahead", "Go forward", "Head straight on"),
    "around": ("Turn around", "Turn all the way around"),
}
_THEN = {
    "left": ("turn left", "take a left", "go left"),
    "right": ("turn right", "take a right", "go right"),
    "straight": ("go straight", "continue straight ahead", "keep going straight"),
    "around": ("turn around", "turn back"),
}
# {turn}: a _START phrase; {room}: the room entered; {start}: the start room; {mark}: a landmark passed.
_FIRST = (
    "{turn} and go through the doorway into {room}.",
    "{turn}, then walk through the door into {room}.",
    "{turn} and leave {start} through the doorway into {room}.",
)
_FIRST_PASSING = (
    "{turn}, walk past {mark} and go through the doorway into {room}.",
    "{turn} and pass {mark}, then go through the door into {room}.",
)
# {then}: a _THEN phrase.
_NEXT = (
    "{Then} and go through the next doorway into {room}.",
    "Then {then} and enter {room}.",
    "Once inside, {then} and walk into {room}.",
)
_NEXT_PASSING = (
    "{Then}, pass {mark} and enter {room}.",
    "Then {then}, walk past {mark} and go into {room}.",
)
_NEXT_SHORT = ("{Then} into {room}.",)
_NEXT_SHORT_PASSING = ("{Then} past {mark} into {room}.",)
_NEXT_BARE = ("{Then} through the next doorway.", "{Then} through the next door.")  # a middle room left unnamed
# {goal}: the goal landmark; {room}: the goal's room.
_STOP = (
    "{Then} and stop next to {goal} in {room}.",
    "{Then} and stop next to {goal}.",
    "Once inside, {then} and wait beside {goal}.",
    "{Then} and stop in front of {goal}.",
)
_FIRST_SHORT = ("{turn} through the doorway into {room}.",)
_FIRST_SHORT_PASSING = ("{turn} past {mark} through the doorway into {room}.",)
_STOP_SHORT = ("Stop at {goal}.",)
_STOP_LONG = ("{Then} and stop next to {goal} in {room}.",)
_SAME_ROOM = ("{turn} and stop next to {goal} in {room}.", "{turn}, walk to {goal} in {room} and stop there.")


@dataclass(frozen=True)
class Crossing:
    """The route passes through ``plan.doorways[door]`` at ``point``, going from room ``src`` to ``dst``."""

    door: int
    point: tuple[float, float]
    src: int
    dst: int
    normal: tuple[float, float]  # unit direction through the doorway, the way the route goes


@dataclass(frozen=True)
class Instruction:
    text: str
    rooms: tuple[int, ...]  # rooms in the order the route visits them, the start's first
    turns: tuple[Turn, ...]  # at the start, then after each doorway
    landmarks: tuple[int, ...]  # indices into plan.landmarks of every landmark named; the goal's last


def turn_between(heading: tuple[float, float], direction: tuple[float, float]) -> Turn:
    """How to turn from facing ``heading`` to face ``direction`` (both ``(x, z)`` vectors)."""
    delta = math.degrees(wrap_angle(_yaw_of(direction) - _yaw_of(heading)))  # > 0: to the left
    if abs(delta) <= STRAIGHT_MAX_DEG:
        return "straight"
    if abs(delta) >= AROUND_MIN_DEG:
        return "around"
    return "left" if delta > 0 else "right"


def _yaw_of(v: tuple[float, float]) -> float:
    """Habitat yaw of an ``(x, z)`` direction: 0 for -Z, +pi/2 for -X."""
    return math.atan2(-v[0], -v[1])


def door_crossings(plan: HousePlan, path: Sequence[Point]) -> list[Crossing]:
    """The doorways a path goes through, in order."""
    start_room = room_of(plan, path[0])
    crossings = []
    room = start_room
    for (px, _, pz), (qx, _, qz) in pairwise(path):
        found = []
        for index, door in enumerate(plan.doorways):
            a, b = (px, qx) if door.axis == "x" else (pz, qz)
            if (a - door.at) * (b - door.at) >= 0:
                continue
            t = (door.at - a) / (b - a)
            along = pz + t * (qz - pz) if door.axis == "x" else px + t * (qx - px)
            if door.lo <= along <= door.hi:
                point = (door.at, along) if door.axis == "x" else (along, door.at)
                sign = 1.0 if b > a else -1.0
                found.append((t, index, point, (sign, 0.0) if door.axis == "x" else (0.0, sign)))
        for _, index, point, normal in sorted(found):
            door = plan.doorways[index]
            dst = door.room_b if room == door.room_a else door.room_a
            crossings.append(Crossing(index, point, room, dst, normal))
            room = dst
    return crossings


def room_of(plan: HousePlan, p: Point) -> int:
    """The room whose interior holds ``p`` (a point on a shared wall goes to the first room)."""
    room = plan.room_at(p[0], p[2])
    if room is None:
        raise ValueError(f"point {p} is outside every room of {plan.scene_id}")
    return room


def make_instruction(
    plan: HousePlan, path: Sequence[Point], start_yaw_rad: float, goal_landmark: int, seed: int | Sequence[int]
) -> Instruction:
    """An English instruction for walking ``path`` (start first) to stop by ``plan.landmarks[goal_landmark]``.

    Phrasings and a word budget (R2R's length distribution) are drawn with ``seed``; the same arguments
    always give the same text. The text is kept within the budget where the route allows: it drops
    landmark mentions, uses short clauses, then leaves middle rooms unnamed; callers that need the bound
    check ``len(text.split())``.
    """
    if len(path) < 2:
        raise ValueError("a route needs at least a start and a goal point")
    rng = np.random.default_rng(seed)
    crossings = door_crossings(plan, path)
    rooms = (room_of(plan, path[0]), *(c.dst for c in crossings))
    start_xz = (path[0][0], path[0][2])
    goal_xz = (path[-1][0], path[-1][2])
    targets = [c.point for c in crossings] + [goal_xz]
    heading = forward_vector(start_yaw_rad)
    turns = [turn_between((heading[0], heading[2]), _minus(targets[0], start_xz))]
    turns += [turn_between(c.normal, _minus(targets[k + 1], c.point)) for k, c in enumerate(crossings)]
    passed = _passed_landmarks(plan, path, crossings, rooms, goal_landmark)
    goal = plan.landmarks[goal_landmark].description

    # One choice of phrasing per clause, drawn up front so that shortening keeps the others.
    picks = rng.integers(0, 1 << 30, size=(len(crossings) + 1, 4))
    full_names = [plan.rooms[r].description for r in rooms]
    terse_names = [terse_room_name(plan, r) for r in rooms]
    names = full_names

    def render(
        short: int, marks: bool, long_stop: bool, bare: bool = False, terse: bool = False
    ) -> tuple[str, tuple[int, ...]]:
        """``short``: clauses 1..short after the first use short forms; beyond the route, the stop and the first too.

        ``bare``: the rooms between the first one entered and the goal's are not named. ``terse``: rooms go by
        one feature where that is unambiguous, and turns by their shortest phrase.
        """
        nonlocal names
        names = terse_names if terse else full_names
        word = (lambda options, draw: options[0]) if terse else _pick
        clauses, named = [], []
        if not crossings:
            template = _SAME_ROOM[picks[0, 0] % len(_SAME_ROOM)]
            clauses.append(template.format(turn=word(_START[turns[0]], picks[0, 1]), goal=goal, room=names[0]))
        for k in range(len(crossings)):
            mark = passed[k] if marks else None
            if k == 0:
                if short > len(crossings) + 1:
                    options = _FIRST_SHORT_PASSING if mark is not None else _FIRST_SHORT
                else:
                    options = _FIRST_PASSING if mark is not None else _FIRST
                turn = word(_START[turns[0]], picks[0, 1])
            else:
                if bare and k < len(crossings) - 1:
                    options = _NEXT_BARE
                elif k <= short:
                    options = _NEXT_SHORT_PASSING if mark is not None else _NEXT_SHORT
                else:
                    options = _NEXT_PASSING if mark is not None else _NEXT
                turn = word(_THEN[turns[k]], picks[k, 1])
            template = options[picks[k, 0] % len(options)]
            fields = {"turn": turn, "then": turn, "Then": _cap(turn), "room": names[k + 1], "start": names[0]}
            fields["mark"] = "" if mark is None else plan.landmarks[mark].description
            if mark is not None and "{mark}" in template:
                named.append(mark)
            clauses.append(template.format(**fields))
        if crossings:
            options = _STOP_LONG if long_stop else _STOP_SHORT if short > len(crossings) else _STOP
            then = word(_THEN[turns[-1]], picks[-1, 1])
            clauses.append(
                options[picks[-1, 0] % len(options)].format(then=then, Then=_cap(then), goal=goal, room=names[-1])
            )
        return " ".join(_cap(c) for c in clauses), (*named, goal_landmark)

    # Shorten until it fits the budget: terse names and turns, short middle clauses one by one, then the stop and
    # the first, then drop landmark mentions, then leave the middle rooms unnamed. The goal, its room and the first
    # room entered stay named.
    budget = min(WORDS[1], max(WORDS[0], rng.lognormal(math.log(BUDGET_MEDIAN_WORDS), BUDGET_SIGMA)))
    last = len(crossings) + 2
    attempts = [(0, True, False, False, False), (0, True, False, False, True)]
    attempts += [(k, True, False, False, True) for k in range(1, last + 1)]
    attempts += [(last, False, False, False, True), (last, False, False, True, True)]
    text, named = render(*attempts[0])
    for attempt in attempts:
        text, named = render(*attempt)
        if len(text.split()) <= budget:
            break
    if len(text.split()) < WORDS[0]:
        text, named = render(0, True, True)
    return Instruction(text=text, rooms=tuple(rooms), turns=tuple(turns), landmarks=named)


def terse_room_name(plan: HousePlan, room: int) -> str:
    """The room by its walls, else its floor, where no other room of the house shares that look; else in full."""
    from plugnav.sim.house.layout import FLOOR_TEXTURES, WALL_TEXTURES

    r = plan.rooms[room]
    if sum(other.wall_texture == r.wall_texture for other in plan.rooms) == 1:
        return f"the {r.kind} with {WALL_TEXTURES[r.wall_texture]}"
    if sum(other.floor_texture == r.floor_texture for other in plan.rooms) == 1:
        return f"the {r.kind} with {FLOOR_TEXTURES[r.floor_texture]}"
    return r.description


def _passed_landmarks(
    plan: HousePlan, path: Sequence[Point], crossings: list[Crossing], rooms: Sequence[int], goal_landmark: int
) -> list[int | None]:
    """Per leg before the last doorway: the landmark closest to that leg, if within ``PASS_DISTANCE_M``."""
    samples = _sample(path)
    # Leg of each sample: how many doorway crossings come before it along the path.
    legs = np.zeros(len(samples), dtype=int)
    for c in crossings:
        ahead = np.hypot(samples[:, 0] - c.point[0], samples[:, 1] - c.point[1])
        legs[int(np.argmin(ahead)) :] += 1
    passed: list[int | None] = []
    for leg in range(len(crossings)):
        points = samples[legs == leg]
        best, best_d = None, PASS_DISTANCE_M
        for index in plan.landmarks_in(rooms[leg]):
            if index == goal_landmark or len(points) == 0:
                continue
            d = float(landmark_distance(plan, index, points).min())
            if d <= best_d:
                best, best_d = index, d
        passed.append(best)
    return passed


def landmark_distance(plan: HousePlan, index: int, points: np.ndarray) -> np.ndarray:
    """Distance in metres from each ``(x, z)`` row of ``points`` to the footprint of ``plan.landmarks[index]``."""
    m = plan.landmarks[index]
    dx = np.maximum(np.abs(points[:, 0] - m.x) - m.half_extent, 0.0)
    dz = np.maximum(np.abs(points[:, 1] - m.z) - m.half_extent, 0.0)
    return np.hypot(dx, dz)


def _sample(path: Sequence[Point]) -> np.ndarray:
    """Points along the path every ``_SAMPLE_M`` or closer, (M, 2) ``(x, z)``."""
    out = []
    for (px, _, pz), (qx, _, qz) in pairwise(path):
        n = max(1, math.ceil(math.hypot(qx - px, qz - pz) / _SAMPLE_M))
        t = np.arange(n) / n
        out.append(np.stack([px + t * (qx - px), pz + t * (qz - pz)], axis=1))
    out.append(np.array([[path[-1][0], path[-1][2]]]))
    return np.concatenate(out)


def _minus(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    return (a[0] - b[0], a[1] - b[1])


def _pick(options: Sequence[str], draw: int) -> str:
    return options[int(draw) % len(options)]


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]
