"""Ablation sweeps: the Cartesian product of configuration grids, one ordinary run folder per cell.

``DIR/sweep.json`` records the grid and the cells; every cell is ``DIR/<cell name>``, a run folder like any
``plugnav eval --out`` makes, run through :func:`~plugnav.eval.evaluation.evaluate` on its configured executor (so
``run.executor = ray`` spreads each cell's episodes over Ray actors). Rerunning the same sweep resumes: a
finished cell is skipped after reading its records, an unfinished one continues where it stopped.
"""

from __future__ import annotations

import contextlib
import difflib
import itertools
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plugnav.config import RENAMED, Config, apply_overrides, build_config, valid_keys
from plugnav.core import Episode
from plugnav.errors import ConfigError
from plugnav.eval.components import DEFAULT_COMPONENTS, Components, with_agent_requirements
from plugnav.eval.evaluation import evaluate
from plugnav.eval.executors import HoldsSession, RunResult, executor_for
from plugnav.eval.run_folder import safe_name, write_atomic
from plugnav.folders import SWEEP, claim_output, folder_kind
from plugnav.report.sweep_page import SWEEP_FILE, SWEEP_FORMAT, read_sweep


@dataclass(frozen=True)
class Axis:
    """One swept key and the values it takes, in the order given."""

    key: str  # a dotted config key (agent.history_window)
    values: tuple[str, ...]


@dataclass(frozen=True)
class Cell:
    name: str  # the cell's folder under the sweep directory
    settings: Mapping[str, str]  # key -> value of every axis


def parse_axis(item: str) -> Axis:
    """``"agent.frames=1,2"`` -> ``Axis("agent.frames", ("1", "2"))``.

    Raises:
        ConfigError: no ``=``, an unknown key, an empty or repeated value.
    """
    key, sep, values_text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--grid expects KEY=V1,V2,... (for example agent.frames=1,2); got {item!r}")
    if key in RENAMED:
        raise ConfigError(f"--grid: '{key}' is now '{RENAMED[key]}'")
    if key not in valid_keys():
        close = difflib.get_close_matches(key, valid_keys(), n=3, cutoff=0.6)
        hint = f" Did you mean {' or '.join(repr(k) for k in close)}?" if close else ""
        raise ConfigError(f"--grid: unknown key '{key}'.{hint} Valid keys: {', '.join(valid_keys())}")
    values = tuple(v.strip() for v in values_text.split(","))
    if not values or any(not v for v in values):
        raise ConfigError(f"--grid {key}: expected comma-separated values, none empty; got {values_text!r}")
    if len(set(values)) != len(values):
        raise ConfigError(f"--grid {key}: a value is repeated in {values_text!r}")
    return Axis(key, values)


def check_axes(axes: Sequence[Axis]) -> None:
    keys = [a.key for a in axes]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise ConfigError(f"--grid: each key may be swept once; repeated: {', '.join(repeated)}")
    if not axes:
        raise ConfigError("plugnav sweep needs at least one --grid KEY=V1,V2 (or a comma-separated --strategy)")


def _short(key: str, keys: Sequence[str]) -> str:
    """The key's last part when no other swept key ends the same way (agent.frames -> frames)."""
    last = key.rsplit(".", 1)[-1]
    return last if sum(k.rsplit(".", 1)[-1] == last for k in keys) == 1 else key


def cells(axes: Sequence[Axis]) -> list[Cell]:
    """Every combination of the axes' values, the first axis varying slowest; names from the settings."""
    keys = [a.key for a in axes]
    out = []
    for values in itertools.product(*(a.values for a in axes)):
        settings = dict(zip(keys, values, strict=True))
        name = safe_name("__".join(f"{_short(k, keys)}={v}" for k, v in settings.items()).replace("=", "-"))
        out.append(Cell(name, settings))
    names = [c.name for c in out]
    if len(set(names)) != len(names):
        raise ConfigError("--grid: two cells would share a folder name; use values that differ after cleaning")
    return out


@dataclass(frozen=True)
class SweepPlan:
    out_dir: Path
    axes: tuple[Axis, ...]
    cells: tuple[Cell, ...]
    configs: Mapping[str, Config]  # cell name -> its resolved configuration


def plan_sweep(
    out_dir: str | Path,
    axes: Sequence[Axis],
    *,
    preset: str | None = None,
    config_file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    workers: int | None = None,
) -> SweepPlan:
    """Resolve every cell's configuration (so a bad value fails before anything runs) and check ``sweep.json``.

    Raises:
        ConfigError: a bad key or value in any cell, an agent whose needs the cell's simulator settings cannot meet,
            or ``out_dir`` holds a sweep with another grid.
    """
    check_axes(axes)
    out = Path(out_dir)
    grid = cells(axes)
    configs = {}
    for cell in grid:
        config = build_config(preset=preset, config_file=config_file, overrides=overrides)
        config = apply_overrides(config, cell.settings, source="--grid")
        if workers is not None:
            key = "ray.workers" if config.run.executor == "ray" else "sim.workers"
            config = apply_overrides(config, {key: workers}, source="--workers")
        try:
            with_agent_requirements(config)  # what the cell's agent needs, checked before any cell runs
        except ConfigError as exc:
            raise ConfigError(f"sweep cell {cell.name}: {exc}") from None
        configs[cell.name] = config
    plan = SweepPlan(out, tuple(axes), tuple(grid), configs)
    _check_or_write_sweep_file(plan)
    return plan


# Sections and keys only the VLM agent reads: a cell of another agent accepts them and records them as not applying.
VLM_ONLY_SECTIONS = ("vlm", "hf", "openai")
VLM_ONLY_KEYS = ("agent.strategy",)


def not_applying(config: Config, settings: Mapping[str, str]) -> list[str]:
    """The keys of a cell's settings that its agent does not read (``agent.strategy`` of a ``zero`` cell)."""
    if config.agent.kind == "vlm":
        return []
    return [k for k in settings if k in VLM_ONLY_KEYS or k.split(".")[0] in VLM_ONLY_SECTIONS]


def sweep_document(plan: SweepPlan) -> dict[str, Any]:
    cells = []
    for c in plan.cells:
        cell: dict[str, Any] = {"name": c.name, "settings": dict(c.settings)}
        ignored = not_applying(plan.configs[c.name], c.settings)
        if ignored:
            cell["not_applying"] = ignored  # the agent of this cell does not read them
        cells.append(cell)
    return {
        "format": SWEEP_FORMAT,
        "axes": [{"key": a.key, "values": list(a.values)} for a in plan.axes],
        "cells": cells,
    }


def _check_or_write_sweep_file(plan: SweepPlan) -> None:
    path = plan.out_dir / SWEEP_FILE
    document = sweep_document(plan)
    if folder_kind(plan.out_dir) == SWEEP and path.exists():
        saved = read_sweep(plan.out_dir)
        if saved["axes"] != document["axes"]:
            raise ConfigError(
                f"{path}: this folder holds a sweep over another grid ({_describe_axes(saved['axes'])}); "
                f"this one is {_describe_axes(document['axes'])}. Use another --out folder."
            )
        claim_output(plan.out_dir, SWEEP)
        return
    claim_output(plan.out_dir, SWEEP)
    write_atomic(path, json.dumps(document, indent=2) + "\n")


def _describe_axes(axes: Sequence[Mapping[str, Any]]) -> str:
    return " x ".join(f"{a['key']}={','.join(a['values'])}" for a in axes)


@dataclass(frozen=True)
class CellResult:
    cell: Cell
    run_dir: Path
    ran: int  # episodes run now
    skipped: int  # episodes the folder already held


def run_sweep(
    plan: SweepPlan,
    *,
    command: Sequence[str] | None = None,
    progress: bool | None = None,
    components: Components = DEFAULT_COMPONENTS,
    episodes: Sequence[Episode] | None = None,
    on_cell: Callable[[CellResult], None] | None = None,
) -> list[CellResult]:
    """Run every cell in order (each on its configured executor), resuming what the folders hold."""
    first_of: dict[str, Config] = {}  # each executor's first cell: its session (a Ray instance) serves them all
    for config in plan.configs.values():
        first_of.setdefault(config.run.executor, config)
    with contextlib.ExitStack() as stack:
        for config in first_of.values():
            executor = executor_for(config)
            if isinstance(executor, HoldsSession):  # one Ray for every cell, not one start (seconds) per cell
                stack.enter_context(executor.session(config))
        return _run_cells(plan, command, progress, components, episodes, on_cell)


def _run_cells(
    plan: SweepPlan,
    command: Sequence[str] | None,
    progress: bool | None,
    components: Components,
    episodes: Sequence[Episode] | None,
    on_cell: Callable[[CellResult], None] | None,
) -> list[CellResult]:
    results = []
    for cell in plan.cells:
        run_dir = plan.out_dir / cell.name
        result: RunResult = evaluate(
            plan.configs[cell.name],
            run_dir,
            command=command,
            progress=progress,
            components=components,
            episodes=episodes,
            label=cell.name,
        )
        done = CellResult(cell, run_dir, result.ran, result.skipped)
        results.append(done)
        if on_cell is not None:
            on_cell(done)
    return results
