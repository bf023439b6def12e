"""The instant model: a measuring instrument that answers at once, so only plugnav's own time is left.

It is not a test double: ``plugnav bench`` uses it to time the agent and the runner around the model
(prompt building, optional client-side frame encoding, parsing, recording) with the model's own time
taken out of the loop.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence

from plugnav.core import Action, Completion, GenerationSettings, Message

# A moving pattern (never stop: episodes run their whole step budget), with reflections of a typical length.
SCRIPT: tuple[tuple[Action, str], ...] = (
    (Action.MOVE_FORWARD, "The hallway continues ahead; I keep walking toward the doorway the instruction names."),
    (Action.MOVE_FORWARD, "The doorway is closer now and the kitchen table is visible through it on the right."),
    (Action.TURN_LEFT, "A wall blocks the way ahead, so I turn left to look for the opening into the next room."),
    (Action.MOVE_FORWARD, "The opening is straight ahead; I walk through it as the instruction says."),
)

BatchHook = Callable[[Sequence[Sequence[Message]]], object]
"""Work done on every batch before answering, e.g. a backend's client-side encoding of the frames."""


class InstantModel:
    """``core.VisionLanguageModel`` that replies from :data:`SCRIPT` without computing anything.

    Args:
        on_batch: called with each batch before the replies are made (its time counts as the call's).
        prefers_visual_input: what ``agent.visual_input = auto`` resolves to with this model.

    Attributes:
        calls: ``generate`` calls so far; ``seconds``: wall time spent inside them.
    """

    def __init__(self, *, on_batch: BatchHook | None = None, prefers_visual_input: str = "video") -> None:
        self.on_batch = on_batch
        self.prefers_visual_input = prefers_visual_input
        self.calls = 0
        self.seconds = 0.0
        self._replies = tuple(json.dumps({"action": a.value, "reflection": r}) for a, r in SCRIPT)

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        start = time.perf_counter()
        if self.on_batch is not None:
            self.on_batch(batch)
        replies = [self._replies[(self.calls + i) % len(self._replies)] for i in range(len(batch))]
        self.calls += 1
        latency = time.perf_counter() - start
        self.seconds += latency
        return [Completion(text=text, latency_s=latency) for text in replies]
