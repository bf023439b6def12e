"""The ``plugnav`` command: parse arguments, make one library call, return an exit code.

``main`` builds the parser from one module per command group (``run_commands``, ``data_commands``,
``model_commands``); the flags that set configuration keys come from one table (``flags.KEY_FLAGS``).
"""

from plugnav.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
