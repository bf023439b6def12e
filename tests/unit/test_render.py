"""render.py without a GL context: the EGL check, the camera conversions, and a cheap import."""

from __future__ import annotations

import ctypes.util
import math
import subprocess
import sys

import pytest

from plugnav.errors import MissingDependency
from plugnav.sim.house import render, world


def test_missing_egl_names_the_debian_packages(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(MissingDependency, match="libegl1 libegl-mesa0 libgl1-mesa-dri libgles2"):
        render._check_egl()


def test_vertical_fov_gives_the_horizontal_fov() -> None:
    assert world.vertical_fov_deg(90.0, 256, 256) == pytest.approx(90.0)
    vfov = world.vertical_fov_deg(120.0, 320, 180)
    assert math.tan(math.radians(vfov) / 2) * 320 / 180 == pytest.approx(math.tan(math.radians(60.0)))


def test_miniworld_heading_of_habitat_yaw() -> None:
    # MiniWorld dir pi/2 faces -z, as Habitat yaw 0 does; dir 0 faces +x, as yaw -pi/2 does.
    assert world.miniworld_dir(0.0) == pytest.approx(math.pi / 2)
    assert world.miniworld_dir(-math.pi / 2) == pytest.approx(0.0)


def test_importing_render_loads_no_gl() -> None:
    code = "import sys, plugnav.sim.house.render, plugnav.sim.house.simulator; print('pyglet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
