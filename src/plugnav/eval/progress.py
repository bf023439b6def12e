"""Progress on stderr: a one-line bar on a terminal; plain log lines without one (nohup, SLURM, CI logs).

Off a terminal a run writes a start line (episodes to run, already done, folder), a line every
``LOG_EVERY_EPISODES`` episodes or ``LOG_EVERY_S`` seconds (done/total, SR so far, steps/s, ETA) and an
end line.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TextIO

BAR_WIDTH = 24  # characters
MIN_REDRAW_S = 0.1  # redraw at most this often (steps can be much faster than a terminal)
LOG_EVERY_EPISODES = 10  # off a terminal: a progress line every this many finished episodes ...
LOG_EVERY_S = 60.0  # ... or after this many seconds without one


class Progress:
    """Call :meth:`step` after each agent step and :meth:`episode` after each finished episode.

    Args:
        total: episodes this session will run.
        done: episodes already finished (a resumed run), counted in the bar but not in the rates.
        stream: where to draw; by default stderr.
        enabled: ``True``: the bar; ``False``: nothing; ``None`` (default): the bar on a terminal, log lines off one.
        where: the run folder, named in the log lines.
    """

    def __init__(
        self,
        total: int,
        *,
        done: int = 0,
        successes: int = 0,
        stream: TextIO | None = None,
        enabled: bool | None = None,
        label: str = "",
        where: str = "",
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        tty = _is_tty(self.stream)
        self.enabled = enabled if enabled is not None else tty
        self.logging = enabled is None and not tty
        self.total = total + done
        self.done = done
        self.successes = successes
        self.label = label
        self._start = time.monotonic()
        self._new_episodes = 0
        self._steps = 0
        self._last_draw = 0.0
        self._last_log = self._start
        self._log(f"starting: {total} episode(s) to run, {done} already done" + (f", in {where}" if where else ""))

    def step(self, count: int = 1) -> None:
        self._steps += count
        self._draw()
        if self.logging and time.monotonic() - self._last_log >= LOG_EVERY_S:
            self._log(self.status())

    def episode(self, success: bool) -> None:
        self.done += 1
        self._new_episodes += 1
        self.successes += int(success)
        self._draw(force=True)
        if self.logging and (
            self._new_episodes % LOG_EVERY_EPISODES == 0 or time.monotonic() - self._last_log >= LOG_EVERY_S
        ):
            self._log(self.status())

    def status(self) -> str:
        """``done/total``, SR so far, steps/s and ETA, for a log line."""
        elapsed = max(time.monotonic() - self._start, 1e-9)
        left = self.total - self.done
        eta = _clock(elapsed / self._new_episodes * left) if self._new_episodes else "?"
        sr = f"{100.0 * self.successes / self.done:.1f}%" if self.done else "-"
        return f"{self.done}/{self.total} episodes, SR {sr}, {self._steps / elapsed:.1f} steps/s, ETA {eta}"

    def _log(self, text: str) -> None:
        if not self.logging:
            return
        self._last_log = time.monotonic()
        prefix = f"plugnav: {self.label}: " if self.label else "plugnav: "
        self.stream.write(f"{prefix}{text}\n")
        self.stream.flush()

    def line(self) -> str:
        elapsed = max(time.monotonic() - self._start, 1e-9)
        fraction = self.done / self.total if self.total else 1.0
        filled = round(BAR_WIDTH * fraction)
        bar = "#" * filled + "." * (BAR_WIDTH - filled)
        left = self.total - self.done
        eta = _clock(elapsed / self._new_episodes * left) if self._new_episodes else "?"
        sr = f"{100.0 * self.successes / self.done:.1f}%" if self.done else "-"
        prefix = f"{self.label} " if self.label else ""
        return (
            f"{prefix}[{bar}] {self.done}/{self.total} | SR {sr} | {self._steps / elapsed:.1f} steps/s | "
            f"ETA {eta} | {_clock(elapsed)}"
        )

    def _draw(self, *, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last_draw < MIN_REDRAW_S:
            return
        self._last_draw = now
        self.stream.write("\r\x1b[2K" + self.line())
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
        elapsed = time.monotonic() - self._start
        self._log(f"finished this session: {self._new_episodes} episode(s) in {_clock(elapsed)}; {self.status()}")


def _is_tty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _clock(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def note_nothing_to_do(episodes: int, where: str | Path, stream: TextIO | None = None) -> None:
    """Say that a run folder already holds every episode of its run."""
    out = stream if stream is not None else sys.stderr
    out.write(f"plugnav: nothing to do: all {episodes} episode(s) are already in {where}\n")
    out.flush()
