"""Everything the Habitat backends decide, as plain data: no habitat import here.

``sim/habitat.py`` turns these values into habitat-sim / habitat-lab objects one to one, so a test can
check every number the simulator will be given without habitat-sim installed:

* :func:`habitat_settings` — the ``habitat_sim.SimulatorConfiguration`` / ``AgentConfiguration`` /
  ``CameraSensorSpec`` values from an :class:`~plugnav.core.AgentSpec` and a :class:`~plugnav.config.SimConfig`;
* :func:`action_key` / :func:`action_from_habitat` — plugnav actions and Habitat's names and ids;
* :func:`xyzw_to_wxyz` / :func:`wxyz_to_xyzw` — episode files (and ``core``) store quaternions as
  ``[x, y, z, w]``; numpy-quaternion, which habitat-sim's ``AgentState`` uses, takes ``(w, x, y, z)``;
* :func:`scene_path` / :func:`resolve_scene` / :func:`navmesh_path` / :func:`check_scenes` — where an episode's
  scene file and its ``.navmesh`` are, and one error listing every missing file before any episode runs;
* :func:`habitat_lab_overrides` / :func:`lab_episode_fields` — the habitat-lab cross-check's config
  overrides and episode fields.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import numpy as np

from plugnav.config import SimConfig
from plugnav.core import (
    MOVING_ACTIONS,
    Action,
    AgentSpec,
    Episode,
    PanoramaView,
    Point,
    Quaternion,
    panorama_yaw_offsets,
)
from plugnav.errors import ConfigError

RGB_UUID = "rgb"  # habitat-sim sensor uuid of the colour camera (habitat-lab uses the same name)
DEPTH_UUID = "depth"  # habitat-sim sensor uuid of the depth camera
HABITAT_DATA_PREFIX = "data/scene_datasets/"  # habitat-lab strips this from scene_ids before joining scenes_dir
MP3D_LAYOUT = "mp3d/<scan>/<scan>.glb"  # VLN-CE's scene_id layout under scenes_dir
EMBEDDED_SCENE_PREFIX = "house/"  # scene_ids of the embedded simulator's houses (see sim/house)
HFOV_TOLERANCE_DEG = 1e-3  # the rendered camera's HFOV must equal the spec's within this
QUATERNION_NORM_TOLERANCE = 1e-3  # |‖q‖ - 1| accepted from episode files (float32-rounded values)
MISSING_SCENES_LISTED = 50  # check_scenes names at most this many missing files, then counts the rest
# habitat-lab Env step limit. 0 turns it off: plugnav's runner alone decides when an episode ends, so
# habitat-lab never ends one early (its default 500 would clash with longer runs).
LAB_MAX_EPISODE_STEPS = 0


# --- habitat-sim configuration as data ------------------------------------------------------------


@dataclass(frozen=True)
class SensorSettings:
    """One ``habitat_sim.CameraSensorSpec``."""

    uuid: str
    sensor_type: Literal["COLOR", "DEPTH"]  # name of the habitat_sim.SensorType member
    resolution: tuple[int, int]  # (height, width) pixels, habitat-sim's order
    position: Point  # metres from the agent's base: (0, camera height, 0)
    hfov_deg: float  # horizontal field of view, degrees
    orientation: Point = (0.0, 0.0, 0.0)  # radians about x, y, z from the agent's heading (a panorama view's yaw)


@dataclass(frozen=True)
class ActionSettings:
    """One entry of ``AgentConfiguration.action_space``: ``ActionSpec(name, ActuationSpec(amount))``."""

    name: str  # habitat-sim control name, also the key sim.step() is called with
    amount: float  # metres for move_forward, degrees for turn_left / turn_right


@dataclass(frozen=True)
class AgentSettings:
    """``habitat_sim.agent.AgentConfiguration``."""

    height: float  # metres, the agent cylinder
    radius: float  # metres, the agent cylinder (the scene's navmesh decides collisions)
    sensors: tuple[SensorSettings, ...]
    actions: tuple[ActionSettings, ...]


@dataclass(frozen=True)
class BackendSettings:
    """``habitat_sim.SimulatorConfiguration``."""

    scene_id: str  # path of the scene file
    scene_dataset_config_file: str  # "default" for plain .glb scenes
    gpu_device_id: int  # CUDA device index the EGL context is created on
    allow_sliding: bool  # VLN-CE: a blocked step slides along the wall
    enable_physics: bool  # VLN-CE needs no physics (no "withbullet" build)
    # habitat-sim loads <scene>_semantic.ply when it finds one (MP3D ships them) unless this is off: GPU memory
    # for a mesh no RGB/depth agent reads.
    load_semantic_mesh: bool


@dataclass(frozen=True)
class HabitatSettings:
    """What ``habitat_sim.Configuration(sim_cfg, [agent_cfg])`` is built from."""

    backend: BackendSettings
    agent: AgentSettings


def habitat_settings(spec: AgentSpec, sim_cfg: SimConfig, scene: str | Path) -> HabitatSettings:
    """The habitat-sim configuration that enforces ``spec`` in ``scene`` (VLN-CE's embodiment)."""
    camera_position: Point = (0.0, float(spec.camera_height_m), 0.0)
    resolution = (int(spec.height), int(spec.width))
    sensors = [SensorSettings(RGB_UUID, "COLOR", resolution, camera_position, float(spec.hfov_deg))]
    if sim_cfg.depth:
        sensors.append(SensorSettings(DEPTH_UUID, "DEPTH", resolution, camera_position, float(spec.hfov_deg)))
    for k, yaw in enumerate(panorama_yaw_offsets(spec.panorama_views)):
        turned: Point = (0.0, yaw, 0.0)
        sensors.append(
            SensorSettings(panorama_uuid(RGB_UUID, k), "COLOR", resolution, camera_position, spec.hfov_deg, turned)
        )
        if sim_cfg.depth:
            sensors.append(
                SensorSettings(
                    panorama_uuid(DEPTH_UUID, k), "DEPTH", resolution, camera_position, spec.hfov_deg, turned
                )
            )
    actions = tuple(ActionSettings(action_key(a), _actuation_amount(a, spec)) for a in MOVING_ACTIONS)
    return HabitatSettings(
        backend=BackendSettings(
            scene_id=str(scene),
            scene_dataset_config_file=sim_cfg.scene_dataset,
            gpu_device_id=int(sim_cfg.gpu_device_id),
            allow_sliding=True,
            enable_physics=False,
            load_semantic_mesh=False,
        ),
        agent=AgentSettings(
            height=float(spec.agent_height_m),
            radius=float(spec.radius_m),
            sensors=tuple(sensors),
            actions=actions,
        ),
    )


def panorama_uuid(base: str, index: int) -> str:
    """The sensor uuid of panorama view ``index`` (``rgb_pano_3``, ``depth_pano_3``)."""
    return f"{base}_pano_{index}"


def panorama_from(observations: Mapping[str, Any], views: int, *, depth: bool) -> tuple[PanoramaView, ...]:
    """The panorama views of one ``get_sensor_observations()`` result (RGBA -> RGB, (H, W, 1) depth -> (H, W))."""
    out = []
    for k, yaw in enumerate(panorama_yaw_offsets(views)):
        rgb = np.ascontiguousarray(np.asarray(observations[panorama_uuid(RGB_UUID, k)])[..., :3], dtype=np.uint8)
        depth_m = None
        if depth:
            raw = np.asarray(observations[panorama_uuid(DEPTH_UUID, k)], dtype=np.float32)
            depth_m = np.ascontiguousarray(raw.reshape(raw.shape[0], raw.shape[1]))
        out.append(PanoramaView(yaw, rgb, depth_m))
    return tuple(out)


def _actuation_amount(action: Action, spec: AgentSpec) -> float:
    if action is Action.MOVE_FORWARD:
        return float(spec.forward_step_m)
    return float(spec.turn_deg)


# --- actions --------------------------------------------------------------------------------------


def action_key(action: Action) -> str:
    """The name habitat-sim's ``sim.step()`` takes for a moving action (Habitat's names are plugnav's).

    Raises:
        ValueError: ``action`` is STOP, which habitat-sim has no control for (stopping is the runner's).
    """
    if action is Action.STOP:
        raise ValueError("habitat-sim has no 'stop' control: the runner ends the episode instead of stepping")
    return action.value


def action_from_habitat(key: str | int) -> Action:
    """A plugnav action from a Habitat action name (``"turn_left"``) or id (``2``)."""
    if isinstance(key, bool):
        raise ValueError(f"not a Habitat action: {key!r}")
    if isinstance(key, int):
        return Action.from_habitat_id(key)
    try:
        return Action(key)
    except ValueError:
        names = ", ".join(a.value for a in Action)
        raise ValueError(f"not a Habitat action name: {key!r}; expected one of {names}") from None


# --- quaternions ----------------------------------------------------------------------------------


def xyzw_to_wxyz(q: Sequence[float]) -> tuple[float, float, float, float]:
    """``[x, y, z, w]`` (episode files, ``core``) -> ``(w, x, y, z)`` (``numpy-quaternion``'s constructor)."""
    x, y, z, w = _four(q, "[x, y, z, w]")
    return (w, x, y, z)


def wxyz_to_xyzw(q: Sequence[float]) -> Quaternion:
    """``(w, x, y, z)`` (``quaternion.as_float_array``) -> ``(x, y, z, w)`` (episode files, ``core``)."""
    w, x, y, z = _four(q, "(w, x, y, z)")
    return (x, y, z, w)


def _four(q: Sequence[float], order: str) -> tuple[float, float, float, float]:
    values = tuple(float(v) for v in q)
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"expected a quaternion {order} of 4 finite numbers, got {tuple(q)!r}")
    norm = math.sqrt(sum(v * v for v in values))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(f"expected a unit quaternion {order}, got {values!r} (norm {norm:.6f})")
    return values  # type: ignore[return-value]


# --- scenes ---------------------------------------------------------------------------------------


def scene_path(scene_id: str, scenes_dir: str | Path) -> Path:
    """Where ``scene_id`` lives: ``scenes_dir / scene_id``, as habitat-lab's R2R dataset joins them.

    A leading ``data/scene_datasets/`` is dropped first (habitat-lab does the same), so files written
    with full paths and VLN-CE's ``mp3d/<scan>/<scan>.glb`` both resolve under ``scenes_dir``.
    An absolute ``scene_id`` is used as it is.
    """
    relative = scene_id[len(HABITAT_DATA_PREFIX) :] if scene_id.startswith(HABITAT_DATA_PREFIX) else scene_id
    if PurePosixPath(relative).is_absolute():
        return Path(relative)
    return Path(scenes_dir) / relative


def resolve_scene(scene_id: str, scenes_dir: str | Path) -> Path:
    """The scene file of ``scene_id``; raises ``ConfigError`` naming the file expected when it is missing."""
    path = scene_path(scene_id, scenes_dir)
    if not path.is_file():
        raise ConfigError(
            f"scene '{scene_id}' not found: expected the file {path}. {_scenes_advice(scenes_dir, [scene_id])}"
        )
    return path


def navmesh_path(scene: str | Path) -> Path:
    """Where habitat-sim looks for ``scene``'s navigation mesh: the scene path with its last extension replaced.

    (habitat-sim's ``StageAttributesManager`` for plain ``.glb`` scenes: ``mp3d/X/X.glb`` -> ``mp3d/X/X.navmesh``.)
    """
    return Path(scene).with_suffix(".navmesh")


def check_scenes(episodes: Iterable[Episode], scenes_dir: str | Path) -> list[Path]:
    """Check, before any episode runs, that every episode's scene file and its ``.navmesh`` exist.

    Returns:
        the scene files in first-use order.

    Raises:
        ConfigError: one message listing every missing scene file (or, when all scenes are there, every
            missing ``.navmesh``) with how many episodes need it. Without its navmesh habitat-sim only logs
            a warning and lets the agent walk through walls. This is a setup error (``sim.scenes_dir`` or the
            downloaded scenes), not a malformed episode file, so it is a ``ConfigError``.
    """
    uses = Counter(episode.scene_id for episode in episodes)
    found: list[Path] = []
    missing: list[tuple[str, Path, int]] = []
    for scene_id, count in uses.items():  # Counter keeps first-seen order
        path = scene_path(scene_id, scenes_dir)
        if path.is_file():
            found.append(path)
        else:
            missing.append((scene_id, path, count))
    if missing:
        needed = sum(count for _, _, count in missing)
        raise ConfigError(
            f"{len(missing)} of {len(uses)} scenes needed by the episodes are missing "
            f"({needed} episodes cannot run). Expected these files:\n"
            + _missing_lines(missing)
            + "\n"
            + _scenes_advice(scenes_dir, [sid for sid, _, _ in missing])
        )
    no_navmesh = [
        (sid, navmesh_path(path), count)
        for (sid, count), path in zip(uses.items(), found, strict=True)
        if not navmesh_path(path).is_file()
    ]
    if no_navmesh:
        needed = sum(count for _, _, count in no_navmesh)
        raise ConfigError(
            f"{len(no_navmesh)} of {len(uses)} scenes have no navigation mesh beside them ({needed} episodes "
            "cannot run: habitat-sim would only log 'Navmesh not loaded' and let the agent walk through walls). "
            "Expected these files:\n"
            + _missing_lines(no_navmesh)
            + "\nR2R VLN-CE's Matterport3D download (the habitat task data) has a .navmesh next to each .glb."
        )
    return found


def _missing_lines(missing: list[tuple[str, Path, int]]) -> str:
    lines = [f"  {path}  ({n} episode{'s' if n != 1 else ''}, scene_id '{sid}')" for sid, path, n in missing]
    if len(lines) > MISSING_SCENES_LISTED:
        lines = [*lines[:MISSING_SCENES_LISTED], f"  ... and {len(lines) - MISSING_SCENES_LISTED} more"]
    return "\n".join(lines)


def _scenes_advice(scenes_dir: str | Path, scene_ids: Iterable[str]) -> str:
    advice = (
        f"sim.scenes_dir is '{scenes_dir}'; R2R VLN-CE expects Matterport3D scenes as <scenes_dir>/{MP3D_LAYOUT} "
        "(set it with --set sim.scenes_dir=DIR; see the README's Habitat section for the download)."
    )
    if any(is_embedded_scene(sid) for sid in scene_ids):
        advice += (
            f" Scene ids starting with '{EMBEDDED_SCENE_PREFIX}' are the embedded houses: run them with --sim house."
        )
    return advice


def mp3d_scene_id(scan: str) -> str:
    """VLN-CE's scene_id for a Matterport3D scan: ``mp3d/<scan>/<scan>.glb``."""
    return f"mp3d/{scan}/{scan}.glb"


def is_embedded_scene(scene_id: str) -> bool:
    """Whether ``scene_id`` names one of the embedded simulator's houses (an episode file for ``--sim house``)."""
    return scene_id.startswith(EMBEDDED_SCENE_PREFIX)


# --- pathfinder results ---------------------------------------------------------------------------


def geodesic_from(found: bool, distance: float) -> float:
    """plugnav's geodesic distance from a ``pathfinder.find_path`` result: ``inf`` unless a finite path was found."""
    distance = float(distance)
    return distance if found and math.isfinite(distance) and distance >= 0.0 else math.inf


def path_from(found: bool, distance: float, points: Iterable[Sequence[float]]) -> list[Point]:
    """plugnav's shortest path from a ``find_path`` result: its waypoints, or ``[]`` when there is no path."""
    if not math.isfinite(geodesic_from(found, distance)):
        return []
    out = [(float(p[0]), float(p[1]), float(p[2])) for p in points]
    return out if all(math.isfinite(v) for p in out for v in p) else []


# --- habitat-lab cross-check ----------------------------------------------------------------------


def habitat_lab_overrides(spec: AgentSpec, sim_cfg: SimConfig) -> list[str]:
    """Hydra overrides that make habitat-lab's R2R VLN task (``sim_cfg.habitat_lab_config``) match ``spec``.

    Besides the embodiment they turn episode shuffling off, set the success distance to
    ``sim_cfg.habitat_lab_success_distance`` (habitat-lab's default is 0.2 m), pass the scene dataset
    config (``sim_cfg.scene_dataset``), keep the scene's own navmesh (habitat-lab would otherwise rebuild
    it from the agent size, and the two backends would no longer walk the same mesh), and either give
    depth in metres (``sim_cfg.depth``) or delete the benchmark config's depth sensor, so it is not rendered.

    Raises:
        ConfigError: habitat-lab declares ``turn_angle`` and ``hfov`` as integers; a fractional value
            in ``spec`` cannot be passed on unchanged.
    """
    turn = _whole_degrees(spec.turn_deg, "spec.turn_deg")
    hfov = _whole_degrees(spec.hfov_deg, "spec.hfov_deg")
    sensors = "habitat.simulator.agents.main_agent.sim_sensors"
    position = f"[0.0,{float(spec.camera_height_m)!r},0.0]"
    out = [
        "habitat.environment.iterator_options.shuffle=False",
        f"habitat.environment.max_episode_steps={LAB_MAX_EPISODE_STEPS}",
        f"habitat.task.measurements.success.success_distance={float(sim_cfg.habitat_lab_success_distance)!r}",
        f"habitat.simulator.forward_step_size={float(spec.forward_step_m)!r}",
        f"habitat.simulator.turn_angle={turn}",
        f"habitat.simulator.habitat_sim_v0.gpu_device_id={int(sim_cfg.gpu_device_id)}",
        f"habitat.simulator.scene_dataset={sim_cfg.scene_dataset}",
        "habitat.simulator.habitat_sim_v0.allow_sliding=True",
        "habitat.simulator.habitat_sim_v0.enable_physics=False",
        "habitat.simulator.default_agent_navmesh=False",
        f"habitat.simulator.agents.main_agent.height={float(spec.agent_height_m)!r}",
        f"habitat.simulator.agents.main_agent.radius={float(spec.radius_m)!r}",
    ]
    # The benchmark config (rgbd_agent) has both sensors: depth is set up when asked for, deleted otherwise.
    for sensor in ("rgb_sensor", "depth_sensor") if sim_cfg.depth else ("rgb_sensor",):
        out += [
            f"{sensors}.{sensor}.width={int(spec.width)}",
            f"{sensors}.{sensor}.height={int(spec.height)}",
            f"{sensors}.{sensor}.hfov={hfov}",
            f"{sensors}.{sensor}.position={position}",
        ]
    out.append(f"{sensors}.depth_sensor.normalize_depth=False" if sim_cfg.depth else f"~{sensors}.depth_sensor")
    return out


def _whole_degrees(value: float, key: str) -> int:
    if not float(value).is_integer():
        raise ConfigError(
            f"--sim habitat-lab: '{key}' is {value!r}, but habitat-lab's config takes whole degrees only; "
            "use a whole number or --sim habitat"
        )
    return int(value)


def lab_episode_fields(episode: Episode, scene: str | Path, scene_dataset: str = "default") -> dict[str, Any]:
    """Keyword arguments of habitat-lab's ``VLNEpisode`` for ``episode``, in habitat-lab's own conventions.

    ``goals`` and ``instruction`` are plain dicts here (``NavigationGoal`` and ``InstructionData``
    keyword arguments); the rotation stays ``[x, y, z, w]``, which is what habitat-lab reads from files.
    ``scene_dataset``: the episode's ``scene_dataset_config``; habitat-lab's ``Env`` copies the first
    episode's into ``habitat.simulator.scene_dataset``, over whatever the config says.
    """
    info = {} if episode.geodesic_distance is None else {"geodesic_distance": float(episode.geodesic_distance)}
    return {
        "episode_id": str(episode.episode_id),
        "scene_id": str(scene),
        "scene_dataset_config": str(scene_dataset),
        "start_position": [float(v) for v in episode.start_position],
        "start_rotation": [float(v) for v in episode.start_rotation],
        "goals": [{"position": [float(v) for v in episode.goal_position], "radius": float(episode.success_distance)}],
        "reference_path": [[float(v) for v in p] for p in episode.reference_path],
        "instruction": {
            "instruction_text": episode.instruction_text,
            "instruction_tokens": list(episode.instruction_tokens),
        },
        "trajectory_id": episode.trajectory_id if episode.trajectory_id is not None else 0,
        "info": info,
    }
