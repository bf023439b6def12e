"""The report's charts, drawn with matplotlib (Agg, no display): real axes, labels and units on every one.

Figures are built with ``matplotlib.figure.Figure`` directly, never through ``pyplot``'s global state, so
drawing is safe next to the run's background threads and needs no backend switch.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure
from PIL import Image

from plugnav.core import Point

DPI = 100
CHART_IN = (4.2, 2.4)  # width, height in inches of the small per-run and per-episode charts
PATH_PLOT_PX = 360  # plain path plot size (non-house scenes)
HIST_BINS_M = 1.0  # histogram bin width in metres
LINE = "#1f6fd1"
THRESHOLD = "#d22"
BAR = "#6a8fd6"
AGENT = "#ff8c00"
REFERENCE = "#2858dc"


def _save(figure: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI, bbox_inches="tight")
    return path


class DistanceCharts:
    """Per-episode charts of the geodesic distance to the goal (m) over moves, the success distance dashed.

    One figure is drawn over and over (fixed margins, no tight bounding box): about 50 ms a chart instead of 100.
    """

    def __init__(self) -> None:
        self.figure = Figure(figsize=CHART_IN)
        self.axes = self.figure.subplots()
        self.figure.subplots_adjust(left=0.15, right=0.97, bottom=0.2, top=0.95)

    def draw(self, distances: Sequence[float | None], success_distance: float, path: Path) -> Path:
        """The chart of one episode as a PNG at ``path``."""
        axes = self.axes
        axes.clear()
        points = [(i, d) for i, d in enumerate(distances) if d is not None and math.isfinite(d)]
        if points:
            axes.plot([i for i, _ in points], [d for _, d in points], color=LINE, linewidth=1.8, label="agent")
        axes.axhline(success_distance, color=THRESHOLD, linestyle="--", linewidth=1, label="success distance")
        axes.set_xlabel("move")
        axes.set_ylabel("distance to goal (m)")
        axes.set_xlim(0, max(len(distances) - 1, 1))
        axes.set_ylim(0, max([d for _, d in points] + [success_distance]) * 1.1)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=7, loc="upper right")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.figure.savefig(path, dpi=DPI)
        return path


def histogram_chart(values: Sequence[float], path: Path, *, bin_m: float = HIST_BINS_M) -> Path:
    """Histogram of final distances to the goal (m) in ``bin_m`` wide bins from 0; a PNG at ``path``."""
    finite = [v for v in values if math.isfinite(v)]
    bins = max(1, math.ceil((max(finite) if finite else 0.0) / bin_m + 1e-9))
    figure = Figure(figsize=CHART_IN)
    axes = figure.subplots()
    axes.hist(finite, bins=[i * bin_m for i in range(bins + 1)], color=BAR, edgecolor="white")
    axes.set_xlabel("final distance to goal (m)")
    axes.set_ylabel("episodes")
    axes.yaxis.get_major_locator().set_params(integer=True)
    axes.grid(alpha=0.3, axis="y")
    return _save(figure, path)


def path_plot(
    path: Sequence[Point],
    reference: Sequence[Point],
    goal: Point,
    success_distance: float,
    *,
    size: int = PATH_PLOT_PX,
) -> Image.Image:
    """Top-down plot of the agent's path (orange) against the reference (blue) in metres: +x right, -z up."""
    figure = Figure(figsize=(size / DPI, size / DPI), dpi=DPI)
    axes = figure.subplots()
    circle_x = [goal[0] + success_distance * math.cos(t * math.pi / 32) for t in range(65)]
    circle_z = [goal[2] + success_distance * math.sin(t * math.pi / 32) for t in range(65)]
    axes.plot(circle_x, circle_z, color=THRESHOLD, linewidth=1, label=f"success radius {success_distance:g} m")
    if len(reference) > 1:
        axes.plot(
            [p[0] for p in reference], [p[2] for p in reference], color=REFERENCE, linewidth=2.5, label="reference"
        )
    if len(path) > 1:
        axes.plot([p[0] for p in path], [p[2] for p in path], color=AGENT, linewidth=2.5, label="agent")
    start = path[0] if path else goal
    axes.plot([start[0]], [start[2]], "o", color="#00963c", label="start")
    axes.plot([goal[0]], [goal[2]], "x", color=THRESHOLD, markersize=9, markeredgewidth=2.5, label="goal")
    axes.set_aspect("equal", adjustable="datalim")
    axes.invert_yaxis()  # -z up, as the simulator's maps are drawn
    axes.set_xlabel("x (m)")
    axes.set_ylabel("z (m)")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=6, loc="best")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    buffer.seek(0)
    with Image.open(buffer) as image:
        return image.convert("RGB")


SERIES_COLORS = ("#1f6fd1", "#e8710a", "#1e8e3e", "#d93025", "#9334e6", "#12a4af", "#f538a0", "#7f6000")


@dataclass(frozen=True)
class Series:
    """Points of one line of a sweep chart: a mean and a 95% interval per x value (``None`` where not run)."""

    label: str
    means: Sequence[float | None]
    intervals: Sequence[tuple[float, float] | None]


def interval_chart(
    x_values: Sequence[str],
    series: Sequence[Series],
    *,
    x_label: str,
    y_label: str,
    title: str,
    path: Path,
) -> Path:
    """A metric against one swept key: a point per value and series, its 95% interval as an error bar."""
    figure = Figure(figsize=(max(4.2, 1.1 * len(x_values) + 2.4), 3.0))
    axes = figure.subplots()
    width = 0.5 / max(len(series), 1)
    for n, line in enumerate(series):
        offset = (n - (len(series) - 1) / 2) * width
        color = SERIES_COLORS[n % len(SERIES_COLORS)]
        xs, ys, low_err, high_err = [], [], [], []
        for x, (mean, interval) in enumerate(zip(line.means, line.intervals, strict=True)):
            if mean is None:
                continue
            low, high = interval if interval is not None else (mean, mean)
            xs.append(x + offset)
            ys.append(mean)
            low_err.append(max(0.0, mean - low))
            high_err.append(max(0.0, high - mean))
        axes.errorbar(xs, ys, yerr=[low_err, high_err], fmt="o-", color=color, capsize=4, label=line.label or None)
    axes.set_xticks(range(len(x_values)), list(x_values))
    axes.set_xlim(-0.5, len(x_values) - 0.5)
    axes.set_xlabel(x_label)
    axes.set_ylabel(y_label)
    axes.set_title(title, fontsize=9)
    axes.grid(alpha=0.3, axis="y")
    if any(line.label for line in series):  # below the axes, so it never covers a point or a bar
        columns = min(3, len(series))
        axes.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=columns, frameon=False)
    return _save(figure, path)
