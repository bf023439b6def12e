"""One exported example as a dataset row, and back: the conversation the agent sent plus the expert's reply.

A row holds ``messages`` in the chat format of transformers' processors and TRL (``{"role", "content": [{"type":
"text", "text"}, {"type": "image"}, {"type": "video"}]}``, the assistant's reply last) and ``images``, every frame of
the prompt in order. ``frames_per_part`` says how many of them each visual part takes (1 for an image, k for a
video of k frames) and ``frame_ids`` which episode frames they are, so :func:`row_conversation` rebuilds exactly
the :class:`~plugnav.core.Message` objects the agent built.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
from PIL import Image

from plugnav.core import ImagePart, Message, VideoPart, render_messages

COLUMNS = (
    "messages",
    "images",
    "frames_per_part",
    "frame_ids",
    "episode_id",
    "scene_id",
    "step",
    "tag",
    "action",
    "executed_action",
    "label",
    "executed_label",
    "prompt",
)


def features() -> Any:
    """The ``datasets.Features`` of an export (images as the ``Image`` feature)."""
    from datasets import Features, Image, List, Value

    part = {"type": Value("string"), "text": Value("string")}
    return Features(
        {
            "messages": List({"role": Value("string"), "content": List(part)}),
            "images": List(Image()),
            "frames_per_part": List(Value("int32")),
            "frame_ids": List(Value("int32")),
            "episode_id": Value("string"),
            "scene_id": Value("string"),
            "step": Value("int32"),  # 1-based step of the episode
            "tag": Value("string"),  # the call's purpose ("decide", ...)
            "action": Value("string"),  # the primitive action the expert's answer begins with at this step
            "executed_action": Value("string"),  # the primitive action the rollout carried out at this step
            # The expert's answer in the reply's terms: an action name (seed), a waypoint number or "stop"
            # (waypoints), "reached" or "not reached" (a verify_stop call); and the answer the rollout was given.
            "label": Value("string"),
            "executed_label": Value("string"),  # differs from label on DAgger decisions
            "prompt": Value("string"),  # core.render_messages of the conversation, frames as indices
        }
    )


def conversation_row(messages: Sequence[Message], reply: str) -> dict[str, Any]:
    """The ``messages``/``images``/``frames_per_part``/``frame_ids``/``prompt`` columns of one example."""
    chat: list[dict[str, Any]] = []
    images: list[Image.Image] = []
    per_part: list[int] = []
    ids: list[int] = []
    for message in messages:
        content: list[dict[str, Any]] = []
        for part in message.content:
            if isinstance(part, str):
                content.append({"type": "text", "text": part})
            elif isinstance(part, VideoPart):
                content.append({"type": "video", "text": None})
                images.extend(Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in part.frames)
                per_part.append(len(part.frames))
                ids.extend(part.frame_ids if part.frame_ids else [-1] * len(part.frames))
            else:
                content.append({"type": "image", "text": None})
                images.append(Image.fromarray(np.asarray(part.image, dtype=np.uint8)))
                per_part.append(1)
                ids.append(part.frame if part.frame is not None else -1)
        chat.append({"role": message.role, "content": content})
    chat.append({"role": "assistant", "content": [{"type": "text", "text": reply}]})
    return {
        "messages": chat,
        "images": images,
        "frames_per_part": per_part,
        "frame_ids": ids,
        "prompt": render_messages(messages),
    }


def row_conversation(row: Mapping[str, Any]) -> tuple[list[Message], str]:
    """The conversation (without the reply) and the reply of a row, as the agent's ``Message`` objects."""
    images = [np.asarray(_rgb(image)) for image in row["images"]]
    per_part = list(row["frames_per_part"])
    ids = list(row["frame_ids"])
    messages: list[Message] = []
    taken = parts = 0
    chat = list(row["messages"])
    for entry in chat[:-1]:
        content: list[str | ImagePart | VideoPart] = []
        for part in entry["content"]:
            if part["type"] == "text":
                content.append(part["text"] or "")
                continue
            n = per_part[parts]
            frames, frame_ids = images[taken : taken + n], ids[taken : taken + n]
            parts, taken = parts + 1, taken + n
            if part["type"] == "video":
                known = tuple(frame_ids) if all(i >= 0 for i in frame_ids) else ()
                content.append(VideoPart(tuple(frames), known))
            else:
                content.append(ImagePart(frames[0], frame_ids[0] if frame_ids[0] >= 0 else None))
        messages.append(Message(entry["role"], tuple(content)))
    reply = "".join(p["text"] or "" for p in chat[-1]["content"] if p["type"] == "text")
    return messages, reply


def _rgb(image: Any) -> Any:
    return image.convert("RGB") if isinstance(image, Image.Image) and image.mode != "RGB" else image


@contextlib.contextmanager
def quiet_datasets() -> Iterator[None]:
    """``datasets``' progress bars off inside (a bar per one-episode shard is only noise), back as they were after.

    Also a decorator. Without ``datasets`` installed it does nothing: the caller says what to install.
    """
    try:
        import datasets
    except ImportError:
        yield
        return
    enabled = not datasets.are_progress_bars_disabled()
    datasets.disable_progress_bars()
    try:
        yield
    finally:
        if enabled:
            datasets.enable_progress_bars()
