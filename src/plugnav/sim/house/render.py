"""MiniWorld rendering of house plans: the only module that imports miniworld or pyglet.

One MiniWorld environment lives per process (``HouseRenderer.shared()``): creating and closing
environments leaks ~5 MB each, so a new plan is loaded by regenerating the world in ``_gen_world``
(``env.reset()``), which leaks nothing. The compiled worlds of the last ``WORLD_CACHE_SIZE`` plans are
kept (their rooms, objects and display lists), so simulators of one process that take turns in
different houses, as the slots of a lockstep batch do, switch between them without rebuilding any.
The renderer only draws a given pose; motion and collisions are plugnav's own (``motion.py`` on the
nav grid).

The world itself (rooms, doorways, landmarks, drawn room by room) and the conversions of heading and field of
view are ``world.py``'s.

Importing this module is cheap: pyglet and miniworld are imported on first use, after
``pyglet.options["headless"] = True``, because rendering through EGL needs that option set before
pyglet's GL module loads. Processes forked after that cannot render: use ``spawn``.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import importlib
import io
import os
from collections import OrderedDict
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from plugnav.core import AgentSpec, Point
from plugnav.errors import MissingDependency, PlugnavError
from plugnav.sim.house.framebuffer import FrameBuffer
from plugnav.sim.house.objfile import read_obj
from plugnav.sim.house.plan import HousePlan
from plugnav.sim.house.world import (
    WINDOW_PX,
    World,
    make_env_class,
    make_static_box_class,
    miniworld_dir,
    vertical_fov_deg,
)

EGL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libgles2"
"""Debian packages that provide headless OpenGL (EGL + Mesa's llvmpipe)."""

FRAMEBUFFER_SAMPLES = 4  # MSAA samples per observation frame buffer; Mesa's llvmpipe offers at most 4
Z_NEAR_M = 0.04  # MiniWorld's clipping planes (render_obs' gluPerspective), needed to decode depth
Z_FAR_M = 100.0
WORLD_CACHE_SIZE = 16  # compiled houses kept per process (a lockstep batch of K slots in K houses needs K)

_miniworld: dict[str, Any] = {}  # the lazily imported modules and the environment class
_decoder: ThreadPoolExecutor | None = None  # decodes PNGs ahead of their upload (created on first load)
_decoding: dict[str, Future[np.ndarray]] = {}  # PNG path -> texels being decoded, taken by _load_texture


@dataclass(frozen=True)
class _GLTexture:
    """What MiniWorld keeps of a texture (``Texture.tex`` and ``ObjMesh.textures`` entries)."""

    id: int
    target: int
    width: int
    height: int


def _check_egl() -> None:
    if ctypes.util.find_library("EGL") is None:
        raise MissingDependency(
            "the embedded simulator renders headless through EGL, but libEGL was not found. "
            f"Install the Debian packages: apt-get install {EGL_PACKAGES}"
        )


MINIWORLD_MODULES = ("entity", "miniworld", "objmesh", "opengl", "params")


def _modules() -> dict[str, Any]:
    """Import pyglet (headless) and miniworld once, build the env class."""
    if _miniworld:
        return _miniworld
    _check_egl()
    try:
        import pyglet

        pyglet.options["headless"] = True
        import pyglet.gl as gl

        modules = {name: importlib.import_module(f"miniworld.{name}") for name in MINIWORLD_MODULES}
    except ImportError as exc:
        raise MissingDependency(
            f"the embedded simulator could not load MiniWorld/pyglet with EGL ({exc}). "
            f"Install the Debian packages {EGL_PACKAGES} and reinstall plugnav (miniworld, pyglet<2)."
        ) from exc
    opengl, objmesh = modules["opengl"], modules["objmesh"]
    texture_load, mesh_init = opengl.Texture.__dict__["load"].__func__, objmesh.ObjMesh.__init__
    _miniworld.update(gl=gl, pyglet=pyglet, **modules, original_texture_load=texture_load, original_mesh_init=mesh_init)
    _miniworld["env_class"] = make_env_class(modules["miniworld"].MiniWorldEnv, _miniworld)
    _miniworld["static_box"] = make_static_box_class(modules["entity"].Box)
    return _miniworld


@contextlib.contextmanager
def fast_loaders() -> Iterator[None]:
    """MiniWorld's texture and mesh loaders replaced by this module's, for the duration of the block.

    MiniWorld loads every texture and mesh of a world while it builds it (``reset``), through
    ``Texture.load`` and ``ObjMesh.__init__``; inside this block those are :func:`_load_texture` (PIL
    decoding) and :func:`_init_mesh` (vectorised OBJ reading), with the same results. Outside it, MiniWorld
    is as shipped.
    """
    mods = _modules()
    texture, mesh = mods["opengl"].Texture, mods["objmesh"].ObjMesh
    saved_load, saved_init = texture.__dict__["load"], mesh.__init__
    gl, pyglet, opengl = mods["gl"], mods["pyglet"], mods["opengl"]
    texture.load = classmethod(lambda cls, path: _load_texture(gl, path))
    mesh.__init__ = lambda obj, path: _init_mesh(pyglet, opengl, obj, path)
    try:
        yield
    finally:
        texture.load = saved_load
        mesh.__init__ = saved_init


def texture_rgb(path: str) -> np.ndarray:
    """The texels uploaded for a PNG: ``(H, W, 3)`` uint8, bottom row first (OpenGL's order)."""
    from PIL import Image

    with Image.open(path) as image:
        flipped = image.convert("RGB").transpose(Image.Transpose.FLIP_TOP_BOTTOM)
        return np.asarray(flipped, dtype=np.uint8)


def _texture_files(plan: HousePlan) -> list[str]:
    """PNG files that loading ``plan`` will decode, as far as names tell (room textures, mesh skins)."""
    mods = _modules()
    opengl, meshes = mods["opengl"], mods["objmesh"].ObjMesh.cache
    from miniworld.utils import get_file_path

    paths = []
    for name in sorted({t for r in plan.rooms for t in (r.wall_texture, r.floor_texture, r.ceil_texture)}):
        registered = opengl.Texture.tex_paths.get(name)
        paths.append(registered[0] if registered else get_file_path("textures", f"{name}_1", "png"))
    for kind in sorted({m.kind for m in plan.landmarks}):
        if get_file_path("meshes", kind, "obj") not in meshes:  # loaded meshes keep their textures
            paths.append(get_file_path("meshes", kind, "png"))
    return [p for p in paths if os.path.exists(p) and p not in opengl.Texture.tex_cache]


def _start_decoding(plan: HousePlan) -> None:
    """Decode the plan's textures on worker threads (PIL releases the GIL) while the GL side sets up."""
    global _decoder
    if _decoder is None:
        _decoder = ThreadPoolExecutor(max_workers=os.cpu_count() or 1, thread_name_prefix="plugnav-texture")
    for path in _texture_files(plan):
        if path not in _decoding:
            _decoding[path] = _decoder.submit(texture_rgb, path)


def _load_texture(gl: ModuleType, path: str) -> _GLTexture:
    """MiniWorld's ``Texture.load`` with PIL decoding (pyglet's pure-Python conversion took ~1 s a texture).

    Same GL state as MiniWorld's loader: RGB internal format, mipmaps, trilinear filtering.
    """
    pending = _decoding.pop(path, None)
    texels = np.ascontiguousarray(pending.result() if pending is not None else texture_rgb(path))
    height, width = texels.shape[:2]
    tex_id = gl.GLuint(0)
    gl.glGenTextures(1, ctypes.byref(tex_id))
    gl.glEnable(gl.GL_TEXTURE_2D)
    gl.glBindTexture(gl.GL_TEXTURE_2D, tex_id)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)  # rows of width*3 bytes need not be 4-aligned
    gl.glTexImage2D(
        gl.GL_TEXTURE_2D,
        0,
        gl.GL_RGB,
        width,
        height,
        0,
        gl.GL_RGB,
        gl.GL_UNSIGNED_BYTE,
        texels.ctypes.data_as(ctypes.POINTER(gl.GLubyte)),
    )
    gl.glHint(gl.GL_GENERATE_MIPMAP_HINT, gl.GL_NICEST)
    gl.glGenerateMipmap(gl.GL_TEXTURE_2D)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_LINEAR)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER, gl.GL_LINEAR_MIPMAP_LINEAR)
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
    return _GLTexture(id=tex_id.value, target=gl.GL_TEXTURE_2D, width=width, height=height)


def _init_mesh(pyglet: ModuleType, opengl: ModuleType, mesh: Any, path: str) -> None:
    """``ObjMesh.__init__`` with the file read by ``objfile.read_obj`` (same arrays, vectorised)."""
    materials = mesh._load_mtl(path)
    arrays = read_obj(path, materials)
    mesh.min_coords, mesh.max_coords = arrays.min_coords, arrays.max_coords
    mesh.vlists, mesh.textures = [], []
    for name, start, end in arrays.chunks:
        mesh.vlists.append(
            pyglet.graphics.vertex_list(
                3 * (end - start),
                ("v3f", arrays.verts[start:end].reshape(-1)),
                ("t2f", arrays.texcs[start:end].reshape(-1)),
                ("n3f", arrays.norms[start:end].reshape(-1)),
                ("c3f", arrays.colors[start:end].reshape(-1)),
            )
        )
        material = materials[name]
        mesh.textures.append(opengl.Texture.load(material["map_Kd"]) if "map_Kd" in material else None)


def miniworld_asset(folder: str, name: str, ext: str) -> str:
    """Path of a file shipped with MiniWorld (``textures``/``meshes``), imported headless first."""
    _modules()
    from miniworld.utils import get_file_path

    return get_file_path(folder, name, ext)


def load_mesh_with_miniworld(path: str) -> Any:
    """A mesh read by MiniWorld's own (slow, per-face Python) ``ObjMesh.__init__``, for comparisons."""
    HouseRenderer.shared()
    mods = _modules()
    mesh = mods["objmesh"].ObjMesh.__new__(mods["objmesh"].ObjMesh)
    mods["original_mesh_init"](mesh, path)
    return mesh


def load_mesh(path: str) -> Any:
    """A mesh read the way this module makes MiniWorld read it."""
    HouseRenderer.shared()
    with fast_loaders():
        return _modules()["objmesh"].ObjMesh(path)


def read_texture_rgb(texture: Any) -> np.ndarray:
    """Level 0 of a loaded GL texture (ours or pyglet's) as ``(H, W, 3)`` uint8, bottom row first."""
    gl = _modules()["gl"]
    out = np.zeros((texture.height, texture.width, 3), dtype=np.uint8)
    gl.glBindTexture(gl.GL_TEXTURE_2D, texture.id)
    gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
    gl.glGetTexImage(
        gl.GL_TEXTURE_2D, 0, gl.GL_RGB, gl.GL_UNSIGNED_BYTE, out.ctypes.data_as(ctypes.POINTER(gl.GLubyte))
    )
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
    return out


def load_texture_with_miniworld(path: str) -> Any:
    """MiniWorld's own (slow, pyglet-decoded) texture loader, kept for comparisons."""
    HouseRenderer.shared()  # a GL context must exist
    mods = _modules()
    return mods["original_texture_load"](mods["opengl"].Texture, path)


def load_texture_with_pil(path: str) -> _GLTexture:
    """The loader this module installs into MiniWorld."""
    HouseRenderer.shared()
    return _load_texture(_modules()["gl"], path)


def _render_params(modules: dict[str, Any]) -> Any:
    # A copy without randomness; DEFAULT_PARAMS itself is shared by every MiniWorld user.
    params = modules["params"].DEFAULT_PARAMS.no_random()
    params.set("cam_pitch", 0.0)
    params.set("cam_fwd_disp", 0.0)
    return params


class HouseRenderer:
    """Draws RGB (and depth) frames of a house plan from given poses, with one MiniWorld env."""

    _shared: HouseRenderer | None = None

    def __init__(self) -> None:
        self._modules = _modules()
        self._env: Any = None
        self._plan: HousePlan | None = None
        self._worlds: OrderedDict[HousePlan, World] = OrderedDict()  # least recently drawn first
        self._framebuffers: dict[tuple[int, int], Any] = {}
        self.cull_rooms = True  # draw only the rooms the camera can see (visibility.py); False: the whole house

    @classmethod
    def shared(cls) -> HouseRenderer:
        """The process's renderer (created on first use; GL contexts and envs are not freed cleanly)."""
        if cls._shared is None:
            cls._shared = cls()
        return cls._shared

    @property
    def plan(self) -> HousePlan | None:
        return self._plan

    def load(self, plan: HousePlan) -> None:
        """Make ``plan`` the rendered world (a no-op when it already is)."""
        if plan is self._plan or (self._plan is not None and plan == self._plan):
            return
        world = self._worlds.get(plan)
        if world is not None:
            self._env.restore(plan, world)
            self._worlds.move_to_end(plan)
            self._plan = plan
            return
        _start_decoding(plan)
        try:
            with contextlib.redirect_stdout(io.StringIO()), fast_loaders():  # MiniWorld prints MSAA fallbacks
                if self._env is None:
                    self._env = self._create_env(plan)
                else:
                    self._env.plan = plan
                    self._env.reset()
        except BaseException:
            self._undo_failed_build()
            raise
        finally:
            _decoding.clear()  # files named like a texture but not used by MiniWorld (rare): drop them
        self._plan = plan
        self._worlds[plan] = self._env.snapshot()
        while len(self._worlds) > WORLD_CACHE_SIZE:
            _, dropped = self._worlds.popitem(last=False)
            self._modules["gl"].glDeleteLists(*dropped.room_lists)

    def _undo_failed_build(self) -> None:
        """After a ``reset()`` that raised half-way: the env draws the world it drew before, or none."""
        world = self._worlds.get(self._plan) if self._plan is not None else None
        if self._env is not None and world is not None:
            self._env.restore(self._plan, world)
        else:
            self._plan = None  # the next load builds afresh

    def _create_env(self, plan: HousePlan) -> Any:
        try:
            return self._modules["env_class"](plan, _render_params(self._modules), WINDOW_PX, WINDOW_PX)
        except self._modules["pyglet"].window.NoSuchDisplayException as exc:
            raise MissingDependency(
                f"the embedded simulator could not open a headless EGL display ({exc}). "
                f"Install the Debian packages: apt-get install {EGL_PACKAGES}"
            ) from exc

    def _framebuffer(self, width: int, height: int) -> Any:
        key = (width, height)
        if key not in self._framebuffers:
            self._framebuffers[key] = FrameBuffer(self._modules["gl"], width, height, FRAMEBUFFER_SAMPLES)
        return self._framebuffers[key]

    def render(
        self, position: Point, yaw_rad: float, spec: AgentSpec, *, depth: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """RGB ``(H, W, 3)`` uint8 and, if asked, depth ``(H, W)`` float32 metres seen from a pose.

        Args:
            position: the agent's floor position, Habitat convention (metres).
            yaw_rad: Habitat yaw (0 looks along -Z, left turns add).
            spec: resolution, horizontal FOV and camera height.
            depth: also read the depth buffer (planar z-distance, as Habitat's depth sensor).
        """
        if self._env is None:
            raise PlugnavError("HouseRenderer.render called before load(plan)")
        self._env.cull_rooms = self.cull_rooms
        agent = self._env.agent
        agent.pos = np.array([position[0], 0.0, position[2]], dtype=float)
        agent.dir = miniworld_dir(yaw_rad)
        agent.cam_height = spec.camera_height_m
        agent.cam_fov_y = vertical_fov_deg(spec.hfov_deg, spec.width, spec.height)
        framebuffer = self._framebuffer(spec.width, spec.height)
        rgb = self._env.render_obs(framebuffer)
        if not depth:
            return rgb, None
        return rgb, framebuffer.depth_metres(Z_NEAR_M, Z_FAR_M)
