"""Paired statistics for two runs over the same episodes, from ``scipy.stats``: BCa bootstrap intervals and
McNemar's exact test.

With 20-100 episodes most differences between two agents are noise; pairing by episode removes the
episode-difficulty variance both runs share, so these numbers are much tighter than two separate intervals.
A sample with no variation (every episode 0, or every episode 1) has no BCa interval (its acceleration is
0/0): a binary one then gets the exact Clopper-Pearson interval (``scipy.stats.binomtest``), named as such.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

BOOTSTRAP_SAMPLES = 10_000  # resamples of the episode set; the interval's ends move by < 0.5 points between seeds
BOOTSTRAP_SEED = 0  # fixed, so one pair of runs always prints the same interval
CONFIDENCE = 0.95

BCA = "BCa bootstrap"
PERCENTILE = "percentile bootstrap"  # where BCa is undefined for a sample that still varies
EXACT = "exact (Clopper-Pearson)"  # a binary sample with no variation
CONSTANT = "constant"  # a non-binary sample with no variation: the interval is the value itself


@dataclass(frozen=True)
class PairedDifference:
    """``mean(b - a)`` over paired episodes with its interval and how the interval was made (``method``)."""

    mean: float
    low: float
    high: float
    pairs: int
    method: str = BCA

    @property
    def excludes_zero(self) -> bool:
        return self.low > 0.0 or self.high < 0.0


def exact_proportion_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a proportion, ``successes`` of ``n`` (``n`` >= 1)."""
    ci = stats.binomtest(successes, n).proportion_ci(confidence_level=confidence, method="exact")
    return (float(ci.low), float(ci.high))


def _bootstrap(values: np.ndarray, samples: int, seed: int, confidence: float, method: str) -> tuple[float, float]:
    with warnings.catch_warnings():  # a degenerate sample warns and returns NaN: the caller falls back
        warnings.simplefilter("ignore")
        result = stats.bootstrap(
            (values,),
            np.mean,
            n_resamples=samples,
            confidence_level=confidence,
            method=method,
            rng=np.random.default_rng(seed),
        )
    return (float(result.confidence_interval.low), float(result.confidence_interval.high))


def _binary(values: np.ndarray) -> bool:
    return bool(np.all((values == 0.0) | (values == 1.0)))


def _interval(values: np.ndarray, samples: int, seed: int, confidence: float, *, kind: str) -> tuple[float, float, str]:
    """(low, high, method) of the mean of ``values``.

    ``kind``: ``"difference"`` (paired differences of 0/1 outcomes), ``"proportion"`` (0/1 outcomes) or ``"other"``.
    """
    if np.all(values == values[0]):
        value, n = float(values[0]), len(values)
        if kind == "difference" and value == 0.0:
            # No discordant episode: |difference| <= the discordant share, whose exact upper bound is this.
            bound = exact_proportion_interval(0, n, confidence)[1]
            return (-bound, bound, EXACT)
        if kind in ("difference", "proportion"):
            low, high = exact_proportion_interval(n if abs(value) == 1.0 else 0, n, confidence)
            return ((low, high) if value >= 0.0 else (-high, -low)) + (EXACT,)
        return (value, value, CONSTANT)
    low, high = _bootstrap(values, samples, seed, confidence, "BCa")
    if np.isfinite(low) and np.isfinite(high):
        return (low, high, BCA)
    low, high = _bootstrap(values, samples, seed, confidence, "percentile")
    return (low, high, PERCENTILE)


def paired_bootstrap(
    a: Sequence[float],
    b: Sequence[float],
    *,
    samples: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> PairedDifference:
    """The mean paired difference ``b - a`` and its BCa bootstrap interval (episodes resampled).

    Where every difference is the same, the interval is exact for binary outcomes (see the module docstring).

    Raises:
        ValueError: the sequences differ in length or are empty.
    """
    if len(a) != len(b):
        raise ValueError(f"paired values need equal lengths; got {len(a)} and {len(b)}")
    if not a:
        raise ValueError("paired values need at least one episode")
    first, second = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    diff = second - first
    kind = "difference" if _binary(first) and _binary(second) else "other"
    low, high, method = _interval(diff, samples, seed, confidence, kind=kind)
    return PairedDifference(float(diff.mean()), low, high, len(diff), method)


@dataclass(frozen=True)
class McNemar:
    """McNemar's exact test on paired binary outcomes (success of run A vs run B per episode)."""

    only_a: int  # episodes A solved and B did not
    only_b: int  # episodes B solved and A did not
    p_value: float  # two-sided exact binomial p-value; 1.0 when no episode is discordant


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> McNemar:
    """Two-sided exact McNemar test: the discordant pairs against Binomial(n, 1/2) (``scipy.stats.binomtest``).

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
    return McNemar(only_a, only_b, float(stats.binomtest(only_b, n, 0.5).pvalue))


def mean_interval(
    values: Sequence[float],
    *,
    samples: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> tuple[float, float, str] | None:
    """(low, high, method) of the mean of ``values``: BCa bootstrap, exact for a binary sample with no variation."""
    if not values:
        return None
    data = np.asarray(values, dtype=np.float64)
    return _interval(data, samples, seed, confidence, kind="proportion" if _binary(data) else "other")


def bootstrap_mean_interval(
    values: Sequence[float],
    *,
    samples: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> tuple[float, float] | None:
    """The interval of :func:`mean_interval` without its method; ``None`` without values."""
    found = mean_interval(values, samples=samples, seed=seed, confidence=confidence)
    return None if found is None else (found[0], found[1])
