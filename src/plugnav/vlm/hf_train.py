"""Training inputs for a transformers VLM: the same chat template, processor and pixel bounds as inference.

:func:`encode_for_training` turns conversations (the agent's ``Message`` objects) and target replies into
padded model inputs with ``labels``: the reply tokens and the end-of-turn token are learned, every prompt
token (system, user, frames) and every pad is masked with ``-100``. The prompt is rendered exactly as
:class:`plugnav.vlm.hf.HFVisionLanguageModel` renders it at test time (``add_generation_prompt=True``), and
the reply follows it, so the model learns to continue the very text it will be given.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from plugnav._optional import require
from plugnav.core import Message
from plugnav.vlm.hf import FEATURE, VIDEO_FPS, _chat_message
from plugnav.vlm.triton_guard import block_triton_if_mesa_llvm_loaded

IGNORE_INDEX = -100
"""The label transformers' loss skips."""

END_OF_TURN = "<|im_end|>"
"""What closes an assistant turn in Qwen's chat format; the tokenizer's eos token is used where it is absent."""


def end_of_turn(tokenizer: Any) -> str:
    return END_OF_TURN if END_OF_TURN in tokenizer.get_vocab() else str(tokenizer.eos_token)


def encode_for_training(
    processor: Any,
    conversations: Sequence[Sequence[Message]],
    replies: Sequence[str],
    *,
    min_pixels: int,
    max_pixels: int,
) -> dict[str, Any]:
    """Padded inputs (right-padded) with ``labels`` that keep only each reply and its end-of-turn token.

    Args:
        processor: the checkpoint's processor (chat template, tokenizer, image and video processors).
        conversations: the prompts, as the agent sends them (no assistant turn).
        replies: the target reply of each conversation.
        min_pixels: per image or video frame, as ``vlm.min_pixels`` at test time.
        max_pixels: as ``vlm.max_pixels``.
    """
    block_triton_if_mesa_llvm_loaded()
    torch = require("torch", feature=FEATURE)
    tokenizer = processor.tokenizer
    end = end_of_turn(tokenizer)
    texts: list[str] = []
    images: list[np.ndarray] = []
    videos: list[np.ndarray] = []
    for conversation, reply in zip(conversations, replies, strict=True):
        chat = [_chat_message(message, images, videos) for message in conversation]
        prompt = processor.apply_chat_template(chat, tokenize=False, add_generation_prompt=True)
        texts.append(prompt + reply + end)
    pixels = {"shortest_edge": min_pixels, "longest_edge": max_pixels}
    videos_kwargs: dict[str, Any] = {"size": pixels, "cap_pixels_per_frame": False}
    if videos:
        videos_kwargs["video_metadata"] = [
            {"total_num_frames": len(v), "fps": VIDEO_FPS, "frames_indices": list(range(len(v)))} for v in videos
        ]
    side = tokenizer.padding_side
    tokenizer.padding_side = "right"
    try:
        inputs = processor(
            text=texts,
            images=images or None,
            videos=videos or None,
            padding=True,
            return_tensors="pt",
            images_kwargs={"size": pixels},
            videos_kwargs=videos_kwargs,
        )
    finally:
        tokenizer.padding_side = side
    inputs.pop("video_metadata", None)
    labels = torch.full_like(inputs["input_ids"], IGNORE_INDEX)
    for row, reply in enumerate(replies):
        learned = len(tokenizer(reply + end, add_special_tokens=False)["input_ids"])
        length = int(inputs["attention_mask"][row].sum())
        labels[row, length - learned : length] = inputs["input_ids"][row, length - learned : length]
    inputs["labels"] = labels
    return dict(inputs)
