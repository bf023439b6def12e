"""In-process Qwen2.5-VL (or any image-text-to-text model) through Hugging Face transformers.

A batch of conversations is rendered with the processor's chat template, padded on the left and generated in one
``model.generate`` call. Greedy decoding at temperature 0; sampling parameters go to ``generate`` otherwise.
With a JSON schema, decoding is constrained by an xgrammar logits processor, one matcher per batch row.

Pixels per image and per video frame are bounded by ``HFConfig.min_pixels``/``max_pixels`` for both the image
and the video processor. transformers 5's Qwen video processor can additionally cap each frame at an even share of
a whole-video token budget (qwen-vl-utils' behaviour, ``cap_pixels_per_frame``); plugnav sends two to a few
frames per step, far below that budget, so it turns the extra cap off explicitly: every frame gets exactly the
same pixel bounds as an image, and two frames cost the tokens of one image (one temporal patch).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from plugnav._optional import require
from plugnav.config import Config, HFConfig, VLMConfig
from plugnav.core import Completion, GenerationSettings, ImagePart, Message, VideoPart
from plugnav.errors import ConfigError
from plugnav.vlm.checkpoints import has_random_weights, load_model, processor_source
from plugnav.vlm.model_source import resolve_model_source
from plugnav.vlm.triton_guard import block_triton_if_mesa_llvm_loaded

FEATURE = "the transformers VLM backend (vlm.backend = hf)"

# Frame rate assumed for a VideoPart (qwen-vl-utils assumes 2 fps for a list of frames). It spaces the temporal
# rotary positions of successive temporal patches; two frames form a single patch, so it only matters for k > 2.
VIDEO_FPS = 2.0


class HFVisionLanguageModel:
    """``core.VisionLanguageModel`` backed by transformers, loaded from a local folder or the Hugging Face cache.

    Args:
        vlm: ``model`` (hub id or folder) and ``top_p`` are used.
        hf: everything: ``device``, ``dtype``, ``min_pixels``, ``max_pixels``, ``cpu_threads``, ``repetition_penalty``.

    Raises:
        ConfigError: the weights are neither a local folder nor available offline.
    """

    prefers_visual_input = "video"  # two frames merge into one temporal patch: about one image's tokens

    @classmethod
    def from_config(cls, config: Config) -> HFVisionLanguageModel:
        return cls(config.vlm, config.hf)

    def __init__(self, vlm: VLMConfig, hf: HFConfig) -> None:
        local_only = resolve_model_source(vlm.model)  # before torch loads: a model that is not here fails at once
        block_triton_if_mesa_llvm_loaded()  # before transformers imports torch._dynamo (and with it triton)
        self._torch = require("torch", feature=FEATURE)
        self._transformers = require("transformers", feature=FEATURE)
        require("torchvision", feature=FEATURE)  # Qwen's video processor is torchvision-only
        self.vlm = vlm
        self.hf = hf
        if hf.cpu_threads > 0:
            self._torch.set_num_threads(hf.cpu_threads)
        self.processor, self.model = _load(vlm.model, hf, self._torch, self._transformers, local_only)
        self.processor.tokenizer.padding_side = "left"  # new tokens continue every row at the same column
        generation = self.model.generation_config
        eos = generation.eos_token_id if generation.eos_token_id is not None else self.processor.tokenizer.eos_token_id
        self._eos_ids: tuple[int, ...] = tuple(eos) if isinstance(eos, (list, tuple)) else (int(eos),)
        pad = generation.pad_token_id
        if pad is None:
            pad = self.processor.tokenizer.pad_token_id
        self._pad_id: int = int(pad) if pad is not None else self._eos_ids[0]
        pixels = {"shortest_edge": hf.min_pixels, "longest_edge": hf.max_pixels}
        self._images_kwargs = {"size": pixels}
        self._videos_kwargs = {"size": pixels, "cap_pixels_per_frame": False}
        self._grammar_compiler: Any = None
        self._grammars: dict[str, Any] = {}  # compiled grammar per schema (canonical JSON text)

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        """Generate one completion per conversation in a single padded forward pass per token."""
        if not batch:
            return []
        start = time.perf_counter()
        inputs = self._encode(batch)
        logits_processors = self._transformers.LogitsProcessorList()
        if settings.json_schema is not None:
            xgrammar_hf = require("xgrammar.contrib.hf", feature="structured output in the transformers backend")
            # A matcher keeps per-row state, so each generate call needs a fresh processor.
            logits_processors.append(xgrammar_hf.LogitsProcessor(self._compiled_grammar(dict(settings.json_schema))))
        if settings.seed is not None and settings.temperature > 0.0:
            self._torch.manual_seed(settings.seed)
        with self._torch.inference_mode():
            output = self.model.generate(
                **inputs,
                max_new_tokens=settings.max_new_tokens,
                logits_processor=logits_processors,
                pad_token_id=self._pad_id,
                eos_token_id=list(self._eos_ids),
                **self._sampling_kwargs(settings.temperature),
                **self._length_kwargs(settings),
            )
        new_tokens = output[:, inputs["input_ids"].shape[1] :].cpu().numpy()
        prompt_tokens = inputs["attention_mask"].sum(dim=1).tolist()
        latency = time.perf_counter() - start
        completions = []
        for row, n_prompt in zip(new_tokens, prompt_tokens, strict=True):
            n_completion = _completion_length(row, self._eos_ids)
            text = self.processor.tokenizer.decode(row[:n_completion].tolist(), skip_special_tokens=True)
            completions.append(
                Completion(text=text, latency_s=latency, prompt_tokens=int(n_prompt), completion_tokens=n_completion)
            )
        return completions

    def _encode(self, batch: Sequence[Sequence[Message]]) -> Any:
        """Chat-template, tokenise and preprocess a batch into padded model inputs on the model's device."""
        texts: list[str] = []
        images: list[np.ndarray] = []
        videos: list[np.ndarray] = []
        for conversation in batch:
            chat = [_chat_message(message, images, videos) for message in conversation]
            texts.append(self.processor.apply_chat_template(chat, tokenize=False, add_generation_prompt=True))
        videos_kwargs: dict[str, Any] = dict(self._videos_kwargs)
        if videos:
            videos_kwargs["video_metadata"] = [
                {"total_num_frames": len(v), "fps": VIDEO_FPS, "frames_indices": list(range(len(v)))} for v in videos
            ]
        inputs = self.processor(
            text=texts,
            images=images or None,
            videos=videos or None,
            padding=True,
            return_tensors="pt",
            images_kwargs=self._images_kwargs,
            videos_kwargs=videos_kwargs,
        )
        inputs.pop("video_metadata", None)  # bookkeeping, not a model input
        return inputs.to(self.model.device)

    def _sampling_kwargs(self, temperature: float) -> dict[str, Any]:
        """Decoding knobs set explicitly, so a checkpoint's generation_config (the 7B: top_k=1) cannot leak in."""
        if temperature <= 0.0:
            return {"do_sample": False, "repetition_penalty": self.hf.repetition_penalty}
        return {
            "do_sample": True,
            "temperature": temperature,
            "top_p": self.vlm.top_p,
            "top_k": 0,  # 0 = no top-k filter
            "repetition_penalty": self.hf.repetition_penalty,
        }

    def _length_kwargs(self, settings: GenerationSettings) -> dict[str, Any]:
        """A minimum reply length (``hf.min_new_tokens``), for unconstrained calls only."""
        if self.hf.min_new_tokens <= 0 or settings.json_schema is not None:
            return {}
        return {"min_new_tokens": min(self.hf.min_new_tokens, settings.max_new_tokens)}

    def _compiled_grammar(self, schema: dict) -> Any:
        key = json.dumps(schema, sort_keys=True)
        if key not in self._grammars:
            if self._grammar_compiler is None:
                xgrammar = require("xgrammar", feature="structured output in the transformers backend")
                vocab_size = self.model.config.get_text_config().vocab_size  # the logits' width, not len(tokenizer)
                info = xgrammar.TokenizerInfo.from_huggingface(
                    self.processor.tokenizer, vocab_size=vocab_size, stop_token_ids=list(self._eos_ids)
                )
                self._grammar_compiler = xgrammar.GrammarCompiler(info)
            # Fixed separators instead of free whitespace: an untrained (or confused) model can otherwise spend
            # its whole token budget on newlines between JSON tokens.
            self._grammars[key] = self._grammar_compiler.compile_json_schema(key, any_whitespace=False)
        return self._grammars[key]


def _chat_message(message: Message, images: list[np.ndarray], videos: list[np.ndarray]) -> dict[str, Any]:
    """A chat-template message dict; visual parts are appended to ``images``/``videos`` in prompt order."""
    parts: list[dict[str, str]] = []
    for part in message.content:
        if isinstance(part, str):
            parts.append({"type": "text", "text": part})
        elif isinstance(part, ImagePart):
            images.append(part.image)
            parts.append({"type": "image"})
        elif isinstance(part, VideoPart):
            videos.append(np.stack(part.frames))  # (T, H, W, 3) uint8
            parts.append({"type": "video"})
        else:
            raise TypeError(f"message content part must be str, ImagePart or VideoPart; got {type(part).__name__}")
    return {"role": message.role, "content": parts}


def _completion_length(row: np.ndarray, eos_ids: tuple[int, ...]) -> int:
    """Generated tokens up to and including the first end-of-sequence token (later ones are padding)."""
    ends = np.flatnonzero(np.isin(row, eos_ids))
    return int(ends[0]) + 1 if ends.size else len(row)


def _load(model_name: str, hf: HFConfig, torch: Any, transformers: Any, local_only: bool) -> tuple[Any, Any]:
    """Processor and model, or a one-line ``ConfigError`` saying what to pass when the weights are not here."""
    cuda = torch.cuda.is_available()
    device_map = ("auto" if cuda else None) if hf.device == "auto" else hf.device
    # On the CPU, float32: bfloat16 matmuls are slow there and batched rows would not match single ones.
    dtype = ("auto" if cuda else torch.float32) if hf.dtype == "auto" else getattr(torch, hf.dtype)
    model_class = getattr(transformers, "AutoModelForImageTextToText", None) or (
        transformers.Qwen2_5_VLForConditionalGeneration
    )
    if has_random_weights(model_name) and not cuda and hf.device == "auto":
        raise ConfigError(
            f"vlm.model: {model_name} is the 7B-shaped random model (8.3 B parameters built at load) and no CUDA "
            "device is visible; set hf.device=cpu to build it on the CPU anyway (about 33 GB in float32)"
        )
    try:
        processor = transformers.AutoProcessor.from_pretrained(
            processor_source(model_name), local_files_only=local_only
        )
        model = load_model(model_name, model_class, dtype=dtype, device_map=device_map, local_files_only=local_only)
    except OSError as exc:
        raise ConfigError(
            f"vlm.model: cannot load '{model_name}': it is not a local checkpoint folder and its weights are not "
            f"in the Hugging Face cache ({type(exc).__name__}). Pass a local folder (e.g. one written by "
            "`plugnav vlm make-tiny --out DIR`), download the model where there is internet, "
            "or use `--vlm openai` with a server"
        ) from None
    return processor, model.eval()
