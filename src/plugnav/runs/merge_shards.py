"""Joining the run folders of ``--shard 1/N … N/N`` into one run folder (``plugnav merge``).

The shards must have been made with the same configuration (apart from the keys in
:data:`MERGE_IGNORED_KEYS`: the shard and how it was executed, not what was evaluated), hold disjoint
episodes, and together cover the whole episode list of that configuration (recomputed from its
episode source and limit). The merged folder is a run folder like any other — ``config.json``
without the shard, ``episodes.jsonl`` in the episode list's order, ``frames/``, ``summary.json`` —
so ``plugnav report`` and ``plugnav compare`` read it as they read a single run. For deterministic
agents its summary equals the unsharded run's, except the wall-clock figures in :data:`TIMING_KEYS`.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from plugnav.config import Config, diff_configs, flatten, from_dict
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.evaluation import load_run_episodes
from plugnav.eval.run_folder import (
    CONFIG_FILE,
    EPISODES_FILE,
    EXECUTION_KEYS,
    frames_dir,
    prepare_run_folder,
    read_config_document,
    read_records,
)
from plugnav.eval.run_summary import write_summary
from plugnav.eval.writers import video_path
from plugnav.folders import RUN, check_input, claim_output, folder_kind
from plugnav.scoring.records import EpisodeRecord

# What merge ignores when it compares the shards' configurations: the shard itself and how it was executed.
MERGE_IGNORED_KEYS = ("run.shard", *EXECUTION_KEYS)

# Summary fields measured with the wall clock (and model latency): they differ between any two runs.
TIMING_KEYS = ("wall_time_s", "s_per_step", "episodes_per_hour", "model_s_per_step")

MAX_LISTED_IDS = 50  # episode ids named in one error message before "… and N more"


def without_timing(summary: Mapping[str, Any]) -> dict[str, Any]:
    """``summary`` without :data:`TIMING_KEYS`: the part equal between equivalent runs of deterministic agents."""
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


def merge_runs(
    shard_dirs: Sequence[str | Path],
    out_dir: str | Path,
    *,
    command: Sequence[str] | None = None,
    label: str = "",
) -> dict[str, Any]:
    """Merge shard run folders into the run folder ``out_dir`` and return its summary.

    Args:
        shard_dirs: the shards' run folders, in any order.
        out_dir: the merged run folder; must not exist yet or hold no episodes.
        command: the command line stored in the merged ``config.json`` (default: ``sys.argv``).
        label: the merged run's name in tables and reports ("" = the folder's name).

    Raises:
        ConfigError: the shards' configurations differ (the keys and values are named).
        PlugnavError: episodes are duplicated across shards, missing, or not in the episode list
            (the ids and the shards are named); ``out_dir`` already holds a run.
    """
    shards = [Path(d) for d in shard_dirs]
    if not shards:
        raise ConfigError("merge: give at least one shard run folder")
    out = Path(out_dir)
    _check_out_dir(out, shards)
    documents = [read_config_document(shard)["config"] for shard in shards]
    _check_same_configuration(shards, documents)
    config = _unsharded(from_dict(documents[0], source=str(shards[0] / CONFIG_FILE)))
    episodes = load_run_episodes(config)
    held = {shard: read_records(shard) for shard in shards}
    _check_coverage(config, [e.episode_id for e in episodes], held)

    position = {e.episode_id: i for i, e in enumerate(episodes)}
    located = [(record, shard) for shard, records in held.items() for record in records]
    located.sort(key=lambda item: position[item[0].episode_id])
    prepare_run_folder(out, config, command, label=label)
    _write_records(out, [dataclasses.replace(r, index=position[r.episode_id]) for r, _ in located])
    for record, shard in located:
        _copy_frames(frames_dir(shard, record.episode_id), frames_dir(out, record.episode_id))
        video = video_path(shard, record.episode_id)
        if video.exists():
            video_path(out, record.episode_id).parent.mkdir(parents=True, exist_ok=True)
            _link_or_copy(str(video), str(video_path(out, record.episode_id)))
    return write_summary(out)


def _unsharded(config: Config) -> Config:
    return dataclasses.replace(config, run=dataclasses.replace(config.run, shard=""))


def _check_out_dir(out: Path, shards: Sequence[Path]) -> None:
    resolved = out.resolve()
    if any(shard.resolve() == resolved for shard in shards):
        raise ConfigError(f"merge: --out {out} is one of the shards; write the merged run to a new folder")
    for shard in shards:
        check_input(shard, (RUN,), flag="merge: shard")
    episodes = out / EPISODES_FILE
    if folder_kind(out) == RUN and episodes.exists() and episodes.stat().st_size > 0:
        raise PlugnavError(f"merge: {episodes} already holds episodes; choose a new --out folder or remove it")
    claim_output(out, RUN)


def _check_same_configuration(shards: Sequence[Path], documents: Sequence[Mapping[str, Any]]) -> None:
    reference = flatten(documents[0])
    problems = []
    for shard, document in zip(shards[1:], documents[1:], strict=True):
        values = flatten(document)
        differing = [k for k in diff_configs(documents[0], document) if k not in MERGE_IGNORED_KEYS]
        if differing:
            changes = "; ".join(f"{k}: {reference.get(k)!r} vs {values.get(k)!r}" for k in differing)
            problems.append(f"{shards[0]} and {shard} differ in {len(differing)} key(s): {changes}")
    if problems:
        raise ConfigError(
            "merge: the shards were not made with the same configuration, so their episodes do not form one run ("
            + " | ".join(problems)
            + ")"
        )


def _check_coverage(config: Config, expected: Sequence[str], held: Mapping[Path, Sequence[EpisodeRecord]]) -> None:
    holders: dict[str, list[Path]] = {}
    for shard, records in held.items():
        for record in records:
            holders.setdefault(record.episode_id, []).append(shard)
    known = set(expected)
    duplicated = [i for i in expected if len(holders.get(i, ())) > 1]
    missing = [i for i in expected if i not in holders]
    unknown = sorted(i for i in holders if i not in known)
    source = f"{config.run.episodes}" + (f" (limit {config.run.limit})" if config.run.limit else "")
    problems = []
    if duplicated:
        listed = [f"{i} (in {', '.join(map(str, holders[i]))})" for i in duplicated]
        problems.append(f"{len(duplicated)} episode(s) are in more than one shard: {_listing(listed)}")
    if missing:
        problems.append(
            f"{len(missing)} of the {len(expected)} episode(s) of {source} are in no shard: {_listing(missing)}"
            " (run or resume the shard that holds them)"
        )
    if unknown:
        listed = [f"{i} (in {', '.join(map(str, holders[i]))})" for i in unknown]
        problems.append(f"{len(unknown)} recorded episode(s) are not in {source}: {_listing(listed)}")
    if problems:
        raise PlugnavError("merge: the shards do not cover the episodes exactly once: " + "; ".join(problems))


def _listing(items: Sequence[str]) -> str:
    shown = ", ".join(items[:MAX_LISTED_IDS])
    return shown + (f" … and {len(items) - MAX_LISTED_IDS} more" if len(items) > MAX_LISTED_IDS else "")


def _write_records(out: Path, records: Sequence[EpisodeRecord]) -> None:
    # One write and one rename: a merge cut short leaves no half-written episodes.jsonl behind.
    path = out / EPISODES_FILE
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as f:
        f.writelines(record.to_json() + "\n" for record in records)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _copy_frames(source: Path, target: Path) -> None:
    """Hard-link the episode's frames (a copy where links are not possible, e.g. across file systems)."""
    if source.is_dir():
        shutil.copytree(source, target, copy_function=_link_or_copy, dirs_exist_ok=True)


def _link_or_copy(source: str, target: str) -> None:
    try:
        os.link(source, target)
    except OSError:
        shutil.copy2(source, target)
