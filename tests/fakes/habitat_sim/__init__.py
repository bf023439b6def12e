"""A test-only stand-in for habitat-sim. Never installed: the tests that need it put ``tests/fakes`` on ``sys.path``.

What it is: the part of habitat-sim's Python API that ``plugnav.sim.habitat`` uses, under habitat-sim's own
names, with its signatures, defaults and types as read from habitat-sim v0.3.3 (``src_python/habitat_sim/``
``simulator.py``, ``agent/agent.py``, ``agent/controls/{controls,default_controls,object_controls}.py``,
``utils/validators.py``, ``utils/common.py``; the pybind11 bindings in ``src/esp/bindings/{Sim,Sensor,
ShortestPath,Scene}Bindings.cpp``; ``src/esp/sim/Simulator.cpp`` and ``StageAttributesManager.cpp`` for how
the navmesh and the semantic mesh are found). v0.2.5 has the same names, except that its
``SimulatorConfiguration`` has ``pbr_image_based_lighting`` where v0.3.3 has ``enable_hbao``.

What is behind it: plugnav's embedded houses. A scene file is a small JSON file naming a house
(``{"plugnav_fake_scene": "house/12"}``, written by ``tests/habitat_fake.py``); the ``.navmesh`` beside it
(found as habitat-sim finds one: the scene path with its last extension replaced) names the house and the agent
radius it was baked for. Paths come from the house's ``NavGrid``, sliding from its motion model, frames from the
MiniWorld renderer; so through this stand-in ``--sim habitat`` walks the same free space as ``--sim house``.

As in habitat-sim: pybind11 objects refuse unknown attributes and wrong types (``TypeError``), attrs classes
with slots refuse unknown attributes; a missing navmesh is only logged and the agent then walks through walls;
``reconfigure`` re-creates the agent at a random navigable point; ``close`` drops the scene's assets;
observations are RGBA ``(H, W, 4)`` uint8 and depth ``(H, W)`` float32 metres, flipped views as habitat-sim
returns them; positions are float32.

Stricter than habitat-sim, on purpose, for mistakes a real run would only show as wrong results or a crash later:
a second ``Simulator`` while one is alive raises (habitat-sim lets it borrow the first one's GL context, which
closing the first destroys: habitat-sim issues #1292, #1784, #1741); ``step`` before ``initialize_agent`` (after
construction or ``reconfigure``) raises, where habitat-sim would step from a random start; ``CameraSensorSpec``
refuses unknown attributes, where habitat-sim's (``py::dynamic_attr()``) silently keeps a misspelt one.

Not modelled: physics, semantic sensors, several agents, async and batch rendering, magnum types (a ``Vector3``
is a float32 numpy array of 3, a ``Vector2i`` a tuple of 2 ints, an ``mn.Deg`` a :class:`Degd`).
"""

from __future__ import annotations

import enum
import json
import logging
import math
import numbers
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import quaternion as qt

__version__ = "0.3.3"

logger = logging.getLogger("habitat_sim")
EPS = 1e-5  # object_controls.py: collided when the filter shortened the squared move by more than this
SCENE_KEY = "plugnav_fake_scene"  # scene files: {"plugnav_fake_scene": "house/<seed>"}
NAVMESH_KEY = "plugnav_fake_navmesh"  # navmesh files: {"plugnav_fake_navmesh": "house/<seed>", "agent_radius": r}

_alive: list[Simulator] = []  # the process's live simulators (at most one)


# --- pybind11-like values -------------------------------------------------------------------------------


def _type_error(cls: str, name: str, value: Any, expected: str) -> TypeError:
    return TypeError(
        f"(): incompatible function arguments. {cls}.{name} expects {expected}; invoked with {type(value).__name__}"
    )


def _as_str(cls: str, name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise _type_error(cls, name, value, "str")
    return value


def _as_bool(cls: str, name: str, value: Any) -> bool:
    if isinstance(value, bool | np.bool_) or (isinstance(value, numbers.Integral) and value in (0, 1)):
        return bool(value)
    raise _type_error(cls, name, value, "bool")


def _as_int(cls: str, name: str, value: Any) -> int:
    if isinstance(value, numbers.Integral):
        return int(value)
    raise _type_error(cls, name, value, "int")


def _as_float(cls: str, name: str, value: Any) -> float:
    if isinstance(value, numbers.Real) and not isinstance(value, str):
        return float(value)
    raise _type_error(cls, name, value, "float")


def _as_vector3(cls: str, name: str, value: Any) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float32)
    except (TypeError, ValueError):
        raise _type_error(cls, name, value, "magnum.Vector3") from None
    if array.shape != (3,):
        raise _type_error(cls, name, value, "magnum.Vector3 (3 floats)")
    return array.copy()


def _as_vector2i(cls: str, name: str, value: Any) -> tuple[int, int]:
    if (
        isinstance(value, str)
        or not hasattr(value, "__len__")
        or len(value) != 2
        or not all(isinstance(v, numbers.Integral) for v in value)
    ):
        raise _type_error(cls, name, value, "magnum.Vector2i (2 ints)")
    return (int(value[0]), int(value[1]))


class Degd:
    """``magnum.Degd``: what ``hfov`` getters return; ``float()`` gives degrees, nothing else converts implicitly."""

    __slots__ = ("_value",)

    def __init__(self, value: float) -> None:
        self._value = float(value)

    def __float__(self) -> float:
        return self._value

    def __repr__(self) -> str:
        return f"Deg({self._value:g})"


class _Field:
    """A pybind11 ``def_readwrite`` member: typed on assignment."""

    def __init__(self, convert: Any, default: Any) -> None:
        self.convert = convert
        self.default = default

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name
        self.slot = "_" + name

    def __get__(self, obj: Any, objtype: Any = None) -> Any:
        if obj is None:
            return self
        return getattr(obj, self.slot)

    def __set__(self, obj: Any, value: Any) -> None:
        setattr(obj, self.slot, self.convert(type(obj).__name__, self.name, value))


class _Binding:
    """A pybind11 class without ``py::dynamic_attr()``: unknown attributes raise ``AttributeError``."""

    def __setattr__(self, name: str, value: Any) -> None:
        base = name[1:] if name.startswith("_") else name
        if base in _fields(type(self)) or isinstance(getattr(type(self), base, None), property):
            object.__setattr__(self, name, value)
            return
        owner = f"habitat_sim._ext.habitat_sim_bindings.{type(self).__name__}"
        raise AttributeError(f"'{owner}' object has no attribute '{name}'")

    def __init__(self) -> None:
        for name, field in _fields(type(self)).items():
            default = field.default() if callable(field.default) else field.default
            setattr(self, name, default)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_same(getattr(self, n), getattr(other, n)) for n in _fields(type(self)))

    __hash__ = None  # type: ignore[assignment]


def _fields(cls: type) -> dict[str, _Field]:
    out: dict[str, _Field] = {}
    for klass in reversed(cls.__mro__):
        out.update({k: v for k, v in vars(klass).items() if isinstance(v, _Field)})
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    return a == b


# --- configuration (src/esp/bindings/SimBindings.cpp, SensorBindings.cpp) ------------------------------


class SensorType(enum.Enum):
    """``habitat_sim.SensorType`` (a pybind11 enum: ints and strings do not convert to it)."""

    NONE = 0
    CUSTOM = 1
    COLOR = 2
    DEPTH = 3
    SEMANTIC = 4
    AUDIO = 5


def _as_sensor_type(cls: str, name: str, value: Any) -> SensorType:
    if not isinstance(value, SensorType):
        raise _type_error(cls, name, value, "habitat_sim.SensorType")
    return value


class SimulatorConfiguration(_Binding):
    """``habitat_sim.SimulatorConfiguration`` with v0.3.3's members and defaults (SimulatorConfiguration.h)."""

    scene_dataset_config_file = _Field(_as_str, "default")
    scene_id = _Field(_as_str, "")
    random_seed = _Field(_as_int, 0)
    default_agent_id = _Field(_as_int, 0)
    gpu_device_id = _Field(_as_int, 0)
    allow_sliding = _Field(_as_bool, True)
    create_renderer = _Field(_as_bool, True)
    leave_context_with_background_renderer = _Field(_as_bool, False)
    frustum_culling = _Field(_as_bool, True)
    enable_physics = _Field(_as_bool, False)
    use_semantic_textures = _Field(_as_bool, True)
    enable_gfx_replay_save = _Field(_as_bool, False)
    physics_config_file = _Field(_as_str, "./data/default.physics_config.json")
    override_scene_light_defaults = _Field(_as_bool, False)
    scene_light_setup = _Field(_as_str, "no_lights")
    load_semantic_mesh = _Field(_as_bool, True)  # habitat-sim's default: on
    force_separate_semantic_scene_graph = _Field(_as_bool, False)
    requires_textures = _Field(_as_bool, True)
    navmesh_settings = _Field(lambda cls, name, value: value, None)
    enable_hbao = _Field(_as_bool, False)


class CameraSensorSpec(_Binding):
    """``habitat_sim.CameraSensorSpec`` (SensorSpec -> VisualSensorSpec -> CameraSensorSpec members)."""

    uuid = _Field(_as_str, "rgba_camera")
    sensor_type = _Field(_as_sensor_type, SensorType.COLOR)
    sensor_subtype = _Field(lambda cls, name, value: value, "PINHOLE")
    position = _Field(_as_vector3, lambda: np.array([0.0, 1.5, 0.0], dtype=np.float32))
    orientation = _Field(_as_vector3, lambda: np.zeros(3, dtype=np.float32))
    noise_model = _Field(_as_str, "None")
    near = _Field(_as_float, 0.01)
    far = _Field(_as_float, 1000.0)
    resolution = _Field(_as_vector2i, (128, 128))  # [H, W], habitat-sim's order
    gpu2gpu_transfer = _Field(_as_bool, False)
    channels = _Field(_as_int, 4)
    ortho_scale = _Field(_as_float, 0.1)

    @property
    def hfov(self) -> Degd:
        return Degd(self._hfov)

    @hfov.setter
    def hfov(self, value: Any) -> None:
        self._hfov = float(value) if isinstance(value, Degd) else _as_float("CameraSensorSpec", "hfov", value)

    def __init__(self) -> None:
        super().__init__()
        self._hfov = 90.0

    def __eq__(self, other: object) -> bool:
        return super().__eq__(other) and self._hfov == other._hfov  # type: ignore[union-attr]

    __hash__ = None  # type: ignore[assignment]


class ActuationSpec:
    """``habitat_sim.ActuationSpec`` (attrs, auto_attribs): ``amount`` and an optional ``constraint``."""

    __slots__ = ("amount", "constraint")

    def __init__(self, amount: float, constraint: float | None = None) -> None:
        self.amount = amount
        self.constraint = constraint

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ActuationSpec) and (self.amount, self.constraint) == (other.amount, other.constraint)

    __hash__ = None  # type: ignore[assignment]


class ActionSpec:
    """``habitat_sim.ActionSpec``: the registered control ``name`` and its ``actuation``."""

    __slots__ = ("actuation", "name")

    def __init__(self, name: str, actuation: ActuationSpec | None = None) -> None:
        self.name = name
        self.actuation = actuation

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ActionSpec) and (self.name, self.actuation) == (other.name, other.actuation)

    __hash__ = None  # type: ignore[assignment]


def _default_action_space() -> dict[str, ActionSpec]:
    return {
        "move_forward": ActionSpec("move_forward", ActuationSpec(amount=0.25)),
        "turn_left": ActionSpec("turn_left", ActuationSpec(amount=10.0)),
        "turn_right": ActionSpec("turn_right", ActuationSpec(amount=10.0)),
    }


class AgentConfiguration:
    """``habitat_sim.AgentConfiguration`` (attrs, slots): height, radius, sensors, action space, body type."""

    __slots__ = ("action_space", "body_type", "height", "radius", "sensor_specifications")

    def __init__(
        self,
        height: float = 1.5,
        radius: float = 0.1,
        sensor_specifications: list[CameraSensorSpec] | None = None,
        action_space: dict[Any, ActionSpec] | None = None,
        body_type: str = "cylinder",
    ) -> None:
        self.height = height
        self.radius = radius
        self.sensor_specifications = [] if sensor_specifications is None else sensor_specifications
        self.action_space = _default_action_space() if action_space is None else action_space
        self.body_type = body_type

    def __eq__(self, other: object) -> bool:
        return isinstance(other, AgentConfiguration) and all(
            getattr(self, n) == getattr(other, n) for n in self.__slots__
        )

    __hash__ = None  # type: ignore[assignment]


class Configuration:
    """``habitat_sim.Configuration`` (attrs, slots): the backend config and the agents' configs."""

    __slots__ = ("agents", "enable_batch_renderer", "metadata_mediator", "sim_cfg")

    def __init__(
        self,
        sim_cfg: SimulatorConfiguration,
        agents: list[AgentConfiguration],
        metadata_mediator: Any = None,
        enable_batch_renderer: bool = False,
    ) -> None:
        self.sim_cfg = sim_cfg
        self.agents = agents
        self.metadata_mediator = metadata_mediator
        self.enable_batch_renderer = enable_batch_renderer

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Configuration) and all(getattr(self, n) == getattr(other, n) for n in self.__slots__)

    __hash__ = None  # type: ignore[assignment]


# --- agent state (agent/agent.py, utils/validators.py, utils/common.py) ---------------------------------


class AgentState:
    """``habitat_sim.AgentState`` (attrs, slots): position (3,) and a unit rotation, validated on use."""

    __slots__ = ("position", "rotation", "sensor_states")

    def __init__(self, position: Any = None, rotation: Any = None, sensor_states: dict | None = None) -> None:
        self.position = np.zeros(3) if position is None else position
        self.rotation = qt.quaternion(1, 0, 0, 0) if rotation is None else rotation
        self.sensor_states = {} if sensor_states is None else sensor_states


def _validate_state(state: AgentState) -> None:
    """``attr.validate(state)``: ``all_is_finite`` on the position, ``is_unit_length`` (tol 1e-4) on the rotation."""
    if not isinstance(state, AgentState):
        raise TypeError(f"expected an AgentState, got {type(state).__name__}")
    if not np.all(np.isfinite(state.position)):
        raise ValueError(f"{state.position} contains non-finite values which are forbidden in the position")
    rotation = state.rotation
    if isinstance(rotation, qt.quaternion):
        if not np.isclose(rotation.norm(), 1.0, rtol=1e-4, atol=0):
            raise ValueError(f"{rotation} is suppose to be a normalized quaternion but is not {rotation.norm()}")
    else:
        coeffs = np.asarray(rotation)
        assert coeffs.ndim == 1
        if not np.isclose(np.linalg.norm(coeffs), 1.0, rtol=1e-4, atol=0):
            raise ValueError(f"{rotation} is not a unit length vector which is required for rotation")


def quat_from_coeffs(coeffs: Any) -> qt.quaternion:
    """``habitat_sim.utils.common.quat_from_coeffs``: coefficients ``[x, y, z, w]`` (the backend's order)."""
    return qt.quaternion(coeffs[3], coeffs[0], coeffs[1], coeffs[2])


def _f32_quat(q: qt.quaternion) -> np.ndarray:
    """A magnum ``Quaternion`` (float32) as ``[w, x, y, z]``."""
    return qt.as_float_array(q).astype(np.float32)


def _rotate(wxyz: np.ndarray, vector: np.ndarray) -> np.ndarray:
    q = qt.from_float_array(wxyz.astype(np.float64))
    return qt.rotate_vectors(q, vector.astype(np.float64)).astype(np.float32)


# --- navigation (src/esp/bindings/ShortestPathBindings.cpp) ---------------------------------------------


class ShortestPath(_Binding):
    """``habitat_sim.ShortestPath``: fill ``requested_start``/``requested_end``, then ``pathfinder.find_path(path)``."""

    requested_start = _Field(_as_vector3, lambda: np.zeros(3, dtype=np.float32))
    requested_end = _Field(_as_vector3, lambda: np.zeros(3, dtype=np.float32))
    points = _Field(lambda cls, name, value: [_as_vector3(cls, name, p) for p in value], list)
    geodesic_distance = _Field(_as_float, 0.0)


class MultiGoalShortestPath(_Binding):
    """``habitat_sim.MultiGoalShortestPath``: the path from ``requested_start`` to the nearest ``requested_ends``."""

    requested_start = _Field(_as_vector3, lambda: np.zeros(3, dtype=np.float32))
    requested_ends = _Field(lambda cls, name, value: [_as_vector3(cls, name, p) for p in value], list)
    points = _Field(lambda cls, name, value: [_as_vector3(cls, name, p) for p in value], list)
    geodesic_distance = _Field(_as_float, 0.0)
    closest_end_point_index = _Field(_as_int, -1)


class PathFinder:
    """``habitat_sim.PathFinder`` over a house's free space; loaded from a fake ``.navmesh`` file."""

    __slots__ = ("_grid", "_rng")

    def __init__(self) -> None:
        self._grid: Any = None
        self._rng = np.random.default_rng(0)

    @property
    def is_loaded(self) -> bool:
        return self._grid is not None

    def load_nav_mesh(self, path: str) -> bool:
        from plugnav.sim.house.layout import plan_from_scene_id
        from plugnav.sim.house.navgrid import NavGrid

        data = _read_json(_as_str("PathFinder", "load_nav_mesh", path))
        if not isinstance(data, dict) or NAVMESH_KEY not in data:
            logger.error("Navmesh load error: %s is not a navmesh", path)
            return False
        self._grid = NavGrid(plan_from_scene_id(data[NAVMESH_KEY]), radius_m=float(data["agent_radius"]))
        return True

    def seed(self, new_seed: int) -> None:
        self._rng = np.random.default_rng(_as_int("PathFinder", "seed", new_seed))

    def _require_loaded(self, method: str) -> Any:
        if self._grid is None:
            raise RuntimeError(f"PathFinder.{method}: no navmesh loaded")
        return self._grid

    def get_random_navigable_point(self, max_tries: int = 10, island_index: int = -1) -> np.ndarray:
        grid = self._require_loaded("get_random_navigable_point")
        rooms = grid.plan.rooms
        while True:
            room = rooms[int(self._rng.integers(len(rooms)))]
            x, z = self._rng.uniform(room.min_x, room.max_x), self._rng.uniform(room.min_z, room.max_z)
            if grid.is_free(x, z):
                return np.array([x, 0.0, z], dtype=np.float32)

    def is_navigable(self, pt: Any, max_y_delta: float = 0.5) -> bool:
        point = _as_vector3("PathFinder", "is_navigable", pt)
        return self.is_loaded and bool(self._grid.is_free(float(point[0]), float(point[2])))

    def find_path(self, path: ShortestPath | MultiGoalShortestPath) -> bool:
        if not isinstance(path, ShortestPath | MultiGoalShortestPath):
            raise _type_error("PathFinder", "find_path", path, "habitat_sim.ShortestPath or MultiGoalShortestPath")
        ends = [path.requested_end] if isinstance(path, ShortestPath) else list(path.requested_ends)
        path.geodesic_distance, path.points = math.inf, []
        if self._grid is None or not ends:
            return False
        start = tuple(float(v) for v in path.requested_start)
        distances = [self._grid.geodesic_distance(start, tuple(float(v) for v in end)) for end in ends]
        best = int(np.argmin(distances))
        if not math.isfinite(distances[best]):
            return False
        path.geodesic_distance = float(np.float32(distances[best]))
        path.points = self._grid.shortest_path(start, tuple(float(v) for v in ends[best]))
        if isinstance(path, MultiGoalShortestPath):
            path.closest_end_point_index = best
        return True

    def try_step(self, start: Any, end: Any) -> np.ndarray:
        """The end of a move from ``start`` toward ``end``, sliding along what blocks it (``allow_sliding``)."""
        from plugnav.sim.house.motion import slide_move

        grid = self._require_loaded("try_step")
        a, b = _as_vector3("PathFinder", "try_step", start), _as_vector3("PathFinder", "try_step", end)
        moved = slide_move(
            grid.is_free,
            float(a[0]),
            float(a[2]),
            float(b[0]) - float(a[0]),
            float(b[2]) - float(a[2]),
            segment_free=grid.segment_free,
        )
        return np.array([moved.x, a[1], moved.z], dtype=np.float32)

    def try_step_no_sliding(self, start: Any, end: Any) -> np.ndarray:
        grid = self._require_loaded("try_step_no_sliding")
        a, b = _as_vector3("PathFinder", "try_step", start), _as_vector3("PathFinder", "try_step", end)
        free = grid.is_free(float(a[0]), float(a[2])) and grid.segment_free(
            float(a[0]), float(a[2]), float(b[0]), float(b[2])
        )
        return b if free else a


# --- the simulator (simulator.py, Simulator.cpp) --------------------------------------------------------


class _Sensor:
    """An attached camera: what ``scene_node.subtree_sensors[uuid]`` gives (``VisualSensor`` properties)."""

    def __init__(self, spec: CameraSensorSpec) -> None:
        self._spec = spec

    def specification(self) -> CameraSensorSpec:
        return self._spec

    @property
    def hfov(self) -> Degd:
        return self._spec.hfov

    @property
    def framebuffer_size(self) -> tuple[int, int]:
        height, width = self._spec.resolution
        return (width, height)  # magnum Vector2i, W x H


class _SceneNode:
    """The agent's body node: float32 translation and rotation (magnum), sensors below it."""

    def __init__(self, sensors: Mapping[str, _Sensor]) -> None:
        self.translation = np.zeros(3, dtype=np.float32)
        self.rotation = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)  # w, x, y, z
        self.subtree_sensors = dict(sensors)


class Agent:
    """``habitat_sim.Agent``: acts on its scene node through the registered controls and the move filter."""

    def __init__(self, agent_config: AgentConfiguration, move_filter: Any) -> None:
        self.agent_config = agent_config
        self._sensors = {s.uuid: _Sensor(s) for s in agent_config.sensor_specifications}
        self.scene_node = _SceneNode(self._sensors)
        self.initial_state: AgentState | None = None
        self._move_filter = move_filter

    def act(self, action_id: Any) -> bool:
        assert action_id in self.agent_config.action_space, f"No action {action_id} in action space"
        action = self.agent_config.action_space[action_id]
        node = self.scene_node
        amount = float(action.actuation.amount)
        if action.name == "move_forward":
            start = node.translation.copy()
            end = (start + _rotate(node.rotation, np.array([0.0, 0.0, -amount], dtype=np.float32))).astype(np.float32)
            filtered = self._move_filter(start, end)
            node.translation = np.asarray(filtered, dtype=np.float32)
            before = float(np.dot(end - start, end - start))
            after = float(np.dot(node.translation - start, node.translation - start))
            return (after + EPS) < before
        if action.name in ("turn_left", "turn_right"):
            angle = math.radians(amount if action.name == "turn_left" else -amount)
            turn = qt.from_rotation_vector(np.array([0.0, angle, 0.0]))
            rotated = qt.from_float_array(node.rotation.astype(np.float64)) * turn  # rotate_y_local
            node.rotation = _f32_quat(rotated.normalized())
            return False
        raise AssertionError(f"No move_fn for action '{action.name}'")

    def get_state(self) -> AgentState:
        node = self.scene_node
        w, x, y, z = (float(v) for v in node.rotation)
        return AgentState(np.array(node.translation, dtype=np.float32), qt.quaternion(w, x, y, z))

    def set_state(self, state: AgentState, reset_sensors: bool = True, is_initial: bool = False) -> None:
        _validate_state(state)
        if not isinstance(state.rotation, qt.quaternion):
            state.rotation = quat_from_coeffs(state.rotation)
        self.scene_node.translation = _as_vector3("Agent", "set_state", state.position)
        self.scene_node.rotation = _f32_quat(state.rotation)
        if is_initial:
            self.initial_state = state


class Simulator:
    """``habitat_sim.Simulator(config)``: one scene, one agent, the house's renderer and free space."""

    def __init__(self, config: Configuration) -> None:
        if not isinstance(config, Configuration):
            raise _type_error("Simulator", "__init__", config, "habitat_sim.Configuration")
        self._initialized = False
        self._claim()
        self.agents: list[Agent] = []
        self.pathfinder: PathFinder | None = None
        self._initialized_agents: set[int] = set()
        self._plan: Any = None
        self.fake_loaded_scenes: list[str] = []  # scene assets held (not habitat-sim API: what close() frees)
        self.fake_semantic_meshes: list[str] = []  # semantic meshes loaded (not habitat-sim API)
        self.config = config
        self._set_from_config(config)
        self._initialized = True

    def _claim(self) -> None:
        others = [s for s in _alive if s is not self]
        if others:
            raise RuntimeError(
                "habitat_sim stand-in: a second Simulator in one process; habitat-sim would make it borrow the "
                "first one's GL context, which closing the first destroys (one Simulator per process)"
            )
        if self not in _alive:
            _alive.append(self)

    @staticmethod
    def _sanitize_config(config: Configuration) -> None:
        if len(config.agents) == 0:
            raise RuntimeError("Config has not agents specified.  Must specify at least 1 agent")
        if len(config.agents) > 1:
            raise NotImplementedError("habitat_sim stand-in: one agent only")
        for spec in config.agents[0].sensor_specifications:
            if not isinstance(spec, CameraSensorSpec):
                raise TypeError(f"sensor_specifications: expected CameraSensorSpec, got {type(spec).__name__}")
            if spec.sensor_type not in (SensorType.COLOR, SensorType.DEPTH):
                raise NotImplementedError(f"habitat_sim stand-in: no {spec.sensor_type} sensors")
        for key, action in config.agents[0].action_space.items():
            if not isinstance(action, ActionSpec) or not isinstance(action.actuation, ActuationSpec | None):
                raise TypeError(f"action_space[{key!r}]: expected ActionSpec(name, ActuationSpec(amount))")

    def _set_from_config(self, config: Configuration) -> None:
        self._sanitize_config(config)
        if config.sim_cfg.enable_physics:
            raise RuntimeError(
                "Physics has been enabled in the SimulatorConfiguration but Habitat-Sim was not built with Bullet "
                "support enabled."
            )
        self._load_scene(config.sim_cfg)
        self.agents = [Agent(cfg, self.step_filter) for cfg in config.agents]
        self._initialized_agents = set()
        if self.pathfinder is None or not self.pathfinder.is_loaded:
            logger.warning("Navmesh not loaded or computed, no collision checking will be done.")
        for agent_id in range(len(self.agents)):
            self._place_randomly(agent_id)

    def _load_scene(self, sim_cfg: SimulatorConfiguration) -> None:
        from plugnav.sim.house.layout import plan_from_scene_id

        scene = Path(sim_cfg.scene_id)
        data = _read_json(str(scene)) if scene.is_file() else None
        if not isinstance(data, dict) or SCENE_KEY not in data:
            raise RuntimeError(f"Simulator::reconfigure: could not load the scene '{sim_cfg.scene_id}'")
        if sim_cfg.scene_dataset_config_file != "default" and not Path(sim_cfg.scene_dataset_config_file).is_file():
            raise RuntimeError(f"scene dataset config '{sim_cfg.scene_dataset_config_file}' not found")
        self._plan = plan_from_scene_id(data[SCENE_KEY])
        self.fake_loaded_scenes.append(str(scene))
        semantic = Path(f"{scene.with_suffix('')}_semantic.ply")  # found as MP3D's is: <stem>_semantic.ply
        if sim_cfg.load_semantic_mesh and semantic.is_file():
            self.fake_semantic_meshes.append(str(semantic))
        self.pathfinder = PathFinder()
        navmesh = scene.with_suffix(".navmesh")
        if navmesh.is_file():
            self.pathfinder.load_nav_mesh(str(navmesh))
        else:
            logger.warning("Requested navmesh file not found, checked at filename : '%s'", navmesh)
        self.pathfinder.seed(sim_cfg.random_seed)

    def _place_randomly(self, agent_id: int) -> None:
        state = AgentState()
        if self.pathfinder is not None and self.pathfinder.is_loaded:
            state.position = self.pathfinder.get_random_navigable_point()
            state.rotation = qt.from_rotation_vector([0.0, float(self.pathfinder._rng.uniform(0, 2 * np.pi)), 0.0])
        self.agents[agent_id].set_state(state, is_initial=True)

    def reconfigure(self, config: Configuration) -> None:
        if not isinstance(config, Configuration):
            raise _type_error("Simulator", "reconfigure", config, "habitat_sim.Configuration")
        self._claim()
        self._sanitize_config(config)
        if self.config != config:  # as habitat-sim: the same configuration again changes nothing
            self._set_from_config(config)
            self.config = config

    def close(self, destroy: bool = True) -> None:
        if not getattr(self, "_initialized", False):
            return
        self.agents = []
        self.pathfinder = None
        self.fake_loaded_scenes = []
        self._initialized_agents = set()
        if self in _alive:
            _alive.remove(self)

    def __del__(self) -> None:
        self.close(destroy=True)

    def get_agent(self, agent_id: int) -> Agent:
        return self.agents[agent_id]

    def reset(self, agent_ids: int | None = None) -> dict[str, Any]:
        """Every agent back to its initial state (``initialize_agent`` with it); the default agent's observations."""
        for agent_id, agent in enumerate(self.agents):
            if agent.initial_state is None:
                raise RuntimeError("reset called before agent was given an initial state")
            self.initialize_agent(agent_id, agent.initial_state)
        return self.get_sensor_observations(self.config.sim_cfg.default_agent_id if agent_ids is None else agent_ids)

    def initialize_agent(self, agent_id: int, initial_state: AgentState | None = None) -> Agent:
        agent = self.get_agent(agent_id)
        if initial_state is None:
            self._place_randomly(agent_id)
        else:
            agent.set_state(initial_state, is_initial=True)
        self._initialized_agents.add(agent_id)
        return agent

    def step_filter(self, start_pos: Any, end_pos: Any) -> np.ndarray:
        if self.pathfinder is not None and self.pathfinder.is_loaded:
            if self.config.sim_cfg.allow_sliding:
                return self.pathfinder.try_step(start_pos, end_pos)
            return self.pathfinder.try_step_no_sliding(start_pos, end_pos)
        return end_pos

    def step(self, action: Any, dt: float = 1.0 / 60.0) -> dict[str, Any]:
        if isinstance(action, Mapping):
            raise NotImplementedError("habitat_sim stand-in: one agent only")
        agent_id = self.config.sim_cfg.default_agent_id
        if agent_id not in self._initialized_agents:
            raise RuntimeError(
                "habitat_sim stand-in: step() before initialize_agent(); habitat-sim would step from the random "
                "start it drew when the scene was (re)configured"
            )
        collided = self.get_agent(agent_id).act(action)
        observations = self.get_sensor_observations(agent_id)
        observations["collided"] = collided
        return observations

    def get_sensor_observations(self, agent_ids: int = 0) -> dict[str, Any]:
        from plugnav.core import AgentSpec
        from plugnav.geometry import quaternion_to_yaw
        from plugnav.sim.house.render import HouseRenderer

        agent = self.get_agent(agent_ids)
        node = agent.scene_node
        w, x, y, z = (float(v) for v in node.rotation)
        yaw = quaternion_to_yaw((x, y, z, w))
        renderer = HouseRenderer.shared()
        renderer.load(self._plan)
        observations: dict[str, Any] = {}
        for uuid, sensor in agent._sensors.items():
            spec = sensor.specification()
            height, width = spec.resolution
            view = AgentSpec(
                hfov_deg=float(spec.hfov), width=width, height=height, camera_height_m=float(spec.position[1])
            )
            position = (float(node.translation[0]), float(node.translation[1]), float(node.translation[2]))
            rgb, depth = renderer.render(position, yaw, view, depth=spec.sensor_type is SensorType.DEPTH)
            if spec.sensor_type is SensorType.DEPTH:
                frame = np.asarray(depth, dtype=np.float32)
            else:
                frame = np.concatenate([rgb, np.full((height, width, 1), 255, dtype=np.uint8)], axis=-1)
            bottom_up = np.ascontiguousarray(frame[::-1])  # the render target's row order
            observations[uuid] = np.flip(bottom_up, axis=0)  # as Sensor.get_observation returns it: a flipped view
        return observations


def _read_json(path: str) -> Any:
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
