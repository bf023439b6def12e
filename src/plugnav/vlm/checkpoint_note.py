"""What a fine-tuned checkpoint was trained with, and the warnings an evaluation with other settings gets.

``plugnav train sft`` writes ``plugnav_checkpoint.json`` beside the weights (strategy, prompt template hash,
visual input, base model, export folder). An evaluation whose ``vlm.model`` is such a folder compares it with
its own configuration: a different strategy or prompt template means the model is asked in words it was not
trained on (:func:`plugnav.eval.components.checkpoint_warnings`). Each mismatch is logged and kept in the run
folder's ``warnings.json``, which ``summary.json`` shows.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from plugnav.config import Config
from plugnav.core import HashesPrompts
from plugnav.tables import STRATEGIES, resolve

NOTE_FILE = "plugnav_checkpoint.json"
log = logging.getLogger(__name__)


def write_note(checkpoint_dir: str | Path, note: dict[str, Any]) -> Path:
    path = Path(checkpoint_dir) / NOTE_FILE
    path.write_text(json.dumps(note, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def read_note(model: str) -> dict[str, Any] | None:
    """The note of a local checkpoint folder; ``None`` for a hub id, a server's model name or a folder without one."""
    path = Path(model).expanduser() / NOTE_FILE
    if not path.is_file():
        return None
    try:
        note = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"unreadable": str(path)}
    return note if isinstance(note, dict) else {"unreadable": str(path)}


def evaluated_visual_input(config: Config) -> str | None:
    """How ``config``'s agent sends frames (``video`` or ``images``): a strategy's own choice, else the config's,
    ``auto`` being video for the transformers backend and images for servers; ``None`` if unknown."""
    try:
        strategy = resolve(STRATEGIES, config.agent.strategy, key="agent.strategy")
    except Exception:  # an unknown strategy fails the run elsewhere, with its own message
        return None
    fixed = getattr(strategy, "visual_input", None)
    if isinstance(fixed, str):
        return fixed
    if config.agent.visual_input != "auto":
        return config.agent.visual_input
    return "video" if config.vlm.backend == "hf" else "images"


def dagger_model_warnings(model: str, strategy: str) -> list[str]:
    """Why a DAgger model may answer the export's prompts unlike it was trained (another strategy)."""
    note = read_note(model)
    if note is None or "unreadable" in note or note.get("strategy") in (None, strategy):
        return []
    return [
        f"--dagger-model {model}: the checkpoint was trained for strategy {note.get('strategy')!r}; this export's "
        f"prompts are {strategy!r}'s, so its DAgger decisions answer prompts it was not trained on"
    ]


def prompt_template_hash(config: Config) -> str:
    """The fingerprint of the prompt templates ``config``'s strategy renders (``core.HashesPrompts``).

    A strategy of one's own that does not hash its templates gets ``"unhashed:<strategy>"``, so a checkpoint
    trained on it still warns when evaluated with another strategy, but not when its templates change.

    Raises:
        ConfigError: the strategy is unknown, or its templates cannot be loaded.
    """
    strategy = resolve(STRATEGIES, config.agent.strategy, key="agent.strategy")
    if isinstance(strategy, HashesPrompts):
        return strategy.template_hash(config)
    return f"unhashed:{config.agent.strategy}"
