"""``habitat.tasks.vln.vln``: ``InstructionData`` and ``VLNEpisode``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from habitat.tasks.nav.nav import NavigationEpisode, not_none


@dataclass
class InstructionData:
    instruction_text: str
    instruction_tokens: list[Any] | None = None


@dataclass(kw_only=True)
class VLNEpisode(NavigationEpisode):
    reference_path: list[list[float]] | None = None
    instruction: InstructionData | None = None
    trajectory_id: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        not_none(self, "reference_path", "instruction", "trajectory_id")
