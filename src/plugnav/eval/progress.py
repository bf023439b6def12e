"""A one-line progress bar on stderr: episodes done, ETA, running SR and steps/s (quiet off a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR_WIDTH = 24  # characters
MIN_REDRAW_S = 0.1  # redraw at most this often (steps can be much faster than a terminal)


class Progress:
    """Call :meth:`step` after each agent step and :meth:`episode` after each finished episode.

    Args:
        total: episodes this session will run.
        done: episodes already finished (a resumed run), counted in the bar but not in the rates.
        stream: where to draw; by default stderr.
        enabled: draw at all; by default only when ``stream`` is a terminal.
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
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled if enabled is not None else _is_tty(self.stream)
        self.total = total + done
        self.done = done
        self.successes = successes
        self.label = label
        self._start = time.monotonic()
        self._new_episodes = 0
        self._steps = 0
        self._last_draw = 0.0

    def step(self, count: int = 1) -> None:
        self._steps += count
        self._draw()

    def episode(self, success: bool) -> None:
        self.done += 1
        self._new_episodes += 1
        self.successes += int(success)
        self._draw(force=True)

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


def _is_tty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _clock(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
