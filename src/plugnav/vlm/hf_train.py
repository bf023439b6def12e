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
    decision_spans: Sequence[tuple[int, int] | None] | None = None,
    decision_weight: float = 1.0,
) -> dict[str, Any]:
    """Padded inputs (right-padded) with ``labels`` that keep only each reply and its end-of-turn token.

    Args:
        processor: the checkpoint's processor (chat template, tokenizer, image and video processors).
        conversations: the prompts, as the agent sends them (no assistant turn).
        replies: the target reply of each conversation.
        min_pixels: per image or video frame, as ``vlm.min_pixels`` at test time.
        max_pixels: as ``vlm.max_pixels``.
        decision_spans: per reply, the character span ``[start, end)`` of its decision (``None``: none); with
            ``decision_weight`` != 1 the inputs get ``loss_weights``: ``decision_weight`` on every learned token
            that overlaps the span, 1 on the other learned tokens, 0 elsewhere (see :func:`weighted_token_loss`).
        decision_weight: the loss weight of the decision's tokens.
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
    weighted = decision_spans is not None and decision_weight != 1.0
    weights = torch.zeros(inputs["input_ids"].shape, dtype=torch.float32)
    for row, reply in enumerate(replies):
        encoded = tokenizer(reply + end, add_special_tokens=False, return_offsets_mapping=weighted)
        learned = len(encoded["input_ids"])
        length = int(inputs["attention_mask"][row].sum())
        labels[row, length - learned : length] = inputs["input_ids"][row, length - learned : length]
        weights[row, length - learned : length] = 1.0
        span = decision_spans[row] if weighted and decision_spans is not None else None
        if span is not None:
            for k, (start, stop) in enumerate(encoded["offset_mapping"]):
                if start < span[1] and stop > span[0]:  # the token overlaps the decision's characters
                    weights[row, length - learned + k] = decision_weight
    inputs["labels"] = labels
    if weighted:
        inputs["loss_weights"] = weights
    return dict(inputs)


def weighted_token_loss(logits: Any, labels: Any, weights: Any) -> Any:
    """Next-token cross-entropy, each learned token weighted: ``sum(w * ce) / sum(w)`` over the batch.

    Args:
        logits: (batch, length, vocab) float.
        labels: (batch, length) int, ``IGNORE_INDEX`` where nothing is learned.
        weights: (batch, length) float, aligned with ``labels`` (token t's weight scores predicting token t).
    """
    torch = require("torch", feature=FEATURE)
    shifted_logits = logits[:, :-1, :].float()
    shifted_labels, shifted_weights = labels[:, 1:], weights[:, 1:].to(shifted_logits.device)
    losses = torch.nn.functional.cross_entropy(
        shifted_logits.reshape(-1, shifted_logits.shape[-1]),
        shifted_labels.reshape(-1),
        ignore_index=IGNORE_INDEX,
        reduction="none",
    ).reshape(shifted_labels.shape)
    w = shifted_weights * (shifted_labels != IGNORE_INDEX)
    return (losses * w).sum() / w.sum().clamp_min(1e-12)
