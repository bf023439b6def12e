"""The scipy statistics against the hand-written ones they replaced, on the paired-comparison fixtures.

McNemar's p-values are identical; intervals differ only where BCa differs from the percentile bootstrap
(0-5 points here, 25 at one end of an 8-pair sample) and where the sample does not vary (exact instead of a point).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plugnav.report.stats import BCA, EXACT, mcnemar_exact, mean_interval, paired_bootstrap

FIXTURES = [  # (a, b): the samples of tests/unit/test_paired.py and an SR-like pair of 100 episodes
    ([0.0] * 10 + [1.0] * 10, [1.0] * 15 + [0.0] * 5),
    ([0.1, 0.5, 0.9, 0.3], [0.4, 0.2, 1.0, 0.8]),
    ([0.0] * 10 + [1.0] * 5, [1.0] * 15),
    ([1.0] * 3 + [0.0] * 5, [0.0] * 3 + [1.0] * 5),
    (
        list(np.random.default_rng(1).integers(0, 2, 100).astype(float)),
        list(np.random.default_rng(2).integers(0, 2, 100).astype(float)),
    ),
]


def _old_percentile(a, b, samples=10_000, seed=0):
    diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    means = diff[np.random.default_rng(seed).integers(0, len(diff), size=(samples, len(diff)))].mean(axis=1)
    low, high = np.quantile(means, [0.025, 0.975])
    return float(low), float(high)


def _old_mcnemar(a, b):
    only_a = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    only_b = sum(1 for x, y in zip(a, b, strict=True) if y and not x)
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    return min(1.0, 2.0 * math.fsum(math.comb(n, i) for i in range(k + 1)) / 2.0**n)


@pytest.mark.parametrize(("a", "b"), FIXTURES)
def test_mcnemar_p_values_are_the_hand_written_ones(a, b) -> None:
    assert mcnemar_exact([x > 0 for x in a], [y > 0 for y in b]).p_value == pytest.approx(_old_mcnemar(a, b), rel=1e-12)


@pytest.mark.parametrize(("a", "b"), FIXTURES)
def test_bca_intervals_stay_within_a_few_points_of_the_percentile_ones(a, b) -> None:
    new = paired_bootstrap(a, b)
    low, high = _old_percentile(a, b)
    assert new.method == BCA
    assert new.mean == pytest.approx(float(np.mean(np.subtract(b, a))))
    # Measured: 0-5 points at n = 4-100, 25 points at the upper end of the 8-pair sample (BCa's skew correction).
    tolerance = 2.0 / len(a) + 1e-9  # two episodes' worth of the mean
    assert abs(new.low - low) <= tolerance and abs(new.high - high) <= tolerance
    assert new.low <= new.mean <= new.high


def test_a_degenerate_sample_replaces_the_old_point_interval_by_the_exact_one() -> None:
    a, b = [0.0] * 10, [1.0] * 10
    assert _old_percentile(a, b) == (1.0, 1.0)
    new = paired_bootstrap(a, b)
    assert new.method == EXACT and new.low == pytest.approx(0.025 ** (1 / 10)) and new.high == 1.0
    assert mean_interval([1.0] * 10)[:2] == pytest.approx((new.low, 1.0))
