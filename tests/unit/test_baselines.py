"""Baselines: zero, forward, random (per-episode determinism) and the oracle on a fake open plane."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from plugnav.agent.baselines import ForwardAgent, OracleAgent, RandomAgent, ZeroAgent
from plugnav.config import AgentConfig, Config
from plugnav.core import MOVING_ACTIONS, Action, AgentContext, AgentSpec, Episode, Observation, Point
from plugnav.errors import ConfigError
from plugnav.eval.components import agent_class
from plugnav.geometry import forward_vector, quaternion_to_yaw, yaw_to_quaternion

SPEC = AgentSpec()


def _episode(episode_id: str = "1", goal: Point = (0.0, 0.0, -3.0), yaw: float = 0.0) -> Episode:
    return Episode(episode_id, "plane", "go", (0.0, 0.0, 0.0), yaw_to_quaternion(yaw), goal)


class OpenPlane:
    """A fake Simulator: an endless empty floor; geodesic = straight line; optional blocked forward steps."""

    def __init__(self, spec: AgentSpec = SPEC, blocked_steps: int = 0) -> None:
        self.spec = spec
        self.blocked_steps = blocked_steps  # the first N move_forward calls do not move the agent
        self.position: Point = (0.0, 0.0, 0.0)
        self.yaw = 0.0

    def _obs(self, collided: bool = False) -> Observation:
        return Observation(np.zeros((2, 2, 3), np.uint8), self.position, self.yaw, collided=collided)

    def reset(self, episode: Episode) -> Observation:
        self.position, self.yaw = episode.start_position, quaternion_to_yaw(episode.start_rotation)
        return self._obs()

    def step(self, action: Action) -> Observation:
        assert action is not Action.STOP
        if action is Action.MOVE_FORWARD:
            if self.blocked_steps > 0:
                self.blocked_steps -= 1
                return self._obs(collided=True)
            fx, _, fz = forward_vector(self.yaw)
            x, y, z = self.position
            self.position = (x + self.spec.forward_step_m * fx, y, z + self.spec.forward_step_m * fz)
        else:
            sign = 1.0 if action is Action.TURN_LEFT else -1.0
            self.yaw += sign * math.radians(self.spec.turn_deg)
        return self._obs()

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return math.dist(a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return [a, b]

    def close(self) -> None:
        pass


def _run(agent: object, sim: OpenPlane, episode: Episode, max_steps: int = 200) -> tuple[list[Action], Point]:
    obs = sim.reset(episode)
    agent.reset(episode, sim.spec, max_steps)  # type: ignore[attr-defined]
    actions: list[Action] = []
    for _ in range(max_steps):
        action = agent.act(obs).action  # type: ignore[attr-defined]
        actions.append(action)
        if action is Action.STOP:
            break
        obs = sim.step(action)
    return actions, sim.position


def test_zero_agent_stops_at_step_zero() -> None:
    actions, _ = _run(ZeroAgent(), OpenPlane(), _episode())
    assert actions == [Action.STOP]


def test_forward_agent_always_walks() -> None:
    actions, position = _run(ForwardAgent(), OpenPlane(), _episode(), max_steps=8)
    assert actions == [Action.MOVE_FORWARD] * 8
    assert position[2] == pytest.approx(-2.0)


def _random_actions(agent: RandomAgent, episode_id: str, n: int = 60) -> list[Action]:
    agent.reset(_episode(episode_id), SPEC, n)
    obs = OpenPlane().reset(_episode(episode_id))
    return [agent.act(obs).action for _ in range(n)]


def test_random_agent_is_deterministic_per_episode_whatever_the_order() -> None:
    first = RandomAgent(seed=7, stop_prob=0.1)
    a, b = _random_actions(first, "a"), _random_actions(first, "b")
    other = RandomAgent(seed=7, stop_prob=0.1)
    assert _random_actions(other, "b") == b and _random_actions(other, "a") == a  # reversed order, same actions
    assert a != b
    assert _random_actions(RandomAgent(seed=8, stop_prob=0.1), "a") != a


def test_random_agent_moves_uniformly_and_stops_with_its_probability() -> None:
    actions = _random_actions(RandomAgent(seed=0, stop_prob=0.0), "x", n=3000)
    counts = {action: actions.count(action) for action in MOVING_ACTIONS}
    assert Action.STOP not in actions
    assert all(900 < count < 1100 for count in counts.values()), counts
    assert set(_random_actions(RandomAgent(seed=0, stop_prob=1.0), "x", n=5)) == {Action.STOP}
    with pytest.raises(ValueError, match="stop_prob"):
        RandomAgent(stop_prob=1.5)


@pytest.mark.parametrize(
    ("goal", "yaw"),
    [
        ((0.0, 0.0, -3.0), 0.0),  # straight ahead
        ((4.0, 0.0, 0.0), 0.0),  # to the right
        ((-2.0, 0.0, 5.0), 0.0),  # behind, to the left
        ((6.3, 0.0, -1.7), 1.0),  # an odd bearing and start heading
        ((0.2, 0.0, 0.3), 2.0),  # already within stop distance
    ],
)
def test_oracle_reaches_the_goal_and_stops_within_half_a_metre(goal: Point, yaw: float) -> None:
    episode = _episode(goal=goal, yaw=yaw)
    sim = OpenPlane()
    actions, position = _run(OracleAgent(sim, stop_m=0.5), sim, episode)
    assert actions[-1] is Action.STOP
    assert math.dist(position, goal) <= 0.5
    distance = math.dist(episode.start_position, goal)
    # Near-optimal: at most half a turn-around plus the straight walk plus a few corrections.
    assert len(actions) <= 12 + math.ceil(distance / SPEC.forward_step_m) + 5
    reversals = sum({a, b} == {Action.TURN_LEFT, Action.TURN_RIGHT} for a, b in itertools.pairwise(actions))
    assert reversals == 0
    if Action.MOVE_FORWARD in actions:  # no zig-zag once walking: a straight line needs at most two corrections
        walking = actions[actions.index(Action.MOVE_FORWARD) :]
        assert sum(a in (Action.TURN_LEFT, Action.TURN_RIGHT) for a in walking) <= 2


class LCorridor(OpenPlane):
    """Shortest paths bend at (0, 0, -3) while the agent is on the first leg (walk along -Z, then +X)."""

    CORNER: Point = (0.0, 0.0, -3.0)

    def _via_corner(self, a: Point) -> bool:
        return a[2] > self.CORNER[2] + 0.1 and a[0] < 0.5

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return math.dist(a, self.CORNER) + math.dist(self.CORNER, b) if self._via_corner(a) else math.dist(a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return [a, self.CORNER, b] if self._via_corner(a) else [a, b]


def test_oracle_follows_a_bent_path() -> None:
    sim = LCorridor()
    goal = (3.0, 0.0, -3.0)
    trace: list[Point] = []
    oracle = OracleAgent(sim, stop_m=0.5)
    obs = sim.reset(_episode(goal=goal))
    oracle.reset(_episode(goal=goal), SPEC, 100)
    for _ in range(100):
        action = oracle.act(obs).action
        if action is Action.STOP:
            break
        obs = sim.step(action)
        trace.append(obs.position)
    assert action is Action.STOP and math.dist(obs.position, goal) <= 0.5
    assert all(abs(x) < 0.2 for x, _, z in trace if z > -2.8)  # stayed on the first leg until the corner


def test_oracle_turns_away_after_a_blocked_step_and_still_arrives() -> None:
    sim = OpenPlane(blocked_steps=2)
    oracle = OracleAgent(sim, stop_m=0.5)
    actions, position = _run(oracle, sim, _episode(goal=(0.0, 0.0, -3.0)))
    assert actions[:2] == [Action.MOVE_FORWARD, Action.TURN_LEFT]  # blocked once, so it turns instead of pushing
    assert actions[-1] is Action.STOP and math.dist(position, (0.0, 0.0, -3.0)) <= 0.5


def test_oracle_stops_when_the_goal_is_unreachable() -> None:
    class Walled(OpenPlane):
        def geodesic_distance(self, a: Point, b: Point) -> float:
            return math.inf

    decision = OracleAgent(Walled()).act(Walled().reset(_episode()))
    assert decision.action is Action.STOP and "unreachable" in decision.reflection


def make_agent(agent: AgentConfig, **deps: object):
    config = Config(agent=agent)
    return agent_class(config).from_config(config, AgentContext(**deps))  # type: ignore[arg-type]


def test_the_agents_table_builds_each_baseline() -> None:
    none = {"model": None, "simulator": None, "visual_input": "video"}
    assert isinstance(make_agent(AgentConfig(kind="zero"), **none), ZeroAgent)
    assert isinstance(make_agent(AgentConfig(kind="forward"), **none), ForwardAgent)
    random_agent = make_agent(AgentConfig(kind="random", random_seed=3, random_stop_prob=0.2), **none)
    assert isinstance(random_agent, RandomAgent) and (random_agent.seed, random_agent.stop_prob) == (3, 0.2)
    sim = OpenPlane()
    oracle = make_agent(AgentConfig(kind="oracle", oracle_stop_m=0.3), model=None, simulator=sim, visual_input="video")
    assert isinstance(oracle, OracleAgent) and oracle.simulator is sim and oracle.stop_m == 0.3
    with pytest.raises(ConfigError, match="oracle needs the simulator"):
        make_agent(AgentConfig(kind="oracle"), **none)


class Slippery(OpenPlane):
    """Every forward step reports a collision yet moves the full step (a slide along a wall that gains ground)."""

    def step(self, action: Action) -> Observation:
        super().step(action)
        return self._obs(collided=action is Action.MOVE_FORWARD)


def test_oracle_judges_progress_by_distance_not_by_collisions() -> None:
    goal = (0.0, 0.0, -3.0)
    slippery, open_plane = Slippery(), OpenPlane()
    actions, position = _run(OracleAgent(slippery), slippery, _episode(goal=goal))
    assert actions == _run(OracleAgent(open_plane), open_plane, _episode(goal=goal))[0]  # as if nothing touched it
    assert actions[-1] is Action.STOP and math.dist(position, goal) <= 0.5


class Snag(OpenPlane):
    """A post the straight line clips: forward steps at yaw 0 do not move the agent while it is near the start."""

    def step(self, action: Action) -> Observation:
        near_start = math.dist(self.position, (0.0, 0.0, 0.0)) < 0.3
        if action is Action.MOVE_FORWARD and near_start and abs(math.remainder(self.yaw, 2 * math.pi)) < 1e-9:
            return self._obs(collided=True)
        return super().step(action)


def test_oracle_never_repeats_a_stalled_heading_at_the_same_spot() -> None:
    sim = Snag()
    goal = (0.0, 0.0, -3.0)
    oracle = OracleAgent(sim)
    obs = sim.reset(_episode(goal=goal))
    oracle.reset(_episode(goal=goal), SPEC, 100)
    stalled_forwards = 0
    for _ in range(100):
        action = oracle.act(obs).action
        if action is Action.STOP:
            break
        before = obs.position
        obs = sim.step(action)
        stalled_forwards += action is Action.MOVE_FORWARD and obs.position == before
    assert action is Action.STOP and math.dist(obs.position, goal) <= 0.5
    assert stalled_forwards == 1  # the first stalled step is learnt from, never repeated


def test_oracle_passes_a_doorway_jamb_it_clips_in_an_embedded_house() -> None:
    """val_unseen episode 8: the path hugs a jamb; a quantised heading clips it and slides along the wall.

    The former control law aimed ever further along the path after each colliding step, so it aimed
    through the wall and oscillated there until the step limit.
    """
    from plugnav.sim.house.simulator import HouseSimulator

    goal = (13.833729701583204, 0.0, 9.68378600615763)
    start = (13.22289283026784, 0.0, 4.697160395568926)
    episode = Episode("8", "house/100008", "go", start, (0.0, 0.9643928233425092, 0.0, 0.26447397279404217), goal)
    sim = HouseSimulator(SPEC, render=False)
    try:
        obs = sim.reset(episode)
        oracle = OracleAgent(sim)
        oracle.reset(episode, SPEC, 500)
        actions: list[Action] = []
        while len(actions) < 500 and Action.STOP not in actions:
            actions.append(oracle.act(obs).action)
            if actions[-1] is not Action.STOP:
                obs = sim.step(actions[-1])
        assert actions[-1] is Action.STOP and sim.geodesic_distance(obs.position, goal) <= 0.5
        shortest = sim.geodesic_distance(start, goal)
        assert len(actions) <= math.ceil(shortest / SPEC.forward_step_m) + 12  # the walk plus a few turns
    finally:
        sim.close()
