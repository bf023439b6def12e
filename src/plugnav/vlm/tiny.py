"""A tiny, randomly initialised Qwen2.5-VL checkpoint for offline pipeline checks.

The checkpoint uses the real ``Qwen2_5_VLConfig`` (tiny dimensions), a real ``Qwen2Tokenizer`` (a byte-level
BPE trained here on navigation prose, with Qwen's special tokens; see :mod:`plugnav.vlm.tiny_corpus`), Qwen's
image and video processors and a chat template that renders text, image and video parts. Everything is
written with ``save_pretrained``, so ``AutoProcessor.from_pretrained(dir)`` and
``Qwen2_5_VLForConditionalGeneration.from_pretrained(dir)`` load it exactly as they load
``Qwen/Qwen2.5-VL-7B-Instruct``. Its replies are random text: it checks the plumbing, it does not navigate.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from plugnav._optional import require
from plugnav.errors import ConfigError
from plugnav.folders import MODEL, claim_output
from plugnav.vlm.checkpoints import no_progress_bars
from plugnav.vlm.seven_b import RANDOM_WEIGHTS_MARKER, SOURCE, VISION, seven_b_config
from plugnav.vlm.tiny_corpus import CORPUS
from plugnav.vlm.triton_guard import block_triton_if_mesa_llvm_loaded

FEATURE = "the tiny Qwen2.5-VL checkpoint"

# Qwen's special tokens, appended after the trained BPE vocabulary in this order (ids are deterministic).
SPECIAL_TOKENS: tuple[str, ...] = (
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
)

# What the BPE is trained on: navigation prose and the JSON reply format, so common words become single tokens.
TRAINING_TEXT: tuple[str, ...] = (
    "Walk forward through the doorway and turn left at the kitchen table.",
    "Go past the sofa, enter the bedroom on the right and stop next to the bed.",
    "Turn right, walk down the hallway and wait at the bottom of the stairs.",
    "You are a navigation agent in an indoor house. Your camera looks straight ahead.",
    'Reply with one JSON object: {"action": "move_forward", "reflection": "I see a door ahead."}',
    '{"action": "turn_left", "reflection": "The kitchen is done; next find the hallway."}',
    '{"action": "turn_right", "reflection": "A wall blocks the way."} {"action": "stop", "reflection": "done"}',
    "First frame: before your last action. Second frame: now. Step 3 of 50, 47 steps left.",
)
# BPE vocabulary cap before the special tokens: room for every word of the training text to become one token.
TOKENIZER_VOCAB_SIZE = 4096

# A chat template in the shape of Qwen2.5-VL's: a default system turn, then each message's parts in order.
# Newlines are written as {{ '\\n' }} because the {%- -%} tags strip the whitespace around them.
CHAT_TEMPLATE = (
    "{%- for message in messages -%}"
    "{%- if loop.first and message['role'] != 'system' -%}"
    "<|im_start|>system{{ '\\n' }}You are a helpful assistant.<|im_end|>{{ '\\n' }}"
    "{%- endif -%}"
    "<|im_start|>{{ message['role'] }}{{ '\\n' }}"
    "{%- if message['content'] is string -%}{{ message['content'] }}"
    "{%- else -%}{%- for part in message['content'] -%}"
    "{%- if part['type'] == 'image' or part['type'] == 'image_url' -%}<|vision_start|><|image_pad|><|vision_end|>"
    "{%- elif part['type'] == 'video' or part['type'] == 'video_url' -%}<|vision_start|><|video_pad|><|vision_end|>"
    "{%- elif part['type'] == 'text' -%}{{ part['text'] }}"
    "{%- endif -%}{%- endfor -%}{%- endif -%}"
    "<|im_end|>{{ '\\n' }}"
    "{%- endfor -%}"
    "{%- if add_generation_prompt -%}<|im_start|>assistant{{ '\\n' }}{%- endif -%}"
)

# Tiny dimensions. The text head dim is 64 / 2 heads = 32, the smallest vLLM's CPU attention serves (its head
# sizes: 32 to 512), with grouped KV heads as in the 7B; mrope_section sums to half of it (16).
TEXT_DIMS: dict[str, Any] = {
    "hidden_size": 64,
    "intermediate_size": 128,
    "num_hidden_layers": 2,
    "num_attention_heads": 2,
    "num_key_value_heads": 1,
    "max_position_embeddings": 4096,
    "rope_parameters": {"rope_type": "default", "rope_theta": 1000000.0, "mrope_section": [4, 6, 6]},
}
# The vision tower: the 7B's patching (14-pixel patches, 2x2 merge, 2 frames per temporal patch, 112-pixel
# windows), narrower and shallower; the merger projects into the text width (out_hidden_size).
VISION_DIMS: dict[str, Any] = {
    **{"depth": 2, "hidden_size": 32, "intermediate_size": 64, "num_heads": 2, "out_hidden_size": 64},
    **{key: VISION[key] for key in ("patch_size", "spatial_merge_size", "temporal_patch_size", "window_size")},
    **{"fullatt_block_indexes": [1], "tokens_per_second": VISION["tokens_per_second"]},
}
# Qwen2.5-VL-7B-Instruct's processor bounds (pixels per image or frame).
# Larger randomly initialised variants for learning checks (``make_tiny_checkpoint(size=...)``): the same
# architecture and tokenizer, wider and deeper; every text and vision head stays 32 wide.
SIZES: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "tiny": ({}, {}),
    "small": (
        {"hidden_size": 128, "intermediate_size": 256, "num_hidden_layers": 4, "num_attention_heads": 4},
        {"depth": 2, "hidden_size": 64, "intermediate_size": 128, "num_heads": 2, "out_hidden_size": 128},
    ),
    "base": (
        {"hidden_size": 256, "intermediate_size": 768, "num_hidden_layers": 6, "num_attention_heads": 8},
        {"depth": 4, "hidden_size": 128, "intermediate_size": 256, "num_heads": 4, "out_hidden_size": 256},
    ),
}
# The 7B's architecture (plugnav.vlm.seven_b) with the tiny tokenizer: a config and processors, no weights file.
SEVEN_B_SHAPE = "7b-shape"
ALL_SIZES: tuple[str, ...] = (*SIZES, SEVEN_B_SHAPE)
PROCESSOR_MIN_PIXELS = 256 * 28 * 28
PROCESSOR_MAX_PIXELS = 640 * 28 * 28


def make_tiny_checkpoint(
    out_dir: str | Path, *, seed: int = 0, size: str = "tiny", force: bool = False, allow_cpu: bool = False
) -> Path:
    """Write a tiny random Qwen2.5-VL checkpoint (model, tokenizer, processors) to ``out_dir``.

    The same ``seed`` and ``size`` give the same files. Takes about a second on a CPU.

    Args:
        out_dir: the folder to write.
        seed: weight initialisation seed.
        size: a key of ``SIZES``: ``tiny`` (0.3 M parameters), ``small`` (1.1 M), ``base`` (6.2 M); or
            ``7b-shape``: Qwen2.5-VL-7B's architecture (8.3 B parameters), written as its config and a
            marker, its random bf16 weights built on the device each time it is loaded.
        force: replace a model already in ``out_dir`` (never a folder of another kind).
        allow_cpu: write a ``7b-shape`` folder where no CUDA device is visible (loading it on the CPU needs
            ``hf.device = cpu`` and about 33 GB of memory).

    Raises:
        ValueError: an unknown size.
        ConfigError: ``7b-shape`` without a CUDA device and without ``allow_cpu``.
        PlugnavError: ``out_dir`` is a file, holds a model (without ``force``) or a folder of another kind.

    Returns:
        The checkpoint folder, ready for ``from_pretrained`` (``7b-shape``: for ``checkpoints.load_model``).
    """
    if size not in ALL_SIZES:
        raise ValueError(f"unknown tiny checkpoint size {size!r}; expected one of {', '.join(ALL_SIZES)}")
    if size == SEVEN_B_SHAPE and not allow_cpu:
        block_triton_if_mesa_llvm_loaded()
        torch = require("torch", feature=FEATURE)
        if not torch.cuda.is_available():
            raise ConfigError(
                "vlm make-tiny --size 7b-shape: no CUDA device here, and its 8.3 B random weights are built on the "
                "device at every load; pass --allow-cpu to write the folder anyway"
            )
    out = claim_output(out_dir, MODEL, force=force, resumable=False)  # before the imports: a refusal is at once
    block_triton_if_mesa_llvm_loaded()  # before transformers imports torch._dynamo (and with it triton)
    torch = require("torch", feature=FEATURE)
    transformers = require("transformers", feature=FEATURE)

    tokenizer = _train_tokenizer(transformers)
    ids = {token: tokenizer.convert_tokens_to_ids(token) for token in SPECIAL_TOKENS}
    if size == SEVEN_B_SHAPE:
        _write_seven_b_shape(out, transformers, tokenizer, ids, seed)
        return out
    text_dims, vision_dims = ({**TEXT_DIMS, **SIZES[size][0]}, {**VISION_DIMS, **SIZES[size][1]})
    config = transformers.Qwen2_5_VLConfig(
        text_config={
            **text_dims,
            "vocab_size": len(tokenizer),
            "bos_token_id": ids["<|endoftext|>"],
            "eos_token_id": ids["<|im_end|>"],
            "pad_token_id": ids["<|endoftext|>"],
        },
        vision_config=vision_dims,
        image_token_id=ids["<|image_pad|>"],
        video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"],
        vision_end_token_id=ids["<|vision_end|>"],
    )
    with torch.random.fork_rng(devices=[]):  # seed the initialisation without touching the caller's RNG
        torch.manual_seed(seed)
        model = transformers.Qwen2_5_VLForConditionalGeneration(config).eval()
    model.generation_config = _generation_config(transformers, ids)
    with no_progress_bars(transformers):  # one shard of a few hundred kB: a bar is only noise
        model.save_pretrained(out)
    _processor(transformers, tokenizer).save_pretrained(out)
    return out


def _write_seven_b_shape(out: Path, transformers: Any, tokenizer: Any, ids: dict[str, int], seed: int) -> None:
    """The 7B-shaped folder: config, generation config, processors and the random-weights marker."""
    config = seven_b_config(transformers, ids)
    config.architectures = ["Qwen2_5_VLForConditionalGeneration"]
    config.save_pretrained(out)
    _generation_config(transformers, ids).save_pretrained(out)
    _processor(transformers, tokenizer).save_pretrained(out)
    marker = {"format": 1, "architecture": SOURCE, "seed": seed, "dtype": "bfloat16"}
    (out / RANDOM_WEIGHTS_MARKER).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")


def _generation_config(transformers: Any, ids: dict[str, int]) -> Any:
    return transformers.GenerationConfig(
        bos_token_id=ids["<|endoftext|>"],
        eos_token_id=[ids["<|im_end|>"], ids["<|endoftext|>"]],
        pad_token_id=ids["<|endoftext|>"],
    )


def _processor(transformers: Any, tokenizer: Any) -> Any:
    """Qwen2.5-VL's processor with the 7B's pixel bounds around ``tokenizer``."""
    pixels = {"shortest_edge": PROCESSOR_MIN_PIXELS, "longest_edge": PROCESSOR_MAX_PIXELS}
    return transformers.Qwen2_5_VLProcessor(
        image_processor=transformers.Qwen2VLImageProcessor(size=pixels),
        tokenizer=tokenizer,
        video_processor=transformers.Qwen2VLVideoProcessor(size=pixels, cap_pixels_per_frame=False),
        chat_template=CHAT_TEMPLATE,
    )


def _train_tokenizer(transformers: Any) -> Any:
    """A ``Qwen2Tokenizer`` whose byte-level BPE is trained on ``TRAINING_TEXT`` and ``CORPUS``, plus Qwen's
    special tokens."""
    tokenizers = require("tokenizers", feature=FEATURE, hint="pip install 'plugnav[hf]'")  # comes with transformers
    # Qwen2Tokenizer's own split, so the trained merges match how the loaded tokenizer splits text.
    qwen2_split = require("transformers.models.qwen2.tokenization_qwen2", feature=FEATURE).PRETOKENIZE_REGEX
    bpe = tokenizers.Tokenizer(tokenizers.models.BPE())
    bpe.normalizer = tokenizers.normalizers.NFC()
    bpe.pre_tokenizer = tokenizers.pre_tokenizers.Sequence(
        [
            tokenizers.pre_tokenizers.Split(tokenizers.Regex(qwen2_split), behavior="isolated", invert=False),
            tokenizers.pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False),
        ]
    )
    trainer = tokenizers.trainers.BpeTrainer(
        vocab_size=TOKENIZER_VOCAB_SIZE,
        initial_alphabet=tokenizers.pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    bpe.train_from_iterator((*TRAINING_TEXT, *CORPUS), trainer=trainer)
    trained = json.loads(bpe.to_str())["model"]
    merges = [tuple(m.split(" ")) if isinstance(m, str) else tuple(m) for m in trained["merges"]]
    tokenizer = transformers.Qwen2Tokenizer(
        vocab=dict(trained["vocab"]),
        merges=merges,
        unk_token=None,
        bos_token=None,
        eos_token="<|im_end|>",
        pad_token="<|endoftext|>",
        extra_special_tokens=[t for t in SPECIAL_TOKENS if t not in ("<|im_end|>", "<|endoftext|>")],
        chat_template=CHAT_TEMPLATE,
    )
    tokenizer.padding_side = "left"
    return tokenizer
