"""Executors: where a run folder's episodes run (``run.executor``), behind the one :class:`Executor` protocol.

:data:`plugnav.tables.EXECUTORS` names them: ``local`` (this process, lockstep slots:
:class:`plugnav.eval.evaluation.LocalExecutor`) and ``ray`` (Ray actors, :mod:`.ray`); a ``module:Class`` of
one's own is accepted like any table name. :func:`plugnav.eval.evaluation.evaluate` is the one entry point: it
bundles its arguments in a :class:`RunRequest` and hands it to the executor the configuration names.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from plugnav.config import Config
from plugnav.core import Episode
from plugnav.eval.components import DEFAULT_COMPONENTS, Components
from plugnav.tables import EXECUTORS, resolve


@dataclass(frozen=True)
class RunRequest:
    """One evaluation to run into a run folder: the arguments of :func:`~plugnav.eval.evaluation.evaluate`."""

    config: Config  # the resolved configuration (config.run says which episodes, steps, batch, executor)
    out_dir: Path  # the run folder; created if absent, resumed if it holds this configuration's run
    command: Sequence[str] | None = None  # stored in config.json (None: sys.argv)
    progress: bool | None = None  # the progress bar on stderr; None = only when stderr is a terminal
    components: Components = DEFAULT_COMPONENTS  # how simulators, the model and agents are made
    episodes: Sequence[Episode] | None = None  # run these instead of loading config.run.episodes
    label: str = ""  # the run's name in tables, reports and the progress line


@dataclass(frozen=True)
class RunResult:
    run_dir: Path
    summary: dict[str, Any]
    ran: int  # episodes run by this call
    skipped: int  # episodes the folder already held (resumed)


class Executor(Protocol):
    """Runs a request's episodes somewhere and leaves every record and the summary in its run folder.

    Built by ``from_config(config)``. An executor starts with :func:`plugnav.eval.evaluation.open_run` (the
    folder's lock, resume, the checkpoint warnings) so every executor resumes, refuses and warns alike.
    """

    def run(self, request: RunRequest) -> RunResult:
        """Run what the folder still lacks; raises ``KeyboardInterrupt`` only after the summary is updated."""
        ...


@runtime_checkable
class HoldsSession(Protocol):
    """An executor whose start-up (a Ray instance) several runs in a row can share, as a sweep's cells do."""

    def session(self, config: Config) -> AbstractContextManager[None]:
        """Start what the runs share unless it is already up; stop it on exit if it was started here."""
        ...


def executor_for(config: Config) -> Executor:
    """The executor ``run.executor`` names, built from ``config``.

    Raises:
        ConfigError: the name is neither in :data:`plugnav.tables.EXECUTORS` nor an importable ``module:Class``.
    """
    return resolve(EXECUTORS, config.run.executor, key="run.executor").from_config(config)
