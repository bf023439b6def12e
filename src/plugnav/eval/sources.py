"""Where episodes come from: an R2R VLN-CE file on disk, or ``embedded:SPLIT[:COUNT]`` houses."""

from __future__ import annotations

from pathlib import Path

from plugnav.core import Episode
from plugnav.errors import ConfigError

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
