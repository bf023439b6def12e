"""``habitat.tasks.nav.nav``: ``NavigationGoal`` and ``NavigationEpisode`` (attrs classes in habitat-lab)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


def not_none(instance: Any, *names: str) -> None:
    """``habitat.core.utils.not_none_validator`` on the named fields."""
    for name in names:
        if getattr(instance, name) is None:
            raise ValueError(f"Argument '{name}' must be set")


@dataclass(kw_only=True)
class NavigationGoal:
    position: list[float] | None = None
    radius: float | None = None

    def __post_init__(self) -> None:
        not_none(self, "position")


@dataclass(kw_only=True)
class NavigationEpisode:
    """``BaseEpisode`` -> ``Episode`` -> ``NavigationEpisode`` fields, with their defaults and not-None checks."""

    episode_id: str | None = None
    scene_id: str | None = None
    scene_dataset_config: str = "default"
    additional_obj_config_paths: list[str] = field(default_factory=list)
    start_position: list[float] | None = None
    start_rotation: list[float] | None = None
    info: dict[str, Any] | None = None
    goals: list[NavigationGoal] | None = None
    start_room: str | None = None
    shortest_paths: list[Any] | None = None
    _shortest_path_cache: Any = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        not_none(self, "episode_id", "scene_id", "scene_dataset_config", "start_position", "start_rotation", "goals")
