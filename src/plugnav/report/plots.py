"""The sweep's interval charts, drawn with matplotlib (Agg, no display): real axes, labels and units.

PNG files, as the sweep's Markdown page embeds them; the run report's small charts are SVG (``report.svg``).

Figures are built with ``matplotlib.figure.Figure`` directly, never through ``pyplot``'s global state, so
drawing is safe next to the run's background threads and needs no backend switch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure

DPI = 100


def _save(figure: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI, bbox_inches="tight")
    return path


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
