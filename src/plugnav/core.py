"""The seams of plugnav: value types, the three Protocols, and Habitat's conventions.

Everything else in the package is a backend, a consumer or a helper of what is here.

Conventions (Habitat's, used everywhere):
    * positions are metres, ``y`` is up, an agent with yaw 0 looks along ``-Z``;
    * a rotation is a unit quaternion ``(x, y, z, w)``; an agent turns about ``+y`` only;
    * ``heading_rad`` is that yaw: a left turn adds to it; the forward vector is
      ``(-sin(yaw), 0, -cos(yaw))``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Literal, Protocol, runtime_checkable

import numpy as np

Point = tuple[float, float, float]
"""A position in metres, Habitat convention (y up, -Z forward)."""

Quaternion = tuple[float, float, float, float]
"""A rotation as ``(x, y, z, w)``, the order of Habitat's episode files."""


class Action(str, Enum):
    """The four actions of R2R VLN-CE, with Habitat's names and integer ids."""

    STOP = "stop"
    MOVE_FORWARD = "move_forward"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"

    @property
    def habitat_id(self) -> int:
        """Habitat's action id: STOP=0, MOVE_FORWARD=1, TURN_LEFT=2, TURN_RIGHT=3."""
        return _HABITAT_IDS[self]

    @classmethod
    def from_habitat_id(cls, action_id: int) -> Action:
        for action, known in _HABITAT_IDS.items():
            if known == action_id:
                return action
        raise ValueError(f"no action has Habitat id {action_id!r}; expected 0, 1, 2 or 3")


_HABITAT_IDS = {Action.STOP: 0, Action.MOVE_FORWARD: 1, Action.TURN_LEFT: 2, Action.TURN_RIGHT: 3}

MOVING_ACTIONS: tuple[Action, ...] = (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT)


@dataclass(frozen=True)
class AgentSpec:
    """The embodiment: what the prompt tells the model and what the simulator enforces."""

    forward_step_m: float = 0.25  # VLN-CE's MOVE_FORWARD
    turn_deg: float = 15.0  # VLN-CE's TURN_LEFT / TURN_RIGHT
    hfov_deg: float = 90.0  # VLN-CE's RGB sensor; the seed paper used 120
    width: int = 256  # RGB width in pixels
    height: int = 256  # RGB height in pixels
    radius_m: float = 0.1  # VLN-CE agent radius, used for collisions
    camera_height_m: float = 1.25  # VLN-CE sensor height above the floor
    agent_height_m: float = 1.5  # VLN-CE agent (cylinder) height


@dataclass(frozen=True)
class Episode:
    """One R2R VLN-CE episode; field names follow the dataset files."""

    episode_id: str
    scene_id: str  # e.g. "mp3d/<scan>/<scan>.glb", or "house/<seed>" for the embedded houses
    instruction_text: str
    start_position: Point
    start_rotation: Quaternion  # x, y, z, w
    goal_position: Point
    success_distance: float = 3.0  # metres; the goal's "radius" in the files
    reference_path: tuple[Point, ...] = ()  # sparse waypoints, start first
    gt_locations: tuple[Point, ...] = ()  # dense ground-truth path (~0.25 m spacing) for nDTW
    geodesic_distance: float | None = None  # start -> goal, as stored in the file's info
    trajectory_id: int | None = None
    instruction_tokens: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class Observation:
    """What the agent perceives after a reset or a step."""

    rgb: np.ndarray  # (H, W, 3) uint8
    position: Point  # metres, Habitat convention
    heading_rad: float  # yaw about +y; 0 looks along -Z, a left turn adds
    depth: np.ndarray | None = None  # (H, W) float32 metres, where the backend renders it
    collided: bool = False  # the last move_forward was blocked (and slid, or did not move)


class Simulator(Protocol):
    """A 3D world the agent moves in. ``sim/check.py`` checks that a backend keeps this contract."""

    spec: AgentSpec

    def reset(self, episode: Episode) -> Observation:
        """Load the episode's scene if needed and place the agent at its start pose."""
        ...

    def step(self, action: Action) -> Observation:
        """Apply a moving action; never called with ``Action.STOP``."""
        ...

    def geodesic_distance(self, a: Point, b: Point) -> float:
        """Shortest walkable distance in metres in the current scene; ``inf`` when unreachable."""
        ...

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        """Waypoints from ``a`` to ``b`` (both included) in the current scene; ``[]`` when unreachable."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class ReportsBackendMetrics(Protocol):
    """A simulator that also scores episodes itself (habitat-lab), so runs can show both side by side."""

    def backend_metrics(self, *, stopped: bool) -> dict[str, float]:
        """The backend's own measures of the episode just run (e.g. distance_to_goal, success, spl)."""
        ...


@dataclass(frozen=True, eq=False)
class ImagePart:
    image: np.ndarray  # (H, W, 3) uint8


@dataclass(frozen=True, eq=False)
class VideoPart:
    frames: tuple[np.ndarray, ...]  # each (H, W, 3) uint8, oldest first


ContentPart = str | ImagePart | VideoPart


@dataclass(frozen=True, eq=False)
class Message:
    role: Literal["system", "user", "assistant"]
    content: tuple[ContentPart, ...]


@dataclass(frozen=True)
class Completion:
    text: str
    latency_s: float  # seconds this completion took (a padded batch shares one time; a server reports per request)
    prompt_tokens: int | None = None
    completion_tokens: int | None = None


class VisionLanguageModel(Protocol):
    """A chat VLM. ``generate`` takes a batch so that backends which can batch do."""

    def generate(
        self,
        batch: Sequence[Sequence[Message]],
        *,
        max_new_tokens: int,
        temperature: float,
        json_schema: dict | None = None,
    ) -> list[Completion]:
        """One completion per conversation, in order. ``json_schema`` asks for constrained output."""
        ...


@dataclass(frozen=True)
class Decision:
    """An agent's choice for one step, with what the run log keeps about how it was reached."""

    action: Action
    reflection: str = ""
    raw_text: str = ""
    parse_error: str | None = None
    retries: int = 0
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    latency_s: float = 0.0


class Agent(Protocol):
    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        """Start an episode; ``max_steps`` is the runner's step budget (the prompt states it)."""
        ...

    def act(self, observation: Observation) -> Decision: ...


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
