"""VLN-CE's episode metrics as pure functions of a recorded path, and their aggregate over a run.

Definitions (VLN-CE's, checked against ``shared/metric_vectors.json``):

* path_length (TL): Euclidean sum of consecutive moves; turns and stop add nothing.
* distance_to_goal (NE): ``distance(final position, goal)``.
* success (SR): STOP was called and distance_to_goal < success_distance (strictly).
* spl: success * shortest / max(shortest, path_length).
* oracle_success (OS): some position on the path, the start included, is within success_distance.
* ndtw: exp(-DTW(path, reference) / (len(reference) * d_th)) on Euclidean point distances, d_th = 3.0,
  consecutive duplicate positions dropped from the path first; sdtw = success * ndtw. DTW is exact by
  default; ``dtw="fastdtw"`` computes it as VLN-CE does by default (PyPI ``fastdtw``, radius 1), which
  is never below the exact distance, so its nDTW is never above the exact one.

A goal that cannot be reached (``distance`` returns ``inf`` or NaN) never makes a record non-finite:
success, oracle success and spl count it as a failure, and distance_to_goal falls back to the
straight-line distance, so run means stay finite.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from itertools import pairwise
from typing import Literal

import numpy as np

from plugnav._optional import require
from plugnav.core import Point

DistanceFn = Callable[[Point, Point], float]
"""Distance in metres between two positions; the simulator's geodesic, or Euclidean."""

NDTW_THRESHOLD_M = 3.0  # d_th of nDTW, VLN-CE's success distance
FASTDTW_RADIUS = 1  # fastdtw's default, which VLN-CE's NDTW measure keeps (it passes only dist=)
DTW_METHODS = ("exact", "fastdtw")  # metrics.dtw

DtwMethod = Literal["exact", "fastdtw"]
DEFAULT_SUCCESS_DISTANCE = 3.0  # metres; VLN-CE and Duan and Tang (habitat-lab's own default is 0.2)
WILSON_Z = 1.959963984540054  # standard normal quantile for a two-sided 95% interval

METRIC_KEYS: tuple[str, ...] = (
    "path_length",
    "distance_to_goal",
    "success",
    "spl",
    "oracle_success",
    "ndtw",
    "sdtw",
)
"""The keys of an ``episode_metrics`` record, in reporting order."""


def euclidean(a: Sequence[float], b: Sequence[float]) -> float:
    """Straight-line distance between two points in metres."""
    return math.dist(a, b)


def path_length(path: Sequence[Point]) -> float:
    """Sum of the Euclidean lengths of consecutive moves (TL)."""
    return math.fsum(math.dist(a, b) for a, b in pairwise(path))


def drop_consecutive_duplicates(path: Sequence[Point]) -> list[Point]:
    """The path without positions equal to the one before (turns and stop do not move the agent)."""
    kept: list[Point] = []
    for point in path:
        if not kept or tuple(point) != tuple(kept[-1]):
            kept.append(point)
    return kept


def dtw_distance(a: Sequence[Point], b: Sequence[Point]) -> float:
    """Exact dynamic time warping distance with Euclidean point costs (steps: right, down, diagonal).

    O(len(a) * len(b)) time; the table is filled one anti-diagonal at a time with numpy, so each cell
    is computed with the same arithmetic as the textbook double loop (bit-identical results).
    """
    pa = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    pb = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    n, m = len(pa), len(pb)
    if n == 0 or m == 0:
        raise ValueError(f"DTW needs two non-empty sequences, got lengths {n} and {m}")
    cost = np.sqrt(((pa[:, None, :] - pb[None, :, :]) ** 2).sum(axis=-1))  # (n, m) metres
    flipped = cost[:, ::-1]  # its diagonals are cost's anti-diagonals, read as views
    # last[i + 1]: DTW of a[: i + 1] and b[: j + 1] for the cell (i, j) of the previous anti-diagonal;
    # before: the one before that. Index 0 stands for row -1 (a's empty prefix); inf marks cells off the
    # table, and the empty-empty prefix (row -1, column -1) costs 0.
    before = np.full(n + 1, np.inf)
    before[0] = 0.0
    last = np.full(n + 1, np.inf)
    for s in range(n + m - 1):  # cells (i, j) with i + j == s, 0-based
        lo, hi = max(0, s - m + 1), min(n - 1, s)
        current = np.full(n + 1, np.inf)
        best = np.minimum(np.minimum(last[lo : hi + 1], last[lo + 1 : hi + 2]), before[lo : hi + 1])
        current[lo + 1 : hi + 2] = np.diagonal(flipped, m - 1 - s) + best
        before, last = last, current
    return float(last[n])


def fastdtw_distance(a: Sequence[Point], b: Sequence[Point], *, radius: int = FASTDTW_RADIUS) -> float:
    """DTW distance as VLN-CE computes it by default: ``fastdtw(a, b, radius=1, dist=euclidean)`` (PyPI ``fastdtw``).

    An approximation from above: never below :func:`dtw_distance`.

    Raises:
        MissingDependency: the ``fastdtw`` package is not installed.
    """
    fastdtw = require("fastdtw", feature="metrics.dtw = fastdtw", hint="pip install fastdtw  (or 'plugnav[habitat]')")
    pa = [tuple(float(v) for v in p) for p in a]
    pb = [tuple(float(v) for v in p) for p in b]
    if not pa or not pb:
        raise ValueError(f"DTW needs two non-empty sequences, got lengths {len(pa)} and {len(pb)}")
    distance, _ = fastdtw.fastdtw(pa, pb, radius=radius, dist=euclidean)
    return float(distance)


def ndtw(
    path: Sequence[Point],
    reference: Sequence[Point],
    *,
    threshold: float = NDTW_THRESHOLD_M,
    dtw: DtwMethod = "exact",
) -> float:
    """Normalised DTW in (0, 1]: exp(-DTW(path, reference) / (len(reference) * threshold)).

    Consecutive duplicates are dropped from ``path`` (not from ``reference``: its length is the
    normaliser, as in VLN-CE). ``dtw``: ``"exact"`` or ``"fastdtw"`` (VLN-CE's default).
    """
    if len(reference) == 0:
        raise ValueError("nDTW needs a non-empty reference path")
    positions = drop_consecutive_duplicates(path)
    if dtw == "exact":
        distance = dtw_distance(positions, reference)
    elif dtw == "fastdtw":
        distance = fastdtw_distance(positions, reference)
    else:
        raise ValueError(f"dtw: expected one of {', '.join(DTW_METHODS)}, got {dtw!r}")
    return math.exp(-distance / (len(reference) * threshold))


def spl(success: float, shortest: float, length: float) -> float:
    """Success weighted by path length; 0 when the shortest distance is not finite.

    A start already at the goal (shortest 0) that stops without moving scores its success.
    """
    if not math.isfinite(shortest) or success == 0.0:
        return 0.0
    longest = max(shortest, length)
    return success if longest == 0.0 else success * shortest / longest


def episode_metrics(
    path: Sequence[Point],
    goal: Point,
    stop_called: bool,
    reference: Sequence[Point],
    *,
    distance: DistanceFn | None = None,
    shortest_distance: float | None = None,
    success_distance: float = DEFAULT_SUCCESS_DISTANCE,
    dtw: DtwMethod = "exact",
) -> dict[str, float]:
    """VLN-CE's metrics of one episode.

    Args:
        path: the agent's positions after each step, the start first (at least the start).
        goal: the goal position.
        stop_called: the agent chose STOP (reaching the step limit is not a stop).
        reference: the path nDTW compares with: the dense ``gt_locations`` where known, else the
            sparse reference path.
        distance: geodesic distance of the scene; Euclidean when ``None``.
        shortest_distance: start -> goal geodesic for SPL (recomputed at reset, not the file's
            ``info.geodesic_distance``); computed with ``distance`` when ``None``.
        success_distance: metres; success needs distance_to_goal strictly below it.
        dtw: how nDTW's DTW is computed: ``"exact"`` or ``"fastdtw"`` (VLN-CE's default, see :func:`ndtw`).

    Returns:
        exactly the keys of ``METRIC_KEYS``, each a finite float.
    """
    if len(path) == 0:
        raise ValueError("the path needs at least the start position")
    measure = euclidean if distance is None else distance
    positions = drop_consecutive_duplicates(path)
    final_distance = float(measure(positions[-1], goal))
    reached = math.isfinite(final_distance) and final_distance < success_distance
    success = 1.0 if stop_called and reached else 0.0
    oracle = any(_within(float(measure(p, goal)), success_distance) for p in positions)
    shortest = float(measure(positions[0], goal)) if shortest_distance is None else float(shortest_distance)
    length = path_length(positions)
    trajectory_ndtw = ndtw(positions, reference, dtw=dtw)
    return {
        "path_length": length,
        "distance_to_goal": final_distance if math.isfinite(final_distance) else euclidean(positions[-1], goal),
        "success": success,
        "spl": spl(success, shortest, length),
        "oracle_success": 1.0 if oracle else 0.0,
        "ndtw": trajectory_ndtw,
        "sdtw": success * trajectory_ndtw,
    }


def _within(value: float, radius: float) -> bool:
    return math.isfinite(value) and value < radius


def wilson_interval(successes: float, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (default: 95%); ``(0, 1)`` when ``n == 0``.

    Unlike the normal approximation it stays inside [0, 1] and is honest for few episodes:
    1 success in 20 episodes gives about 0.9%-23.6%.
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # At 0 (or n) successes the bound is exactly 0 (or 1); rounding would leave about 1e-17.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return (low, high)


def aggregate(
    per_episode: Sequence[Mapping[str, float]], *, keys: Sequence[str] = METRIC_KEYS
) -> dict[str, float | int | list[float] | None]:
    """Means over episodes of each of ``keys``, the episode count and a 95% Wilson interval on success.

    Returns:
        ``{key: mean for key in keys, "episodes": n, "sr_ci95": [low, high]}``; with no episodes the
        means are ``None`` and the interval is ``[0.0, 1.0]``.

    Raises:
        ValueError: a record lacks ``success`` or one of ``keys`` (its index is named).
    """
    required = [*keys, "success"] if "success" not in keys else list(keys)
    for index, record in enumerate(per_episode):
        absent = [key for key in required if key not in record]
        if absent:
            raise ValueError(f"episode record #{index} lacks the metric(s) {', '.join(absent)}")
    n = len(per_episode)
    summary: dict[str, float | int | list[float] | None] = {
        key: (math.fsum(float(record[key]) for record in per_episode) / n if n else None) for key in keys
    }
    summary["episodes"] = n
    successes = math.fsum(float(record["success"]) for record in per_episode)
    summary["sr_ci95"] = list(wilson_interval(successes, n))
    return summary
