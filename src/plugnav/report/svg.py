"""The report's small charts as SVG text: axes with ticks, labels and units, drawn without matplotlib.

A chart is a few hundred bytes of text written in well under a millisecond (matplotlib's PNG took 50-200 ms),
and it stays sharp at any zoom. The distance to the goal over moves, the histogram of final distances and the
plain top-down path plot (for scenes whose simulator draws no map) are drawn here; the sweep's interval charts,
which Markdown pages embed, stay matplotlib PNGs (``report.plots``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from xml.sax.saxutils import escape

from plugnav.core import Point

CHART_PX = (420, 240)  # width, height of the small per-run and per-episode charts
TICKS = 5  # about this many ticks per axis
MAX_BINS = 50  # a histogram with more bins than this widens them (a whole number of bin_m each)
FONT_PX = 11
LINE = "#1f6fd1"
THRESHOLD = "#d22"
BAR = "#6a8fd6"
AGENT = "#ff8c00"
REFERENCE = "#2858dc"
START = "#00963c"
GRID = "#dddddd"
INK = "#333333"


@dataclass(frozen=True)
class Box:
    """The plotting area in pixels: left, top, width, height."""

    left: float
    top: float
    width: float
    height: float

    @property
    def right(self) -> float:
        return self.left + self.width

    @property
    def bottom(self) -> float:
        return self.top + self.height


@dataclass(frozen=True)
class Scale:
    """A linear map from data values ``low..high`` to pixels ``start..end`` (``end < start`` flips it)."""

    low: float
    high: float
    start: float
    end: float

    def __call__(self, value: float) -> float:
        span = self.high - self.low
        return self.start + (value - self.low) / span * (self.end - self.start) if span else self.start


def nice_ticks(low: float, high: float, count: int = TICKS) -> list[float]:
    """Round tick values (steps of 1, 2, 2.5 or 5 times a power of ten) from ``low`` to ``high``, both included
    where they fall on a step."""
    raw = (high - low) / max(count, 1) if math.isfinite(low) and math.isfinite(high) else 0.0
    if not (math.isfinite(raw) and raw > 1e-300):
        return [low] if math.isfinite(low) else []
    power = 10.0 ** math.floor(math.log10(raw))
    step = next((m * power for m in (1.0, 2.0, 2.5, 5.0) if m * power >= raw * (1 - 1e-9)), 10.0 * power)
    first = math.ceil(low / step - 1e-9)
    ticks = []
    for n in range(first, first + 3 * max(count, 1) + 2):  # at most about 2 x count steps fit
        if n * step > high + 1e-9 * step:
            break
        ticks.append(round(n * step, 10))
    return ticks


def tick_label(value: float) -> str:
    """A tick value as short text: ``0``, ``2.5``, ``10``, ``0.25``."""
    text = f"{value:.6g}"
    return "0" if text in ("-0", "0") else text


def _number(value: float) -> str:
    return f"{value:.1f}".rstrip("0").rstrip(".") or "0"


def _points(points: Iterable[tuple[float, float]]) -> str:
    return " ".join(f"{_number(x)},{_number(y)}" for x, y in points)


def _document(width: int, height: int, body: Sequence[str], title: str) -> str:
    return "\n".join(
        [
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
            f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="{FONT_PX}" role="img">',
            f"<title>{escape(title)}</title>",
            f'<rect width="{width}" height="{height}" fill="white"/>',
            *body,
            "</svg>",
            "",
        ]
    )


def _line(x1: float, y1: float, x2: float, y2: float, stroke: str, extra: str = "") -> str:
    ends = f'x1="{_number(x1)}" y1="{_number(y1)}" x2="{_number(x2)}" y2="{_number(y2)}"'
    return f'<line {ends} stroke="{stroke}"{extra}/>'


def _polyline(points: Iterable[tuple[float, float]], stroke: str, width: float) -> str:
    return (
        f'<polyline points="{_points(points)}" fill="none" stroke="{stroke}" stroke-width="{width:g}" '
        'stroke-linejoin="round"/>'
    )


def _text(x: float, y: float, text: str, *, anchor: str = "middle", extra: str = "") -> str:
    return f'<text x="{_number(x)}" y="{_number(y)}" text-anchor="{anchor}" fill="{INK}"{extra}>{escape(text)}</text>'


def _axes(
    box: Box, x: Scale, y: Scale, x_ticks: Sequence[float], y_ticks: Sequence[float], labels: tuple[str, str]
) -> list[str]:
    """Grid lines, the frame, tick labels and the two axis labels."""
    parts = []
    for value in y_ticks:
        py = y(value)
        parts.append(_line(box.left, py, box.right, py, GRID))
        parts.append(_text(box.left - 5, py + FONT_PX / 3, tick_label(value), anchor="end"))
    for value in x_ticks:
        px = x(value)
        parts.append(_line(px, box.top, px, box.bottom, GRID))
        parts.append(_text(px, box.bottom + FONT_PX + 3, tick_label(value)))
    parts.append(
        f'<rect x="{_number(box.left)}" y="{_number(box.top)}" width="{_number(box.width)}" '
        f'height="{_number(box.height)}" fill="none" stroke="{INK}"/>'
    )
    x_label, y_label = labels
    parts.append(_text(box.left + box.width / 2, box.bottom + 2 * FONT_PX + 8, x_label))
    middle = box.top + box.height / 2
    parts.append(_text(12, middle, y_label, extra=f' transform="rotate(-90 12 {_number(middle)})"'))
    return parts


def _legend(box: Box, entries: Sequence[tuple[str, str]]) -> list[str]:
    """Entries ``(svg of a 20 x 10 swatch drawn at 0,0, label)`` in a box at the top right of the plotting area."""
    width = 34 + max(len(label) for _, label in entries) * FONT_PX * 0.55
    left = box.right - width - 6
    top = box.top + 6
    parts = [
        f'<rect x="{_number(left)}" y="{_number(top)}" width="{_number(width)}" '
        f'height="{len(entries) * 15 + 6}" fill="white" fill-opacity="0.85" stroke="{GRID}"/>'
    ]
    for n, (swatch, label) in enumerate(entries):
        y = top + 6 + n * 15
        parts.append(f'<g transform="translate({_number(left + 6)} {_number(y)})">{swatch}</g>')
        parts.append(_text(left + 30, y + 9, label, anchor="start"))
    return parts


def _legend_row(left: float, top: float, entries: Sequence[tuple[str, str]]) -> list[str]:
    """The same entries in one row from ``left`` at ``top``, outside the plotting area: they cover nothing."""
    parts = []
    for swatch, label in entries:
        parts.append(f'<g transform="translate({_number(left)} {_number(top)})">{swatch}</g>')
        parts.append(_text(left + 24, top + 9, label, anchor="start"))
        left += 36 + len(label) * FONT_PX * 0.55
    return parts


DASHED = ' stroke-dasharray="5 3"'


def _line_swatch(color: str, *, dashed: bool = False, width: float = 2) -> str:
    return _line(0, 5, 20, 5, color, f' stroke-width="{width:g}"' + (DASHED if dashed else ""))


def _cross(x: float, y: float, half: float, stroke: str) -> str:
    a, b, c, d = (_number(v) for v in (x - half, y - half, x + half, y + half))
    return f'<path d="M{a},{b} L{c},{d} M{a},{d} L{c},{b}" stroke="{stroke}" stroke-width="2.5"/>'


def distance_chart(distances: Sequence[float | None], success_distance: float) -> str:
    """The geodesic distance to the goal (m) over an episode's moves, the success distance dashed."""
    width, height = CHART_PX
    box = Box(52, 10, width - 62, height - 50)
    points = [(i, d) for i, d in enumerate(distances) if d is not None and math.isfinite(d)]
    x_high = max(len(distances) - 1, 1)
    y_high = max([d for _, d in points] + [success_distance]) * 1.1 or 1.0
    x = Scale(0, x_high, box.left, box.right)
    y = Scale(0, y_high, box.bottom, box.top)
    moves = [t for t in nice_ticks(0, x_high) if t == int(t)]  # a move is a whole number
    body = _axes(box, x, y, moves, nice_ticks(0, y_high), ("move", "distance to goal (m)"))
    threshold = y(success_distance)
    body.append(_line(box.left, threshold, box.right, threshold, THRESHOLD, DASHED))
    if points:
        body.append(_polyline(((x(i), y(d)) for i, d in points), LINE, 1.8))
    legend = [(_line_swatch(LINE), "agent"), (_line_swatch(THRESHOLD, dashed=True, width=1), "success distance")]
    body += _legend(box, legend)
    return _document(width, height, body, "distance to goal over moves")


def histogram_counts(values: Sequence[float], bin_m: float) -> tuple[list[int], float]:
    """Counts of the finite ``values`` in bins ``[k w, (k + 1) w)`` from 0 up to the bin of the largest, and the
    bin width ``w``: ``bin_m``, or a whole multiple of it where that would make more than ``MAX_BINS`` bins."""
    finite = [max(v, 0.0) for v in values if math.isfinite(v)]
    largest = max(finite, default=0.0)
    width = bin_m * max(1, math.ceil((largest / bin_m + 1) / MAX_BINS))
    counts = [0] * (int(largest // width) + 1)
    for value in finite:
        counts[min(int(value // width), len(counts) - 1)] += 1
    return counts, width


def histogram_chart(values: Sequence[float], bin_m: float) -> str:
    """Histogram of final distances to the goal (m) in ``bin_m`` wide bins from 0."""
    width, height = CHART_PX
    box = Box(52, 10, width - 62, height - 50)
    counts, bin_m = histogram_counts(values, bin_m)
    x_high = len(counts) * bin_m
    y_high = max(max(counts), 1)
    x = Scale(0, x_high, box.left, box.right)
    y = Scale(0, y_high * 1.05, box.bottom, box.top)
    y_ticks = [t for t in nice_ticks(0, y_high) if t == int(t)] or [0.0]
    body = _axes(box, x, y, nice_ticks(0, x_high), y_ticks, ("final distance to goal (m)", "episodes"))
    for n, count in enumerate(counts):
        if count:
            left, right, top = x(n * bin_m), x((n + 1) * bin_m), y(count)
            body.append(
                f'<rect x="{_number(left)}" y="{_number(top)}" width="{_number(right - left)}" '
                f'height="{_number(box.bottom - top)}" fill="{BAR}" stroke="white"/>'
            )
    return _document(width, height, body, "final distance to goal over episodes")


def path_plot(
    path: Sequence[Point], reference: Sequence[Point], goal: Point, success_distance: float, *, size: int
) -> str:
    """Top-down plot of the agent's path (orange) against the reference (blue) in metres: +x right, -z up, one
    metre as long across as up and down; the legend below."""
    box = Box(60, 10, size - 70, size - 68)  # room for tick labels such as -12.25
    angles = [t * math.pi / 32 for t in range(65)]
    circle = [(goal[0] + success_distance * math.cos(a), goal[2] + success_distance * math.sin(a)) for a in angles]
    start = path[0] if path else goal
    every = [*circle, *((p[0], p[2]) for p in (*path, *reference)), (start[0], start[2]), (goal[0], goal[2])]
    xs, zs = [p[0] for p in every], [p[1] for p in every]
    # Equal aspect: the shorter side of the data is widened about its centre to the plotting area's shape.
    span = max((max(xs) - min(xs)) / box.width, (max(zs) - min(zs)) / box.height, 1e-6) * 1.1
    x_mid, z_mid = (max(xs) + min(xs)) / 2, (max(zs) + min(zs)) / 2
    x = Scale(x_mid - span * box.width / 2, x_mid + span * box.width / 2, box.left, box.right)
    z = Scale(z_mid - span * box.height / 2, z_mid + span * box.height / 2, box.top, box.bottom)  # -z up
    body = _axes(box, x, z, nice_ticks(x.low, x.high), nice_ticks(z.low, z.high), ("x (m)", "z (m)"))
    body.append(_polyline(((x(a), z(b)) for a, b in circle), THRESHOLD, 1))
    for points, color in ((reference, REFERENCE), (path, AGENT)):
        if len(points) > 1:
            body.append(_polyline(((x(p[0]), z(p[2])) for p in points), color, 2.5))
    body.append(f'<circle cx="{_number(x(start[0]))}" cy="{_number(z(start[2]))}" r="4" fill="{START}"/>')
    body.append(_cross(x(goal[0]), z(goal[2]), 5, THRESHOLD))
    body += _legend_row(
        box.left,
        size - 18,
        [
            (_line_swatch(THRESHOLD, width=1), f"success radius {success_distance:g} m"),
            (_line_swatch(REFERENCE, width=2.5), "reference"),
            (_line_swatch(AGENT, width=2.5), "agent"),
            (f'<circle cx="10" cy="5" r="4" fill="{START}"/>', "start"),
            (_cross(10, 5, 5, THRESHOLD), "goal"),
        ],
    )
    return _document(size, size, body, "the agent's path and the reference path from above")
