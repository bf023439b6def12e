"""Which episodes a run takes, and in what order: where they come from (an R2R VLN-CE file, or
``embedded:SPLIT[:COUNT]`` houses), the order they go in (``run.order``), and the shard of them a job runs
(``--shard I/N``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal, TypeVar

from plugnav.core import Episode
from plugnav.errors import ConfigError

# --- sources ---------------------------------------------------------------------------------------------------------

EMBEDDED_PREFIX = "embedded:"


def parse_embedded(source: str) -> tuple[str, int | None]:
    """``embedded:val_unseen:20`` -> ``("val_unseen", 20)``; the count is ``None`` when omitted."""
    from plugnav.sim.house.episodes import DEFAULT_COUNTS

    body = source[len(EMBEDDED_PREFIX) :]
    split, _, count_text = body.partition(":")
    if split not in DEFAULT_COUNTS:
        raise ConfigError(f"{source}: unknown embedded split '{split}'. Known: {', '.join(DEFAULT_COUNTS)}")
    if not count_text:
        return split, None
    if not count_text.isdigit() or int(count_text) < 1:
        raise ConfigError(f"{source}: the count after the split must be a positive integer; got '{count_text}'")
    return split, int(count_text)


def load_episode_source(
    source: str, *, gt_path: str | None = None, limit: int | None = None, language: str = "all"
) -> list[Episode]:
    """Episodes in file order from a VLN-CE file (R2R-CE or RxR-CE) or an embedded split; ``limit`` keeps the first N.

    For files, ``gt_path=None`` or ``""`` looks for VLN-CE's ``<split>_gt.json.gz`` (RxR-CE:
    ``<split>_<role>_gt.json.gz``) beside the file and uses it when present (nDTW is then scored against
    the dense path, as VLN-CE does). ``language`` keeps only RxR-CE instructions in that language.
    """
    limit = limit or None
    if language != "all" and source.startswith(EMBEDDED_PREFIX):
        raise ConfigError(
            f"{source}: run.language={language} filters RxR-CE files; the embedded houses' instructions are English "
            "(write them in RxR-CE's layout with `plugnav episodes build --layout rxr` to filter)"
        )
    if source.startswith(EMBEDDED_PREFIX):
        from plugnav.sim.house.episodes import DEFAULT_COUNTS, make_episodes

        split, count = parse_embedded(source)
        count = count if count is not None else DEFAULT_COUNTS[split]
        if limit is not None:
            count = min(count, limit)
        return make_episodes(split, count)

    from plugnav.data.files import load_episode_file
    from plugnav.data.r2r import find_gt_path

    path = Path(source)
    gt = Path(gt_path) if gt_path else find_gt_path(path)
    return load_episode_file(path, gt_path=gt, limit=limit, language=language)


EPISODE_SEPARATOR = "#"  # SOURCE#EPISODE_ID names one episode of a source


def find_episode(reference: str) -> Episode:
    """The episode ``SOURCE#EPISODE_ID`` names, e.g. ``embedded:val_unseen#3`` or ``val_unseen.json.gz#17``."""
    source, sep, episode_id = reference.rpartition(EPISODE_SEPARATOR)
    if not sep or not source:
        raise ConfigError(f"'{reference}': expected SOURCE#EPISODE_ID, e.g. embedded:val_unseen#3")
    for episode in load_episode_source(source):
        if episode.episode_id == episode_id:
            return episode
    raise ConfigError(f"{source}: no episode with episode_id '{episode_id}'")


def scene_or_episode(reference: str) -> str | Episode:
    """``SOURCE#EPISODE_ID`` -> that episode; anything else is taken as a scene id."""
    return find_episode(reference) if EPISODE_SEPARATOR in reference else reference


# --- order -----------------------------------------------------------------------------------------------------------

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


# --- shards ----------------------------------------------------------------------------------------------------------

T = TypeVar("T")


def parse_shard(spec: str, *, source: str = "--shard") -> tuple[int, int]:
    """``"2/3"`` -> ``(2, 3)``: shard 2 of 3, 1-based.

    Raises:
        ConfigError: not ``I/N`` with whole numbers ``1 <= I <= N``; the message names ``source``.
    """
    index_text, sep, count_text = spec.strip().partition("/")
    index_text, count_text = index_text.strip(), count_text.strip()
    if not sep or not index_text.isdigit() or not count_text.isdigit():
        raise ConfigError(f"{source}: expected I/N with whole numbers, e.g. 1/4 (shard 1 of 4); got {spec!r}")
    index, count = int(index_text), int(count_text)
    if count < 1:
        raise ConfigError(f"{source}: the shard count N in I/N must be at least 1; got {spec!r}")
    if not 1 <= index <= count:
        raise ConfigError(f"{source}: the shard number I in I/N counts from 1 to N={count}; got {spec!r}")
    return index, count


def shard_bounds(total: int, index: int, count: int) -> tuple[int, int]:
    """``[start, stop)`` positions of shard ``index`` (1-based) of ``count`` in a list of ``total`` items."""
    if not 1 <= index <= count:
        raise ConfigError(f"shard {index}/{count}: the shard number counts from 1 to {count}")
    return (index - 1) * total // count, index * total // count


def shard_episodes(episodes: Sequence[T], index: int, count: int) -> list[T]:
    """The episodes of shard ``index`` (1-based) of ``count``: a contiguous block, order kept."""
    start, stop = shard_bounds(len(episodes), index, count)
    return list(episodes[start:stop])


def select_shard(episodes: Sequence[T], spec: str, *, source: str = "run.shard") -> list[T]:
    """``episodes`` restricted to the shard ``spec`` (``"I/N"``); all of them when ``spec`` is empty."""
    if not spec:
        return list(episodes)
    return shard_episodes(episodes, *parse_shard(spec, source=source))
