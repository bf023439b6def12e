"""What ``plugnav episodes info`` prints: counts, scenes, geodesic distances and instruction lengths of a file."""

from __future__ import annotations

import statistics
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

from plugnav.core import Episode
from plugnav.data.r2r import PathLike


def summarize_episodes(episodes: Sequence[Episode]) -> dict[str, Any]:
    """Count, scenes and the spread of geodesic distance and instruction length.

    Returns:
        ``{"count": int, "scenes": {scene_id: count} (sorted by scene_id),
        "geodesic_distance": {"count", "mean", "min", "max"} or None (from ``info.geodesic_distance``,
        episodes without it skipped), "instruction_words": {"mean", "min", "max"} or None}``.
    """
    scenes = Counter(episode.scene_id for episode in episodes)
    geodesic = [e.geodesic_distance for e in episodes if e.geodesic_distance is not None]
    words = [len(e.instruction_text.split()) for e in episodes]
    languages = Counter(e.language for e in episodes if e.language is not None)
    return {
        "count": len(episodes),
        "scenes": dict(sorted(scenes.items())),
        "geodesic_distance": _spread(geodesic) | {"count": len(geodesic)} if geodesic else None,
        "instruction_words": _spread(words) | _percentiles(words) if words else None,
        "languages": dict(sorted(languages.items())),
        "without_goal": sum(1 for e in episodes if not e.has_goal),
    }


R2R_INSTRUCTION_WORDS = {"mean": 26.1, "median": 24, "p10": 14, "p90": 41}
"""R2R val_unseen's instruction lengths, counted by whitespace (2,349 instructions), for comparison."""


def _spread(values: Sequence[float]) -> dict[str, float]:
    return {"mean": statistics.fmean(values), "min": min(values), "max": max(values)}


def _percentiles(values: Sequence[float]) -> dict[str, float]:
    ordered = sorted(values)

    def at(q: float) -> float:
        return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]

    return {"median": statistics.median(ordered), "p10": at(0.1), "p90": at(0.9)}


def format_summary(path: PathLike, summary: Mapping[str, Any]) -> str:
    """The text ``plugnav episodes info`` prints for a ``summarize_episodes`` result."""
    lines = [f"file: {path}", f"episodes: {summary['count']}", f"scenes: {len(summary['scenes'])}"]
    width = max((len(scene) for scene in summary["scenes"]), default=0)
    lines += [f"  {scene:<{width}}  {count}" for scene, count in summary["scenes"].items()]
    geodesic, words, r2r = summary["geodesic_distance"], summary["instruction_words"], R2R_INSTRUCTION_WORDS
    lines.append(
        "geodesic distance (m): not in the file"
        if geodesic is None
        else f"geodesic distance (m): mean {geodesic['mean']:.2f}, range {geodesic['min']:.2f} - "
        f"{geodesic['max']:.2f} ({geodesic['count']} episodes)"
    )
    lines += (
        ["instruction length (words): no episodes"]
        if words is None
        else [
            f"instruction length (words): mean {words['mean']:.1f}, median {words['median']:g}, "
            f"10th-90th percentile {words['p10']:g} - {words['p90']:g}, range {words['min']} - {words['max']}",
            f"  R2R val_unseen for comparison: mean {r2r['mean']}, median {r2r['median']}, "
            f"10th-90th percentile {r2r['p10']} - {r2r['p90']}",
        ]
    )
    if summary.get("languages"):
        lines.append("languages: " + ", ".join(f"{k} {v}" for k, v in summary["languages"].items()))
    if summary.get("without_goal"):
        lines.append(f"episodes without a goal (test split): {summary['without_goal']}")
    return "\n".join(lines)
