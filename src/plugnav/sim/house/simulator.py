"""``HouseSimulator``: the embedded backend of ``core.Simulator`` on procedural MiniWorld houses.

Motion is plugnav's own (``motion.py`` on the scene's ``NavGrid``): exact 0.25 m steps, exact
15-degree turns kept as an integer heading index, Habitat-style sliding on collisions. MiniWorld
(``render.py``) only draws the resulting pose. Coordinates in and out are Habitat's.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import numpy as np

from plugnav.config import SimConfig
from plugnav.core import Action, AgentSpec, Episode, Observation, PanoramaView, Point, TopDownMap, panorama_yaw_offsets
from plugnav.errors import PlugnavError
from plugnav.geometry import quaternion_to_yaw, wrap_angle
from plugnav.sim.house.layout import plan_from_scene_id
from plugnav.sim.house.motion import Heading, forward_delta, slide_move
from plugnav.sim.house.navgrid import NavGrid
from plugnav.sim.house.plan import HousePlan

NAVGRID_CACHE_SIZE = 8  # nav grids kept per simulator (one per recently visited house)
FLOOR_Y = 0.0  # every house floor lies at y = 0

PlanResolver = Callable[[str], HousePlan]
"""Maps an episode's ``scene_id`` to its house plan."""


class HouseSimulator:
    """Procedural houses rendered with MiniWorld; implements ``plugnav.core.Simulator``.

    Args:
        spec: the embodiment (step, turn, resolution, HFOV, camera height, radius).
        depth: also render depth (metres) into each observation (and into its panorama views).
        render: draw frames at all; ``False`` gives black RGB frames and no depth, for pure-motion
            uses (oracles, tests) that need no pictures and no OpenGL.
        resolve_plan: ``scene_id`` -> ``HousePlan``; the default reads ``house/<seed>`` ids.
    """

    provides = frozenset({"rgb", "depth", "panorama"})

    @classmethod
    def from_config(cls, sim_cfg: SimConfig, spec: AgentSpec) -> HouseSimulator:
        return cls(spec, depth=sim_cfg.depth, render=sim_cfg.render != "off")

    def __init__(
        self,
        spec: AgentSpec = AgentSpec(),  # noqa: B008 - AgentSpec is frozen
        *,
        depth: bool = False,
        render: bool = True,
        resolve_plan: PlanResolver = plan_from_scene_id,
    ) -> None:
        self.spec = spec
        self._depth = depth
        self._render = render
        self._resolve_plan = resolve_plan
        self._navgrids: OrderedDict[str, NavGrid] = OrderedDict()
        self._scene_id: str | None = None
        self._plan: HousePlan | None = None
        self._x = 0.0
        self._z = 0.0
        self._heading = Heading(0.0, spec.turn_deg)
        self._renderer = None
        if render:
            from plugnav.sim.house.render import HouseRenderer

            self._renderer = HouseRenderer.shared()

    @property
    def plan(self) -> HousePlan:
        """The current scene's plan (after a reset)."""
        if self._plan is None:
            raise PlugnavError("HouseSimulator: call reset(episode) before using the scene")
        return self._plan

    @property
    def navgrid(self) -> NavGrid:
        """The current scene's free space at the spec's radius (after a reset)."""
        if self._scene_id is None:
            raise PlugnavError("HouseSimulator: call reset(episode) before using the scene")
        return self._navgrids[self._scene_id]

    def reset(self, episode: Episode) -> Observation:
        """Load ``episode.scene_id`` if it is not the current scene, then place the agent at the start."""
        if episode.scene_id != self._scene_id:
            self._load_scene(episode.scene_id)
        self._x, self._z = float(episode.start_position[0]), float(episode.start_position[2])
        self._heading = Heading(quaternion_to_yaw(episode.start_rotation), self.spec.turn_deg)
        return self._observe(collided=False)

    def _load_scene(self, scene_id: str) -> None:
        plan = self._resolve_plan(scene_id)
        if scene_id in self._navgrids:
            self._navgrids.move_to_end(scene_id)
        else:
            self._navgrids[scene_id] = NavGrid(plan, radius_m=self.spec.radius_m)
            while len(self._navgrids) > NAVGRID_CACHE_SIZE:
                self._navgrids.popitem(last=False)
        self._plan = plan
        self._scene_id = scene_id

    def step(self, action: Action) -> Observation:
        """Apply ``move_forward``, ``turn_left`` or ``turn_right``."""
        if self._scene_id is None:
            raise PlugnavError("HouseSimulator: call reset(episode) before step()")
        if action == Action.MOVE_FORWARD:
            dx, dz = forward_delta(self._heading.yaw_rad, self.spec.forward_step_m)
            grid = self.navgrid
            moved = slide_move(grid.is_free, self._x, self._z, dx, dz, segment_free=grid.segment_free)
            self._x, self._z = moved.x, moved.z
            return self._observe(collided=moved.collided)
        if action == Action.TURN_LEFT:
            self._heading = self._heading.turned(1)
        elif action == Action.TURN_RIGHT:
            self._heading = self._heading.turned(-1)
        else:
            raise PlugnavError(f"HouseSimulator.step: expected a moving action, got {action!r}")
        return self._observe(collided=False)

    def _observe(self, *, collided: bool) -> Observation:
        position: Point = (self._x, FLOOR_Y, self._z)
        yaw = self._heading.yaw_rad
        panorama: tuple[PanoramaView, ...] = ()
        if self._renderer is None:
            rgb = np.zeros((self.spec.height, self.spec.width, 3), dtype=np.uint8)
            depth = None  # nothing drawn, nothing measured
        else:
            self._renderer.load(self.plan)  # a no-op unless another simulator in this process moved it
            rgb, depth = self._renderer.render(position, yaw, self.spec, depth=self._depth)
            panorama = tuple(
                PanoramaView(offset, *self._renderer.render(position, yaw + offset, self.spec, depth=self._depth))
                for offset in panorama_yaw_offsets(self.spec.panorama_views)
            )
        return Observation(
            rgb=rgb, position=position, heading_rad=wrap_angle(yaw), depth=depth, collided=collided, panorama=panorama
        )

    def geodesic_distance(self, a: Point, b: Point) -> float:
        return self.navgrid.geodesic_distance(a, b)

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        return self.navgrid.shortest_path(a, b)

    def top_down_map(self, episode: Episode, size: int) -> TopDownMap:
        """The episode's house from above, with its start, goal and reference path, and a legend entry for the agent."""
        from plugnav.sim.house.drawing import draw_map, map_frame

        plan = self._resolve_plan(episode.scene_id)
        color = TopDownMap.path_color
        image = draw_map(plan, episode=episode, size=size, legend=[("agent", color)])
        frame = map_frame(plan, size)
        return TopDownMap(np.asarray(image), frame.scale, frame.min_x, frame.min_z, color)

    def close(self) -> None:
        """Release this simulator's nav grids; the process's renderer stays for the next simulator."""
        self._navgrids.clear()
        self._scene_id = None
        self._plan = None
