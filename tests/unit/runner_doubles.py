"""Test doubles for the runner: a simulator on an open plane and scripted agents."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from plugnav.core import (
    Action,
    AgentSpec,
    Completion,
    Decision,
    Episode,
    Message,
    Observation,
    Point,
    forward_vector,
    quaternion_to_yaw,
    yaw_to_quaternion,
)


class PlaneSimulator:
    """An endless floor: forward moves 0.25 m, turns 15 degrees, geodesic = Euclidean.

    ``fail_on_step``: raise on that step of every episode (1-based); ``wall_x``: a wall at this x
    that blocks forward moves (collided, no motion).
    """

    def __init__(self, *, fail_on_step: int | None = None, wall_x: float | None = None) -> None:
        self.spec = AgentSpec(width=8, height=8)
        self.fail_on_step = fail_on_step
        self.wall_x = wall_x
        self.position: Point = (0.0, 0.0, 0.0)
        self.heading = 0.0
        self.steps = 0
        self.closed = False

    def _observe(self, collided: bool = False) -> Observation:
        shade = int(self.steps * 10 % 256)
        rgb = np.full((self.spec.height, self.spec.width, 3), shade, dtype=np.uint8)
        return Observation(rgb=rgb, position=self.position, heading_rad=self.heading, collided=collided)

    def reset(self, episode: Episode) -> Observation:
        self.position = episode.start_position
        self.heading = quaternion_to_yaw(episode.start_rotation)
        self.steps = 0
        return self._observe()

    def step(self, action: Action) -> Observation:
        assert action is not Action.STOP, "the runner must never step with STOP"
        self.steps += 1
        if self.fail_on_step is not None and self.steps == self.fail_on_step:
            raise RuntimeError("renderer lost its context")
        collided = False
        if action is Action.MOVE_FORWARD:
            fx, _, fz = forward_vector(self.heading)
            x, y, z = self.position
            nx, nz = x + 0.25 * fx, z + 0.25 * fz
            if self.wall_x is not None and nx > self.wall_x:
                collided = True
            else:
                self.position = (round(nx, 9), y, round(nz, 9))
        elif action is Action.TURN_LEFT:
            self.heading += math.radians(15.0)
        else:
            self.heading -= math.radians(15.0)
        return self._observe(collided)

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return math.dist(a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return [a, b]

    def close(self) -> None:
        self.closed = True


class ScriptedAgent:
    """Plays a fixed list of actions, then repeats the last one."""

    def __init__(self, actions: Sequence[Action], *, reflection: str = "ok") -> None:
        self.actions = list(actions)
        self.reflection = reflection
        self.i = 0
        self.resets: list[tuple[str, int]] = []

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self.i = 0
        self.resets.append((episode.episode_id, max_steps))

    def act(self, observation: Observation) -> Decision:
        action = self.actions[min(self.i, len(self.actions) - 1)]
        self.i += 1
        return Decision(action=action, reflection=self.reflection, raw_text=f'{{"action": "{action.value}"}}')


class RaisingAgent(ScriptedAgent):
    """Raises on its ``fail_at``-th decision, as a model does when its server is gone."""

    def __init__(self, actions: Sequence[Action], *, fail_at: int) -> None:
        super().__init__(actions)
        self.fail_at = fail_at

    def act(self, observation: Observation) -> Decision:
        if self.i + 1 == self.fail_at:
            self.i += 1
            raise ConnectionError("model server unreachable after 2 retries")
        return super().act(observation)


class GoalSeekingAgent:
    """Walks straight at the goal on the plane and stops within 0.5 m (deterministic)."""

    def __init__(self) -> None:
        self.goal: Point = (0.0, 0.0, 0.0)

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        self.goal = episode.goal_position

    def act(self, observation: Observation) -> Decision:
        x, _, z = observation.position
        gx, _, gz = self.goal
        if math.hypot(gx - x, gz - z) < 0.5:
            return Decision(action=Action.STOP, reflection="at the goal")
        wanted = math.atan2(-(gx - x), -(gz - z))
        error = math.remainder(wanted - observation.heading_rad, 2 * math.pi)
        if abs(error) <= math.radians(7.5):
            action = Action.MOVE_FORWARD
        else:
            action = Action.TURN_LEFT if error > 0 else Action.TURN_RIGHT
        return Decision(action=action, reflection="heading for the goal", prompt_tokens=100, completion_tokens=10)


class EchoModel:
    """A VisionLanguageModel that answers each conversation with a fixed reply; counts its calls."""

    def __init__(self, reply: str = '{"action": "stop", "reflection": "done"}') -> None:
        self.reply = reply
        self.batch_sizes: list[int] = []

    def generate(
        self,
        batch: Sequence[Sequence[Message]],
        *,
        max_new_tokens: int,
        temperature: float,
        json_schema: dict | None = None,
    ) -> list[Completion]:
        self.batch_sizes.append(len(batch))
        return [Completion(text=self.reply, latency_s=0.01, prompt_tokens=50, completion_tokens=5) for _ in batch]


def make_episode(i: int, *, goal_x: float = -3.0, goal_z: float = -3.0) -> Episode:
    """An episode on the plane: start at the origin facing -Z, goal about 4.2 m away."""
    return Episode(
        episode_id=f"ep{i}",
        scene_id="plane/0",
        instruction_text=f"walk to the far corner number {i}",
        start_position=(0.0, 0.0, 0.0),
        start_rotation=yaw_to_quaternion(0.0),
        goal_position=(goal_x, 0.0, goal_z),
        reference_path=((0.0, 0.0, 0.0), (goal_x, 0.0, goal_z)),
        geodesic_distance=math.hypot(goal_x, goal_z),
    )
