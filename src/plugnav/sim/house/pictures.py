"""Pictures of the embedded houses: a scene's or an episode's map, and an episode's first frame."""

from __future__ import annotations

from PIL import Image

from plugnav.core import AgentSpec, Episode
from plugnav.errors import PlugnavError
from plugnav.sim.house.drawing import draw_map
from plugnav.sim.house.layout import plan_from_scene_id
from plugnav.sim.house.plan import SCENE_PREFIX

MAP_SIZE_PX = 768  # longer side of a map saved by `plugnav scenes show`


def _check_embedded(scene_id: str) -> None:
    if not scene_id.startswith(SCENE_PREFIX):
        raise PlugnavError(
            f"scene {scene_id!r} is not an embedded house; expected '{SCENE_PREFIX}<seed>' "
            "(Habitat scenes cannot be drawn from a plan)"
        )


def scene_map(target: str | Episode, *, size: int = MAP_SIZE_PX) -> Image.Image:
    """Top-down map of a house (``"house/<seed>"``) or of an episode in one (with start, goal, path)."""
    episode = target if isinstance(target, Episode) else None
    scene_id = target.scene_id if isinstance(target, Episode) else target
    _check_embedded(scene_id)
    return draw_map(plan_from_scene_id(scene_id), episode=episode, size=size)


def first_frame(episode: Episode, spec: AgentSpec = AgentSpec()) -> Image.Image:  # noqa: B008 - frozen
    """The RGB frame the agent sees at the episode's start pose."""
    from plugnav.sim.house.simulator import HouseSimulator

    _check_embedded(episode.scene_id)
    sim = HouseSimulator(spec)
    try:
        return Image.fromarray(sim.reset(episode).rgb)
    finally:
        sim.close()
