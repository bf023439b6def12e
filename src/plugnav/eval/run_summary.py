"""A run's ``summary.json`` and ``warnings.json``: written from the run folder's records, read by reports."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from plugnav.errors import PlugnavError
from plugnav.eval.run_folder import (
    CONFIG_FILE,
    EPISODES_FILE,
    SUMMARY_FILE,
    read_config_document,
    read_records,
    write_atomic,
)
from plugnav.folders import read_json_file
from plugnav.scoring.records import finite_json
from plugnav.scoring.summary import summarize

log = logging.getLogger(__name__)


WARNINGS_FILE = "warnings.json"


def record_warnings(run_dir: str | Path, warnings: list[str]) -> None:
    """Log each warning and keep them in ``warnings.json`` (removed when there are none)."""
    path = Path(run_dir) / WARNINGS_FILE
    for warning in warnings:
        log.warning("%s", warning)
    if warnings:
        path.write_text(json.dumps(warnings, indent=2) + "\n", encoding="utf-8")
    elif path.exists():
        path.unlink()


def read_warnings(run_dir: str | Path) -> list[str]:
    path = Path(run_dir) / WARNINGS_FILE
    try:
        warnings = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    return [str(w) for w in warnings] if isinstance(warnings, list) else []


def write_summary(run_dir: str | Path) -> dict[str, Any]:
    """Recompute ``summary.json`` from ``episodes.jsonl`` (and ``config.json``) and write it."""
    run_dir = Path(run_dir)
    if not (run_dir / CONFIG_FILE).exists() and not (run_dir / EPISODES_FILE).exists():
        raise PlugnavError(f"{run_dir}: not a run folder (it has neither {CONFIG_FILE} nor {EPISODES_FILE})")
    config = read_config_document(run_dir)["config"] if (run_dir / CONFIG_FILE).exists() else None
    summary = summarize(read_records(run_dir), config)
    warnings = read_warnings(run_dir)
    if warnings:
        summary["warnings"] = warnings
    write_atomic(run_dir / SUMMARY_FILE, json.dumps(finite_json(summary), indent=2, allow_nan=False) + "\n")
    return summary


def read_summary(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / SUMMARY_FILE
    return read_json_file(path, unreadable=f"{path}: no summary; run `plugnav report {run_dir}` to write it")
