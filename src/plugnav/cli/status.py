"""Exit statuses and the one-line error form every plugnav command shares."""

from __future__ import annotations

import argparse
from typing import NoReturn

EXIT_EPISODE_ERRORS = 1  # the run finished, but some episodes ended in an error
EXIT_BAD_INPUT = 2  # one line on stderr said what was wrong; nothing was lost
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it
EXIT_TERMINATED = 143  # 128 + SIGTERM, what SLURM and Kubernetes expect after they send it


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other plugnav error, with exit status 2."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix("plugnav").strip()
        where = f"{command}: " if command else ""
        self.exit(EXIT_BAD_INPUT, f"plugnav: error: {where}{message} (see {self.prog} --help)\n")
