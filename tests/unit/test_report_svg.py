"""The report's SVG charts: well-formed, labelled, and every mark where its data puts it."""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET

import pytest
from hypothesis import given
from hypothesis import strategies as st

from plugnav.report.svg import distance_chart, histogram_chart, histogram_counts, nice_ticks, path_plot

NS = {"svg": "http://www.w3.org/2000/svg"}


def _parse(text: str) -> ET.Element:
    root = ET.fromstring(text)
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    return root


def _texts(root: ET.Element) -> list[str]:
    return [t.text or "" for t in root.iterfind(".//svg:text", NS)]


def _y_labels(root: ET.Element) -> dict[str, float]:
    """The tick labels of the vertical axis (right-aligned beside it) and their heights."""
    texts = root.iterfind(".//svg:text", NS)
    return {t.text or "": float(t.attrib["y"]) for t in texts if t.attrib["text-anchor"] == "end"}


def _x_labels(root: ET.Element) -> list[str]:
    """The tick labels under the plotting area, left to right: the centred texts nearest below it."""
    centred = [t for t in root.iterfind(".//svg:text", NS) if t.attrib["text-anchor"] == "middle"]
    row = min(float(t.attrib["y"]) for t in centred if "transform" not in t.attrib)
    ticks = [t for t in centred if float(t.attrib["y"]) == row]
    return [t.text or "" for t in sorted(ticks, key=lambda t: float(t.attrib["x"]))]


def _polylines(root: ET.Element) -> list[list[tuple[float, float]]]:
    lines = []
    for element in root.iterfind(".//svg:polyline", NS):
        lines.append([tuple(map(float, p.split(","))) for p in element.attrib["points"].split()])
    return lines


def test_the_distance_chart_draws_each_finite_distance_against_labelled_axes() -> None:
    distances = [5.0, 4.0, None, 3.0, math.nan, 1.0]
    root = _parse(distance_chart(distances, success_distance=3.0))
    texts = _texts(root)
    assert {"move", "distance to goal (m)", "agent", "success distance"} <= set(texts)
    (line,) = _polylines(root)
    assert len(line) == 4  # None and NaN are left out
    xs, ys = [x for x, _ in line], [y for _, y in line]
    move = xs[1] - xs[0]
    assert move > 0 and xs == pytest.approx(
        [xs[0], xs[0] + move, xs[0] + 3 * move, xs[0] + 5 * move]
    )  # moves 0, 1, 3, 5
    assert ys == sorted(ys)  # a falling distance is drawn lower and lower (larger pixel y)
    threshold = next(e for e in root.iterfind(".//svg:line", NS) if e.attrib.get("stroke-dasharray"))
    assert float(threshold.attrib["y1"]) == pytest.approx(ys[2])  # the 3 m point sits on the 3 m line
    heights = _y_labels(root)  # the distance axis: 0 at the bottom, 4 m where the 4 m point is drawn
    assert heights["0"] > heights["4"] and heights["4"] == pytest.approx(ys[1] + 11 / 3, abs=0.2)
    assert _x_labels(root) == ["0", "1", "2", "3", "4", "5"]


def test_a_short_episode_has_whole_moves_on_its_axis() -> None:
    root = _parse(distance_chart([2.0, 1.5, 1.0], success_distance=3.0))
    assert _x_labels(root) == ["0", "1", "2"]


def test_a_chart_of_no_finite_distance_still_draws_its_axes_and_threshold() -> None:
    root = _parse(distance_chart([None, math.inf], success_distance=3.0))
    assert _polylines(root) == []
    assert "distance to goal (m)" in _texts(root)


def test_histogram_bins_start_at_zero_and_end_with_the_bin_of_the_largest_value() -> None:
    values = [0.5, 1.2, 1.3, 7.9, 3.0, math.inf, 8.0]
    assert histogram_counts(values, 1.0) == ([1, 2, 0, 1, 0, 0, 0, 1, 1], 1.0)  # 8.0 opens [8, 9)
    assert histogram_counts([2.9999999], 1.0) == ([0, 0, 1], 1.0)
    assert histogram_counts([], 1.0) == ([0], 1.0)
    assert histogram_counts([0.0, 0.0], 2.0) == ([2], 2.0)


def test_a_huge_distance_widens_the_bins_instead_of_making_millions() -> None:
    counts, width = histogram_counts([0.5, 1e9], 1.0)
    assert len(counts) <= 50 and width == int(width) and width * len(counts) > 1e9
    assert counts[0] == 1 and counts[-1] == 1 and sum(counts) == 2


def test_histogram_bars_are_as_tall_as_their_counts() -> None:
    root = _parse(histogram_chart([0.5, 1.2, 1.3, 4.5], 1.0))
    bars = [e for e in root.iterfind(".//svg:rect", NS) if e.attrib.get("fill") == "#6a8fd6"]
    heights = [float(b.attrib["height"]) for b in bars]
    assert len(bars) == 3
    assert heights[0] == pytest.approx(heights[2], abs=0.1)
    assert heights[1] == pytest.approx(2 * heights[0], abs=0.2)
    assert {"final distance to goal (m)", "episodes"} <= set(_texts(root))
    assert set(_y_labels(root)) == {"0", "1", "2"}  # counts are whole
    tops = sorted(float(b.attrib["y"]) for b in bars)
    assert _y_labels(root)["2"] == pytest.approx(tops[0] + 11 / 3, abs=0.2)  # the tallest bar reaches the 2


def test_the_path_plot_keeps_one_metre_equal_across_and_up_and_puts_minus_z_up() -> None:
    path = [(0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (1.0, 0.0, -2.0)]
    reference = [(0.0, 0.0, 0.0), (0.0, 0.0, -6.0)]
    root = _parse(path_plot(path, reference, (0.0, 0.0, -6.0), 1.5, size=400))
    circle, drawn_reference, agent = _polylines(root)
    width = max(x for x, _ in circle) - min(x for x, _ in circle)
    height = max(y for _, y in circle) - min(y for _, y in circle)
    assert width == pytest.approx(height, abs=0.5)
    assert drawn_reference[1][1] < drawn_reference[0][1]  # the goal at z = -6 is above the start at z = 0
    assert agent[2][0] > agent[1][0]  # +x is to the right
    assert {"x (m)", "z (m)", "success radius 1.5 m", "reference", "agent", "start", "goal"} <= set(_texts(root))
    assert root.attrib["width"] == root.attrib["height"] == "400"


def test_a_path_plot_of_a_single_point_is_still_drawn() -> None:
    root = _parse(path_plot([], [], (2.0, 0.0, 2.0), 0.0, size=300))
    assert len(_polylines(root)) == 1  # the (empty) success circle only


@given(
    low=st.floats(-1e4, 1e4, allow_nan=False),
    width=st.floats(1e-3, 1e4, allow_nan=False),
)
def test_ticks_are_round_evenly_spaced_and_inside_the_range(low: float, width: float) -> None:
    high = low + width
    ticks = nice_ticks(low, high)
    assert 2 <= len(ticks) <= 11
    assert all(low - 1e-6 * width <= t <= high + 1e-6 * width for t in ticks)
    steps = {round(b - a, 9) for a, b in itertools.pairwise(ticks)}
    assert len({round(s / max(steps), 6) for s in steps}) == 1
    step = max(steps)
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert any(math.isclose(mantissa, m, rel_tol=1e-6) for m in (1.0, 2.0, 2.5, 5.0))
