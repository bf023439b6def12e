"""Where a run succeeds and how it fails: metrics per scene, per instruction length and per path length, and a
failure taxonomy. Pure functions of the records, written into ``summary.json`` under ``breakdowns``.

Failure classes, tested in this order, so each failed episode lands in exactly one:

* ``error``: the episode ended in an error;
* ``never_moved``: the path has length 0 (stopped at once, or every move was blocked);
* ``missed_stop``: the agent came within the success distance at some point but ended outside it;
* ``ran_out_of_steps``: the step limit ended it, never having been within the success distance;
* ``wrong_direction``: it stopped no closer to the goal than it started;
* ``stopped_early``: it stopped closer than it started but outside the success distance, never having been within.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from itertools import pairwise
from typing import Any

from plugnav.scoring.metrics import aggregate
from plugnav.scoring.records import END_ERROR, END_MAX_STEPS, EpisodeRecord

BREAKDOWN_KEYS = ("success", "spl", "oracle_success", "ndtw", "distance_to_goal", "path_length")
INSTRUCTION_WORD_BUCKETS = (15, 30, 50)  # word-count edges; R2R's instructions mostly fall in 15-50
PATH_LENGTH_BUCKETS_M = (5.0, 10.0, 15.0)  # metres of the shortest path; R2R-CE's mean is about 9.5 m
FAILURE_CLASSES = ("error", "never_moved", "missed_stop", "ran_out_of_steps", "wrong_direction", "stopped_early")


def bucket_label(value: float, edges: Sequence[float], unit: str) -> str:
    """``"<15 words"``, ``"15-30 words"``, ..., ``">=50 words"`` for ``value`` against increasing ``edges``."""
    if value < edges[0]:
        return f"<{edges[0]:g} {unit}"
    for low, high in pairwise(edges):
        if value < high:
            return f"{low:g}-{high:g} {unit}"
    return f">={edges[-1]:g} {unit}"


def _bucket_order(edges: Sequence[float], unit: str) -> list[str]:
    labels = [f"<{edges[0]:g} {unit}"] + [f"{low:g}-{high:g} {unit}" for low, high in pairwise(edges)]
    return [*labels, f">={edges[-1]:g} {unit}"]


def reference_length(record: EpisodeRecord) -> float | None:
    """The episode's shortest-path length (m): the geodesic at reset, else the reference path's length."""
    if record.shortest_distance is not None and math.isfinite(record.shortest_distance):
        return record.shortest_distance
    path = record.gt_locations or record.reference_path
    return math.fsum(math.dist(a, b) for a, b in pairwise(path)) if len(path) > 1 else None


def failure_class(record: EpisodeRecord) -> str | None:
    """The record's failure class (see the module docstring); ``None`` for a success or an unscored episode."""
    metrics = record.metrics
    if not metrics or metrics.get("success", 0.0) > 0:
        return None
    if record.end_reason == END_ERROR:
        return "error"
    if metrics.get("path_length", 0.0) <= 0.0:
        return "never_moved"
    if metrics.get("oracle_success", 0.0) > 0:
        return "missed_stop"
    if record.end_reason == END_MAX_STEPS:
        return "ran_out_of_steps"
    start = record.distances[0] if record.distances else None
    final = metrics.get("distance_to_goal", math.inf)
    if start is None or final >= start:
        return "wrong_direction"
    return "stopped_early"


def _group(records: Sequence[EpisodeRecord], key: Any, order: Sequence[str] | None = None) -> dict[str, Any]:
    groups: dict[str, list[EpisodeRecord]] = defaultdict(list)
    for record in records:
        label = key(record)
        if label is not None:
            groups[label].append(record)
    names = [name for name in order if name in groups] if order is not None else sorted(groups)
    return {name: aggregate([dict(r.metrics) for r in groups[name]], keys=BREAKDOWN_KEYS) for name in names}


def breakdowns(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """``{"scene", "instruction_words", "path_length", "failures"}`` (and ``"language"`` for RxR-CE runs); groups
    hold ``aggregate`` of their episodes.

    Only episodes with metrics (a goal was known) are counted.
    """
    scored = [r for r in records if r.metrics]
    word_order = _bucket_order(INSTRUCTION_WORD_BUCKETS, "words")
    path_order = _bucket_order(PATH_LENGTH_BUCKETS_M, "m")

    def path_bucket(record: EpisodeRecord) -> str | None:
        length = reference_length(record)
        return None if length is None else bucket_label(length, PATH_LENGTH_BUCKETS_M, "m")

    failures: Counter[str] = Counter(c for c in map(failure_class, scored) if c is not None)
    by_language = {"language": _group(scored, lambda r: r.language)} if any(r.language for r in scored) else {}
    return {
        **by_language,  # RxR-CE runs
        "scene": _group(scored, lambda r: r.scene_id),
        "instruction_words": _group(
            scored, lambda r: bucket_label(len(r.instruction.split()), INSTRUCTION_WORD_BUCKETS, "words"), word_order
        ),
        "path_length": _group(scored, path_bucket, path_order),
        "failures": {
            "episodes": len(scored),
            "successes": sum(1 for r in scored if r.metrics.get("success", 0.0) > 0),
            **{name: failures.get(name, 0) for name in FAILURE_CLASSES},
        },
    }


def breakdown_rows(group: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per group for a table: name, episodes, SR, SPL, nDTW, NE (fractions and metres as they are)."""
    return [
        {
            "name": name,
            "episodes": values["episodes"],
            "success": values["success"],
            "spl": values["spl"],
            "ndtw": values["ndtw"],
            "distance_to_goal": values["distance_to_goal"],
        }
        for name, values in group.items()
    ]
