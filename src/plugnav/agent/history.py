"""The agent's memory within one episode: what it did and what it concluded at each step."""

from __future__ import annotations

from dataclasses import dataclass

from plugnav.core import Action


@dataclass(frozen=True)
class HistoryEntry:
    """One past decision, as the prompt shows it."""

    step: int  # 1-based step number, as the prompt counts steps
    action: Action
    reflection: str  # the model's summary at that step; "" when its reply could not be parsed


class HistoryBuffer:
    """All decisions of the current episode, oldest first; the prompt reads the last W.

    The buffer keeps the whole episode (at most the step budget, a few hundred short entries), so
    the window can be any size and the last reflection is there even when the window is 0.
    """

    def __init__(self) -> None:
        self._entries: list[HistoryEntry] = []

    def reset(self) -> None:
        """Forget everything: called at every episode start, so no memory leaks between episodes."""
        self._entries.clear()

    def append(self, step: int, action: Action, reflection: str) -> None:
        self._entries.append(HistoryEntry(step=step, action=action, reflection=reflection))

    def window(self, size: int) -> tuple[HistoryEntry, ...]:
        """The last ``size`` entries, oldest first; ``size = 0`` (history disabled) gives none."""
        if size < 0:
            raise ValueError(f"history window must be >= 0; got {size}")
        return tuple(self._entries[-size:]) if size else ()

    def last(self) -> HistoryEntry | None:
        """The most recent entry, or ``None`` at the start of an episode."""
        return self._entries[-1] if self._entries else None

    def __len__(self) -> int:
        return len(self._entries)
