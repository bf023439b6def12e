"""Small dependency-free charts for the report: inline SVG line plots and histograms, PIL path plots.

The SVG is built from numbers only (no text from the run goes in), so it can be embedded as markup.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from markupsafe import Markup
from PIL import Image, ImageDraw

from plugnav.core import Point

CHART_W, CHART_H = 360, 160  # SVG chart size in CSS pixels
PAD_L, PAD_R, PAD_T, PAD_B = 40, 10, 10, 28  # room for axis labels
LINE = "#1f6fd1"
THRESHOLD = "#d22"
BAR = "#6a8fd6"
HIST_BINS_M = 1.0  # histogram bin width in metres
PATH_PLOT_PX = 360  # plain path plot size (non-house scenes)


def _axis_ticks(top: float, count: int = 4) -> list[float]:
    if top <= 0:
        return [0.0]
    raw = top / count
    magnitude = 10 ** math.floor(math.log10(raw))
    step = min((m * magnitude for m in (1, 2, 2.5, 5, 10) if m * magnitude >= raw), default=raw)
    return [i * step for i in range(int(top / step) + 1)]


def _svg(body: list[str], label: str) -> Markup:
    head = (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{CHART_W}" height="{CHART_H}" '
        f'viewBox="0 0 {CHART_W} {CHART_H}" role="img" aria-label="{label}" class="chart">'
    )
    return Markup(head + "".join(body) + "</svg>")


def _frame(x_max: float, y_max: float, x_label: str, y_label: str) -> tuple[list[str], float, float]:
    plot_w, plot_h = CHART_W - PAD_L - PAD_R, CHART_H - PAD_T - PAD_B
    sx, sy = plot_w / max(x_max, 1e-9), plot_h / max(y_max, 1e-9)
    body = [
        f'<rect x="{PAD_L}" y="{PAD_T}" width="{plot_w}" height="{plot_h}" fill="#fafafa" stroke="#999"/>',
        f'<text x="{PAD_L + plot_w / 2:.0f}" y="{CHART_H - 4}" font-size="11" text-anchor="middle">{x_label}</text>',
        f'<text x="10" y="{PAD_T + plot_h / 2:.0f}" font-size="11" text-anchor="middle" '
        f'transform="rotate(-90 10 {PAD_T + plot_h / 2:.0f})">{y_label}</text>',
    ]
    for tick in _axis_ticks(y_max):
        y = PAD_T + plot_h - tick * sy
        body.append(f'<line x1="{PAD_L}" y1="{y:.1f}" x2="{PAD_L + plot_w}" y2="{y:.1f}" stroke="#e3e3e3"/>')
        body.append(f'<text x="{PAD_L - 4}" y="{y + 4:.1f}" font-size="10" text-anchor="end">{tick:g}</text>')
    for tick in _axis_ticks(x_max):
        x = PAD_L + tick * sx
        body.append(f'<text x="{x:.1f}" y="{PAD_T + plot_h + 12}" font-size="10" text-anchor="middle">{tick:g}</text>')
    return body, sx, sy


def distance_chart(distances: Sequence[float | None], success_distance: float) -> Markup:
    """Geodesic distance to the goal (m) over moves, with the success distance as a dashed line."""
    values = [d for d in distances if d is not None and math.isfinite(d)]
    y_max = max([*values, success_distance]) * 1.1 if values else success_distance * 1.1
    x_max = max(len(distances) - 1, 1)
    body, sx, sy = _frame(x_max, y_max, "move", "distance to goal (m)")
    base = CHART_H - PAD_B
    threshold_y = base - success_distance * sy
    body.append(
        f'<line x1="{PAD_L}" y1="{threshold_y:.1f}" x2="{CHART_W - PAD_R}" y2="{threshold_y:.1f}" '
        f'stroke="{THRESHOLD}" stroke-dasharray="4 3"/>'
    )
    points = [
        f"{PAD_L + i * sx:.1f},{base - d * sy:.1f}"
        for i, d in enumerate(distances)
        if d is not None and math.isfinite(d)
    ]
    if points:
        body.append(f'<polyline fill="none" stroke="{LINE}" stroke-width="2" points="{" ".join(points)}"/>')
    return _svg(body, "distance to goal over moves")


def histogram_chart(values: Sequence[float], *, bin_m: float = HIST_BINS_M) -> Markup:
    """Histogram of final distances to the goal (m), ``bin_m`` wide bins from 0."""
    finite = [v for v in values if math.isfinite(v)]
    bins = max(1, math.ceil((max(finite) if finite else 0.0) / bin_m + 1e-9))
    counts = [0] * bins
    for v in finite:
        counts[min(int(v / bin_m), bins - 1)] += 1
    body, sx, sy = _frame(bins * bin_m, max(max(counts, default=0), 1) * 1.1, "final distance to goal (m)", "episodes")
    base = CHART_H - PAD_B
    for i, n in enumerate(counts):
        x, w, h = PAD_L + i * bin_m * sx, bin_m * sx, n * sy
        width = max(w - 2, 1)
        body.append(f'<rect x="{x + 1:.1f}" y="{base - h:.1f}" width="{width:.1f}" height="{h:.1f}" fill="{BAR}"/>')
    return _svg(body, "histogram of final distance to goal")


def path_plot(
    path: Sequence[Point],
    reference: Sequence[Point],
    goal: Point,
    success_distance: float,
    *,
    size: int = PATH_PLOT_PX,
) -> Image.Image:
    """Top-down plot of the agent's path (orange) against the reference (blue): +x right, -z up."""
    points = [*path, *reference, goal]
    xs, zs = [p[0] for p in points], [p[2] for p in points]
    margin = success_distance + 0.5
    min_x, max_x, min_z, max_z = min(xs) - margin, max(xs) + margin, min(zs) - margin, max(zs) + margin
    scale = size / max(max_x - min_x, max_z - min_z)
    image = Image.new("RGB", (size, size), (250, 250, 250))
    draw = ImageDraw.Draw(image)

    def px(p: Point) -> tuple[float, float]:
        return ((p[0] - min_x) * scale, (p[2] - min_z) * scale)

    gx, gz = px(goal)
    r = success_distance * scale
    draw.ellipse((gx - r, gz - r, gx + r, gz + r), outline=(210, 30, 30), width=1)
    if len(reference) > 1:
        draw.line([px(p) for p in reference], fill=(40, 90, 220), width=3)
    if len(path) > 1:
        draw.line([px(p) for p in path], fill=(255, 140, 0), width=3)
    sx, sz = px(path[0]) if path else px(goal)
    draw.ellipse((sx - 5, sz - 5, sx + 5, sz + 5), fill=(0, 150, 60))
    draw.line((gx - 6, gz - 6, gx + 6, gz + 6), fill=(210, 30, 30), width=3)
    draw.line((gx - 6, gz + 6, gx + 6, gz - 6), fill=(210, 30, 30), width=3)
    return image
