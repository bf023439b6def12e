"""``check_simulator``: the conformance test every ``core.Simulator`` backend passes (like Gymnasium's check_env).

It uses only the protocol, so the embedded houses and Habitat are held to the same contract.
Tolerances allow for Habitat's float32 state; the embedded simulator meets them with room to spare.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from plugnav.core import Action, Episode, Observation, Point, Simulator
from plugnav.geometry import forward_vector, quaternion_to_yaw, wrap_angle

POSITION_TOL_M = 0.01  # reset pose and forward step length
HEADING_TOL_RAD = 1e-4  # turns and the start yaw (float32 quaternions drift ~1e-6 over a circle)
GEODESIC_TOL_M = 0.05  # geodesic(a, a), geodesic >= Euclidean, path end points: the nav grids' accuracy
DETERMINISM_ACTIONS: tuple[Action, ...] = (
    Action.MOVE_FORWARD,
    Action.TURN_LEFT,
    Action.MOVE_FORWARD,
    Action.MOVE_FORWARD,
    Action.TURN_RIGHT,
    Action.TURN_RIGHT,
    Action.MOVE_FORWARD,
    Action.TURN_LEFT,
    Action.MOVE_FORWARD,
)  # replayed after two resets: poses and frames must match exactly


class SimulatorCheckError(AssertionError):
    """A simulator broke the ``core.Simulator`` contract; the message names the property."""


def _require(condition: bool, prop: str, detail: str) -> None:
    if not condition:
        raise SimulatorCheckError(f"check_simulator: {prop}: {detail}")


def _horizontal_distance(a: Sequence[float], b: Sequence[float]) -> float:
    return math.hypot(float(a[0]) - float(b[0]), float(a[2]) - float(b[2]))


def _angle_diff(a: float, b: float) -> float:
    return abs(wrap_angle(a - b))


def _check_observation(sim: Simulator, obs: Observation, where: str) -> None:
    spec = sim.spec
    _require(isinstance(obs, Observation), "observation type", f"{where} returned {type(obs).__name__}")
    rgb = obs.rgb
    _require(
        isinstance(rgb, np.ndarray) and rgb.shape == (spec.height, spec.width, 3) and rgb.dtype == np.uint8,
        "rgb shape",
        f"{where}: expected ({spec.height}, {spec.width}, 3) uint8, got "
        f"{getattr(rgb, 'shape', None)} {getattr(rgb, 'dtype', type(rgb).__name__)}",
    )
    _require(
        len(obs.position) == 3 and all(math.isfinite(float(v)) for v in obs.position),
        "finite position",
        f"{where}: position {obs.position}",
    )
    _require(
        math.isfinite(obs.heading_rad) and -math.pi < obs.heading_rad <= math.pi,
        "heading range",
        f"{where}: heading {obs.heading_rad} not in (-pi, pi]",
    )
    if obs.depth is not None:
        depth = obs.depth
        _require(
            isinstance(depth, np.ndarray) and depth.shape == (spec.height, spec.width) and depth.dtype == np.float32,
            "depth shape",
            f"{where}: expected ({spec.height}, {spec.width}) float32, got {depth.shape} {depth.dtype}",
        )
        _require(bool(np.isfinite(depth).all()), "finite depth", f"{where}: depth has non-finite values")


def _check_reset(sim: Simulator, episode: Episode) -> Observation:
    obs = sim.reset(episode)
    _check_observation(sim, obs, "reset")
    offset = _horizontal_distance(obs.position, episode.start_position)
    _require(
        offset <= POSITION_TOL_M,
        "reset position",
        f"agent at {obs.position}, episode starts at {episode.start_position} ({offset:.4f} m apart)",
    )
    start_yaw = quaternion_to_yaw(episode.start_rotation)
    _require(
        _angle_diff(obs.heading_rad, start_yaw) <= HEADING_TOL_RAD,
        "reset heading",
        f"heading {obs.heading_rad:.6f} rad, start_rotation gives {start_yaw:.6f} rad",
    )
    return obs


def _check_forward(sim: Simulator, episode: Episode) -> None:
    """Find a heading with free space ahead (turning left from the start) and check one step there."""
    spec = sim.spec
    for turns in range(_turns_per_circle(spec.turn_deg) or 1):
        before = sim.reset(episode)
        for _ in range(turns):
            before = sim.step(Action.TURN_LEFT)
        after = sim.step(Action.MOVE_FORWARD)
        _check_observation(sim, after, "move_forward")
        moved = _horizontal_distance(after.position, before.position)
        if after.collided:
            _require(
                moved <= spec.forward_step_m + POSITION_TOL_M,
                "blocked step length",
                f"a collided step moved {moved:.4f} m, more than {spec.forward_step_m} m",
            )
            continue
        fx, _, fz = forward_vector(before.heading_rad)
        along = (after.position[0] - before.position[0]) * fx + (after.position[2] - before.position[2]) * fz
        _require(
            abs(moved - spec.forward_step_m) <= POSITION_TOL_M and abs(along - spec.forward_step_m) <= POSITION_TOL_M,
            "forward step",
            f"an unblocked move_forward moved {moved:.4f} m ({along:.4f} m along the heading), "
            f"expected {spec.forward_step_m} m",
        )
        _require(
            _angle_diff(after.heading_rad, before.heading_rad) <= HEADING_TOL_RAD,
            "forward keeps heading",
            f"heading changed from {before.heading_rad:.6f} to {after.heading_rad:.6f}",
        )
        return
    _require(False, "forward step", "move_forward collided at every heading from the start pose")


def _turns_per_circle(turn_deg: float) -> int | None:
    count = 360.0 / turn_deg
    return round(count) if abs(count - round(count)) < 1e-9 else None


def _check_turns(sim: Simulator, episode: Episode) -> None:
    turn = math.radians(sim.spec.turn_deg)
    for action, sign in ((Action.TURN_LEFT, 1.0), (Action.TURN_RIGHT, -1.0)):
        start = sim.reset(episode)
        after = sim.step(action)
        _check_observation(sim, after, action.value)
        _require(
            _angle_diff(after.heading_rad, start.heading_rad + sign * turn) <= HEADING_TOL_RAD,
            f"{action.value} angle",
            f"heading went from {start.heading_rad:.6f} to {after.heading_rad:.6f}, "
            f"expected {'+' if sign > 0 else '-'}{sim.spec.turn_deg} deg",
        )
        _require(
            _horizontal_distance(after.position, start.position) <= POSITION_TOL_M,
            f"{action.value} keeps position",
            f"turning moved the agent from {start.position} to {after.position}",
        )
    circle = _turns_per_circle(sim.spec.turn_deg)
    if circle is None:
        return
    start = sim.reset(episode)
    obs = start
    for index in range(circle):
        obs = sim.step(Action.TURN_LEFT)
        _check_observation(sim, obs, f"turn_left {index + 1} of {circle}")
    _require(
        _angle_diff(obs.heading_rad, start.heading_rad) <= HEADING_TOL_RAD,
        "full circle",
        f"{circle} left turns of {sim.spec.turn_deg} deg ended at {obs.heading_rad:.8f} rad, "
        f"started at {start.heading_rad:.8f} rad",
    )


def _replay(sim: Simulator, episode: Episode) -> list[Observation]:
    observations = [sim.reset(episode)]
    observations.extend(sim.step(action) for action in DETERMINISM_ACTIONS)
    return observations


def _check_determinism(sim: Simulator, episode: Episode) -> None:
    first, second = _replay(sim, episode), _replay(sim, episode)
    for index, (a, b) in enumerate(zip(first, second, strict=True)):
        where = "reset" if index == 0 else f"step {index} ({DETERMINISM_ACTIONS[index - 1].value})"
        _require(
            tuple(a.position) == tuple(b.position) and a.heading_rad == b.heading_rad,
            "deterministic poses",
            f"{where}: {a.position}/{a.heading_rad} then {b.position}/{b.heading_rad}",
        )
        _require(np.array_equal(a.rgb, b.rgb), "deterministic frames", f"{where}: the RGB frames differ")
        if a.depth is not None or b.depth is not None:
            _require(
                a.depth is not None and b.depth is not None and np.array_equal(a.depth, b.depth),
                "deterministic depth",
                f"{where}: the depth frames differ",
            )


def _check_geodesics(sim: Simulator, episode: Episode) -> None:
    sim.reset(episode)
    a: Point = tuple(float(v) for v in episode.start_position)  # type: ignore[assignment]
    b: Point = tuple(float(v) for v in episode.goal_position)  # type: ignore[assignment]
    self_distance = sim.geodesic_distance(a, a)
    _require(abs(self_distance) <= GEODESIC_TOL_M, "geodesic(a, a)", f"got {self_distance} m, expected 0")
    distance = sim.geodesic_distance(a, b)
    euclidean = math.dist(a, b)
    _require(
        math.isfinite(distance) and distance >= euclidean - GEODESIC_TOL_M,
        "geodesic >= euclidean",
        f"geodesic start->goal {distance} m, straight line {euclidean:.3f} m",
    )
    path = sim.shortest_path(a, b)
    _require(len(path) >= 2, "shortest_path", f"start->goal gave {len(path)} points")
    _require(
        math.dist(path[0], a) <= GEODESIC_TOL_M and math.dist(path[-1], b) <= GEODESIC_TOL_M,
        "shortest_path ends",
        f"path runs {path[0]} -> {path[-1]}, expected {a} -> {b}",
    )


def check_simulator(sim: Simulator, episode: Episode) -> None:
    """Check that ``sim`` keeps the ``core.Simulator`` contract on ``episode``.

    Checked: observation shapes and types; the reset pose; one forward step in free space is
    ``spec.forward_step_m`` along the heading; turns add/subtract ``spec.turn_deg`` and a full
    circle of left turns returns to the start heading; replaying actions after a reset gives
    identical poses and frames; geodesic distance and shortest path are consistent. The episode's
    goal must be reachable from its start.

    Raises:
        SimulatorCheckError: (an ``AssertionError``) naming the first property that failed.
    """
    _check_reset(sim, episode)
    _check_forward(sim, episode)
    _check_turns(sim, episode)
    _check_determinism(sim, episode)
    _check_geodesics(sim, episode)
