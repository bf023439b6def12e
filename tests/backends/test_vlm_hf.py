"""The transformers backend on the tiny checkpoint: video and image input, batching, structured output."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from plugnav.config import Config, HFConfig, VLMConfig
from plugnav.core import Action, Completion, GenerationSettings, ImagePart, Message, VideoPart
from plugnav.errors import ConfigError
from plugnav.testing import check_vlm_backend

pytestmark = pytest.mark.hf

importlib.import_module("transformers")

SIDE = 256  # frames are 256x256, as the embedded simulator renders them
# With min_pixels = 224*224 (the hf_model fixture) a 256x256 frame becomes 252x252: 18x18 patches of 14 px,
# merged 2x2 -> 81 tokens. With the checkpoint's own 256*28*28 it would be upscaled to 448x448 (256 tokens).
TOKENS_PER_FRAME = 81
ACTIONS = {a.value for a in Action}


def _frames(seed: int, n: int = 2) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return tuple(rng.integers(0, 256, (SIDE, SIDE, 3), dtype=np.uint8) for _ in range(n))


def _conversation(i: int, visual: str) -> list[Message]:
    frames = _frames(i)
    parts = (VideoPart(frames),) if visual == "video" else tuple(ImagePart(f) for f in frames)
    instruction = f"Instruction {i}: walk to the " + "red door and " * i + "stop."
    return [Message("system", ("You navigate a house.",)), Message("user", (instruction, *parts, "Your move?"))]


def _check_completion(c: Completion, max_new_tokens: int) -> None:
    assert isinstance(c.text, str)
    assert c.prompt_tokens is not None and c.prompt_tokens > 0
    assert c.completion_tokens is not None and 1 <= c.completion_tokens <= max_new_tokens
    assert c.latency_s > 0


def test_two_frames_as_video_cost_one_frame_of_tokens(hf_model) -> None:
    (video,) = hf_model.generate([_conversation(1, "video")], GenerationSettings(max_new_tokens=12, temperature=0.0))
    (images,) = hf_model.generate([_conversation(1, "images")], GenerationSettings(max_new_tokens=12, temperature=0.0))
    _check_completion(video, 12)
    _check_completion(images, 12)
    # Same text; images add one frame of tokens plus one more <|vision_start|><|vision_end|> pair.
    assert images.prompt_tokens - video.prompt_tokens == TOKENS_PER_FRAME + 2
    assert video.prompt_tokens > TOKENS_PER_FRAME


def test_batch_of_four_matches_four_single_calls(hf_model) -> None:
    # Different instruction lengths and a mix of video and image input: rows are left-padded by different amounts
    # and carry different 3D (mrope) positions; greedy decoding in fp32 must not notice the padding.
    batch = [_conversation(i, "video" if i % 2 == 0 else "images") for i in range(4)]
    together = hf_model.generate(batch, GenerationSettings(max_new_tokens=16, temperature=0.0))
    alone = [hf_model.generate([c], GenerationSettings(max_new_tokens=16, temperature=0.0))[0] for c in batch]
    assert len(together) == 4
    assert len({c.prompt_tokens for c in together}) == 4  # the rows really differ in length
    for t, a in zip(together, alone, strict=True):
        assert (t.text, t.prompt_tokens, t.completion_tokens) == (a.text, a.prompt_tokens, a.completion_tokens)
    assert len({t.text for t in together}) > 1  # not one reply repeated


def test_completion_tokens_stop_at_end_of_sequence(hf_model) -> None:
    # A schema with one short value forces <|im_end|> early, while max_new_tokens leaves room for padding.
    schema = {"type": "object", "properties": {"a": {"enum": ["x"]}}, "required": ["a"], "additionalProperties": False}
    batch = [_conversation(0, "video"), _conversation(1, "video")]
    for c in hf_model.generate(batch, GenerationSettings(max_new_tokens=40, temperature=0.0, json_schema=schema)):
        assert json.loads(c.text) == {"a": "x"}
        assert 2 <= c.completion_tokens < 40


def test_completion_length_counts_through_the_first_end_token() -> None:
    from plugnav.vlm.hf import _completion_length

    end, pad = 9, 8
    assert _completion_length(np.array([3, 4, end, pad, pad]), (end, pad)) == 3
    assert _completion_length(np.array([3, 4, end, end]), (end,)) == 3
    assert _completion_length(np.array([end]), (end,)) == 1
    assert _completion_length(np.array([3, 4, 5]), (end,)) == 3  # cut off by max_new_tokens


def test_structured_output_always_parses(hf_model) -> None:
    import torch

    from plugnav.agent.parsing import parse_reply, reply_schema

    schema = reply_schema(20)
    max_new_tokens = 120  # enough for 20 characters even as single bytes, so every reply closes its object
    seen = []
    torch.manual_seed(0)  # the sampled calls
    for call in range(5):  # 20 replies: 5 calls of 4, greedy and sampled
        batch = [_conversation(4 * call + i, "video" if i % 2 else "images") for i in range(4)]
        temperature = 0.0 if call % 2 == 0 else 1.0
        for c in hf_model.generate(
            batch, GenerationSettings(max_new_tokens=max_new_tokens, temperature=temperature, json_schema=schema)
        ):
            assert c.completion_tokens < max_new_tokens, c.text
            # Byte-level tokens can put raw control characters inside strings: json needs strict=False.
            reply = json.loads(c.text, strict=False)
            assert list(reply) == ["action", "reflection"]
            assert reply["action"] in ACTIONS
            # xgrammar counts code points, and admits UTF-8-encoded surrogates (invalid UTF-8), which decode to
            # three U+FFFD each: a decoded reflection can run 2 characters over per such code point.
            assert len(reply["reflection"].replace("\ufffd", "")) <= 20
            decision = parse_reply(c.text, fallback=Action.TURN_LEFT)
            assert decision.parse_error is None and decision.action.value == reply["action"]
            seen.append(reply["action"])
    assert len(seen) == 20


def test_unconstrained_random_replies_are_not_json(hf_model) -> None:
    replies = hf_model.generate([_conversation(7, "video")], GenerationSettings(max_new_tokens=30, temperature=0.0))
    with pytest.raises(ValueError):
        json.loads(replies[0].text, strict=False)


def test_sampling_uses_the_temperature(hf_model) -> None:
    import torch

    batch = [_conversation(3, "video")] * 3
    torch.manual_seed(0)
    sampled = hf_model.generate(batch, GenerationSettings(max_new_tokens=16, temperature=1.5))
    greedy = hf_model.generate(batch, GenerationSettings(max_new_tokens=16, temperature=0.0))
    assert len({c.text for c in greedy}) == 1
    assert len({c.text for c in sampled}) > 1  # identical rows diverge only when sampled


def test_missing_hub_model_offline_names_the_alternatives() -> None:
    from plugnav.vlm.hf import HFVisionLanguageModel

    with pytest.raises(ConfigError) as info:
        HFVisionLanguageModel(VLMConfig(model="plugnav-tests/no-such-model"), HFConfig())
    message = str(info.value)
    assert "\n" not in message
    assert "plugnav-tests/no-such-model" in message
    assert "--vlm openai" in message and "make-tiny" in message


def test_make_vlm_picks_the_backend(tiny_checkpoint: Path) -> None:
    from plugnav.vlm import make_vlm
    from plugnav.vlm.hf import HFVisionLanguageModel

    model = make_vlm(Config(vlm=VLMConfig(backend="hf", model=str(tiny_checkpoint))))
    assert isinstance(model, HFVisionLanguageModel)
    assert model.prefers_visual_input == "video"
    with pytest.raises(ConfigError, match=r"vlm\.backend"):
        make_vlm(Config(vlm=VLMConfig(backend="nope")))


def test_cli_check_in_process(tiny_checkpoint: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from plugnav.cli import main

    args = ["vlm", "check", "--vlm", "hf", "--model", str(tiny_checkpoint), "--max-new-tokens", "24"]
    assert main([*args, "--set", "hf.min_pixels=50176"]) == 0
    out = capsys.readouterr().out
    assert "frames:      2 as video" in out
    assert "structured:  on" in out
    assert "tokens:      prompt " in out
    # Constrained, with "action" first: even a reply cut off inside the reflection yields its action.
    parsed = out.split("parsed:")[1].split()[0]
    assert parsed in ACTIONS and "fallback" not in out


def test_cpu_threads_sets_torchs_thread_count(tiny_checkpoint: Path) -> None:
    import torch

    from plugnav.vlm.hf import HFVisionLanguageModel

    before = torch.get_num_threads()
    wanted = 2 if before == 1 else 1  # another count than the one the tests run with
    try:
        HFVisionLanguageModel(VLMConfig(model=str(tiny_checkpoint)), HFConfig(cpu_threads=wanted))
        assert torch.get_num_threads() == wanted
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("video", [False, True])
def test_the_transformers_backend_passes_the_conformance_check(hf_model, video: bool) -> None:
    check_vlm_backend(hf_model, video=video)
