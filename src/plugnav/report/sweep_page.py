"""A sweep's combined results: one table row per cell, and each metric plotted against each swept key.

Reads only the sweep folder (``sweep.json`` and the cells' run folders). Intervals are 95%: Wilson for SR (as in
every run's table), a percentile bootstrap over episodes for the other metrics. Writes ``DIR/sweep.md``,
``DIR/report.html`` and ``DIR/plots/<metric>__<key>.png``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.run_folder import read_records, safe_name
from plugnav.eval.run_summary import write_summary
from plugnav.folders import read_json_file
from plugnav.report.html import write_page
from plugnav.report.paired import metric_columns
from plugnav.report.plots import Series, interval_chart
from plugnav.report.stats import bootstrap_mean_interval
from plugnav.scoring.metrics import wilson_interval

MARKDOWN_FILE = "sweep.md"
REPORT_FILE = "report.html"
PLOTS_DIR = "plots"
MISSING = "–"

SWEEP_METRICS = metric_columns("success", "spl", "ndtw", "oracle_success", "distance_to_goal", "path_length")
"""(metric, header with unit, display scale): the table's metrics."""
PLOTTED = ("success", "spl", "ndtw", "distance_to_goal")


@dataclass(frozen=True)
class CellRow:
    name: str
    settings: Mapping[str, str]
    episodes: int  # finished episodes with metrics
    means: Mapping[str, float | None]  # metric -> mean over the cell's scored episodes
    intervals: Mapping[str, tuple[float, float] | None]  # metric -> 95% interval
    extra: Mapping[str, Any]  # summary values shown as they are (mean_steps, s_per_step)
    not_applying: tuple[str, ...] = ()  # swept keys this cell's agent does not read (a baseline's vlm.model)


def cell_row(sweep_dir: Path, cell: Mapping[str, Any]) -> CellRow:
    """The row of one cell of ``sweep.json``; a cell that has not run yet has no episodes and no values."""
    name, settings, ignored = cell["name"], cell["settings"], tuple(cell.get("not_applying", ()))
    run_dir = sweep_dir / name
    if not (run_dir / "episodes.jsonl").exists():
        return CellRow(name, settings, 0, {}, {}, {}, ignored)
    summary = write_summary(run_dir)
    scored = [r for r in read_records(run_dir) if r.metrics]
    means: dict[str, float | None] = {}
    intervals: dict[str, tuple[float, float] | None] = {}
    for key, _, _ in SWEEP_METRICS:
        values = [float(r.metrics[key]) for r in scored if key in r.metrics]
        means[key] = math.fsum(values) / len(values) if values else None
        if key == "success":
            intervals[key] = wilson_interval(sum(v > 0 for v in values), len(values)) if values else None
        else:
            intervals[key] = bootstrap_mean_interval(values)
    extra = {k: summary.get(k) for k in ("mean_steps", "s_per_step", "parse_error_share")}
    return CellRow(name, settings, len(scored), means, intervals, extra, ignored)


def sweep_rows(sweep_dir: str | Path) -> tuple[list[dict[str, Any]], list[CellRow]]:
    """The sweep's axes (as in ``sweep.json``) and a row per cell, in grid order."""
    sweep_dir = Path(sweep_dir)
    document = read_sweep(sweep_dir)
    rows = [cell_row(sweep_dir, c) for c in document["cells"]]
    return document["axes"], rows


def _value(row: CellRow, key: str, scale: float) -> str:
    mean = row.means.get(key)
    return MISSING if mean is None else f"{scale * mean:.{1 if scale != 1.0 else 2}f}"


def _interval(row: CellRow, key: str, scale: float) -> str:
    interval = row.intervals.get(key)
    if interval is None:
        return MISSING
    digits = 1 if scale != 1.0 else 2
    return f"[{scale * interval[0]:.{digits}f}, {scale * interval[1]:.{digits}f}]"


NOT_APPLYING = "not read"  # beside a swept value that the cell's agent does not read


def _setting(row: CellRow, key: str) -> str:
    value = str(row.settings[key])
    return f"{value} ({NOT_APPLYING})" if key in row.not_applying else value


def table_cells(axes: Sequence[Mapping[str, Any]], rows: Sequence[CellRow]) -> tuple[list[str], list[list[str]]]:
    """Headers and cell texts of the combined table: the swept keys, episodes, each metric with its interval."""
    headers = [a["key"] for a in axes] + ["episodes"]
    for _, header, _ in SWEEP_METRICS:
        headers += [header, "95% CI"]
    headers += ["steps", "s/step"]
    body = []
    for row in rows:
        line = [_setting(row, a["key"]) for a in axes] + [str(row.episodes)]
        for key, _, scale in SWEEP_METRICS:
            line += [_value(row, key, scale), _interval(row, key, scale)]
        steps, seconds = row.extra.get("mean_steps"), row.extra.get("s_per_step")
        line += [MISSING if steps is None else f"{steps:.1f}", MISSING if seconds is None else f"{seconds:.3f}"]
        body.append(line)
    return headers, body


def plot_sweep(sweep_dir: Path, axes: Sequence[Mapping[str, Any]], rows: Sequence[CellRow]) -> list[Path]:
    """One chart per plotted metric and swept key; other keys' combinations are separate series."""
    paths = []
    for axis in axes:
        key, values = axis["key"], list(axis["values"])
        others = [a["key"] for a in axes if a["key"] != key]
        groups: dict[tuple[str, ...], dict[str, CellRow]] = {}
        for row in rows:
            group = tuple(str(row.settings[k]) for k in others)
            groups.setdefault(group, {})[str(row.settings[key])] = row
        for metric in PLOTTED:
            header, scale = next((h, s) for k, h, s in SWEEP_METRICS if k == metric)
            series = []
            for group, by_value in groups.items():
                label = ", ".join(f"{k}={v}" for k, v in zip(others, group, strict=True))
                cells = [by_value.get(v) for v in values]
                means = [None if c is None or c.means.get(metric) is None else scale * c.means[metric] for c in cells]
                intervals = [
                    None
                    if c is None or c.intervals.get(metric) is None
                    else tuple(scale * x for x in c.intervals[metric])
                    for c in cells
                ]
                series.append(Series(label, means, intervals))  # type: ignore[arg-type]
            path = sweep_dir / PLOTS_DIR / f"{metric}__{safe_name(key)}.png"
            title = f"{header} against {key} (95% intervals)"
            paths.append(interval_chart(values, series, x_label=key, y_label=header, title=title, path=path))
    return paths


NOT_APPLYING_NOTE = f"({NOT_APPLYING}): the cell's agent does not read this setting (a baseline given a VLM's)."


def format_sweep_markdown(
    headers: Sequence[str], body: Sequence[Sequence[str]], plots: Sequence[str], *, not_applying: bool = False
) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in body]
    lines += ["", "SR intervals: Wilson; other metrics: percentile bootstrap over episodes (95%)."]
    lines += [NOT_APPLYING_NOTE, ""] if not_applying else [""]
    lines += [f"![{Path(p).stem}]({p})" for p in plots]
    return "\n".join(lines) + "\n"


def write_sweep_report(sweep_dir: str | Path) -> Path:
    """(Re)write ``sweep.md``, ``report.html`` and the plots of a sweep folder; returns the report's path.

    Raises:
        PlugnavError: no cell has finished an episode yet.
    """
    sweep_dir = Path(sweep_dir)
    axes, rows = sweep_rows(sweep_dir)
    if not any(row.episodes for row in rows):
        raise PlugnavError(f"{sweep_dir}: no cell of the sweep has a finished episode yet")
    headers, body = table_cells(axes, rows)
    plots = [p.relative_to(sweep_dir).as_posix() for p in plot_sweep(sweep_dir, axes, rows)]
    ignored = any(row.not_applying for row in rows)
    markdown = format_sweep_markdown(headers, body, plots, not_applying=ignored)
    (sweep_dir / MARKDOWN_FILE).write_text(markdown, encoding="utf-8")
    links = [f"{row.name}/report.html" if (sweep_dir / row.name / "report.html").exists() else None for row in rows]
    page = {"title": sweep_dir.name, "axes": axes, "headers": headers, "body": body, "links": links, "plots": plots}
    page["note"] = NOT_APPLYING_NOTE if ignored else ""
    return write_page(sweep_dir / REPORT_FILE, "sweep.html.j2", **page)


SWEEP_FILE = "sweep.json"


SWEEP_FORMAT = 1


def read_sweep(sweep_dir: str | Path) -> dict[str, Any]:
    """``sweep.json`` of a sweep folder.

    Raises:
        ConfigError: there is none, or it is not a sweep document.
    """
    path = Path(sweep_dir) / SWEEP_FILE
    document = read_json_file(path, unreadable=f"{sweep_dir}: not a sweep folder (no {SWEEP_FILE})", error=ConfigError)
    if not isinstance(document, dict) or document.get("format") != SWEEP_FORMAT or "cells" not in document:
        raise ConfigError(f"{path}: not a plugnav sweep file (format {SWEEP_FORMAT} with 'axes' and 'cells')")
    return document
