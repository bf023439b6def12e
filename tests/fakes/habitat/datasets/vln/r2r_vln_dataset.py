"""``habitat.datasets.vln.r2r_vln_dataset.VLNDatasetV1``: here only an in-memory episode list (no file loading)."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from typing import Any


class VLNDatasetV1:
    def __init__(self, config: Any = None) -> None:
        self.episodes: list[Any] = []
        if config is not None:
            raise NotImplementedError("habitat-lab stand-in: datasets are not read from files")

    def get_episode_iterator(self, *, cycle: bool = True, group_by_scene: bool = True, **kwargs: Any) -> Iterator[Any]:
        """habitat-lab's ``EpisodeIterator`` without shuffling or repeat limits: grouped by scene, cycling."""
        order: dict[str, int] = {}
        for episode in self.episodes:
            order.setdefault(episode.scene_id, len(order))
        episodes = sorted(self.episodes, key=lambda e: order[e.scene_id]) if group_by_scene else list(self.episodes)
        return itertools.cycle(episodes) if cycle else iter(episodes)
