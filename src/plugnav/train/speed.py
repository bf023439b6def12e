"""How fast ``plugnav train sft`` trains: a short LoRA run of the real trainer, its examples/s and peak memory.

On a GPU, :func:`plugnav.train.sft.train_sft` trains in bf16 with gradient checkpointing: the one-GPU recipe
for the 7B. The numbers come from the trainer's own log (``train_runtime``), so they are the run's, first
steps' warm-up included.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from plugnav.train.sft import LOG_FILE, SFTSettings, train_sft
from plugnav.vlm import device


def measure_sft(
    model: str, data: str | Path, out: str | Path, *, steps: int, batch_size: int, lora_rank: int = 16
) -> dict[str, Any]:
    """Train ``steps`` LoRA steps of ``batch_size`` examples on the export ``data``; examples/s, memory, loss.

    Args:
        model: the base model folder (a ``7b-shape`` folder builds its random weights on the GPU).
        data: an export folder (``plugnav data export``).
        out: the adapter folder to write (no intermediate checkpoints: ``save_steps`` lies past the run).
        steps: optimizer steps.
        batch_size: examples per step (no gradient accumulation).
        lora_rank: the adapters' rank.
    """
    settings = SFTSettings(
        data=str(data),
        model=model,
        out=str(out),
        lora_rank=lora_rank,
        max_steps=steps,
        batch_size=batch_size,
        val_fraction=0.0,
        logging_steps=1,
        eval_steps=steps + 1,
        save_steps=steps + 1,
    )
    device.reset_peak_memory()
    train_sft(settings, log=lambda _line: None)
    peak = device.peak_memory_gib()
    history = json.loads((Path(out) / LOG_FILE).read_text(encoding="utf-8"))
    losses = [entry["loss"] for entry in history if "loss" in entry]
    final = next(entry for entry in reversed(history) if "train_runtime" in entry)
    seconds = float(final["train_runtime"])
    return {
        "steps": float(steps),
        "batch_size": float(batch_size),
        "lora_rank": float(lora_rank),
        "seconds": seconds,
        "examples_per_s": steps * batch_size / seconds,
        "s_per_step": seconds / steps,
        "peak_memory_gib": peak,
        "loss_first": float(losses[0]) if losses else float("nan"),
        "loss_last": float(losses[-1]) if losses else float("nan"),
        "bf16_gradient_checkpointing": float(device.cuda_available()),
    }
