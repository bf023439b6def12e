"""Executors that run a run folder's episodes somewhere other than this process (``run.executor``).

The local executor is :func:`plugnav.eval.evaluation.evaluate` itself; :mod:`.ray` runs episodes on
Ray actors. :func:`evaluate_with_executor` picks one from ``config.run.executor``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from plugnav.config import Config
from plugnav.core import Episode
from plugnav.errors import ConfigError
from plugnav.eval.evaluation import DEFAULT_COMPONENTS, Components, RunResult, evaluate


def evaluate_with_executor(
    config: Config,
    out_dir: str | Path,
    *,
    command: Sequence[str] | None = None,
    progress: bool | None = None,
    components: Components = DEFAULT_COMPONENTS,
    episodes: Sequence[Episode] | None = None,
    label: str = "",
) -> RunResult:
    """:func:`~plugnav.eval.evaluation.evaluate` on the executor ``config.run.executor`` names (same arguments)."""
    if config.run.executor == "local":
        return evaluate(
            config, out_dir, command=command, progress=progress, components=components, episodes=episodes, label=label
        )
    if config.run.executor == "ray":
        from plugnav.eval.executors.ray import evaluate_ray

        return evaluate_ray(
            config, out_dir, command=command, progress=progress, components=components, episodes=episodes, label=label
        )
    raise ConfigError(f"run.executor: expected 'local' or 'ray'; got {config.run.executor!r}")
