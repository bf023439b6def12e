"""The order a run's episodes go in (``run.order``): as the file lists them, or grouped by scene as habitat-lab does.

habitat-lab's ``EpisodeIterator`` groups episodes by scene by default (``group_by_scene=True``): scenes in
the order of their first episode in the list, episodes of a scene in list order. VLN-CE's evaluation keeps
that order, so its "first N episodes" are the first N of the grouped list. A run that loads scenes
(Habitat) also reloads each scene once instead of at every change.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from plugnav.core import Episode
from plugnav.errors import ConfigError

Order = Literal["file", "habitat"]


def group_by_scene(episodes: Sequence[Episode]) -> list[Episode]:
    """Episodes grouped by ``scene_id``, scenes in order of first appearance, each group in list order (stable)."""
    first: dict[str, int] = {}
    for episode in episodes:
        first.setdefault(episode.scene_id, len(first))
    return sorted(episodes, key=lambda episode: first[episode.scene_id])


def order_episodes(episodes: Sequence[Episode], order: Order) -> list[Episode]:
    """``episodes`` in ``run.order``: ``"file"`` keeps them, ``"habitat"`` groups them by scene.

    Raises:
        ConfigError: an unknown order (the message names ``run.order``).
    """
    if order == "file":
        return list(episodes)
    if order == "habitat":
        return group_by_scene(episodes)
    raise ConfigError(f"run.order: expected 'file' or 'habitat', got {order!r}")
