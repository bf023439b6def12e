"""Training inputs on the tiny checkpoint: only the reply is learned, and the loss falls on a repeated batch."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from plugnav.core import ImagePart, Message, VideoPart

pytestmark = pytest.mark.hf

importlib.import_module("transformers")

PIXELS = 56 * 56  # small frames: 2x2 merged tokens each


def _conversation(seed: int, video: bool) -> list[Message]:
    rng = np.random.default_rng(seed)
    frames = tuple(rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in range(2))
    parts = (VideoPart(frames, (3, 4)),) if video else tuple(ImagePart(f, 3 + k) for k, f in enumerate(frames))
    text = "Walk past the red box and stop." + " Then wait." * seed
    return [Message("system", ("You navigate a house.",)), Message("user", (text, *parts, "Reply with JSON."))]


REPLIES = [
    json.dumps({"action": "move_forward", "reflection": "The doorway is ahead."}),
    json.dumps({"action": "stop", "reflection": "I am next to the red box."}),
]


def _processor(tiny_checkpoint: Path):
    import transformers

    return transformers.AutoProcessor.from_pretrained(tiny_checkpoint)


@pytest.mark.parametrize("video", [True, False])
def test_prompt_tokens_are_masked_and_only_the_reply_is_learned(tiny_checkpoint: Path, video: bool) -> None:
    from plugnav.vlm.hf_train import IGNORE_INDEX, encode_for_training

    processor = _processor(tiny_checkpoint)
    conversations = [_conversation(0, video), _conversation(3, video)]
    batch = encode_for_training(processor, conversations, REPLIES, min_pixels=PIXELS, max_pixels=PIXELS)
    tokenizer = processor.tokenizer
    ids, labels, mask = batch["input_ids"], batch["labels"], batch["attention_mask"]
    assert int(mask[0].sum()) != int(mask[1].sum())  # the rows differ in length: padding is exercised
    for row, reply in enumerate(REPLIES):
        learned = labels[row] != IGNORE_INDEX
        assert tokenizer.decode(ids[row][learned].tolist()) == reply + "<|im_end|>"
        first = int(np.flatnonzero(learned.numpy())[0])
        assert not learned[:first].any() and bool(learned[first : int(mask[row].sum())].all())
        assert not learned[mask[row] == 0].any()  # pads are never learned
        prompt = tokenizer.decode(ids[row][:first].tolist())
        assert prompt.endswith("<|im_start|>assistant\n")
        assert ("<|video_pad|>" in prompt) == video and ("<|image_pad|>" in prompt) == (not video)


def test_the_loss_goes_down_on_a_repeated_batch(tiny_checkpoint: Path) -> None:
    import torch
    import transformers

    from plugnav.vlm.hf_train import encode_for_training

    processor = _processor(tiny_checkpoint)
    model = transformers.Qwen2_5_VLForConditionalGeneration.from_pretrained(tiny_checkpoint, dtype=torch.float32)
    batch = encode_for_training(
        processor, [_conversation(0, True), _conversation(1, False)], REPLIES, min_pixels=PIXELS, max_pixels=PIXELS
    )
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
    model.train()
    losses = []
    for _ in range(8):
        loss = model(**batch).loss
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.8 * losses[0], losses


def test_an_images_export_is_trls_own_vision_format(tiny_checkpoint: Path, tmp_path: Path) -> None:
    pytest.importorskip("trl")
    from datasets import Dataset
    from trl.trainer.sft_trainer import DataCollatorForVisionLanguageModeling

    from plugnav.config import build_config
    from plugnav.testing import PlaneSimulator
    from plugnav.train.export import ExportSettings, export_dataset, shard_paths

    config = build_config(overrides={"run.max_steps": 3, "agent.visual_input": "images"})
    export_dataset(
        ExportSettings("embedded:val_unseen:1"), config, tmp_path, make_simulator=lambda c: PlaneSimulator(c.spec)
    )
    rows = Dataset.from_parquet([str(p) for p in shard_paths(tmp_path)])
    collator = DataCollatorForVisionLanguageModeling(processor=_processor(tiny_checkpoint))
    batch = collator([{"messages": r["messages"], "images": r["images"]} for r in rows.select(range(2))])
    assert batch["input_ids"].shape[0] == 2 and "pixel_values" in batch


DECISIONS = [  # (reply, its decision's text)
    (REPLIES[0], "move_forward"),
    (REPLIES[1], "stop"),
    (json.dumps({"choice": 3, "reflection": "The third waypoint is the door."}), "3"),
    (json.dumps({"reached": False, "alternative": "turn_left", "reflection": "No box here."}), "false"),
]


def test_the_decision_span_is_the_value_of_the_first_decision_key() -> None:
    from plugnav.train.decision import decision_span

    for reply, decision in DECISIONS:
        start, end = decision_span(reply)
        assert reply[start:end] == decision
    assert decision_span('{"reflection": "no decision"}') is None


def test_the_decision_weight_hits_exactly_the_decision_tokens(tiny_checkpoint: Path) -> None:
    from plugnav.train.decision import decision_span
    from plugnav.vlm.hf_train import IGNORE_INDEX, encode_for_training

    processor = _processor(tiny_checkpoint)
    replies = [reply for reply, _ in DECISIONS]
    conversations = [_conversation(k, k % 2 == 0) for k in range(len(replies))]
    spans = [decision_span(reply) for reply in replies]
    batch = encode_for_training(
        processor, conversations, replies, min_pixels=PIXELS, max_pixels=PIXELS, decision_spans=spans, decision_weight=4
    )
    tokenizer = processor.tokenizer
    for row, (_, decision) in enumerate(DECISIONS):
        weights, labels, ids = batch["loss_weights"][row], batch["labels"][row], batch["input_ids"][row]
        assert bool(((weights > 0) == (labels != IGNORE_INDEX)).all())  # weighted = learned, nothing else
        heavy = (weights == 4).nonzero().flatten().tolist()
        assert heavy == list(range(heavy[0], heavy[-1] + 1))  # one run of tokens
        text = tokenizer.decode(ids[heavy].tolist())
        assert decision in text and len(text.strip(' "')) <= len(decision) + 1, (text, decision)
        assert int((weights == 1).sum()) == int((labels != IGNORE_INDEX).sum()) - len(heavy)  # the rest weigh 1
    plain = encode_for_training(processor, conversations, replies, min_pixels=PIXELS, max_pixels=PIXELS)
    assert "loss_weights" not in plain  # weight 1: the stock loss


def test_the_weighted_loss_is_the_plain_loss_at_weight_one_and_leans_on_the_decision_above(tiny_checkpoint) -> None:
    import torch
    import transformers

    from plugnav.train.decision import decision_span
    from plugnav.vlm.hf_train import encode_for_training, weighted_token_loss

    processor = _processor(tiny_checkpoint)
    model = transformers.Qwen2_5_VLForConditionalGeneration.from_pretrained(tiny_checkpoint, dtype=torch.float32)
    conversations, spans = [_conversation(0, True), _conversation(1, False)], [decision_span(r) for r in REPLIES]
    batch = encode_for_training(
        processor, conversations, REPLIES, min_pixels=PIXELS, max_pixels=PIXELS, decision_spans=spans, decision_weight=8
    )
    weights, labels = batch.pop("loss_weights"), batch["labels"]
    with torch.no_grad():
        outputs = model(**batch)
    ones = (labels != -100).float()
    assert float(weighted_token_loss(outputs.logits, labels, ones)) == pytest.approx(float(outputs.loss), rel=1e-5)
    decision_only = (weights == 8).float()
    heavy = float(weighted_token_loss(outputs.logits, labels, weights))
    plain, decision = float(outputs.loss), float(weighted_token_loss(outputs.logits, labels, decision_only))
    assert min(plain, decision) <= heavy <= max(plain, decision)  # pulled from the plain mean towards the decision's
