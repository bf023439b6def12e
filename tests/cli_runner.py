"""The CLI called in this process, as a user's shell would see it: exit status, stdout, stderr.

For the cases where the process boundary is not what is tested (signals, a fresh interpreter's imports and
an installed entry point are tested with real processes); saves each case an interpreter start and the
imports of torch, transformers and MiniWorld, which this process has made already.
"""

from __future__ import annotations

import contextlib
import io
import logging
import sys
from dataclasses import dataclass
from typing import TextIO

from plugnav.cli import main


@dataclass(frozen=True)
class CliResult:
    """What one CLI call left: its exit status and what it wrote."""

    returncode: int
    stdout: str
    stderr: str


def run_cli(*args: str, check: bool = True) -> CliResult:
    """``plugnav ARGS`` in this process, with its own stdout and stderr (also usable in module fixtures).

    Args:
        args: the command line after ``plugnav``.
        check: raise, with the stderr tail, when the command does not exit with status 0.

    Raises:
        AssertionError: ``check`` and a nonzero exit status.
    """
    out, err = io.StringIO(), io.StringIO()
    logger = logging.getLogger("plugnav")
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        # Its warning lines into this call's stderr. Assigned, not setStream(): that flushes the old stream,
        # which may be an earlier test's capture, closed since.
        before = {h: _swap(h, err) for h in _cli_handlers(logger)}
        try:
            code = main(list(args))
        finally:
            for handler in _cli_handlers(logger):  # back to where they wrote; one this call made: to stderr
                _swap(handler, before.get(handler, sys.__stderr__))
    if check and code != 0:
        raise AssertionError(f"plugnav {' '.join(args)} exited {code}:\n{err.getvalue()[-3000:]}")
    return CliResult(code, out.getvalue(), err.getvalue())


def _cli_handlers(logger: logging.Logger) -> list[logging.StreamHandler]:
    return [h for h in logger.handlers if getattr(h, "plugnav_cli", False) and isinstance(h, logging.StreamHandler)]


def _swap(handler: logging.StreamHandler, stream: TextIO) -> TextIO:
    with handler.lock or contextlib.nullcontext():
        old, handler.stream = handler.stream, stream
    return old
