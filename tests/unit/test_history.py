"""HistoryBuffer: window sizes, order, reset."""

from __future__ import annotations

import pytest

from plugnav.agent.history import HistoryBuffer, HistoryEntry
from plugnav.core import Action


def _filled(n: int) -> HistoryBuffer:
    buffer = HistoryBuffer()
    for step in range(1, n + 1):
        buffer.append(step, Action.MOVE_FORWARD if step % 2 else Action.TURN_LEFT, f"reflection {step}")
    return buffer


def test_window_gives_the_last_w_entries_oldest_first() -> None:
    buffer = _filled(7)
    assert [e.step for e in buffer.window(3)] == [5, 6, 7]
    assert buffer.window(3)[-1] == HistoryEntry(7, Action.MOVE_FORWARD, "reflection 7")


def test_window_larger_than_history_gives_everything() -> None:
    assert [e.step for e in _filled(2).window(5)] == [1, 2]


def test_window_zero_disables_history_but_keeps_the_last_entry() -> None:
    buffer = _filled(4)
    assert buffer.window(0) == ()
    last = buffer.last()
    assert last is not None and last.reflection == "reflection 4"


def test_negative_window_is_an_error() -> None:
    with pytest.raises(ValueError, match=">= 0"):
        _filled(1).window(-1)


def test_reset_clears_everything() -> None:
    buffer = _filled(5)
    buffer.reset()
    assert len(buffer) == 0
    assert buffer.window(5) == ()
    assert buffer.last() is None
