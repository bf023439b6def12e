"""Simulators in spawned processes: same observations as in-process, parallel lockstep, clear errors."""

from dataclasses import replace

import numpy as np
import pytest

from plugnav.config import RunConfig, SimConfig
from plugnav.core import Action, AgentSpec
from plugnav.errors import PlugnavError
from plugnav.eval.runner import Slot, run_lockstep
from plugnav.sim.factory import make_simulator
from plugnav.sim.house.episodes import make_episodes
from plugnav.sim.process import ProcessSimulator, SimulatorProcessError

pytestmark = [pytest.mark.miniworld, pytest.mark.slow]

SPEC = AgentSpec(width=64, height=64)
ACTIONS = [Action.MOVE_FORWARD, Action.TURN_LEFT, Action.MOVE_FORWARD, Action.TURN_RIGHT, Action.MOVE_FORWARD]


def test_a_process_simulator_matches_the_in_process_one():
    episode = make_episodes("val_unseen", 1)[0]
    local = make_simulator(SimConfig(), SPEC)
    remote = make_simulator(SimConfig(processes=True), SPEC)
    try:
        assert isinstance(remote, ProcessSimulator)
        pairs = [(local.reset(episode), remote.reset(episode))]
        pairs += [(local.step(a), remote.step(a)) for a in ACTIONS]
        for near, far in pairs:
            assert far.position == near.position
            assert far.heading_rad == near.heading_rad
            assert far.collided == near.collided
            np.testing.assert_array_equal(far.rgb, near.rgb)
        goal = episode.goal_position
        assert remote.geodesic_distance(episode.start_position, goal) == local.geodesic_distance(
            episode.start_position, goal
        )
        assert remote.shortest_path(episode.start_position, goal) == local.shortest_path(episode.start_position, goal)
    finally:
        local.close()
        remote.close()


def test_errors_in_the_child_are_raised_in_the_parent_and_the_child_keeps_serving():
    episode = make_episodes("val_unseen", 1)[0]
    remote = ProcessSimulator(SimConfig(), SPEC)
    try:
        with pytest.raises(SimulatorProcessError, match=r"reset: .*mp3d/nope/nope\.glb"):
            remote.reset(replace(episode, scene_id="mp3d/nope/nope.glb"))
        assert remote.reset(episode).position == pytest.approx(episode.start_position, abs=1e-6)
    finally:
        remote.close()
    assert issubclass(SimulatorProcessError, PlugnavError)


def test_a_child_that_cannot_build_its_simulator_fails_at_construction():
    with pytest.raises(SimulatorProcessError, match="could not build the simulator"):
        ProcessSimulator(SimConfig(backend="habitat"), SPEC)


class _Scripted:
    """Walks the fixed ACTIONS, then stops."""

    def reset(self, episode, spec, max_steps):
        self.todo = list(ACTIONS)

    def act(self, observation):
        from plugnav.core import Decision

        return Decision(self.todo.pop(0) if self.todo else Action.STOP)


def test_parallel_lockstep_gives_the_same_records_as_sequential():
    episodes = list(enumerate(make_episodes("val_unseen", 4)))
    records = {}
    for processes in (False, True):
        slots = [Slot(make_simulator(SimConfig(processes=processes), SPEC), _Scripted()) for _ in range(2)]
        try:
            records[processes] = [
                (r.episode_id, r.positions, r.headings, r.end_reason)
                for r in run_lockstep(slots, episodes, RunConfig(max_steps=20), parallel=processes)
            ]
        finally:
            for slot in slots:
                slot.simulator.close()
    assert sorted(records[True]) == sorted(records[False])
    assert len(records[True]) == 4
