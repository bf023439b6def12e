"""Scene files for the habitat-sim stand-in (``tests/fakes/habitat_sim``) and the ``fake_habitat`` fixture's helpers.

A stand-in scene is a JSON file at ``<scenes_dir>/<scene_id>`` naming an embedded house; its ``.navmesh`` sits
beside it, named as habitat-sim looks for one (the scene path with its last extension replaced, or ``.navmesh``
appended when it has none). Embedded episodes (``scene_id = "house/<seed>"``) then run unchanged with
``--sim habitat --set sim.scenes_dir=<scenes_dir>``.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterable
from pathlib import Path

from plugnav.core import AgentSpec

FAKES_DIR = Path(__file__).resolve().parent / "fakes"  # holds the habitat_sim and habitat stand-ins
FAKE_MODULES = ("habitat_sim", "habitat")  # top-level names the stand-ins provide


def write_scenes(
    scenes_dir: Path, scene_ids: Iterable[str], *, navmesh: bool = True, semantic: bool = False
) -> list[Path]:
    """Write a stand-in scene (and its ``.navmesh``, and optionally an MP3D-style ``_semantic.ply``) per scene id."""
    written = []
    for scene_id in dict.fromkeys(scene_ids):
        scene = Path(scenes_dir) / scene_id
        scene.parent.mkdir(parents=True, exist_ok=True)
        scene.write_text(json.dumps({"plugnav_fake_scene": scene_id}), encoding="utf-8")
        if navmesh:
            scene.with_suffix(".navmesh").write_text(
                json.dumps({"plugnav_fake_navmesh": scene_id, "agent_radius": AgentSpec.radius_m}), encoding="utf-8"
            )
        if semantic:
            Path(f"{scene.with_suffix('')}_semantic.ply").write_text("stand-in semantic mesh", encoding="utf-8")
        written.append(scene)
    return written


def forget_fake_modules() -> None:
    """Drop the stand-ins from ``sys.modules``, so later tests see habitat-sim as absent again."""
    for name in list(sys.modules):
        if name.split(".")[0] in FAKE_MODULES:
            module = sys.modules[name]
            if str(FAKES_DIR) in str(getattr(module, "__file__", "") or ""):
                del sys.modules[name]


def pythonpath_with_fakes() -> str:
    """``PYTHONPATH`` for subprocesses that must import the stand-ins (and this checkout's tests)."""
    parts = [str(FAKES_DIR), str(FAKES_DIR.parent.parent)]
    if os.environ.get("PYTHONPATH"):
        parts.append(os.environ["PYTHONPATH"])
    return os.pathsep.join(parts)
