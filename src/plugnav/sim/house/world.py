"""The MiniWorld world of a house plan: its rooms, doorways and landmarks, built and drawn room by room.

``make_env_class`` subclasses MiniWorld's env once the modules are loaded (``render._modules``); this module
imports nothing from miniworld at import time.

Conventions converted here and nowhere else: MiniWorld's heading ``dir = 0`` faces +x and
``dir = pi/2`` faces -z, so ``dir = habitat_yaw + pi/2``; positions ``(x, y, z)`` are shared.
MiniWorld's ``cam_fov_y`` is the vertical field of view; the spec gives the horizontal one.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from plugnav.errors import PlugnavError
from plugnav.sim.house.plan import HousePlan, Landmark
from plugnav.sim.house.visibility import visible_rooms

WINDOW_PX = 16  # MiniWorld's human-view frame buffer; unused here, and its default 800x600 costs 34 MB
BALL_KIND = "ball"  # Landmark.kind values that are MiniWorld primitives rather than mesh names
BOX_KIND = "box"


@dataclass(frozen=True)
class World:
    """What rendering a plan needs of a MiniWorld env after ``reset()``: swapped back in to revisit the plan."""

    rooms: list[Any]
    entities: list[Any]  # the static landmarks and the agent
    agent: Any
    wall_segs: Any
    extents: tuple[float, float, float, float]  # min_x, max_x, min_z, max_z
    room_lists: tuple[int, int]  # first display list and count (one list per room)


def vertical_fov_deg(hfov_deg: float, width: int, height: int) -> float:
    """Vertical FOV giving ``hfov_deg`` horizontally on a ``width`` x ``height`` image."""
    half = math.radians(hfov_deg) / 2.0
    return math.degrees(2.0 * math.atan(math.tan(half) * height / width))


def miniworld_dir(habitat_yaw_rad: float) -> float:
    """MiniWorld's heading for a Habitat yaw (MiniWorld dir 0 faces +x; Habitat yaw 0 faces -z)."""
    return habitat_yaw_rad + math.pi / 2.0


def register_texture(opengl: ModuleType, name: str) -> None:
    # Names without the _1.._9 variants (e.g. floor_tiles_white) load only from Texture.tex_paths.
    from miniworld.utils import get_file_path

    if name in opengl.Texture.tex_paths or os.path.exists(get_file_path("textures", f"{name}_1", "png")):
        return
    plain = get_file_path("textures", name, "png")
    if not os.path.exists(plain):
        raise PlugnavError(f"house plan: unknown MiniWorld texture {name!r} (no textures/{name}_1.png or {name}.png)")
    opengl.Texture.tex_paths[name] = [plain]


def landmark_entity(mods: dict[str, Any], landmark: Landmark) -> Any:
    # Every landmark is static, so it is drawn from the display list compiled at load: MiniWorld
    # redraws boxes and balls (which agents may carry there) through Python at every frame.
    if landmark.kind == BOX_KIND:
        side = 2.0 * landmark.half_extent
        return mods["static_box"](color=landmark.color, size=[side, landmark.height, side])
    mesh = f"ball_{landmark.color}" if landmark.kind == BALL_KIND else landmark.kind
    return mods["entity"].MeshEnt(mesh_name=mesh, height=landmark.height, static=True)


def make_static_box_class(base: type) -> type:
    class StaticBox(base):  # type: ignore[misc, valid-type]
        @property
        def is_static(self) -> bool:
            return True

    return StaticBox


def make_env_class(base: type, mods: dict[str, Any]) -> type:
    """MiniWorld's env class ``base`` made to build and draw a ``HousePlan`` (``mods``: the loaded modules)."""

    class HouseEnv(base):  # type: ignore[misc, valid-type]
        """A MiniWorld environment whose world is the current ``HousePlan``."""

        def __init__(self, plan: HousePlan, params: Any, width: int, height: int) -> None:
            self.plan = plan
            window = {"window_width": WINDOW_PX, "window_height": WINDOW_PX}  # the offscreen framebuffer
            super().__init__(obs_width=width, obs_height=height, **window, params=params, domain_rand=False)

        def _gen_world(self) -> None:
            for room in self.plan.rooms:
                for name in (room.wall_texture, room.floor_texture, room.ceil_texture):
                    register_texture(mods["opengl"], name)
                self.add_rect_room(
                    room.min_x,
                    room.max_x,
                    room.min_z,
                    room.max_z,
                    wall_tex=room.wall_texture,
                    floor_tex=room.floor_texture,
                    ceil_tex=room.ceil_texture,
                    wall_height=self.plan.wall_height,
                )
            for door in self.plan.doorways:
                a, b = self.rooms[door.room_a], self.rooms[door.room_b]
                if door.axis == "x":  # wall at constant x: the opening runs along z
                    self.connect_rooms(a, b, min_z=door.lo, max_z=door.hi, max_y=door.height)
                else:
                    self.connect_rooms(a, b, min_x=door.lo, max_x=door.hi, max_y=door.height)
            for landmark in self.plan.landmarks:
                ent = landmark_entity(mods, landmark)
                self.place_entity(ent, pos=np.array([landmark.x, 0.0, landmark.z]), dir=miniworld_dir(landmark.yaw_rad))
            first = self.plan.rooms[0]
            centre = np.array([(first.min_x + first.max_x) / 2, 0.0, (first.min_z + first.max_z) / 2])
            self.place_agent(pos=centre, dir=0.0)

        def _render_static(self) -> None:
            """Compile MiniWorld's light state into list 1 and each room (with its objects) into its own list.

            Drawing only the rooms the camera can see (``visibility.py``) instead of MiniWorld's one
            list of the whole house keeps the frame rate of a 9-room house near that of one room.
            """
            gl = mods["gl"]
            rooms, entities = self.rooms, self.entities
            self.rooms, self.entities = [], []
            try:
                super()._render_static()  # list 1 now holds the light and material state only
            finally:
                self.rooms, self.entities = rooms, entities
            base = gl.glGenLists(len(self.rooms))  # freed by the renderer when it drops this world
            self._room_lists = (base, len(self.rooms))
            # Entities were placed in plan.landmarks order; the agent (not static) comes last.
            room_of = {id(ent): mark.room for ent, mark in zip(self.entities, self.plan.landmarks, strict=False)}
            for index, room in enumerate(self.rooms):
                gl.glNewList(base + index, gl.GL_COMPILE)
                gl.glEnable(gl.GL_TEXTURE_2D)  # a previous list's meshes or boxes may have disabled it
                room._render()
                for ent in self.entities:
                    if ent.is_static and room_of.get(id(ent)) == index:
                        ent.render()
                gl.glEndList()

        def _rooms_to_draw(self, frame_buffer: Any) -> list[int]:
            if not self.cull_rooms:
                return list(range(len(self.rooms)))
            aspect = frame_buffer.width / frame_buffer.height
            half_fov = math.atan(math.tan(math.radians(self.agent.cam_fov_y) / 2) * aspect)
            x, _, z = self.agent.cam_pos
            seen = visible_rooms(self.plan, float(x), float(z), self.agent.dir - math.pi / 2, half_fov)
            # Rooms MiniWorld added itself (corridors between walls that do not touch) are always drawn.
            return seen + list(range(len(self.plan.rooms), len(self.rooms)))

        def _render_world(self, frame_buffer: Any, render_agent: bool) -> np.ndarray:
            gl = mods["gl"]
            gl.glCallList(1)
            base = self._room_lists[0]
            for index in self._rooms_to_draw(frame_buffer):
                gl.glCallList(base + index)
            for ent in self.entities:
                if not ent.is_static and ent is not self.agent:
                    ent.render()
            if render_agent:
                self.agent.render()
            return frame_buffer.resolve()

        def snapshot(self) -> World:
            """The world built by the last ``reset()``."""
            return World(
                rooms=self.rooms,
                entities=self.entities,
                agent=self.agent,
                wall_segs=self.wall_segs,
                extents=(self.min_x, self.max_x, self.min_z, self.max_z),
                room_lists=self._room_lists,
            )

        def restore(self, plan: HousePlan, world: World) -> None:
            """Make a world built earlier for ``plan`` current again, as if ``reset()`` had just built it."""
            self.plan = plan
            self.rooms, self.entities, self.agent = world.rooms, world.entities, world.agent
            self.wall_segs = world.wall_segs
            self.min_x, self.max_x, self.min_z, self.max_z = world.extents
            self._room_lists = world.room_lists

        def render_top_view(self, *args: Any, **kwargs: Any) -> Any:
            self.cull_rooms = False  # seen from above, every room is visible
            try:
                return super().render_top_view(*args, **kwargs)
            finally:
                self.cull_rooms = True

    HouseEnv.cull_rooms = True  # draw only the rooms the camera can see (False: the whole house)
    return HouseEnv
