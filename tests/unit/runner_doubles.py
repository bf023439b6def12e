"""Test doubles for the runner: a simulator on an open plane and scripted agents."""

from __future__ import annotations

import math
from collections.abc import Sequence

from plugnav.core import Action, AgentSpec, CallTrace, Decision, Episode, Observation, Point, StepProgram, decided
from plugnav.geometry import yaw_to_quaternion
from plugnav.testing import PlaneSimulator, ScriptedModel

__all__ = ["GoalSeekingAgent", "PlaneSimulator", "RaisingAgent", "ScriptedAgent", "echo_model", "make_episode"]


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

    requires = frozenset({"rgb"})

    def plan_step(self, observation: Observation) -> StepProgram:
        return decided(self.act(observation))

    def act(self, observation: Observation) -> Decision:
        action = self.actions[min(self.i, len(self.actions) - 1)]
        self.i += 1
        return Decision(action=action, reflection=self.reflection)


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

    requires = frozenset({"rgb"})

    def plan_step(self, observation: Observation) -> StepProgram:
        return decided(self.act(observation))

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
        return Decision(action=action, reflection="heading for the goal", calls=(CallTrace("decide", "", "", 100, 10),))


def echo_model(reply: str = '{"action": "stop", "reflection": "done"}') -> ScriptedModel:
    """A model that answers every conversation with ``reply``."""
    return ScriptedModel([reply])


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
