"""The results table: one row per run (and per published peer), the paper's columns first.

Columns: DTG (m), SR (%), SPL (%) — Duan and Tang's — then TL, NE, OS, nDTW, sDTW, mean steps,
decisions and model calls per episode (``summary.json``'s ``decisions`` and ``model_calls``), the SR 95%
interval, the share of steps with a parse error, tokens per step, seconds per step and episodes per hour.
DTG and NE are the same quantity (the final geodesic distance to the goal); the paper calls it DTG and
VLN-CE calls it NE, so both are listed.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from dataclasses import fields as dataclass_fields
from importlib import resources
from pathlib import Path
from typing import Any

from plugnav.config import flatten
from plugnav.core import AgentSpec
from plugnav.eval.run_folder import EPISODES_FILE, SUMMARY_FILE, read_config_document, read_records
from plugnav.eval.run_summary import read_summary, read_warnings
from plugnav.eval.selection import EMBEDDED_PREFIX
from plugnav.scoring.summary import summarize

AGENT_SPEC_FIELDS = tuple(f.name for f in dataclass_fields(AgentSpec))

MISSING = "–"  # a value a run or a paper does not have


@dataclass(frozen=True)
class Column:
    header: str
    key: str  # summary.json key
    format: Callable[[Any], str]


def _metres(value: Any) -> str:
    return f"{value:.2f}"


def _percent(value: Any) -> str:
    return f"{100.0 * value:.1f}"


def _interval(value: Any) -> str:
    low, high = value
    return f"[{100.0 * low:.1f}, {100.0 * high:.1f}]"


def _number(digits: int) -> Callable[[Any], str]:
    return lambda value: f"{value:.{digits}f}"


COLUMNS: tuple[Column, ...] = (
    Column("DTG (m)", "distance_to_goal", _metres),
    Column("SR (%)", "success", _percent),
    Column("SPL (%)", "spl", _percent),
    Column("TL (m)", "path_length", _metres),
    Column("NE (m)", "distance_to_goal", _metres),
    Column("OS (%)", "oracle_success", _percent),
    Column("nDTW (%)", "ndtw", _percent),
    Column("sDTW (%)", "sdtw", _percent),
    Column("steps", "mean_steps", _number(1)),
    Column("decisions", "decisions", _number(1)),
    Column("calls", "model_calls", _number(1)),
    Column("SR 95% CI", "sr_ci95", _interval),
    Column("parse err (%)", "parse_error_share", _percent),
    Column("tokens/step", "tokens_per_step", _number(0)),
    Column("s/step", "s_per_step", _number(3)),
    Column("episodes/h", "episodes_per_hour", _number(0)),
    Column("errors", "errors", _number(0)),  # episodes that ended in an error (counted, not in the means)
)


RXR_COLUMNS: tuple[Column, ...] = (
    Column("nDTW (%)", "ndtw", _percent),
    Column("sDTW (%)", "sdtw", _percent),
    *(c for c in COLUMNS if c.key not in ("ndtw", "sdtw")),
)
"""RxR-CE's tables lead with nDTW, its primary metric, then the R2R-CE columns."""


def columns_for(rows: Sequence[Row]) -> tuple[Column, ...]:
    """RXR_COLUMNS when every measured row is an RxR-CE run (its summary lists languages), else COLUMNS."""
    measured = [r for r in rows if not r.published]
    return RXR_COLUMNS if measured and all(r.values.get("languages") for r in measured) else COLUMNS


@dataclass(frozen=True)
class Protocol:
    """What makes two results comparable: the split, the episode count, the step limit, the scenes."""

    split: str
    episodes: int
    max_steps: int | None
    scenes: str

    def describe(self) -> str:
        return f"{self.scenes} {self.split}, {self.episodes} episodes, {self.max_steps} steps"


@dataclass(frozen=True)
class Row:
    name: str
    values: Mapping[str, Any]  # summary.json keys
    protocol: Protocol
    published: bool = False
    source: str = ""
    flags: tuple[str, ...] = field(default=())  # e.g. "privileged stop_on_success"

    def cells(self, columns: Sequence[Column] = COLUMNS) -> list[str]:
        out = []
        for column in columns:
            value = self.values.get(column.key)
            out.append(MISSING if value is None else column.format(value))
        return out


def run_protocol(config: Mapping[str, Any], episodes: int) -> Protocol:
    """The protocol of a run from its nested config dict and its episode count."""
    run = config.get("run", {})
    source = str(run.get("episodes", ""))
    if source.startswith(EMBEDDED_PREFIX):
        split, scenes = source[len(EMBEDDED_PREFIX) :].split(":")[0], "embedded houses"
    else:
        name = Path(source).name
        split, scenes = name.split(".")[0] or source, "episode file"
    return Protocol(split=split, episodes=episodes, max_steps=run.get("max_steps"), scenes=scenes)


def run_row(run_dir: str | Path) -> Row:
    """The table row of a run folder: its ``summary.json``, recomputed from ``episodes.jsonl`` when stale."""
    run_dir = Path(run_dir)
    document = read_config_document(run_dir)
    summary = current_summary(run_dir, document["config"])
    flags = ("privileged: stop_on_success",) if summary.get("stop_on_success") else ()
    flags += ablation_flags(summary.get("ablation") or {})
    return Row(
        name=str(document.get("label") or run_dir.name),
        values=summary,
        protocol=run_protocol(document["config"], int(summary.get("episodes", 0))),
        flags=flags,
    )


def ablation_flags(ablation: Mapping[str, Any]) -> tuple[str, ...]:
    """The row's note on its ablation: ``ablated: vision=shuffle``, or that it did not apply; none without one."""
    parts = [f"{k}={ablation.get(k)}" for k in ("vision", "language") if ablation.get(k, "none") != "none"]
    if not parts:
        return ()
    return (("ablated: " if ablation.get("applies") else "ablation not applying: ") + ", ".join(parts),)


def current_summary(run_dir: Path, config: Mapping[str, Any]) -> dict[str, Any]:
    """``summary.json``, or the summary of the records when the file is missing or older than ``episodes.jsonl``."""
    summary_file, episodes_file = run_dir / SUMMARY_FILE, run_dir / EPISODES_FILE
    stale = not summary_file.exists() or (
        episodes_file.exists() and episodes_file.stat().st_mtime > summary_file.stat().st_mtime
    )
    return summarize(read_records(run_dir), config) if stale else read_summary(run_dir)


# What makes two runs' numbers comparable: (label, dotted config keys).
PROTOCOL_KEYS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("episodes", ("run.episodes", "run.limit", "run.shard", "run.order")),
    ("max steps", ("run.max_steps",)),
    ("simulator", ("sim.backend",)),
    ("embodiment", tuple(f"spec.{name}" for name in AGENT_SPEC_FIELDS)),
    ("VLM strategy", ("agent.strategy",)),  # among runs of agent.kind = vlm: who acts is what a table compares
    ("success distance and stop", ("run.stop_on_success",)),
)


def run_differences(run_dirs: Sequence[str | Path]) -> list[str]:
    """One warning line per protocol aspect in which the runs differ, with each run's value."""
    configs = {}
    for run_dir in run_dirs:
        document = read_config_document(run_dir)
        configs[str(document.get("label") or Path(run_dir).name)] = flatten(document["config"])
    warnings = []
    for label, keys in PROTOCOL_KEYS:
        compared = {n: f for n, f in configs.items() if label != "VLM strategy" or f.get("agent.kind") == "vlm"}
        values = {name: ", ".join(f"{k}={flat.get(k)}" for k in keys if k in flat) for name, flat in compared.items()}
        if len(set(values.values())) > 1:
            per_run = "; ".join(f"{name}: {value}" for name, value in values.items())
            warnings.append(f"warning: the runs differ in {label}, so their numbers are not comparable ({per_run})")
    return warnings


def published_rows() -> list[Row]:
    """Peers' published R2R-CE val-unseen numbers, kept as package data (``report/published.json``)."""
    text = resources.files("plugnav.report").joinpath("published.json").read_text(encoding="utf-8")
    rows = []
    for entry in json.loads(text)["rows"]:
        p = entry["protocol"]
        rows.append(
            Row(
                name=entry["name"],
                values=entry["metrics"],
                protocol=Protocol(p["split"], int(p["episodes"]), p["max_steps"], p["scenes"]),
                published=True,
                source=entry["source"],
            )
        )
    return rows


def format_markdown(rows: Sequence[Row]) -> str:
    """One Markdown table: a row per run, published rows marked as such."""
    columns = columns_for(rows)
    headers = ["run", "episodes", *(c.header for c in columns)]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in rows:
        name = _cell_text(row.name)
        if row.published:
            name += " (published, not measured)"
        if row.flags:
            name += " (" + "; ".join(row.flags) + ")"
        lines.append("| " + " | ".join([name, str(row.protocol.episodes), *row.cells(columns)]) + " |")
    return "\n".join(lines)


def _cell_text(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def protocol_warnings(rows: Sequence[Row]) -> list[str]:
    """One line per published row whose protocol differs from the measured runs', naming what differs."""
    measured = [r for r in rows if not r.published]
    warnings = []
    for peer in (r for r in rows if r.published):
        differences = []
        for name, label in (("scenes", "scenes"), ("split", "split"), ("episodes", "episodes"), ("max_steps", "steps")):
            ours = sorted({str(getattr(r.protocol, name)) for r in measured} - {str(getattr(peer.protocol, name))})
            if ours:
                differences.append(f"{label} {'/'.join(ours)} here vs {getattr(peer.protocol, name)}")
        if differences:
            warnings.append(f"warning: {peer.name} is not directly comparable: {'; '.join(differences)}.")
    return warnings


def compare(run_dirs: Sequence[str | Path], *, published: bool = False) -> str:
    """The Markdown comparison of runs (``plugnav compare``), with sources and protocol warnings."""
    rows = [run_row(d) for d in run_dirs]
    if published:
        rows.extend(published_rows())
    parts = [format_markdown(rows)]
    mismatches = [
        f"warning: {row.name}: {warning}"
        for row, run_dir in zip(rows, run_dirs, strict=False)
        for warning in read_warnings(run_dir)
    ]
    if mismatches:
        parts.append("\n".join(mismatches))
    if len(run_dirs) > 1:
        differences = run_differences(run_dirs)
        if differences:
            parts.append("\n".join(differences))
    if published:
        sources = [f"- {r.name}: {r.source}" for r in rows if r.published]
        parts.append("Published rows (not measured by plugnav):\n" + "\n".join(sources))
        warnings = protocol_warnings(rows)
        if warnings:
            parts.append("\n".join(warnings))
    return "\n\n".join(parts)
