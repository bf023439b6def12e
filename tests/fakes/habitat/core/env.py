"""``habitat.Env`` with the simulator wrapper (``HabitatSim``), the VLN task and its three measures.

Follows habitat-lab v0.3.3's ``core/env.py``, ``sims/habitat_simulator/habitat_simulator.py`` and
``tasks/nav/nav.py``: the same order of reconfigure, reset, start state, measures and step bookkeeping.
"""

from __future__ import annotations

import math
import time
from typing import Any

import habitat_sim
import numpy as np

ACTIONS = ("stop", "move_forward", "turn_left", "turn_right")  # HabitatSimActions ids 0..3
SENSOR_UUIDS = {"HabitatSimRGBSensor": "rgb", "HabitatSimDepthSensor": "depth"}
SENSOR_TYPES = {
    "HabitatSimRGBSensor": habitat_sim.SensorType.COLOR,
    "HabitatSimDepthSensor": habitat_sim.SensorType.DEPTH,
}
SENSOR_IGNORED_KEYS = {"height", "type", "width", "max_depth", "min_depth", "normalize_depth", "noise_model_kwargs"}


def overwrite_config(config_from: Any, config_to: Any, ignore_keys: set[str]) -> None:
    """habitat-lab's ``overwrite_config``: copy every key to the habitat-sim object, failing on an unknown one."""
    for key, value in config_from.items():
        name = key.lower()
        if name in ignore_keys:
            continue
        if not hasattr(config_to, name):
            raise NameError(f"{name} is not found on habitat_sim but is found on habitat_lab config.")
        setattr(config_to, name, value)


class HabitatSim(habitat_sim.Simulator):
    """``habitat.sims.habitat_simulator.habitat_simulator.HabitatSim`` (``Sim-v0``)."""

    def __init__(self, config: Any) -> None:
        self.habitat_config = config
        self.sim_config = self.create_sim_config()
        self._current_scene = self.sim_config.sim_cfg.scene_id
        super().__init__(self.sim_config)
        self._prev_sim_obs: dict[str, Any] = {}

    def _agent_config(self) -> Any:
        return self.habitat_config.agents[self.habitat_config.agents_order[0]]

    def create_sim_config(self) -> Any:
        sim_config = habitat_sim.SimulatorConfiguration()
        overwrite_config(self.habitat_config.habitat_sim_v0, sim_config, ignore_keys={"gpu_gpu"})
        sim_config.scene_dataset_config_file = self.habitat_config.scene_dataset
        sim_config.scene_id = self.habitat_config.scene
        lab_agent = self._agent_config()
        agent_config = habitat_sim.AgentConfiguration()
        overwrite_config(
            lab_agent,
            agent_config,
            ignore_keys={
                "is_set_start_state",
                "sim_sensors",
                "start_position",
                "start_rotation",
                "max_climb",
                "max_slope",
            },
        )
        if self.habitat_config.default_agent_navmesh:
            raise NotImplementedError("habitat-lab stand-in: navmesh recomputation (default_agent_navmesh) is not here")
        specs = []
        for sensor in lab_agent.sim_sensors.values():
            spec = habitat_sim.CameraSensorSpec()
            overwrite_config(sensor, spec, ignore_keys=SENSOR_IGNORED_KEYS)
            spec.uuid = SENSOR_UUIDS[sensor.type]
            spec.sensor_type = SENSOR_TYPES[sensor.type]
            spec.resolution = [sensor.height, sensor.width]
            specs.append(spec)
        agent_config.sensor_specifications = specs
        agent_config.action_space = {
            0: habitat_sim.ActionSpec("stop"),
            1: habitat_sim.ActionSpec(
                "move_forward", habitat_sim.ActuationSpec(amount=self.habitat_config.forward_step_size)
            ),
            2: habitat_sim.ActionSpec("turn_left", habitat_sim.ActuationSpec(amount=self.habitat_config.turn_angle)),
            3: habitat_sim.ActionSpec("turn_right", habitat_sim.ActuationSpec(amount=self.habitat_config.turn_angle)),
        }
        return habitat_sim.Configuration(sim_config, [agent_config])

    def reconfigure(self, habitat_config: Any, ep_info: Any = None, should_close_on_new_scene: bool = True) -> None:
        is_same_scene = habitat_config.scene == self._current_scene
        self.habitat_config = habitat_config
        self.sim_config = self.create_sim_config()
        if not is_same_scene:
            self._current_scene = habitat_config.scene
            if should_close_on_new_scene:
                self.close(destroy=False)
            super().reconfigure(self.sim_config)
        self._update_agents_state()

    def _update_agents_state(self) -> bool:
        agent = self._agent_config()
        if agent.is_set_start_state:
            self.set_agent_state([float(k) for k in agent.start_position], [float(k) for k in agent.start_rotation])
            return True
        return False

    def set_agent_state(self, position: list[float], rotation: list[float], agent_id: int = 0) -> bool:
        state = self.get_agent(agent_id).get_state()
        state.position = np.asarray(position)
        state.rotation = rotation  # [x, y, z, w] coefficients
        state.sensor_states = {}
        self.get_agent(agent_id).set_state(state, True)
        return True

    def reset(self) -> dict[str, Any]:  # type: ignore[override]
        sim_obs = super().reset()
        if self._update_agents_state():
            sim_obs = self.get_sensor_observations()
        self._prev_sim_obs = sim_obs
        return self._sensor_observations(sim_obs)

    def step(self, action: Any) -> dict[str, Any]:  # type: ignore[override]
        sim_obs = super().step(action)
        self._prev_sim_obs = sim_obs
        return self._sensor_observations(sim_obs)

    def _sensor_observations(self, sim_obs: dict[str, Any]) -> dict[str, Any]:
        out = {}
        for sensor in self._agent_config().sim_sensors.values():
            uuid = SENSOR_UUIDS[sensor.type]
            obs = sim_obs[uuid]
            if sensor.type == "HabitatSimRGBSensor":
                out[uuid] = obs[:, :, :3]
            else:
                obs = np.expand_dims(np.clip(obs, sensor.min_depth, sensor.max_depth), axis=2)
                if sensor.normalize_depth:
                    obs = (obs - sensor.min_depth) / (sensor.max_depth - sensor.min_depth)
                out[uuid] = obs
        return out

    @property
    def previous_step_collided(self) -> bool:
        return bool(self._prev_sim_obs.get("collided", False))

    def get_agent_state(self, agent_id: int = 0) -> Any:
        return self.get_agent(agent_id).get_state()

    def geodesic_distance(self, position_a: Any, position_b: Any, episode: Any = None) -> float:
        path = habitat_sim.MultiGoalShortestPath()
        if isinstance(position_b[0], list | tuple | np.ndarray):
            path.requested_ends = np.array(position_b, dtype=np.float32)
        else:
            path.requested_ends = np.array([np.array(position_b, dtype=np.float32)])
        path.requested_start = np.array(position_a, dtype=np.float32)
        self.pathfinder.find_path(path)
        return path.geodesic_distance


class VLNTask:
    """``VLN-v0``: task actions by name or id, and the ``distance_to_goal``, ``success`` and ``spl`` measures."""

    def __init__(self, config: Any, sim: HabitatSim) -> None:
        self._config = config
        self._sim = sim
        self.is_stop_called = False
        self._is_episode_active = False
        self.metrics: dict[str, float] = {}

    @property
    def is_episode_active(self) -> bool:
        return self._is_episode_active

    def overwrite_sim_config(self, config: Any, episode: Any) -> Any:
        config.simulator.scene = episode.scene_id
        agent = config.simulator.agents[config.simulator.agents_order[0]]
        agent.start_position = episode.start_position
        agent.start_rotation = [float(k) for k in episode.start_rotation]
        agent.is_set_start_state = True
        return config

    def reset(self, episode: Any) -> dict[str, Any]:
        observations = self._sim.reset()
        observations["instruction"] = {
            "text": episode.instruction.instruction_text,
            "tokens": episode.instruction.instruction_tokens,
            "trajectory_id": episode.trajectory_id,
        }
        self.is_stop_called = False
        self._is_episode_active = True
        return observations

    def step(self, action: dict[str, Any], episode: Any) -> dict[str, Any]:
        name = action["action"]
        if isinstance(name, int | np.integer):
            name = ACTIONS[int(name)]
        if name not in self._config.actions:
            raise KeyError(f"habitat-lab: no task action {name!r}; the task has {', '.join(self._config.actions)}")
        if name == "stop":  # StopAction: no simulator step; get_observations_at() at the current pose
            self.is_stop_called = True
            self._sim._prev_sim_obs = self._sim.get_sensor_observations()
            observations = self._sim._sensor_observations(self._sim._prev_sim_obs)
        else:
            observations = self._sim.step(ACTIONS.index(name))
        self._is_episode_active = not self.is_stop_called
        return observations

    # --- measures (tasks/nav/nav.py: DistanceToGoal, Success, SPL) -------------------------------------

    def _distance_to_goal(self, episode: Any) -> float:
        position = self._sim.get_agent_state().position
        if self._previous_position is None or not np.allclose(self._previous_position, position, atol=1e-4):
            goals = [goal.position for goal in episode.goals]
            self._distance = float(self._sim.geodesic_distance(position, goals, episode))
            self._previous_position = position
        return self._distance

    def reset_measures(self, episode: Any) -> None:
        self._previous_position = None
        self._distance = math.inf
        self._spl_previous = self._sim.get_agent_state().position
        self._walked = 0.0
        self._start_distance = self._distance_to_goal(episode)
        self.update_measures(episode, moved=False)

    def update_measures(self, episode: Any, *, moved: bool = True) -> None:
        distance = self._distance_to_goal(episode)
        radius = self._config.measurements.success.success_distance
        success = 1.0 if self.is_stop_called and distance < radius else 0.0
        position = self._sim.get_agent_state().position
        if moved:
            self._walked += float(np.linalg.norm(np.asarray(position) - np.asarray(self._spl_previous), ord=2))
        self._spl_previous = position
        spl = success * (self._start_distance / max(self._start_distance, self._walked))
        self.metrics = {"distance_to_goal": distance, "success": success, "spl": spl}


class Env:
    """``habitat.Env(config, dataset)``."""

    def __init__(self, config: Any, dataset: Any = None) -> None:
        if "habitat" in config:
            config = config.habitat
        self._config = config
        self._dataset = dataset
        if dataset is None:
            raise NotImplementedError("habitat-lab stand-in: datasets are not read from files; pass dataset=")
        assert len(dataset.episodes) > 0, "dataset should have non-empty episodes list"
        iterator_options = {k.lower(): v for k, v in config.environment.iterator_options.items()}
        self._episode_iterator = dataset.get_episode_iterator(**iterator_options, seed=config.seed)
        self._current_episode = next(self._episode_iterator)
        self._episode_from_iter_on_reset = True
        self._episode_force_changed = False
        self._config.simulator.scene_dataset = self._current_episode.scene_dataset_config
        self._config.simulator.scene = self._current_episode.scene_id
        self._sim = HabitatSim(self._config.simulator)
        self._task = VLNTask(self._config.task, self._sim)
        self._max_episode_steps = config.environment.max_episode_steps
        self._elapsed_steps = 0
        self._episode_start_time: float | None = None
        self._episode_over = False

    @property
    def current_episode(self) -> Any:
        assert self._current_episode is not None
        return self._current_episode

    @current_episode.setter
    def current_episode(self, episode: Any) -> None:
        self._current_episode = episode
        self._episode_from_iter_on_reset = False
        self._episode_force_changed = True

    @property
    def sim(self) -> HabitatSim:
        return self._sim

    @property
    def episode_over(self) -> bool:
        return self._episode_over

    def get_metrics(self) -> dict[str, float]:
        return dict(self._task.metrics)

    def reset(self) -> dict[str, Any]:
        self._episode_start_time = time.time()
        self._elapsed_steps = 0
        self._episode_over = False
        if self._episode_from_iter_on_reset:
            self._current_episode = next(self._episode_iterator)
        self._episode_from_iter_on_reset = True
        self._episode_force_changed = False
        self._config = self._task.overwrite_sim_config(self._config, self.current_episode)
        self._sim.reconfigure(self._config.simulator, self.current_episode)
        observations = self._task.reset(self.current_episode)
        self._task.reset_measures(self.current_episode)
        return observations

    def step(self, action: Any) -> dict[str, Any]:
        assert self._episode_start_time is not None, "Cannot call step before calling reset"
        assert self._episode_over is False, "Episode over, call reset before calling step"
        assert not self._episode_force_changed, "Episode was changed ... Call reset before stepping the environment"
        if isinstance(action, str | int | np.integer):
            action = {"action": action}
        observations = self._task.step(action, self.current_episode)
        self._task.update_measures(self.current_episode)
        self._elapsed_steps += 1
        self._episode_over = not self._task.is_episode_active
        if self._max_episode_steps != 0 and self._max_episode_steps <= self._elapsed_steps:
            self._episode_over = True
        return observations

    def close(self) -> None:
        self._sim.close()
