"""Reflections written from the expert's state: how much of the route is done and what comes next.

In an embedded house the plan names every room and landmark, so a reflection says which room of the
reference route the agent is in and which doorway or landmark comes next, in the words the
instructions use. Elsewhere (Matterport scenes) only distances are known, so it says how much of the
route is behind the agent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

from plugnav.core import Action, Episode, Point
from plugnav.errors import PlugnavError
from plugnav.sim.house.instructions import door_crossings, room_of
from plugnav.sim.house.layout import plan_from_scene_id
from plugnav.sim.house.plan import SCENE_PREFIX, HousePlan

_MOVES = {
    Action.MOVE_FORWARD: "I walk forward",
    Action.TURN_LEFT: "I turn left",
    Action.TURN_RIGHT: "I turn right",
}


@dataclass(frozen=True)
class Route:
    """What the narrator knows of an episode's reference route in a house: its rooms and the goal landmark."""

    plan: HousePlan
    rooms: tuple[int, ...]  # rooms in route order, the start's first
    goal_landmark: str  # how instructions name it: "the red box"


@lru_cache(maxsize=256)
def _route(scene_id: str, reference_path: tuple[Point, ...], goal: Point) -> Route | None:
    if not scene_id.startswith(SCENE_PREFIX) or len(reference_path) < 2:
        return None
    try:
        plan = plan_from_scene_id(scene_id)
        rooms = (room_of(plan, reference_path[0]), *(c.dst for c in door_crossings(plan, reference_path)))
    except (PlugnavError, ValueError):
        return None
    goal_room = rooms[-1]
    marks = [m for m in plan.landmarks if m.room == goal_room] or list(plan.landmarks)
    nearest = min(marks, key=lambda m: math.hypot(m.x - goal[0], m.z - goal[2]))
    return Route(plan, rooms, nearest.description)


def narrate(
    episode: Episode,
    position: Point,
    remaining_m: float,
    action: Action,
    *,
    max_chars: int,
    doing: str | None = None,
) -> str:
    """The expert's reflection at ``position`` before taking ``action``, at most ``max_chars`` characters.

    Args:
        episode: the episode (its scene, reference path and goal).
        position: the agent's position now.
        remaining_m: geodesic distance from ``position`` to the goal, metres.
        action: the expert's action at this step.
        max_chars: the agent's reflection cap.
        doing: what the expert does, in its words (``"I take waypoint 2, ..."``); default: the action's
            (``"I walk forward"``). Ignored for stop.
    """
    move = doing or (_MOVES[action] if action is not Action.STOP else "")
    route = _route(episode.scene_id, tuple(episode.reference_path), episode.goal_position)
    text = _house_text(route, position, remaining_m, action, move) if route is not None else None
    if text is None:
        text = _distance_text(episode, remaining_m, action, move)
    return text[:max_chars]


def _house_text(route: Route, position: Point, remaining_m: float, action: Action, move: str) -> str | None:
    room = route.plan.room_at(position[0], position[2])
    if room is None:
        return None
    here = route.plan.rooms[room].description
    last = len(route.rooms) - 1
    if action is Action.STOP:
        return f"I am next to {route.goal_landmark} in {here}: the route is done, so I stop."
    if room not in route.rooms:
        target = route.plan.rooms[route.rooms[-1]].description
        return f"I am in {here}, off the route; {remaining_m:.1f} m to go. {move} to head back to {target}."
    k = max(i for i, r in enumerate(route.rooms) if r == room)
    if k == 0:
        done = f"I am still in the start room, {here}"
    else:
        done = f"I have passed {k} doorway{'s' if k > 1 else ''} and am in {here}, room {k + 1} of {last + 1}"
    if k < last:
        nxt = f"next is the doorway into {route.plan.rooms[route.rooms[k + 1]].description}"
    else:
        nxt = f"this is the last room; next I go to {route.goal_landmark} and stop"
    return f"{done}; {nxt}. {remaining_m:.1f} m to go, {move}."


def _distance_text(episode: Episode, remaining_m: float, action: Action, move: str) -> str:
    total = episode.geodesic_distance
    if action is Action.STOP:
        return "I have reached the end of the route, so I stop."
    if total and total > 0:
        done = max(0.0, min(1.0, 1.0 - remaining_m / total))
        return f"About {100 * done:.0f}% of the route is done, {remaining_m:.1f} m to go; {move}."
    return f"{remaining_m:.1f} m to go; {move}."
