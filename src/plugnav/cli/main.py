"""``plugnav``'s entry point: the parser of every command group, and how errors and signals end a command.

No evaluation logic lives here. Any ``PlugnavError`` becomes ``plugnav: error: <message>`` on stderr and exit
status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

from plugnav import __version__
from plugnav.cli import data_commands, model_commands, run_commands
from plugnav.cli.status import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED, Parser
from plugnav.errors import PlugnavError, Terminated

# Process settings the library never changes itself, read by libraries when they load: no Ray usage reports from
# evaluation jobs; OpenMP threads that wait passively instead of spinning against the renderer on a small CPU
# machine (a tiny-model step took 24-40 s spinning and 0.4-1.8 s passive on a loaded 2-core machine). A user's
# value wins.
PROCESS_DEFAULTS = {"RAY_USAGE_STATS_ENABLED": "0", "OMP_WAIT_POLICY": "PASSIVE"}


def main(argv: Sequence[str] | None = None) -> int:
    for name, value in PROCESS_DEFAULTS.items():
        os.environ.setdefault(name, value)
    _log_warnings_to_stderr()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a bad flag (already said in one line)
        return int(exc.code or 0)
    if not hasattr(args, "handler"):
        parser.print_help()
        return EXIT_BAD_INPUT
    previous = _terminate_like_interrupt()
    try:
        return int(args.handler(args) or 0)
    except PlugnavError as exc:
        print(f"plugnav: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # the reader went away (plugnav ... | head): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except Terminated:
        print("plugnav: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("plugnav: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="plugnav",
        description="Vision-and-language navigation with a frozen VLM: evaluate agents on R2R VLN-CE episodes.",
    )
    parser.add_argument("--version", action="version", version=f"plugnav {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    data_commands.add_episodes(sub)
    model_commands.add_vlm(sub)
    data_commands.add_scenes(sub)
    run_commands.add_evaluation(sub)
    run_commands.add_merge(sub)
    run_commands.add_export(sub)
    run_commands.add_sweep(sub)
    run_commands.add_bench(sub)
    data_commands.add_data(sub)
    model_commands.add_train(sub)
    return parser


class _LineFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"plugnav: {record.levelname.lower()}: {record.getMessage()}"


def _log_warnings_to_stderr() -> None:
    """plugnav's warnings as ``plugnav: warning: ...`` lines on stderr (once per process)."""
    logger = logging.getLogger("plugnav")
    if not any(getattr(h, "plugnav_cli", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_LineFormatter())
        handler.setLevel(logging.WARNING)
        handler.plugnav_cli = True  # type: ignore[attr-defined]
        logger.addHandler(handler)


def _terminate_like_interrupt() -> Any:
    """SIGTERM raises ``Terminated`` (a ``KeyboardInterrupt``), so a run stops as on Ctrl-C; the old handler."""

    def terminated(signum: int, frame: Any) -> None:
        raise Terminated

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, terminated)
