"""Checks of episodes against the embedded houses, before a run starts: known scenes, starts and goals on the floor."""

from __future__ import annotations

from collections.abc import Sequence

from plugnav.core import AgentSpec, Episode, Point
from plugnav.errors import ConfigError, PlugnavError
from plugnav.sim.house.layout import plan_from_scene_id
from plugnav.sim.house.navgrid import NavGrid
from plugnav.sim.off_map import off_map_line, report_off_map


def check_house_episodes(episodes: Sequence[Episode], spec: AgentSpec, *, allow_off_map: bool = False) -> list[str]:
    """Raise ``ConfigError`` for the first episode whose scene is not an embedded house, and for starts or goals
    off the free floor (at ``spec.radius_m``); with ``allow_off_map`` the latter come back as warnings."""
    grids: dict[str, NavGrid] = {}
    off: list[str] = []
    for episode in episodes:
        grid = grids.get(episode.scene_id)
        if grid is None:
            try:
                plan = plan_from_scene_id(episode.scene_id)
            except PlugnavError as exc:
                raise ConfigError(f"episode {episode.episode_id}: {exc}; or run it with --sim habitat") from None
            grid = grids[episode.scene_id] = NavGrid(plan, radius_m=spec.radius_m)
        for name, point in (("start", episode.start_position), ("goal", episode.goal_position)):
            if not _on_floor(grid, point):
                off.append(off_map_line(episode.episode_id, name, point, "the free floor"))
    rule = f"Starts and goals must lie on the free floor at the agent's radius ({spec.radius_m:g} m)"
    return report_off_map(off, rule, allow_off_map=allow_off_map)


def _on_floor(grid: NavGrid, point: Point) -> bool:
    return grid.is_free(float(point[0]), float(point[2]))
