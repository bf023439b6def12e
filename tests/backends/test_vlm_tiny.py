"""The tiny checkpoint loads through the same from_pretrained path as Qwen2.5-VL-7B and is reproducible."""

from __future__ import annotations

import hashlib
import importlib
import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.hf

transformers = importlib.import_module("transformers")


def _digest(folder: Path, name: str) -> str:
    return hashlib.sha256((folder / name).read_bytes()).hexdigest()


def test_tiny_checkpoint_reloads_as_qwen2_5_vl(tiny_checkpoint: Path) -> None:
    processor = transformers.AutoProcessor.from_pretrained(tiny_checkpoint)
    model = transformers.AutoModelForImageTextToText.from_pretrained(tiny_checkpoint)
    assert type(processor).__name__ == "Qwen2_5_VLProcessor"
    assert type(processor.tokenizer).__name__ == "Qwen2Tokenizer"
    assert type(processor.video_processor).__name__ == "Qwen2VLVideoProcessor"
    assert type(model).__name__ == "Qwen2_5_VLForConditionalGeneration"
    assert sum(p.numel() for p in model.parameters()) < 1_000_000

    tokenizer = processor.tokenizer
    config = model.config
    assert tokenizer.convert_tokens_to_ids("<|image_pad|>") == config.image_token_id
    assert tokenizer.convert_tokens_to_ids("<|video_pad|>") == config.video_token_id
    assert tokenizer.convert_tokens_to_ids("<|vision_start|>") == config.vision_start_token_id
    assert tokenizer.convert_tokens_to_ids("<|vision_end|>") == config.vision_end_token_id
    assert config.get_text_config().vocab_size == len(tokenizer)
    # Special tokens are single tokens and survive a round trip; byte-level BPE encodes any text.
    text = "<|im_start|>user\nturn left ünd gö<|im_end|>"
    ids = tokenizer.encode(text)
    assert tokenizer.convert_tokens_to_ids("<|im_start|>") == ids[0]
    assert tokenizer.decode(ids) == text

    chat = [{"role": "user", "content": [{"type": "text", "text": "go"}, {"type": "video"}, {"type": "image"}]}]
    rendered = processor.apply_chat_template(chat, tokenize=False, add_generation_prompt=True)
    assert rendered == (
        "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n<|im_start|>user\ngo"
        "<|vision_start|><|video_pad|><|vision_end|><|vision_start|><|image_pad|><|vision_end|><|im_end|>\n"
        "<|im_start|>assistant\n"
    )
    video_config = json.loads((tiny_checkpoint / "processor_config.json").read_text())["video_processor"]
    assert video_config["cap_pixels_per_frame"] is False


def test_same_seed_same_files_other_seed_other_weights(tmp_path: Path, tiny_checkpoint: Path) -> None:
    from plugnav.vlm.tiny import make_tiny_checkpoint

    again = make_tiny_checkpoint(tmp_path / "again", seed=0)
    other = make_tiny_checkpoint(tmp_path / "other", seed=1)
    names = sorted(p.name for p in tiny_checkpoint.iterdir())
    assert names == sorted(p.name for p in again.iterdir())
    for name in names:
        assert _digest(again, name) == _digest(tiny_checkpoint, name), name
    assert _digest(other, "model.safetensors") != _digest(tiny_checkpoint, "model.safetensors")
    assert _digest(other, "tokenizer.json") == _digest(tiny_checkpoint, "tokenizer.json")


def test_make_tiny_leaves_the_global_torch_rng_alone(tmp_path: Path) -> None:
    import torch

    from plugnav.vlm.tiny import make_tiny_checkpoint

    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    make_tiny_checkpoint(tmp_path / "t", seed=5)
    assert torch.equal(torch.rand(3), expected)


def test_make_tiny_draws_no_progress_bar_and_restores_the_setting(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from plugnav.vlm.tiny import make_tiny_checkpoint

    logging = transformers.utils.logging
    assert logging.is_progress_bar_enabled()
    make_tiny_checkpoint(tmp_path / "quiet")
    assert "Writing model shards" not in capfd.readouterr().err
    assert logging.is_progress_bar_enabled()
    logging.disable_progress_bar()
    try:
        make_tiny_checkpoint(tmp_path / "quiet-off")
        assert not logging.is_progress_bar_enabled()  # a caller's choice is kept too
    finally:
        logging.enable_progress_bar()


def test_cli_make_tiny_writes_a_loadable_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from plugnav.cli import main

    assert main(["vlm", "make-tiny", "--out", str(tmp_path / "cli")]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "cli")
    assert transformers.AutoConfig.from_pretrained(tmp_path / "cli").model_type == "qwen2_5_vl"


GOLDEN_PROMPTS = Path(__file__).parents[1] / "unit" / "golden"
# Tokens per pre-token piece allowed: Qwen's 151k vocabulary is ~1.0 on common English, a BPE trained on a few
# sentences was 2.2 (twice the sequence length, four times the attention of the real model).
MAX_TOKENS_PER_PIECE = 1.35


def _tokens_per_piece(tokenizer, texts: list[str]) -> float:
    import regex

    qwen2_split = importlib.import_module("transformers.models.qwen2.tokenization_qwen2").PRETOKENIZE_REGEX
    pieces = sum(len(regex.findall(qwen2_split, text)) for text in texts)
    tokens = sum(len(tokenizer.encode(text)) for text in texts)
    return tokens / pieces


def test_prompts_and_instructions_cost_about_as_many_tokens_as_with_qwen(tiny_checkpoint: Path) -> None:
    from plugnav.sim.house.episodes import make_episodes

    tokenizer = transformers.AutoTokenizer.from_pretrained(tiny_checkpoint)
    prompts = [path.read_text(encoding="utf-8") for path in sorted(GOLDEN_PROMPTS.glob("prompt_default_*.txt"))]
    instructions = [episode.instruction_text for episode in make_episodes("val_unseen", 50)]
    assert len(prompts) >= 4
    assert 1.0 <= _tokens_per_piece(tokenizer, prompts) <= MAX_TOKENS_PER_PIECE
    assert 1.0 <= _tokens_per_piece(tokenizer, instructions) <= MAX_TOKENS_PER_PIECE
