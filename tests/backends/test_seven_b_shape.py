"""The 7B-shaped random model: Qwen2.5-VL-7B's architecture (counted on the meta device), its folder, its refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from plugnav.cli import main
from plugnav.config import Config, HFConfig, VLMConfig
from plugnav.core import GenerationSettings, ImagePart, Message
from plugnav.errors import ConfigError
from plugnav.vlm import make_vlm
from plugnav.vlm.checkpoints import load_model
from plugnav.vlm.seven_b import PARAMETERS, RANDOM_WEIGHTS_MARKER, TEXT, VISION, seven_b_config
from plugnav.vlm.tiny import make_tiny_checkpoint

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")
pytestmark = pytest.mark.hf

TOKEN_IDS = {
    name: 151643 + i
    for i, name in enumerate(
        ["<|endoftext|>", "<|im_end|>", "<|image_pad|>", "<|video_pad|>", "<|vision_start|>", "<|vision_end|>"]
    )
}
no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal where no CUDA device is seen")


def test_a_meta_device_build_of_the_architecture_has_about_8_3_billion_parameters():
    with torch.device("meta"):
        model = transformers.Qwen2_5_VLForConditionalGeneration._from_config(
            seven_b_config(transformers, TOKEN_IDS), dtype=torch.bfloat16
        )
    counted = sum(p.numel() for p in model.parameters())
    assert counted == PARAMETERS
    assert 8.2e9 < counted < 8.4e9  # Qwen2.5-VL-7B-Instruct: "about 8.3 B"
    assert model.lm_head.weight.shape == (TEXT["vocab_size"], TEXT["hidden_size"])  # untied from the embedding
    assert len(model.model.language_model.layers) == TEXT["num_hidden_layers"]
    assert len(model.model.visual.blocks) == VISION["depth"]
    attention = model.model.language_model.layers[0].self_attn
    assert attention.k_proj.out_features == 4 * 128  # 4 key-value heads of dimension 128


def test_loading_a_7b_shape_folder_builds_the_architecture_on_the_device_it_names(tmp_path):
    folder = make_tiny_checkpoint(tmp_path / "seven-b", size="7b-shape", allow_cpu=True)
    # The meta device: the whole load path (marker, config, dtype from the marker) without 16 GB of memory.
    model = load_model(str(folder), transformers.Qwen2_5_VLForConditionalGeneration, dtype="auto", device_map="meta")
    parameters = list(model.parameters())
    assert sum(p.numel() for p in parameters) == PARAMETERS
    assert {p.dtype for p in parameters} == {torch.bfloat16} and {p.device.type for p in parameters} == {"meta"}
    assert (
        model.generation_config.eos_token_id
        == json.loads((folder / "generation_config.json").read_text())["eos_token_id"]
    )


@no_cuda
def test_make_tiny_7b_shape_is_refused_in_one_line_without_a_gpu(tmp_path, capsys):
    assert main(["vlm", "make-tiny", "--size", "7b-shape", "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--allow-cpu" in err and "CUDA" in err
    assert not (tmp_path / "m" / "config.json").exists()


@no_cuda
def test_the_7b_shape_folder_holds_its_config_and_processor_but_no_weights(tmp_path, capsys):
    out = tmp_path / "seven-b"
    assert main(["vlm", "make-tiny", "--size", "7b-shape", "--allow-cpu", "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert not list(out.glob("*.safetensors")) and not list(out.glob("*.bin"))
    assert sum(p.stat().st_size for p in out.iterdir()) < 2_000_000
    config = transformers.AutoConfig.from_pretrained(out)
    assert config.text_config.hidden_size == 3584 and config.vision_config.depth == 32
    assert json.loads((out / RANDOM_WEIGHTS_MARKER).read_text())["dtype"] == "bfloat16"
    processor = transformers.AutoProcessor.from_pretrained(out)
    assert max(processor.tokenizer.get_vocab().values()) < config.text_config.vocab_size

    # Loading it builds 8.3 B parameters: on the CPU only when hf.device says so, else one line.
    with pytest.raises(ConfigError, match=r"hf\.device=cpu") as refused:
        make_vlm(Config(vlm=VLMConfig(backend="hf", model=str(out))))
    assert "\n" not in str(refused.value)


def test_a_minimum_length_forces_unconstrained_replies_to_the_budget(tiny_checkpoint: Path):
    model = make_vlm(
        Config(vlm=VLMConfig(backend="hf", model=str(tiny_checkpoint)), hf=HFConfig(device="cpu", min_new_tokens=9))
    )
    frame = np.zeros((64, 64, 3), dtype=np.uint8)
    conversation = [Message("user", ("Where now?", ImagePart(frame)))]
    free = model.generate([conversation], GenerationSettings(max_new_tokens=9, temperature=0.0))[0]
    assert free.completion_tokens == 9
    short = model.generate([conversation], GenerationSettings(max_new_tokens=5, temperature=0.0))[0]
    assert short.completion_tokens == 5  # the minimum never exceeds the call's budget
