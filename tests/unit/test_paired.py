"""Paired comparison: bootstrap intervals, McNemar's exact test, pairing by episode id."""

from __future__ import annotations

import math

import pytest
from tests.unit.runner_doubles import GoalSeekingAgent, PlaneSimulator, ScriptedAgent, make_episode

from plugnav.config import Config, RunConfig, SimConfig
from plugnav.core import Action
from plugnav.eval.components import Components
from plugnav.eval.evaluation import evaluate
from plugnav.report.paired import compare_pairs, format_paired, paired_comparison
from plugnav.report.stats import BCA, CONSTANT, EXACT, mcnemar_exact, mean_interval, paired_bootstrap
from plugnav.testing import PLANE_BACKEND


def test_identical_binary_runs_get_the_exact_interval_of_no_discordant_episode() -> None:
    d = paired_bootstrap([0.0, 1.0, 1.0, 0.0], [0.0, 1.0, 1.0, 0.0])
    bound = 1.0 - 0.025 ** (1 / 4)  # Clopper-Pearson upper bound of 0 discordant of 4
    assert (d.mean, d.pairs, d.method) == (0.0, 4, EXACT)
    assert (d.low, d.high) == pytest.approx((-bound, bound))
    assert not d.excludes_zero
    constant = paired_bootstrap([1.5, 2.5], [2.0, 3.0])  # not binary: the value itself
    assert (constant.low, constant.high, constant.method) == (0.5, 0.5, CONSTANT)
    same = paired_bootstrap([0.3, 0.5], [0.3, 0.5])  # equal non-binary values (nDTW, NE): no exact interval
    assert (same.low, same.high, same.method) == (0.0, 0.0, CONSTANT)


def test_a_sample_without_variation_gets_an_exact_interval_where_bca_gives_nan() -> None:
    assert mean_interval([1.0] * 20) == pytest.approx((0.025 ** (1 / 20), 1.0, EXACT))
    low, high, method = mean_interval([0.0] * 20)
    assert (low, method) == (0.0, EXACT) and high == pytest.approx(1 - 0.025 ** (1 / 20))
    assert mean_interval([0.0, 1.0] * 10)[2] == BCA


def test_bootstrap_interval_contains_the_mean_and_shrinks_with_more_episodes() -> None:
    a = [0.0] * 10 + [1.0] * 10
    b = [1.0] * 15 + [0.0] * 5
    small = paired_bootstrap(a, b)
    large = paired_bootstrap(a * 10, b * 10)
    assert small.low <= small.mean <= small.high
    assert small.mean == pytest.approx(large.mean)
    assert (large.high - large.low) < (small.high - small.low)


def test_bootstrap_is_seeded() -> None:
    a, b = [0.1, 0.5, 0.9, 0.3], [0.4, 0.2, 1.0, 0.8]
    assert paired_bootstrap(a, b, seed=3) == paired_bootstrap(a, b, seed=3)
    with pytest.raises(ValueError, match="equal lengths"):
        paired_bootstrap([1.0], [1.0, 0.0])


def test_mcnemar_exact_matches_the_binomial_tail() -> None:
    # 10 discordant pairs all one way: p = 2 * 0.5**10.
    m = mcnemar_exact([False] * 10 + [True] * 5, [True] * 15)
    assert (m.only_a, m.only_b) == (0, 10)
    assert m.p_value == pytest.approx(2 * 0.5**10)
    # 3 vs 5 discordant: p = 2 * P(X <= 3), X ~ Bin(8, 1/2).
    m = mcnemar_exact([True] * 3 + [False] * 5, [False] * 3 + [True] * 5)
    assert m.p_value == pytest.approx(2 * sum(math.comb(8, i) for i in range(4)) / 2**8)
    assert mcnemar_exact([True, False], [True, False]).p_value == 1.0


def _run(tmp_path, name, agent_factory, episodes):
    components = Components(simulator=lambda c: PlaneSimulator(), model=lambda c: None, agent=agent_factory)
    config = Config(sim=SimConfig(backend=PLANE_BACKEND), run=RunConfig(max_steps=40, save_frames="off", video="off"))
    evaluate(config, tmp_path / name, episodes=episodes, components=components)
    return tmp_path / name


def test_goal_seeker_against_a_stopper_excludes_zero_on_sr(tmp_path) -> None:
    episodes = [make_episode(i) for i in range(8)]
    zero = _run(tmp_path, "zero", lambda c, s, m: ScriptedAgent([Action.STOP]), episodes)
    seek = _run(tmp_path, "seek", lambda c, s, m: GoalSeekingAgent(), episodes)
    comparison = paired_comparison(zero, seek)
    assert comparison.shared == 8 and comparison.only_a == comparison.only_b == 0
    assert comparison.differences["success"].mean == 1.0 and comparison.differences["success"].excludes_zero
    assert comparison.mcnemar is not None and comparison.mcnemar.p_value < 0.05
    text = format_paired(comparison)
    low = 100 * 0.025 ** (1 / 8)  # Clopper-Pearson lower bound of 8 of 8: every episode went B's way
    assert f"| SR (%) | +100.00 | [+{low:.2f}, +100.00] | {EXACT} | yes |" in text
    assert "episode sets differ" not in text


def test_different_episode_sets_pair_only_the_shared_ones(tmp_path) -> None:
    a = _run(tmp_path, "a", lambda c, s, m: GoalSeekingAgent(), [make_episode(i) for i in range(4)])
    b = _run(tmp_path, "b", lambda c, s, m: GoalSeekingAgent(), [make_episode(i) for i in range(2, 7)])
    text = compare_pairs([a, b])
    assert "over 2 shared episode(s)" in text
    assert "The episode sets differ: 2 only in a, 3 only in b; only the shared episodes are paired." in text
