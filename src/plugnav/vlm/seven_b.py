"""Qwen2.5-VL-7B-Instruct's architecture with random weights: what the 7B costs per step, without its 16 GB file.

Speed does not depend on the weights' values, so a model of the 7B's exact shape with random bf16 weights,
built directly on the GPU, costs what the real 7B costs for a fixed number of generated tokens. The numbers
below are copied from the public checkpoint's ``config.json`` (``SOURCE``); ``Qwen2_5_VLConfig()``'s defaults
are not the 7B. A folder written by :func:`plugnav.vlm.tiny.make_tiny_checkpoint` with ``size="7b-shape"`` holds
this config, the tiny tokenizer and Qwen's processors, and :data:`RANDOM_WEIGHTS_MARKER` instead of weights:
:func:`plugnav.vlm.checkpoints.load_model` builds the weights on the device at load.
"""

from __future__ import annotations

from typing import Any

SOURCE = "https://huggingface.co/Qwen/Qwen2.5-VL-7B-Instruct/blob/main/config.json"
RANDOM_WEIGHTS_MARKER = "plugnav_random_weights.json"
"""A folder holding this file has a config but no weights: they are drawn at random on the device at load."""

# The language model (``text_config``): hidden 3584 = 28 heads x 128; 4 key-value heads (grouped-query attention).
TEXT: dict[str, Any] = {
    "hidden_size": 3584,
    "intermediate_size": 18944,
    "num_hidden_layers": 28,
    "num_attention_heads": 28,
    "num_key_value_heads": 4,
    "vocab_size": 152064,  # the logits' width; Qwen's tokenizer uses 151,665 of them
    "max_position_embeddings": 128000,
    "rms_norm_eps": 1e-06,
    "hidden_act": "silu",
    "tie_word_embeddings": False,
    # M-RoPE: temporal, height and width sections sum to half the head dimension (64).
    "rope_parameters": {"rope_type": "default", "rope_theta": 1000000.0, "mrope_section": [16, 24, 24]},
}
# The vision tower (``vision_config``): 14-pixel patches, 2 frames per temporal patch, 2x2 patches merged into
# one token projected to the text width; windowed attention except in the four full-attention blocks.
VISION: dict[str, Any] = {
    "depth": 32,
    "hidden_size": 1280,
    "intermediate_size": 3420,
    "num_heads": 16,
    "in_chans": 3,
    "out_hidden_size": 3584,
    "patch_size": 14,
    "spatial_merge_size": 2,
    "temporal_patch_size": 2,
    "window_size": 112,
    "fullatt_block_indexes": [7, 15, 23, 31],
    "tokens_per_second": 2,
    "hidden_act": "silu",
}
PARAMETERS = 8_292_166_656  # counted from a meta-device build of TEXT + VISION (tests/unit/test_seven_b.py)
BYTES_PER_PARAMETER_BF16 = 2


def weight_bytes_bf16() -> int:
    """Bytes of the 7B's weights in bf16: what one decoding step at batch 1 reads from GPU memory."""
    return PARAMETERS * BYTES_PER_PARAMETER_BF16


def seven_b_config(transformers: Any, token_ids: dict[str, int]) -> Any:
    """A ``Qwen2_5_VLConfig`` of the 7B's shape with the given special-token ids.

    Args:
        transformers: the imported ``transformers`` module.
        token_ids: ids of ``<|endoftext|>``, ``<|im_end|>``, ``<|image_pad|>``, ``<|video_pad|>``,
            ``<|vision_start|>`` and ``<|vision_end|>`` in the tokenizer that goes with it.
    """
    return transformers.Qwen2_5_VLConfig(
        text_config={
            **TEXT,
            "bos_token_id": token_ids["<|endoftext|>"],
            "eos_token_id": token_ids["<|im_end|>"],
            "pad_token_id": token_ids["<|endoftext|>"],
        },
        vision_config=dict(VISION),
        image_token_id=token_ids["<|image_pad|>"],
        video_token_id=token_ids["<|video_pad|>"],
        vision_start_token_id=token_ids["<|vision_start|>"],
        vision_end_token_id=token_ids["<|vision_end|>"],
        tie_word_embeddings=False,
    )
