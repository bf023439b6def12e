"""Bounds of ``plugnav train sft``'s numeric flags, checked before any weight is loaded.

The LoRA rank is bounded by the language model's width (a rank above it adds nothing a full update would not,
and a rank of 100000 filled 23 GB). The batch size and the examples' length (frames included) are bounded by
an estimate of the memory one training step needs against the memory free on the device.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from plugnav.errors import ConfigError

IMAGE_PATCH_PX = 28 * 28  # pixels per merged visual token of Qwen2.5-VL (14 px patches, 2x2 merge)
CHARS_PER_TOKEN = 2.0  # a conservative bound of the prompt text's tokens (byte-level BPE averages 3-4 on English)
USABLE_SHARE = 0.9  # of the free memory, what a step may take


@dataclass(frozen=True)
class ModelDims:
    """The language model's shape, from its ``config.json``."""

    hidden: int
    layers: int
    intermediate: int
    heads: int
    vocab: int
    parameters: int  # approximate count, language model and vision tower


def read_model_dims(model: str) -> ModelDims | None:
    """The dimensions of a local checkpoint folder, an adapter's base, or a cached hub id; ``None`` if unknown."""
    path = _config_path(model)
    if path is None:
        return None
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    text = config.get("text_config") if isinstance(config.get("text_config"), Mapping) else config
    try:
        hidden = int(text["hidden_size"])
        layers = int(text["num_hidden_layers"])
        intermediate = int(text.get("intermediate_size", 4 * hidden))
        heads = int(text.get("num_attention_heads", max(1, hidden // 64)))
        vocab = int(text.get("vocab_size", config.get("vocab_size", 32000)))
    except (KeyError, TypeError, ValueError):
        return None
    per_layer = 4 * hidden * hidden + 3 * hidden * intermediate
    return ModelDims(hidden, layers, intermediate, heads, vocab, layers * per_layer + 2 * vocab * hidden)


def _config_path(model: str) -> Path | None:
    folder = Path(model).expanduser()
    if folder.is_dir():
        if (folder / "config.json").is_file():
            return folder / "config.json"
        return None
    try:
        from huggingface_hub import try_to_load_from_cache

        cached = try_to_load_from_cache(model, "config.json")
    except Exception:  # an id the hub library rejects: the model check names it elsewhere
        return None
    return Path(cached) if isinstance(cached, str) else None


def check_lora_rank(rank: int, dims: ModelDims | None) -> None:
    """Refuse a LoRA rank above the language model's width.

    Raises:
        ConfigError: ``rank`` exceeds ``dims.hidden``.
    """
    if dims is not None and rank > dims.hidden:
        raise ConfigError(
            f"train sft --lora-rank must be at most the model's width ({dims.hidden}); got {rank} "
            "(use --lora-rank 0 to train every weight)"
        )


def example_tokens(prompts: Iterable[str], frame_ids: Iterable[list[int]], max_pixels: int) -> int:
    """An upper estimate of the longest example's tokens: its prompt text and its frames at ``max_pixels``."""
    per_frame = math.ceil(max_pixels / IMAGE_PATCH_PX)
    longest = 0
    for prompt, frames in zip(prompts, frame_ids, strict=True):
        longest = max(longest, math.ceil(len(prompt) / CHARS_PER_TOKEN) + per_frame * len(frames or ()))
    return longest


def step_bytes(dims: ModelDims, *, batch: int, tokens: int, lora_rank: int, bytes_per_value: int) -> int:
    """Memory of one training step: weights, trained weights' gradients and AdamW state, activations and logits."""
    if lora_rank > 0:
        trained = lora_rank * dims.layers * (8 * dims.hidden + 3 * (dims.hidden + dims.intermediate))
    else:
        trained = dims.parameters
    weights = dims.parameters * bytes_per_value + trained * (4 + 8)  # fp32 gradient and two AdamW moments
    # Per token and layer: ~34 h values kept for the backward pass, plus the attention scores (heads x length).
    per_layer = 34 * dims.hidden + 5 * dims.heads * tokens
    activations = batch * tokens * (dims.layers * per_layer + 3 * dims.vocab) * bytes_per_value
    return int(weights + activations)


def free_memory_bytes(cuda: bool) -> int | None:
    """Free memory of the device a step runs on (GPU 0, or the machine's available RAM); ``None`` if unknown."""
    if cuda:
        try:
            import torch

            return int(torch.cuda.mem_get_info()[0])
        except Exception:
            return None
    try:
        with open("/proc/meminfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return None


def check_fits(
    dims: ModelDims | None,
    *,
    batch: int,
    tokens: int,
    lora_rank: int,
    cuda: bool,
    free: int | None = None,
) -> int | None:
    """Refuse a batch whose step cannot fit in the free memory; the estimate in bytes (``None``: not estimated).

    Raises:
        ConfigError: the estimate exceeds :data:`USABLE_SHARE` of the free memory.
    """
    if dims is None or tokens <= 0:
        return None
    need = step_bytes(dims, batch=batch, tokens=tokens, lora_rank=lora_rank, bytes_per_value=2 if cuda else 4)
    free = free_memory_bytes(cuda) if free is None else free
    if free is not None and need > USABLE_SHARE * free:
        where = "GPU" if cuda else "machine"
        raise ConfigError(
            f"train sft: a step of --batch-size {batch} on examples of up to ~{tokens} tokens (frames included) "
            f"needs about {need / 2**30:.1f} GiB; the {where} has {free / 2**30:.1f} GiB free. Lower --batch-size "
            "(raise --grad-accum to keep the effective batch), or export with fewer pixels (hf.max_pixels)"
        )
    return need
