"""``HabitatSimulator`` against the habitat-sim stand-in (``tests/fakes/habitat_sim``): never skipped.

The stand-in has habitat-sim's names, signatures and types and rejects what habitat-sim would (see its
docstring), backed by the embedded houses; so these tests catch the API mistakes a real run would hit,
the missing-navmesh error, the one-simulator-per-process rule and the scene switching, on the CPU.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
from tests.habitat_fake import write_scenes

from plugnav.config import SimConfig
from plugnav.core import Action, AgentSpec
from plugnav.errors import ConfigError, PlugnavError
from plugnav.sim.check import check_simulator
from plugnav.sim.factory import check_backend_ready
from plugnav.sim.habitat import HabitatLabSimulator, HabitatSimulator
from plugnav.sim.habitat_config import DEPTH_UUID, RGB_UUID, navmesh_path
from plugnav.sim.house.episodes import make_episodes
from plugnav.sim.house.simulator import HouseSimulator

pytestmark = pytest.mark.miniworld

SPEC = AgentSpec(width=64, height=48)
ACTIONS = [Action.MOVE_FORWARD] * 12 + [Action.TURN_LEFT] * 5 + [Action.MOVE_FORWARD] * 12 + [Action.TURN_RIGHT] * 2
POSITION_TOL_M = 1e-4  # float32 positions (habitat-sim) against float64 (the house backend)


@pytest.fixture(scope="module")
def episodes():
    return make_episodes("val_unseen", 3)  # three episodes in three houses


def _sim(scenes: Path, *, depth: bool = False) -> HabitatSimulator:
    return HabitatSimulator(SPEC, SimConfig(backend="habitat", scenes_dir=str(scenes), depth=depth))


@pytest.mark.parametrize("depth", [False, True])
def test_the_adapter_passes_check_simulator(fake_habitat_sim, episodes, tmp_path, depth):
    write_scenes(tmp_path, [e.scene_id for e in episodes])
    sim = _sim(tmp_path, depth=depth)
    try:
        check_simulator(sim, episodes[0])
        obs = sim.reset(episodes[0])
        assert (obs.depth is not None) == depth
        sensors = sim._sim.get_agent(0).scene_node.subtree_sensors
        assert set(sensors) == ({RGB_UUID, DEPTH_UUID} if depth else {RGB_UUID})  # no depth rendered unless asked
    finally:
        sim.close()


def test_the_adapter_walks_and_sees_what_the_house_backend_does(fake_habitat_sim, episodes, tmp_path):
    write_scenes(tmp_path, [e.scene_id for e in episodes])
    sim, house = _sim(tmp_path, depth=True), HouseSimulator(SPEC, depth=True)
    try:
        for episode in episodes:
            pairs = [(sim.reset(episode), house.reset(episode))]
            pairs += [(sim.step(a), house.step(a)) for a in ACTIONS]
            for ours, theirs in pairs:
                assert np.allclose(ours.position, theirs.position, atol=POSITION_TOL_M)
                assert abs(ours.heading_rad - theirs.heading_rad) < 1e-5
                assert ours.collided == theirs.collided
                assert ours.rgb.flags.c_contiguous and ours.rgb.shape == theirs.rgb.shape
                assert np.mean(np.abs(ours.rgb.astype(int) - theirs.rgb)) < 1.0  # the same view, up to float32 poses
                assert np.allclose(ours.depth, theirs.depth, atol=1e-3)
            start, goal = episode.start_position, episode.goal_position
            assert sim.geodesic_distance(start, goal) == pytest.approx(house.geodesic_distance(start, goal), abs=1e-4)
            assert len(sim.shortest_path(start, goal)) == len(house.shortest_path(start, goal))
    finally:
        sim.close()
        house.close()


def test_a_missing_navmesh_is_a_config_error_naming_the_file(fake_habitat_sim, episodes, tmp_path, caplog):
    [scene] = write_scenes(tmp_path, [episodes[0].scene_id], navmesh=False)
    sim = _sim(tmp_path)
    try:
        with caplog.at_level(logging.WARNING, logger="habitat_sim"), pytest.raises(ConfigError) as info:
            sim.reset(episodes[0])
        assert str(navmesh_path(scene)) in str(info.value)
        assert "Navmesh not loaded or computed" in caplog.text  # all that habitat-sim itself says
        with pytest.raises(Exception, match="reset"):
            sim.geodesic_distance(episodes[0].start_position, episodes[0].goal_position)  # no inf, an error
    finally:
        sim.close()


def test_the_preflight_lists_missing_navmeshes(fake_habitat_sim, episodes, tmp_path):
    write_scenes(tmp_path, [episodes[0].scene_id])
    [bare] = write_scenes(tmp_path, [episodes[1].scene_id], navmesh=False)
    with pytest.raises(ConfigError) as info:
        check_backend_ready(SimConfig(backend="habitat", scenes_dir=str(tmp_path)), episodes[:2], AgentSpec())
    assert "1 of 2 scenes have no navigation mesh" in str(info.value)
    assert str(navmesh_path(bare)) in str(info.value)


def test_the_preflight_refuses_starts_and_goals_off_the_navmesh(fake_habitat_sim, episodes, tmp_path):
    import dataclasses

    [scene] = write_scenes(tmp_path, [episodes[0].scene_id])
    far = (500.0, 0.0, 500.0)  # outside every room of the house
    off = [dataclasses.replace(episodes[0], start_position=far), dataclasses.replace(episodes[0], goal_position=far)]
    config = SimConfig(backend="habitat", scenes_dir=str(tmp_path))
    assert check_backend_ready(config, episodes[:1], AgentSpec()) == []
    message = f"episode {episodes[0].episode_id}: its start (500.00, 0.00, 500.00) is off the navmesh of"
    with pytest.raises(ConfigError, match=r"--allow-off-map runs such episodes anyway$") as info:
        check_backend_ready(config, off, AgentSpec())
    assert message in str(info.value) and "its goal (500.00, 0.00, 500.00)" in str(info.value)
    warnings = check_backend_ready(config, off, AgentSpec(), allow_off_map=True)
    assert len(warnings) == 2 and warnings[0].startswith(message)
    navmesh_path(scene).write_text("{}")
    with pytest.raises(ConfigError, match="habitat-sim cannot load this navmesh"):
        check_backend_ready(config, episodes[:1], AgentSpec())


def test_scenes_are_closed_before_the_next_and_semantic_meshes_stay_unloaded(fake_habitat_sim, episodes, tmp_path):
    scenes = write_scenes(tmp_path, [e.scene_id for e in episodes], semantic=True)
    sim = _sim(tmp_path)
    try:
        for episode in [*episodes, episodes[0]]:
            sim.reset(episode)
            assert sim._sim.config.sim_cfg.load_semantic_mesh is False
            assert sim._sim.fake_loaded_scenes == [str(scenes[episodes.index(episode)])]  # the old one was freed
        assert sim._sim.fake_semantic_meshes == []
    finally:
        sim.close()


def test_two_habitat_simulators_in_one_process_are_refused(fake_habitat_sim, episodes, tmp_path):
    write_scenes(tmp_path, [e.scene_id for e in episodes])
    first, second, lab = _sim(tmp_path), _sim(tmp_path), _lab(tmp_path)
    try:
        first.reset(episodes[0])
        for other in (second, lab):
            with pytest.raises(PlugnavError, match="one per process"):  # plugnav's guard, before habitat-sim's
                other.reset(episodes[1])
        first.close()
        second.reset(episodes[1])  # once the first is closed, a new one may start
    finally:
        for sim in (first, second, lab):
            sim.close()


def test_the_stand_in_itself_refuses_a_second_simulator(fake_habitat_sim, episodes, tmp_path):
    hs = fake_habitat_sim
    [scene] = write_scenes(tmp_path, [episodes[0].scene_id])

    def configuration():
        backend = hs.SimulatorConfiguration()
        backend.scene_id = str(scene)
        return hs.Configuration(backend, [hs.AgentConfiguration()])

    first = hs.Simulator(configuration())
    try:
        with pytest.raises(RuntimeError, match="second Simulator in one process"):
            hs.Simulator(configuration())
    finally:
        first.close()
    hs.Simulator(configuration()).close()


def test_the_stand_in_rejects_what_habitat_sim_rejects(fake_habitat_sim, episodes, tmp_path):
    hs = fake_habitat_sim
    [scene] = write_scenes(tmp_path, [episodes[0].scene_id])
    backend = hs.SimulatorConfiguration()
    with pytest.raises(AttributeError):
        backend.load_semantic_meshes = False  # a misspelt member
    with pytest.raises(TypeError):
        backend.scene_id = scene  # a Path, not a str
    camera = hs.CameraSensorSpec()
    with pytest.raises(TypeError):
        camera.sensor_type = "COLOR"
    with pytest.raises(TypeError):
        camera.resolution = [48.0, 64.0]
    with pytest.raises(AttributeError):
        hs.AgentConfiguration().sensors = []
    backend.scene_id = str(scene)
    camera.uuid, camera.resolution = RGB_UUID, [48, 64]
    agent = hs.AgentConfiguration(sensor_specifications=[camera])
    sim = hs.Simulator(hs.Configuration(backend, [agent]))
    try:
        with pytest.raises(RuntimeError, match="initialize_agent"):
            sim.step("move_forward")  # habitat-sim would step from a random start
        state = hs.AgentState()
        state.position = np.array(episodes[0].start_position)
        state.rotation = np.array([0.0, 0.0, 0.0, 2.0])
        with pytest.raises(ValueError):
            sim.initialize_agent(0, state)
        state.rotation = np.array([0.0, 0.0, 0.0, 1.0])  # [x, y, z, w], as habitat-sim reads coefficients
        sim.initialize_agent(0, state)
        with pytest.raises(AssertionError):
            sim.step("stop")  # not a habitat-sim control
        observations = sim.step("move_forward")
        assert observations[RGB_UUID].shape == (48, 64, 4) and observations[RGB_UUID].dtype == np.uint8
        assert isinstance(observations["collided"], bool)
        assert sim.get_agent(0).get_state().position.dtype == np.float32
        path = hs.ShortestPath()
        path.requested_start, path.requested_end = episodes[0].start_position, episodes[0].goal_position
        assert sim.pathfinder.find_path(path) and math.isfinite(path.geodesic_distance)
    finally:
        sim.close()


# --- the habitat-lab cross-check, on the habitat-lab stand-in (tests/fakes/habitat) -----------------------


def _lab(scenes: Path, **changes) -> HabitatLabSimulator:
    return HabitatLabSimulator(SPEC, SimConfig(backend="habitat-lab", scenes_dir=str(scenes), **changes))


@pytest.mark.parametrize("depth", [False, True])
def test_the_habitat_lab_cross_check_passes_check_simulator(fake_habitat_sim, episodes, tmp_path, depth):
    write_scenes(tmp_path, [e.scene_id for e in episodes])
    sim = _lab(tmp_path, depth=depth)
    try:
        check_simulator(sim, episodes[0])
        obs = sim.reset(episodes[1])  # another scene: habitat-lab closes and reconfigures its simulator
        assert (obs.depth is not None) == depth
        assert set(sim._env.sim.get_agent(0).scene_node.subtree_sensors) == (
            {RGB_UUID, DEPTH_UUID} if depth else {RGB_UUID}
        )
        assert sim._env.sim.fake_loaded_scenes == [str(tmp_path / episodes[1].scene_id)]
    finally:
        sim.close()


def test_habitat_lab_scores_the_episode_plugnav_runs(fake_habitat_sim, episodes, tmp_path):
    write_scenes(tmp_path, [e.scene_id for e in episodes])
    sim, house = _lab(tmp_path), HouseSimulator(SPEC, render=False)
    try:
        for episode in episodes:
            sim.reset(episode)
            house.reset(episode)
            for action in ACTIONS:
                ours, theirs = sim.step(action), house.step(action)
                assert np.allclose(ours.position, theirs.position, atol=POSITION_TOL_M)
                assert ours.collided == theirs.collided
            scores = sim.backend_metrics(stopped=True)
            distance = house.geodesic_distance(theirs.position, episode.goal_position)
            assert scores["distance_to_goal"] == pytest.approx(distance, abs=1e-3)
            assert scores["success"] == float(distance < episode.success_distance)  # 3 m, not habitat-lab's 0.2
            assert sim.backend_metrics(stopped=True) == scores  # read once, then kept
    finally:
        sim.close()


def test_habitat_lab_gets_the_scene_dataset_config(fake_habitat_sim, episodes, tmp_path):
    write_scenes(tmp_path, [episodes[0].scene_id])
    dataset = tmp_path / "mp3d.scene_dataset_config.json"
    dataset.write_text("{}")
    sim = _lab(tmp_path, scene_dataset=str(dataset))
    try:
        sim.reset(episodes[0])
        assert sim._env.sim.config.sim_cfg.scene_dataset_config_file == str(dataset)
    finally:
        sim.close()


def test_the_habitat_lab_stand_in_refuses_what_hydra_refuses(fake_habitat_sim):
    from habitat.config.default import ConfigCompositionException, get_config

    base = "benchmark/nav/vln_r2r.yaml"
    assert get_config(base, ["habitat.simulator.turn_angle=30"]).habitat.simulator.turn_angle == 30
    for bad in (
        "habitat.simulator.turn_angel=30",  # misspelt
        "habitat.simulator.turn_angle=15.5",  # an int in habitat-lab's structured config
        "~habitat.simulator.agents.main_agent.sim_sensors.semantic_sensor",  # nothing to delete
        "+habitat.simulator.habitat_sim_v0.load_semantic_mesh=False",  # habitat-lab 0.3.3 has no such key
    ):
        with pytest.raises(ConfigCompositionException):
            get_config(base, [bad])
