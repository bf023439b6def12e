"""check_simulator accepts a simulator that keeps the contract and names the property a broken one breaks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from plugnav.core import Action, AgentSpec, Episode, Observation, Point
from plugnav.geometry import forward_vector, yaw_to_quaternion
from plugnav.sim.check import SimulatorCheckError, check_simulator


@dataclass(frozen=True)
class Faults:
    """What the fake gets wrong (all off: a correct simulator)."""

    step_m: float = 0.0  # added to every forward step
    turn_rad: float = 0.0  # added to every left turn
    start_offset_m: float = 0.0  # reset puts the agent this far off the start
    noisy_frames: bool = False  # frames change from run to run
    rgb_shape: tuple[int, int, int] | None = None
    unwrapped_heading: bool = False  # heading reported in [0, 2 pi)
    geodesic_scale: float = 1.0  # geodesic = scale * Euclidean
    blocked: bool = False  # every forward step collides


class PlaneSimulator:
    """A point agent on an empty plane: exact motion, a frame that encodes the pose."""

    def __init__(self, faults: Faults = Faults(), spec: AgentSpec = AgentSpec()) -> None:  # noqa: B008
        self.spec = spec
        self.faults = faults
        self._rng = np.random.default_rng(0)

    def _obs(self, collided: bool = False) -> Observation:
        shape = self.faults.rgb_shape or (self.spec.height, self.spec.width, 3)
        rgb = np.zeros(shape, dtype=np.uint8)
        rgb[0, 0, 0] = int(self._turns) % 256
        if self.faults.noisy_frames:
            rgb[1, 1, 1] = self._rng.integers(256)
        heading = math.remainder(self._yaw, 2 * math.pi)
        if self.faults.unwrapped_heading:
            heading %= 2 * math.pi
        return Observation(rgb=rgb, position=self._pos, heading_rad=heading, collided=collided)

    def reset(self, episode: Episode) -> Observation:
        x, y, z = episode.start_position
        self._pos: Point = (x + self.faults.start_offset_m, y, z)
        self._yaw = 2 * math.atan2(episode.start_rotation[1], episode.start_rotation[3])
        self._turns = 0
        return self._obs()

    def step(self, action: Action) -> Observation:
        if action == Action.MOVE_FORWARD:
            if self.faults.blocked:
                return self._obs(collided=True)
            fx, _, fz = forward_vector(self._yaw)
            d = self.spec.forward_step_m + self.faults.step_m
            self._pos = (self._pos[0] + fx * d, self._pos[1], self._pos[2] + fz * d)
        else:
            sign = 1 if action == Action.TURN_LEFT else -1
            self._turns += sign
            self._yaw += sign * (math.radians(self.spec.turn_deg) + self.faults.turn_rad)
        return self._obs()

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return self.faults.geodesic_scale * math.dist(a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return [a, b]

    def close(self) -> None:
        pass


EPISODE = Episode("e", "plane", "go", (1.0, 0.0, 2.0), yaw_to_quaternion(2.5), (4.0, 0.0, -2.0))


def test_a_correct_simulator_passes() -> None:
    check_simulator(PlaneSimulator(), EPISODE)


def test_a_simulator_blocked_only_in_some_directions_passes() -> None:
    check_simulator(PlaneSimulator(spec=AgentSpec(width=64, height=48, turn_deg=30.0)), EPISODE)


@pytest.mark.parametrize(
    ("faults", "prop"),
    [
        (Faults(step_m=0.05), "forward step"),
        (Faults(turn_rad=0.01), "turn_left angle"),
        (Faults(start_offset_m=0.1), "reset position"),
        (Faults(noisy_frames=True), "deterministic frames"),
        (Faults(rgb_shape=(10, 10, 3)), "rgb shape"),
        (Faults(unwrapped_heading=True), "heading range"),
        (Faults(geodesic_scale=0.5), "geodesic >= euclidean"),
        (Faults(blocked=True), "forward step"),
    ],
)
def test_a_broken_simulator_fails_naming_the_property(faults: Faults, prop: str) -> None:
    with pytest.raises(SimulatorCheckError, match=prop):
        check_simulator(PlaneSimulator(faults), EPISODE)


def test_the_check_error_is_an_assertion_error() -> None:
    assert issubclass(SimulatorCheckError, AssertionError)  # pytest shows it as a failed check
