"""``plugnav train merge``: a LoRA adapter folded into its base model, as a checkpoint vLLM can serve."""

from __future__ import annotations

import shutil
from pathlib import Path

from plugnav.vlm.checkpoint_note import NOTE_FILE, read_note, write_note


def merge_checkpoint(adapter_dir: str | Path, out_dir: str | Path, *, force: bool = False) -> Path:
    """Write ``adapter_dir`` merged into its base to ``out_dir``, with the processor and the training note.

    Raises:
        ConfigError: ``adapter_dir`` is not a LoRA adapter folder, or its base cannot be loaded.
        PlugnavError: ``out_dir`` is a file or a folder of another kind (a model only with ``force``).
    """
    from plugnav.vlm.checkpoints import merge_adapter

    out = merge_adapter(adapter_dir, out_dir, force=force)
    note = read_note(str(adapter_dir))
    if note is not None and "unreadable" not in note:
        write_note(out, {**note, "kind": "merged", "adapter": str(Path(adapter_dir).resolve())})
    elif (Path(adapter_dir) / NOTE_FILE).is_file():
        shutil.copy(Path(adapter_dir) / NOTE_FILE, out / NOTE_FILE)
    return out
