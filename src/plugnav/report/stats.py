"""Paired statistics for two runs over the same episodes: a bootstrap interval and McNemar's exact test.

With 20-100 episodes most differences between two agents are noise; pairing by episode removes the
episode-difficulty variance both runs share, so these numbers are much tighter than two separate intervals.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

BOOTSTRAP_SAMPLES = 10_000  # resamples of the episode set; the interval's ends move by < 0.5 points between seeds
BOOTSTRAP_SEED = 0  # fixed, so one pair of runs always prints the same interval
CONFIDENCE = 0.95


@dataclass(frozen=True)
class PairedDifference:
    """``mean(b - a)`` over paired episodes with a percentile bootstrap interval."""

    mean: float
    low: float
    high: float
    pairs: int

    @property
    def excludes_zero(self) -> bool:
        return self.low > 0.0 or self.high < 0.0


def paired_bootstrap(
    a: Sequence[float],
    b: Sequence[float],
    *,
    samples: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> PairedDifference:
    """The mean paired difference ``b - a`` and its percentile bootstrap interval (episodes resampled).

    Raises:
        ValueError: the sequences differ in length or are empty.
    """
    if len(a) != len(b):
        raise ValueError(f"paired values need equal lengths; got {len(a)} and {len(b)}")
    if not a:
        raise ValueError("paired values need at least one episode")
    diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(diff), size=(samples, len(diff)))
    means = diff[picks].mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return PairedDifference(float(diff.mean()), float(low), float(high), len(diff))


@dataclass(frozen=True)
class McNemar:
    """McNemar's exact test on paired binary outcomes (success of run A vs run B per episode)."""

    only_a: int  # episodes A solved and B did not
    only_b: int  # episodes B solved and A did not
    p_value: float  # two-sided exact binomial p-value; 1.0 when no episode is discordant


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> McNemar:
    """Two-sided exact McNemar test: the discordant pairs against Binomial(n, 1/2).

    Raises:
        ValueError: the sequences differ in length.
    """
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need equal lengths; got {len(a)} and {len(b)}")
    only_a = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    only_b = sum(1 for x, y in zip(a, b, strict=True) if y and not x)
    n = only_a + only_b
    if n == 0:
        return McNemar(0, 0, 1.0)
    k = min(only_a, only_b)
    tail = math.fsum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return McNemar(only_a, only_b, min(1.0, 2.0 * tail))


def bootstrap_mean_interval(
    values: Sequence[float],
    *,
    samples: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean of ``values`` (episodes resampled); ``None`` without values."""
    if not values:
        return None
    data = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = data[rng.integers(0, len(data), size=(samples, len(data)))].mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return (float(low), float(high))
