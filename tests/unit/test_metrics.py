"""VLN-CE metrics: the shared golden vectors, hypothesis properties, unreachable goals, aggregation."""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.hypothesis_profiles import examples
from tests.shared_files import shared_file

from plugnav.errors import MissingDependency
from plugnav.scoring.metrics import (
    METRIC_KEYS,
    aggregate,
    drop_consecutive_duplicates,
    dtw_distance,
    episode_metrics,
    fastdtw_distance,
    ndtw,
    path_length,
    wilson_interval,
)


def metric_vectors() -> list[dict[str, Any]]:
    return json.loads(shared_file("metric_vectors.json").read_text())


def textbook_dtw(a, b) -> float:
    """The double-loop DTW, written plainly, to check the vectorised one against."""
    n, m = len(a), len(b)
    table = [[math.inf] * (m + 1) for _ in range(n + 1)]
    table[0][0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            # d * d, not d ** 2: Python's ** goes through libm's pow, which can be 1 ulp off the exact square
            # (11.327797420244394 ** 2 is), while numpy's square of an array is the correctly rounded product.
            cost = math.sqrt(sum((x - y) * (x - y) for x, y in zip(a[i - 1], b[j - 1], strict=True)))
            table[i][j] = cost + min(table[i - 1][j], table[i][j - 1], table[i - 1][j - 1])
    return table[n][m]


# --- the golden vectors ---------------------------------------------------------------------------


@pytest.mark.parametrize("case", metric_vectors(), ids=lambda case: case["name"])
def test_metric_vectors(case: dict[str, Any]) -> None:
    result = episode_metrics(
        [tuple(p) for p in case["agent_path"]],
        tuple(case["goal"]),
        case["stop_called"],
        [tuple(p) for p in case["reference_path"]],
        shortest_distance=case["geodesic_distance_start_to_goal"],
        success_distance=case["success_distance"],
    )
    assert set(result) == set(METRIC_KEYS)
    for key, expected in case["expected"].items():
        assert result[key] == pytest.approx(expected, abs=1e-6), key


@pytest.mark.parametrize("case", metric_vectors(), ids=lambda case: case["name"])
def test_metric_vectors_dtw_distance(case: dict[str, Any]) -> None:
    path = drop_consecutive_duplicates([tuple(p) for p in case["agent_path"]])
    assert dtw_distance(path, case["reference_path"]) == pytest.approx(case["dtw_distance_exact"], abs=1e-6)


@pytest.mark.parametrize("case", metric_vectors(), ids=lambda case: case["name"])
def test_metric_vectors_with_computed_shortest_distance(case: dict[str, Any]) -> None:
    # The toy vectors use Euclidean distance; leaving shortest_distance out must compute the same one.
    result = episode_metrics(case["agent_path"], case["goal"], case["stop_called"], case["reference_path"])
    assert result["spl"] == pytest.approx(case["expected"]["spl"], abs=1e-6)


# --- properties -----------------------------------------------------------------------------------

coordinate = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False, allow_infinity=False)
grid = st.integers(min_value=-8, max_value=8).map(lambda v: v * 0.25)  # repeats positions often
point = st.tuples(coordinate, coordinate, coordinate) | st.tuples(grid, st.just(0.0), grid)
points = st.lists(point, min_size=1, max_size=25)


@settings(max_examples=examples(200), deadline=None)
@given(path=points, reference=points, goal=point, stop_called=st.booleans(), radius=st.sampled_from([0.5, 3.0]))
def test_metric_properties(path, reference, goal, stop_called, radius) -> None:
    result = episode_metrics(path, goal, stop_called, reference, success_distance=radius)
    assert all(math.isfinite(value) for value in result.values())
    assert 0.0 <= result["spl"] <= result["success"]
    assert 0.0 < result["ndtw"] <= 1.0
    assert result["oracle_success"] >= result["success"]
    assert 0.0 <= result["sdtw"] <= result["ndtw"]
    assert result["success"] in (0.0, 1.0) and result["oracle_success"] in (0.0, 1.0)
    assert result["path_length"] >= math.dist(path[0], path[-1]) - 1e-9


@settings(max_examples=examples(100), deadline=None)
@given(reference=points)
def test_ndtw_is_one_on_the_reference(reference) -> None:
    assert ndtw(reference, reference) == 1.0
    assert episode_metrics(reference, reference[-1], True, reference)["ndtw"] == 1.0


@settings(max_examples=examples(100), deadline=None)
@given(a=points, b=points)
def test_dtw_equals_the_textbook_double_loop(a, b) -> None:
    assert dtw_distance(a, b) == textbook_dtw(a, b)
    assert dtw_distance(a, b) == dtw_distance(b, a)


# --- definitions, case by case --------------------------------------------------------------------


def test_success_needs_distance_strictly_below_the_radius() -> None:
    reference = [(0.0, 0.0, 0.0), (3.0, 0.0, 0.0)]
    at_radius = episode_metrics([(0.0, 0.0, 0.0), (0.0, 0.0, 3.0)], (3.0, 0.0, 3.0), True, reference)
    assert at_radius["distance_to_goal"] == 3.0
    assert at_radius["success"] == 0.0
    assert at_radius["oracle_success"] == 0.0


def test_oracle_success_counts_the_start() -> None:
    path = [(0.0, 0.0, 0.0), (0.0, 0.0, -5.0)]
    result = episode_metrics(path, (1.0, 0.0, 0.0), True, [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
    assert result["oracle_success"] == 1.0
    assert result["success"] == 0.0


def test_turns_add_nothing_to_path_length() -> None:
    moves = [(0.0, 0.0, 0.0), (0.0, 0.0, -0.25), (0.0, 0.0, -0.5)]
    with_turns = [moves[0], moves[0], moves[0], moves[1], moves[1], moves[2]]
    assert path_length(with_turns) == path_length(moves) == 0.5


def test_stopping_at_the_start_on_the_goal_scores_full_spl() -> None:
    start = (1.0, 0.0, 1.0)
    result = episode_metrics([start], start, True, [start], shortest_distance=0.0)
    assert result["success"] == 1.0
    assert result["spl"] == 1.0


def test_geodesic_distance_function_is_used() -> None:
    def detour(a, b) -> float:  # a wall makes every distance twice the straight line
        return 2.0 * math.dist(a, b)

    path = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]
    result = episode_metrics(path, (2.0, 0.0, 0.0), True, path, distance=detour)
    assert result["distance_to_goal"] == 2.0  # euclidean 1.0 would succeed; geodesic 2.0 < 3.0 does too
    assert result["spl"] == pytest.approx(4.0 / 4.0)  # shortest (geodesic 4.0) >= path length 1.0
    far = episode_metrics(path, (2.5, 0.0, 0.0), True, path, distance=detour)
    assert far["distance_to_goal"] == 3.0
    assert far["success"] == 0.0


# --- unreachable goals ----------------------------------------------------------------------------


def unreachable(a, b) -> float:
    return math.inf


def test_unreachable_goal_gives_a_finite_failure() -> None:
    path = [(0.0, 0.0, 0.0), (0.0, 0.0, -1.0)]
    result = episode_metrics(path, (0.5, 0.0, -1.0), True, path, distance=unreachable)
    assert all(math.isfinite(value) for value in result.values())
    assert result["success"] == 0.0
    assert result["spl"] == 0.0
    assert result["oracle_success"] == 0.0
    assert result["sdtw"] == 0.0
    assert result["distance_to_goal"] == 0.5  # the straight line stands in for the missing geodesic


def test_unreachable_from_the_start_only() -> None:
    # The start is off the navigation mesh (geodesic inf) but the agent stops next to the goal.
    path = [(0.0, 0.0, 0.0), (0.0, 0.0, -1.0)]
    result = episode_metrics(path, (0.5, 0.0, -1.0), True, path, shortest_distance=math.inf)
    assert result["success"] == 1.0
    assert result["spl"] == 0.0
    assert all(math.isfinite(value) for value in result.values())


def test_aggregate_over_an_unreachable_episode_has_no_nan() -> None:
    path = [(0.0, 0.0, 0.0), (0.0, 0.0, -1.0)]
    records = [
        episode_metrics(path, (0.0, 0.0, -1.0), True, path),
        episode_metrics(path, (0.0, 0.0, -1.0), True, path, distance=unreachable, shortest_distance=math.inf),
    ]
    summary = aggregate(records)
    assert all(math.isfinite(summary[key]) for key in METRIC_KEYS)
    assert summary["success"] == 0.5


def test_unreachable_goal_measures_the_straight_line_from_the_final_position() -> None:
    path = [(0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.0, -2.0)]
    result = episode_metrics(path, (0.0, 0.0, -6.0), True, path, distance=unreachable)
    assert result["distance_to_goal"] == 4.0  # from the last position, not the start (6) or the first move (5)


def test_empty_path_or_reference_is_a_programming_error() -> None:
    with pytest.raises(ValueError, match=r"^the path needs at least the start position$"):
        episode_metrics([], (0.0, 0.0, 0.0), True, [(0.0, 0.0, 0.0)])
    with pytest.raises(ValueError, match=r"^nDTW needs a non-empty reference path$"):
        episode_metrics([(0.0, 0.0, 0.0)], (0.0, 0.0, 0.0), True, [])


@pytest.mark.parametrize(("a", "b"), [([], [(0.0, 0.0, 0.0)]), ([(0.0, 0.0, 0.0)], []), ([], [])])
def test_dtw_of_an_empty_sequence_is_refused(a, b) -> None:
    with pytest.raises(ValueError, match=rf"^DTW needs two non-empty sequences, got lengths {len(a)} and {len(b)}$"):
        dtw_distance(a, b)


# --- aggregate and the Wilson interval ------------------------------------------------------------


def test_aggregate_means_count_and_interval() -> None:
    records = [
        {key: float(i == 0) if key in ("success", "oracle_success") else float(i) for key in METRIC_KEYS}
        for i in range(4)
    ]
    summary = aggregate(records)
    assert summary["episodes"] == 4
    assert summary["path_length"] == pytest.approx((0 + 1 + 2 + 3) / 4)
    assert summary["success"] == 0.25
    assert summary["sr_ci95"] == list(wilson_interval(1, 4))
    assert set(summary) == {*METRIC_KEYS, "episodes", "sr_ci95"}


def test_aggregate_of_nothing() -> None:
    summary = aggregate([])
    assert summary["episodes"] == 0
    assert all(summary[key] is None for key in METRIC_KEYS)
    assert summary["sr_ci95"] == [0.0, 1.0]


def test_aggregate_names_an_incomplete_record() -> None:
    good = dict.fromkeys(METRIC_KEYS, 0.0)
    with pytest.raises(ValueError, match=r"^episode record #1 lacks the metric\(s\) ndtw, sdtw$"):
        aggregate([good, {k: v for k, v in good.items() if k not in ("ndtw", "sdtw")}])
    with pytest.raises(ValueError, match=r"^episode record #0 lacks the metric\(s\) success$"):  # named once
        aggregate([{k: v for k, v in good.items() if k != "success"}])


def test_aggregate_of_chosen_keys() -> None:
    summary = aggregate([{"success": 1.0, "steps": 10}, {"success": 0.0, "steps": 30}], keys=("success", "steps"))
    assert summary["steps"] == 20.0
    assert summary["episodes"] == 2


def test_aggregate_of_keys_without_success_still_needs_it_for_the_interval() -> None:
    summary = aggregate([{"success": 1.0, "steps": 10}, {"success": 0.0, "steps": 30}], keys=("steps",))
    assert summary == {"steps": 20.0, "episodes": 2, "sr_ci95": list(wilson_interval(1, 2))}
    with pytest.raises(ValueError, match=r"^episode record #1 lacks the metric\(s\) success$"):
        aggregate([{"success": 1.0, "steps": 10}, {"steps": 30}], keys=("steps",))


def test_wilson_one_success_in_twenty_spans_zero_to_a_quarter() -> None:
    low, high = wilson_interval(1, 20)
    # Textbook Wilson 95% interval for 1/20: 0.0089 to 0.2361.
    assert low == pytest.approx(0.0089, abs=1e-4)
    assert high == pytest.approx(0.2361, abs=1e-4)


@given(n=st.integers(min_value=1, max_value=2000), data=st.data())
def test_wilson_interval_properties(n: int, data) -> None:
    k = data.draw(st.integers(min_value=0, max_value=n))
    low, high = wilson_interval(k, n)
    assert 0.0 <= low <= k / n <= high <= 1.0
    mirrored_low, mirrored_high = wilson_interval(n - k, n)
    assert low == pytest.approx(1.0 - mirrored_high, abs=1e-12)
    assert high == pytest.approx(1.0 - mirrored_low, abs=1e-12)


def test_wilson_interval_narrows_with_more_episodes() -> None:
    widths = [high - low for low, high in (wilson_interval(n // 20, n) for n in (20, 200, 2000))]
    assert widths[0] > widths[1] > widths[2]


@pytest.mark.parametrize("n", [3, 6, 7, 12, 48])  # sizes where centre - half rounds to a tiny positive number
def test_wilson_bounds_are_exact_at_no_or_all_successes(n: int) -> None:
    assert wilson_interval(0, n)[0] == 0.0
    assert wilson_interval(n, n)[1] == 1.0


@pytest.mark.parametrize(("successes", "n"), [(3, 2), (-1, 4), (0, -1)])
def test_wilson_rejects_impossible_counts(successes: int, n: int) -> None:
    message = rf"^need 0 <= successes <= n, got successes={successes}, n={n}$"
    with pytest.raises(ValueError, match=message):
        wilson_interval(successes, n)


def test_wilson_of_no_episodes_is_the_whole_range() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)


# --- fastdtw, VLN-CE's default DTW ---------------------------------------------------------------

# A zig-zag on a 1 m grid where fastdtw's radius-1 window misses the best warping (exact DTW 49.6875).
ZIGZAG = [
    (float(x), 0.0, float(z)) for x, z in [(4, 7), (7, 5), (7, 6), (2, 0), (8, 1), (3, 6), (0, 0), (4, 3), (6, 1)]
]
ZIGZAG_REFERENCE = [
    (float(x), 0.0, float(z)) for x, z in [(0, 0), (0, 8), (6, 8), (0, 7), (1, 6), (0, 5), (5, 6), (6, 6), (3, 3)]
]


@pytest.mark.parametrize("case", metric_vectors(), ids=lambda case: case["name"])
def test_fastdtw_matches_the_golden_crosscheck(case: dict[str, Any]) -> None:
    path = drop_consecutive_duplicates([tuple(p) for p in case["agent_path"]])
    reference = [tuple(p) for p in case["reference_path"]]
    expected = case["reference_impl_crosscheck"]
    assert fastdtw_distance(path, reference) == pytest.approx(expected["fastdtw_0_3_4_radius1_distance"], abs=1e-9)
    assert ndtw(path, reference, dtw="fastdtw") == pytest.approx(expected["ndtw_if_fastdtw"], abs=1e-9)


def test_fastdtw_uses_radius_one_and_a_wide_window_is_exact() -> None:
    assert fastdtw_distance(ZIGZAG, ZIGZAG_REFERENCE) == pytest.approx(50.4766, abs=1e-4)
    wide = fastdtw_distance(ZIGZAG, ZIGZAG_REFERENCE, radius=len(ZIGZAG))
    assert wide == pytest.approx(dtw_distance(ZIGZAG, ZIGZAG_REFERENCE), abs=1e-9)
    approx = episode_metrics(ZIGZAG, ZIGZAG_REFERENCE[-1], True, ZIGZAG_REFERENCE, dtw="fastdtw")
    assert approx["ndtw"] == pytest.approx(math.exp(-50.4766 / (9 * 3.0)), abs=1e-5)


def test_the_dtw_choice_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match=r"^dtw: expected one of exact, fastdtw, got 'fast'$"):
        ndtw(ZIGZAG, ZIGZAG, dtw="fast")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^DTW needs two non-empty sequences, got lengths 0 and 9$"):
        fastdtw_distance([], ZIGZAG)
    monkeypatch.setitem(sys.modules, "fastdtw", None)  # not installed
    with pytest.raises(MissingDependency) as caught:
        fastdtw_distance(ZIGZAG, ZIGZAG)
    assert str(caught.value).startswith("metrics.dtw = fastdtw needs the Python package 'fastdtw' (")
    assert str(caught.value).endswith("). Install it with: pip install fastdtw  (or 'plugnav[habitat]')")


def test_dtw_squares_exactly() -> None:
    # 11.327797420244394 ** 2 through libm's pow is 1 ulp above the correctly rounded product.
    a, b = [(0.0, 1.0, 10.827797420244394)], [(0.0, 0.0, -0.5)]
    assert dtw_distance(a, b) == textbook_dtw(a, b) == math.sqrt(1.0 + 11.327797420244394 * 11.327797420244394)
