"""Splitting one evaluation into N shards (``--shard I/N``), e.g. one per job of a SLURM array.

Shard ``I`` of ``N`` is the ``I``-th of ``N`` contiguous blocks of the episode list, in list order;
block sizes differ by at most one. Contiguous blocks (rather than round-robin) keep the episodes of
a scene together, as R2R files list them, so a backend that loads scenes (Habitat) reloads fewer.
Every episode is in exactly one shard, whatever ``N``; :mod:`plugnav.eval.merge` joins the shards'
run folders back into one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

from plugnav.errors import ConfigError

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
