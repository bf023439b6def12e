"""Simulators in spawned worker processes: same observations as in-process, parallel lockstep, clear errors."""

from dataclasses import replace

import numpy as np
import pytest

from plugnav.config import Config, RunConfig, SimConfig
from plugnav.core import Action, AgentSpec, Decision, decided
from plugnav.errors import ConfigError
from plugnav.eval.evaluation import resolve_run_config
from plugnav.eval.runner import Slot, run_lockstep
from plugnav.sim.factory import make_simulator
from plugnav.sim.house.episodes import make_episodes
from plugnav.sim.process import SimulatorPool, SimulatorProcessError

pytestmark = [pytest.mark.miniworld, pytest.mark.slow]

SPEC = AgentSpec(width=64, height=64)
ACTIONS = [Action.MOVE_FORWARD, Action.TURN_LEFT, Action.MOVE_FORWARD, Action.TURN_RIGHT, Action.MOVE_FORWARD]


def test_a_pooled_simulator_matches_the_in_process_one():
    episode = make_episodes("val_unseen", 1)[0]
    local = make_simulator(SimConfig(), SPEC)
    with SimulatorPool(SimConfig(), SPEC, workers=1) as pool:
        remote = pool.simulator()
        pairs = [(local.reset(episode), remote.reset(episode))]
        pairs += [(local.step(a), remote.step(a)) for a in ACTIONS]
        for near, far in pairs:
            assert far.position == near.position
            assert far.heading_rad == near.heading_rad
            assert far.collided == near.collided
            np.testing.assert_array_equal(far.rgb, near.rgb)
        start, goal = episode.start_position, episode.goal_position
        assert remote.geodesic_distance(start, goal) == local.geodesic_distance(start, goal)
        assert remote.shortest_path(start, goal) == local.shortest_path(start, goal)
    local.close()


def test_errors_in_a_worker_are_raised_in_the_parent_and_the_worker_keeps_serving():
    episode = make_episodes("val_unseen", 1)[0]
    with SimulatorPool(SimConfig(), SPEC, workers=1) as pool:
        remote = pool.simulator()
        with pytest.raises(SimulatorProcessError, match=r"reset: .*mp3d/nope/nope\.glb"):
            remote.reset(replace(episode, scene_id="mp3d/nope/nope.glb"))
        assert remote.reset(episode).position == pytest.approx(episode.start_position, abs=1e-6)


def test_a_simulator_that_cannot_be_built_fails_when_it_is_asked_for():
    with (
        SimulatorPool(SimConfig(backend="habitat"), SPEC, workers=1) as pool,
        pytest.raises(SimulatorProcessError, match="could not build the simulator: MissingDependency"),
    ):
        pool.simulator()


def test_habitat_lab_scores_would_not_cross_processes_so_the_pool_refuses_it():
    with pytest.raises(ConfigError, match=r"not available with sim\.backend=habitat-lab"):
        SimulatorPool(SimConfig(backend="habitat-lab"), SPEC, workers=2)


def test_workers_means_actors_with_ray_and_simulator_processes_otherwise(tmp_path):
    local = resolve_run_config(tmp_path, overrides={"run.batch": "4"}, workers=2)
    assert (local.sim.workers, local.ray.workers) == (2, 0)
    ray = resolve_run_config(tmp_path, overrides={"run.executor": "ray"}, workers=3)
    assert (ray.sim.workers, ray.ray.workers) == (0, 3)
    assert resolve_run_config(tmp_path) == Config()


class _Scripted:
    """Walks the fixed ACTIONS, then stops."""

    def reset(self, episode, spec, max_steps):
        self.todo = list(ACTIONS)

    requires = frozenset({"rgb"})

    def plan_step(self, observation):
        return decided(Decision(self.todo.pop(0) if self.todo else Action.STOP))


def test_parallel_lockstep_in_two_workers_gives_the_same_records_as_in_process():
    episodes = list(enumerate(make_episodes("val_unseen", 4)))
    local_slots = [Slot(make_simulator(SimConfig(), SPEC), _Scripted()) for _ in range(3)]
    expected = sorted(
        (r.episode_id, r.positions, r.headings, r.end_reason)
        for r in run_lockstep(local_slots, episodes, RunConfig(max_steps=20))
    )
    with SimulatorPool(SimConfig(), SPEC, workers=2) as pool:  # three simulators in two processes
        slots = [Slot(pool.simulator(), _Scripted()) for _ in range(3)]
        got = sorted(
            (r.episode_id, r.positions, r.headings, r.end_reason)
            for r in run_lockstep(slots, episodes, RunConfig(max_steps=20), parallel=True)
        )
    assert got == expected and len(got) == 4
