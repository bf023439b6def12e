"""The Habitat backends: the only module that imports ``habitat_sim`` and ``habitat`` (habitat-lab).

Both are imported lazily, when a simulator is constructed, so ``import plugnav`` works without them;
a missing install raises :class:`~plugnav.errors.MissingDependency` with the conda command. Every value
given to Habitat comes from :mod:`plugnav.sim.habitat_config` (pure and unit-tested); this module only
turns those values into Habitat objects and Habitat's answers into plugnav's types.

* :class:`HabitatSimulator` — R2R VLN-CE directly on habitat-sim (no Hydra configs): one
  ``habitat_sim.Simulator`` per process, closed (``destroy=False``, as habitat-lab does) and
  ``reconfigure``-d only when the episode's scene changes.

One simulator per process: habitat-sim gives a second ``Simulator`` in a process the first one's GL
context, and closing the first destroys it (habitat-sim issues #1292, #1784, #1741). A lockstep batch
of K Habitat simulators therefore runs in K worker processes (``plugnav.sim.process.worker_count``).
* :class:`HabitatLabSimulator` — the cross-check: the same episodes through habitat-lab's
  ``habitat.Env`` and its R2R VLN task, with habitat-lab's own ``distance_to_goal``, ``success`` and
  ``spl`` available from :meth:`HabitatLabSimulator.backend_metrics`.

Headless GPU rendering: habitat-sim's ``headless`` build renders through EGL on the CUDA device
``sim.gpu_device_id`` (an index as CUDA counts devices, so after ``CUDA_VISIBLE_DEVICES=3`` the only
visible GPU is device 0). On multi-GPU machines habitat-sim can fail with "unable to find CUDA device 0
among N EGL devices" when libglvnd does not find NVIDIA's EGL vendor file; pointing to it fixes that::

    export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/share/glvnd/egl_vendor.d/10_nvidia.json

(the file ships with the NVIDIA driver; containers sometimes lack it and need ``libEGL_nvidia.so``).
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from plugnav._optional import require
from plugnav.config import SimConfig
from plugnav.core import Action, AgentSpec, Episode, Observation, Point
from plugnav.errors import ConfigError, PlugnavError
from plugnav.geometry import quaternion_to_yaw
from plugnav.sim.habitat_config import (
    DEPTH_UUID,
    HFOV_TOLERANCE_DEG,
    RGB_UUID,
    HabitatSettings,
    action_key,
    geodesic_from,
    habitat_lab_overrides,
    habitat_settings,
    lab_episode_fields,
    navmesh_path,
    panorama_from,
    path_from,
    resolve_scene,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)
from plugnav.sim.off_map import off_map_line, report_off_map

HABITAT_SIM_HINT = (
    "conda install habitat-sim headless -c conda-forge -c aihabitat  (habitat-sim 0.3.x; the stable aihabitat "
    "builds are for Python 3.9 only, so for plugnav's Python >= 3.10 use -c aihabitat-nightly or build "
    "habitat-sim from source; see the README's Habitat section)"
)
HABITAT_LAB_HINT = "pip install habitat-lab==0.3.3  (after habitat-sim 0.3.x; see the README)"
LAB_METRICS = ("distance_to_goal", "success", "spl")  # habitat-lab's R2R VLN measures, recorded by the runner

# The plugnav simulators of this process that hold a live habitat-sim Simulator (at most one may).
_HOLDERS: weakref.WeakSet[Any] = weakref.WeakSet()


def _claim_process(holder: Any) -> None:
    """Refuse a second live habitat-sim simulator in this process, which habitat-sim would corrupt silently.

    habitat-sim gives a second ``Simulator`` the first one's GL context, and closing the first destroys it.
    """
    others = [h for h in _HOLDERS if h is not holder]
    if others:
        raise PlugnavError(
            f"{type(holder).__name__}: this process already holds a habitat-sim simulator "
            f"({type(others[0]).__name__}); habitat-sim allows one per process. Close it first, or run each in "
            "its own process (a lockstep batch does: one worker process per Habitat simulator)"
        )
    _HOLDERS.add(holder)


class HabitatSimulator:
    """R2R VLN-CE on habitat-sim, behind :class:`plugnav.core.Simulator`.

    Args:
        spec: the embodiment; forward step, turn angle, agent size, camera height, resolution and HFOV.
        sim_cfg: ``scenes_dir`` (where ``scene_id`` paths start), ``depth``, ``gpu_device_id``, ``scene_dataset``.

    Raises:
        MissingDependency: habitat-sim is not installed (the message gives the conda command).
        ConfigError: (at :meth:`reset`) the scene loaded without its navigation mesh.
    """

    provides = frozenset({"rgb", "depth", "panorama"})

    @classmethod
    def from_config(cls, sim_cfg: SimConfig, spec: AgentSpec) -> HabitatSimulator:
        return cls(spec, sim_cfg)

    def __init__(self, spec: AgentSpec, sim_cfg: SimConfig) -> None:
        self.spec = spec
        self._cfg = sim_cfg
        self._hs = require("habitat_sim", feature="--sim habitat (the habitat-sim backend)", hint=HABITAT_SIM_HINT)
        self._qt = require("quaternion", feature="--sim habitat (numpy-quaternion, a habitat-sim dependency)")
        self._sim: Any = None
        self._scene: str | None = None

    def reset(self, episode: Episode) -> Observation:
        scene = str(resolve_scene(episode.scene_id, self._cfg.scenes_dir))
        if scene != self._scene:
            self._scene = None  # until the new scene has loaded
            self._load(habitat_settings(self.spec, self._cfg, scene))
            self._scene = scene
        state = self._hs.AgentState()
        state.position = np.asarray(episode.start_position, dtype=np.float32)
        state.rotation = self._qt.quaternion(*xyzw_to_wxyz(episode.start_rotation))
        self._sim.initialize_agent(0, state)
        return self._observation(self._sim.get_sensor_observations(), collided=False)

    def step(self, action: Action) -> Observation:
        if self._sim is None:
            raise PlugnavError("HabitatSimulator: call reset(episode) before step()")
        observations = self._sim.step(action_key(action))
        return self._observation(observations, collided=bool(observations.get("collided", False)))

    def geodesic_distance(self, a: Point, b: Point) -> float:
        found, path = self._find_path(a, b)
        return geodesic_from(found, path.geodesic_distance)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        found, path = self._find_path(a, b)
        return path_from(found, path.geodesic_distance, path.points)

    def close(self) -> None:
        if self._sim is not None:
            self._sim.close()
        self._sim = None
        self._scene = None
        _HOLDERS.discard(self)

    # --- habitat-sim ------------------------------------------------------------------------------

    def _load(self, settings: HabitatSettings) -> None:
        configuration = _configuration(self._hs, settings)
        if self._sim is None:
            _claim_process(self)
            try:
                self._sim = self._hs.Simulator(configuration)
            except BaseException:
                _HOLDERS.discard(self)  # nothing was built: the process is free again
                raise
        else:
            # As habitat-lab does on a new scene: free the old scene's assets before loading the next one.
            self._sim.close(destroy=False)
            self._sim.reconfigure(configuration)
        _check_navmesh(self._sim, settings.backend.scene_id)
        _check_camera(self._sim, self.spec)

    def _find_path(self, a: Point, b: Point) -> tuple[bool, Any]:
        if self._sim is None or self._scene is None:
            raise PlugnavError("HabitatSimulator: call reset(episode) before asking for distances or paths")
        return _find_path(self._hs, self._sim.pathfinder, a, b)

    def _observation(self, observations: Mapping[str, Any], *, collided: bool) -> Observation:
        state = self._sim.get_agent(0).get_state()
        rotation = wxyz_to_xyzw(self._qt.as_float_array(state.rotation))
        return _make_observation(
            observations,
            state.position,
            rotation,
            collided=collided,
            depth=self._cfg.depth,
            panorama_views=self.spec.panorama_views,
        )


def _configuration(hs: Any, settings: HabitatSettings) -> Any:
    """``habitat_sim.Configuration`` from plain settings, field for field."""
    backend = hs.SimulatorConfiguration()
    backend.scene_id = settings.backend.scene_id
    backend.scene_dataset_config_file = settings.backend.scene_dataset_config_file
    backend.gpu_device_id = settings.backend.gpu_device_id
    backend.allow_sliding = settings.backend.allow_sliding
    backend.enable_physics = settings.backend.enable_physics
    backend.load_semantic_mesh = settings.backend.load_semantic_mesh
    sensors = []
    for sensor in settings.agent.sensors:
        camera = hs.CameraSensorSpec()
        camera.uuid = sensor.uuid
        camera.sensor_type = getattr(hs.SensorType, sensor.sensor_type)
        camera.resolution = list(sensor.resolution)
        camera.position = list(sensor.position)
        camera.hfov = sensor.hfov_deg
        camera.orientation = list(sensor.orientation)
        sensors.append(camera)
    agent = hs.AgentConfiguration()
    agent.height = settings.agent.height
    agent.radius = settings.agent.radius
    agent.sensor_specifications = sensors
    agent.action_space = {
        a.name: hs.ActionSpec(a.name, hs.ActuationSpec(amount=a.amount)) for a in settings.agent.actions
    }
    return hs.Configuration(backend, [agent])


def check_habitat_episodes(
    episodes: Sequence[Episode], scenes_dir: str, *, backend: str = "habitat", allow_off_map: bool = False
) -> list[str]:
    """Starts and goals on their scene's navmesh (``PathFinder.is_navigable``), read without building a simulator.

    habitat-sim places an agent off the navmesh without complaint, and its geodesics then start from the
    nearest navigable point, so such an episode is scored against a path it did not start on. Run after
    :func:`~plugnav.sim.habitat_config.check_scenes` (every navmesh file exists). The habitat-lab backend
    keeps the scene's own navmesh too (``default_agent_navmesh=False``), so the same file decides for both.

    Returns:
        warnings for starts or goals off the navmesh when ``allow_off_map``.

    Raises:
        ConfigError: a navmesh habitat-sim cannot load, or (without ``allow_off_map``) starts or goals off it.
    """
    hs = require("habitat_sim", feature=f"--sim {backend} (the habitat-sim backend)", hint=HABITAT_SIM_HINT)
    by_scene: dict[str, list[Episode]] = {}
    for episode in episodes:
        by_scene.setdefault(episode.scene_id, []).append(episode)
    off: list[str] = []
    for scene_id, scene_episodes in by_scene.items():  # one PathFinder at a time
        navmesh = navmesh_path(resolve_scene(scene_id, scenes_dir))
        finder = hs.PathFinder()
        if not finder.load_nav_mesh(str(navmesh)):
            raise ConfigError(f"{navmesh}: habitat-sim cannot load this navmesh (PathFinder.load_nav_mesh)")
        for episode in scene_episodes:
            for name, point in (("start", episode.start_position), ("goal", episode.goal_position)):
                if not finder.is_navigable(np.asarray(point, dtype=np.float32)):
                    off.append(off_map_line(episode.episode_id, name, point, f"the navmesh of {scene_id}"))
    rule = (
        "Starts and goals must be navigable on their scene's navmesh (PathFinder.is_navigable: on the mesh, "
        "within 0.5 m of it in height)"
    )
    return report_off_map(off, rule, allow_off_map=allow_off_map)


def _find_path(hs: Any, pathfinder: Any, a: Point, b: Point) -> tuple[bool, Any]:
    """``pathfinder.find_path`` from ``a`` to ``b``: whether a path was found, and the filled ``ShortestPath``."""
    path = hs.ShortestPath()
    path.requested_start = np.asarray(a, dtype=np.float32)
    path.requested_end = np.asarray(b, dtype=np.float32)
    return bool(pathfinder.find_path(path)), path


def _check_navmesh(sim: Any, scene: str) -> None:
    """Raise unless the scene came with its navigation mesh; habitat-sim only logs its absence.

    Without one there is no collision checking (the agent walks through walls) and no path, so every
    geodesic would be wrong. The preflight (``check_scenes``) looks for the file; this catches a file
    that is there but did not load.
    """
    if not sim.pathfinder.is_loaded:
        raise ConfigError(
            f"habitat-sim loaded the scene {scene} without a navigation mesh: expected {navmesh_path(scene)} "
            "(habitat-sim only logs 'Navmesh not loaded or computed' and then lets the agent walk through walls)"
        )


def _check_camera(sim: Any, spec: AgentSpec) -> None:
    """Raise unless the rendering camera really has the spec's HFOV and resolution (an old habitat-lab ignored HFOV)."""
    camera = sim.get_agent(0).scene_node.subtree_sensors[RGB_UUID]
    hfov = float(camera.hfov)
    if abs(hfov - spec.hfov_deg) > HFOV_TOLERANCE_DEG:
        raise PlugnavError(
            f"habitat-sim renders the RGB camera with HFOV {hfov:g} deg, but spec.hfov_deg is {spec.hfov_deg:g}"
        )
    size = tuple(int(v) for v in camera.framebuffer_size)  # magnum Vector2i: (width, height)
    if size != (spec.width, spec.height):
        raise PlugnavError(
            f"habitat-sim renders {size[0]}x{size[1]} pixels, but the spec asks for {spec.width}x{spec.height}"
        )


def _make_observation(
    observations: Mapping[str, Any],
    position: Any,
    rotation_xyzw: Any,
    *,
    collided: bool,
    depth: bool,
    panorama_views: int = 0,
) -> Observation:
    rgb = np.ascontiguousarray(np.asarray(observations[RGB_UUID])[..., :3], dtype=np.uint8)  # drop alpha
    depth_m = None
    if depth:
        depth_m = np.asarray(observations[DEPTH_UUID], dtype=np.float32)
        depth_m = np.ascontiguousarray(depth_m.reshape(depth_m.shape[0], depth_m.shape[1]))  # (H, W[, 1]) -> (H, W)
    return Observation(
        rgb=rgb,
        position=(float(position[0]), float(position[1]), float(position[2])),
        heading_rad=quaternion_to_yaw(rotation_xyzw),
        depth=depth_m,
        collided=collided,
        panorama=panorama_from(observations, panorama_views, depth=depth),
    )


class HabitatLabSimulator:
    """The habitat-lab cross-check: the same episodes through ``habitat.Env`` and its R2R VLN task.

    habitat-lab's config is ``sim_cfg.habitat_lab_config`` with :func:`habitat_lab_overrides` (the
    embodiment of ``spec``, shuffle off, success distance ``sim_cfg.habitat_lab_success_distance``).
    Episodes are handed to habitat-lab as its own ``VLNEpisode`` objects, so it scores exactly the
    episode plugnav runs. The Env is built at the first :meth:`reset` (habitat-lab needs an episode to start).

    Args:
        spec: the embodiment, as for :class:`HabitatSimulator`.
        sim_cfg: as for :class:`HabitatSimulator`, plus ``habitat_lab_config`` and ``habitat_lab_success_distance``.

    Raises:
        MissingDependency: habitat-sim or habitat-lab is not installed.
        ConfigError: the spec cannot be expressed in habitat-lab's config (fractional degrees).
    """

    provides = frozenset({"rgb", "depth"})

    @classmethod
    def from_config(cls, sim_cfg: SimConfig, spec: AgentSpec) -> HabitatLabSimulator:
        return cls(spec, sim_cfg)

    def __init__(self, spec: AgentSpec, sim_cfg: SimConfig) -> None:
        self.spec = spec
        self._cfg = sim_cfg
        feature = "--sim habitat-lab (the habitat-lab cross-check)"
        self._hs = require("habitat_sim", feature=feature, hint=HABITAT_SIM_HINT)
        self._qt = require("quaternion", feature=feature)
        self._lab = require("habitat", feature=feature, hint=HABITAT_LAB_HINT)
        self._lab_config = require("habitat.config.default", feature=feature, hint=HABITAT_LAB_HINT)
        self._lab_vln = require("habitat.tasks.vln.vln", feature=feature, hint=HABITAT_LAB_HINT)
        self._lab_nav = require("habitat.tasks.nav.nav", feature=feature, hint=HABITAT_LAB_HINT)
        self._lab_r2r = require("habitat.datasets.vln.r2r_vln_dataset", feature=feature, hint=HABITAT_LAB_HINT)
        self._overrides = habitat_lab_overrides(spec, sim_cfg)
        self._env: Any = None
        self._dataset: Any = None
        self._episodes: dict[str, Any] = {}  # plugnav episode_id -> habitat-lab VLNEpisode
        self._final: dict[str, float] | None = None  # this episode's measures once read

    def reset(self, episode: Episode) -> Observation:
        lab_episode = self._lab_episode(episode)
        if self._env is None:
            config = self._lab_config.get_config(self._cfg.habitat_lab_config, overrides=self._overrides)
            _claim_process(self)
            try:
                self._env = self._lab.Env(config=config, dataset=self._dataset)
            except BaseException:
                _HOLDERS.discard(self)  # nothing was built: the process is free again
                raise
        self._env.current_episode = lab_episode
        observations = self._env.reset()
        _check_navmesh(self._env.sim, lab_episode.scene_id)
        _check_camera(self._env.sim, self.spec)
        self._final = None
        return self._observation(observations, collided=False)

    def step(self, action: Action) -> Observation:
        if self._env is None:
            raise PlugnavError("HabitatLabSimulator: call reset(episode) before step()")
        observations = self._env.step(action_key(action))
        return self._observation(observations, collided=bool(self._env.sim.previous_step_collided))

    def backend_metrics(self, *, stopped: bool) -> dict[str, float]:
        """habitat-lab's own ``distance_to_goal``, ``success`` and ``spl`` for the episode just run.

        Call once the runner has ended the episode. ``stopped``: the agent called stop; habitat-lab
        counts success only after its STOP action, so it is taken here (plugnav never steps with STOP).
        Later calls return the same numbers.

        Raises:
            PlugnavError: no episode was run, or habitat-lab's measures lack one of ``LAB_METRICS``.
        """
        if self._final is not None:
            return dict(self._final)
        env = self._require_env("backend_metrics")
        if stopped and not env.episode_over:
            env.step(Action.STOP.value)  # habitat-lab's task action, not a habitat-sim control
        metrics = env.get_metrics()
        absent = [name for name in LAB_METRICS if name not in metrics]
        if absent:
            raise PlugnavError(
                f"habitat-lab's task config {self._cfg.habitat_lab_config} does not measure {', '.join(absent)}"
            )
        self._final = {name: float(metrics[name]) for name in LAB_METRICS}
        return dict(self._final)

    def geodesic_distance(self, a: Point, b: Point) -> float:
        found, path = _find_path(self._hs, self._require_env("geodesic_distance").sim.pathfinder, a, b)
        return geodesic_from(found, path.geodesic_distance)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        found, path = _find_path(self._hs, self._require_env("shortest_path").sim.pathfinder, a, b)
        return path_from(found, path.geodesic_distance, path.points)

    def _require_env(self, method: str) -> Any:
        if self._env is None:
            raise PlugnavError(f"HabitatLabSimulator: call reset(episode) before {method}()")
        return self._env

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
        self._env = None
        _HOLDERS.discard(self)

    def _lab_episode(self, episode: Episode) -> Any:
        key = str(episode.episode_id)
        if key not in self._episodes:
            scene = resolve_scene(episode.scene_id, self._cfg.scenes_dir)
            fields = lab_episode_fields(episode, scene, self._cfg.scene_dataset)
            lab_episode = self._lab_vln.VLNEpisode(
                **{k: v for k, v in fields.items() if k not in ("goals", "instruction")},
                goals=[self._lab_nav.NavigationGoal(**goal) for goal in fields["goals"]],
                instruction=self._lab_vln.InstructionData(**fields["instruction"]),
            )
            if self._dataset is None:
                self._dataset = self._lab_r2r.VLNDatasetV1()
            self._dataset.episodes.append(lab_episode)
            self._episodes[key] = lab_episode
        return self._episodes[key]

    def _observation(self, observations: Mapping[str, Any], *, collided: bool) -> Observation:
        state = self._env.sim.get_agent_state()
        rotation = wxyz_to_xyzw(self._qt.as_float_array(state.rotation))
        return _make_observation(observations, state.position, rotation, collided=collided, depth=self._cfg.depth)
