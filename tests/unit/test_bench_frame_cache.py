"""The OpenAI-compatible backend encodes each frame once, however many steps and batches it appears in."""

from __future__ import annotations

import numpy as np
import pytest

from plugnav.config import OpenAIConfig, VLMConfig
from plugnav.core import ImagePart, Message, VideoPart
from plugnav.vlm import openai_compat
from plugnav.vlm.openai_compat import FrameEncoder, OpenAIVisionLanguageModel, encode_jpeg_base64


@pytest.fixture
def encodes(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts calls of the JPEG encoder (and still encodes)."""
    calls: list[int] = []

    def counting(frame: np.ndarray, quality: int) -> str:
        calls.append(id(frame))
        return encode_jpeg_base64(frame, quality)

    monkeypatch.setattr(openai_compat, "encode_jpeg_base64", counting)
    return calls


def _frame(value: int) -> np.ndarray:
    return np.full((16, 16, 3), value, dtype=np.uint8)


def test_a_frame_seen_in_consecutive_steps_is_encoded_once(encodes: list[int]) -> None:
    client = OpenAIVisionLanguageModel(VLMConfig(backend="openai"), OpenAIConfig())
    try:
        a, b, c = _frame(10), _frame(20), _frame(30)
        step1 = [[Message("user", ("frames", ImagePart(a), ImagePart(b)))]]
        step2 = [[Message("user", ("frames", VideoPart((b, c))))]]
        first = client.encode_batch(step1)
        second = client.encode_batch(step2)
    finally:
        client.close()
    assert len(encodes) == 3  # a, b, c: b's second appearance comes from the cache
    b_url = first[0][0]["content"][2]["image_url"]["url"].removeprefix("data:image/jpeg;base64,")
    video = second[0][0]["content"][1]["video_url"]["url"].removeprefix("data:video/jpeg;base64,").split(",")
    assert video[0] == b_url and video[1] == encode_jpeg_base64(c, 90)


def test_equal_pixels_in_another_array_and_eviction_encode_again(encodes: list[int]) -> None:
    encoder = FrameEncoder(quality=90, capacity=2)
    a, same_pixels, other = _frame(1), _frame(1), _frame(2)  # all alive: no id is recycled here
    encoder.base64(a)
    encoder.base64(same_pixels)  # another array: identity, not content, is the key
    assert len(encodes) == 2
    encoder.base64(other)  # evicts a (capacity 2)
    encoder.base64(a)
    assert len(encodes) == 4


def test_a_dead_frame_is_never_served_for_a_recycled_id(encodes: list[int]) -> None:
    encoder = FrameEncoder(quality=90)
    texts = set()
    for value in range(0, 250, 50):  # each array dies after use; CPython often reuses its id
        texts.add(encoder.base64(_frame(value)))
    assert len(encodes) == 5 and len(texts) == 5
