"""Local checkpoint folders: a full (or merged) checkpoint, or a LoRA adapter whose config names its base model.

:func:`checkpoint_kind` tells them apart; :func:`load_model` loads either (an adapter on top of its base,
merged into it for inference) and :func:`merge_adapter` writes an adapter merged into its base as a plain
checkpoint that vLLM and ``from_pretrained`` read. A folder that is neither is one clear ``ConfigError``.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

from plugnav._optional import require
from plugnav.errors import ConfigError
from plugnav.folders import CHECKPOINT, MODEL, check_input, claim_output, read_json_file
from plugnav.vlm.seven_b import RANDOM_WEIGHTS_MARKER

ADAPTER_CONFIG = "adapter_config.json"
MODEL_CONFIG = "config.json"
PROCESSOR_FILES = ("preprocessor_config.json", "processor_config.json", "tokenizer_config.json")

Kind = Literal["adapter", "checkpoint", "hub"]


def checkpoint_kind(model: str, *, key: str = "vlm.model") -> Kind:
    """``adapter`` (a LoRA folder), ``checkpoint`` (a full model folder) or ``hub`` (not a local folder).

    Raises:
        ConfigError: ``model`` is a local folder that holds neither ``config.json`` nor ``adapter_config.json``.
    """
    path = Path(model).expanduser()
    if not path.is_dir():
        return "hub"
    if (path / ADAPTER_CONFIG).is_file():
        return "adapter"
    if (path / MODEL_CONFIG).is_file():
        return "checkpoint"
    raise ConfigError(
        f"{key}: {path} is not a checkpoint folder: it holds neither a model checkpoint ({MODEL_CONFIG}) nor a "
        f"LoRA adapter ({ADAPTER_CONFIG}); pass a folder written by save_pretrained (`plugnav vlm make-tiny`, "
        "`plugnav train sft` or `plugnav train merge`) or a hub id"
    )


WEIGHT_SUFFIXES = (".safetensors", ".bin")


def check_loadable(folder: str | Path, *, key: str = "vlm.model") -> None:
    """Refuse, in one line, a checkpoint folder whose files cannot make a model: an unreadable ``config.json``,
    no weights, or an adapter whose local base is such a folder (checked the same way).

    Raises:
        ConfigError: what is missing or unreadable, and where.
    """
    path = Path(folder).expanduser()
    if (path / ADAPTER_CONFIG).is_file():
        if not any(p.name.startswith("adapter_model") for p in path.iterdir()):
            raise ConfigError(f"{key}: {path} is a LoRA adapter without its weights (adapter_model.*)")
        base = adapter_base(path)
        if looks_local(base):
            if not Path(base).expanduser().is_dir():
                raise ConfigError(f"{key}: {path} is an adapter of {base}, which does not exist")
            check_loadable(base, key=f"{key} {path}: its base model")
        return
    config_path = path / MODEL_CONFIG
    config = read_json_file(
        config_path,
        unreadable=f"{key}: {config_path}: cannot read it ({{reason}})",
        error=ConfigError,
        where=f"{key}: {config_path}",
        damaged="; the checkpoint is damaged",
    )
    if not isinstance(config, dict) or "model_type" not in config:
        raise ConfigError(f"{key}: {config_path}: not a model configuration (no model_type)")
    if not has_random_weights(str(path)) and not any(p.name.endswith(WEIGHT_SUFFIXES) for p in path.iterdir()):
        raise ConfigError(f"{key}: {path} holds no weights (*.safetensors or *.bin); the checkpoint is incomplete")


def looks_local(name: str) -> bool:
    """``name`` is written as a path, not a hub id."""
    return name.startswith(("/", ".", "~")) or name.count("/") > 1 or Path(name).expanduser().exists()


def adapter_base(adapter_dir: str | Path) -> str:
    """The base model an adapter folder names (``base_model_name_or_path``), resolved against the folder.

    Raises:
        ConfigError: the adapter config is unreadable or names no base.
    """
    path = Path(adapter_dir).expanduser() / ADAPTER_CONFIG
    try:
        base = json.loads(path.read_text(encoding="utf-8")).get("base_model_name_or_path")
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read the adapter config ({exc})") from None
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{path}: names no base model (base_model_name_or_path)")
    beside = (path.parent / base).resolve()
    return str(beside) if not Path(base).is_absolute() and beside.is_dir() else base


def processor_source(model: str) -> str:
    """Where the processor of ``model`` lives: the folder itself, or an adapter's base when it saved none."""
    path = Path(model).expanduser()
    if checkpoint_kind(model) == "adapter" and not any((path / name).is_file() for name in PROCESSOR_FILES):
        return adapter_base(path)
    return model


def has_random_weights(model: str) -> bool:
    """Whether ``model`` is a folder whose weights are drawn at load (``vlm make-tiny --size 7b-shape``)."""
    return (Path(model).expanduser() / RANDOM_WEIGHTS_MARKER).is_file()


def build_random_model(folder: str, model_class: Any, *, dtype: Any, device: str) -> Any:
    """The folder's architecture with random weights, allocated and initialised directly on ``device``.

    Args:
        folder: a folder holding ``config.json``, ``generation_config.json`` and the random-weights marker.
        model_class: the transformers class to build.
        dtype: a torch dtype, or ``"auto"`` for the marker's (bfloat16).
        device: ``cuda``, ``cuda:N`` or ``cpu``.
    """
    torch = require("torch", feature="a random-weights model")
    transformers = require("transformers", feature="a random-weights model")
    path = Path(folder).expanduser()
    try:
        marker = json.loads((path / RANDOM_WEIGHTS_MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path / RANDOM_WEIGHTS_MARKER}: cannot read the random-weights marker ({exc})") from None
    if dtype == "auto":
        dtype = getattr(torch, str(marker.get("dtype", "bfloat16")))
    config = transformers.AutoConfig.from_pretrained(str(path))
    on_cuda = device.startswith("cuda")
    with torch.random.fork_rng(devices=[torch.device(device)] if on_cuda else []), torch.device(device):
        torch.manual_seed(int(marker.get("seed", 0)))
        built = model_class._from_config(config, dtype=dtype)
    built.generation_config = transformers.GenerationConfig.from_pretrained(str(path))
    return built


def load_model(
    model: str, model_class: Any, *, dtype: Any, device_map: Any, merge: bool = True, local_files_only: bool = False
) -> Any:
    """``model_class.from_pretrained`` of a checkpoint or hub id; an adapter is loaded on its base (and merged).

    A random-weights folder is built on ``device_map`` (``auto``: the first GPU; ``None``: the CPU).
    """
    if has_random_weights(model):
        device = "cuda" if device_map == "auto" else (device_map or "cpu")
        return build_random_model(model, model_class, dtype=dtype, device=str(device))
    if checkpoint_kind(model) != "adapter":
        return model_class.from_pretrained(model, dtype=dtype, device_map=device_map, local_files_only=local_files_only)
    peft = require("peft", feature="LoRA adapters", hint="pip install 'plugnav[train]'")
    base = model_class.from_pretrained(
        adapter_base(model), dtype=dtype, device_map=device_map, local_files_only=local_files_only
    )
    tuned = peft.PeftModel.from_pretrained(base, model)
    return tuned.merge_and_unload() if merge else tuned


def merge_adapter(adapter_dir: str | Path, out_dir: str | Path, *, force: bool = False) -> Path:
    """Write the adapter merged into its base model, with the processor, as a plain checkpoint in ``out_dir``.

    Raises:
        ConfigError: ``adapter_dir`` is not a LoRA adapter folder.
    """
    transformers = require("transformers", feature="merging an adapter")
    adapter = str(Path(adapter_dir).expanduser())
    check_input(adapter, (CHECKPOINT,), flag="--adapter")
    if checkpoint_kind(adapter, key="--adapter") != "adapter":
        raise ConfigError(f"--adapter: {adapter} is not a LoRA adapter folder (no {ADAPTER_CONFIG})")
    model_class = getattr(transformers, "AutoModelForImageTextToText", None) or (
        transformers.Qwen2_5_VLForConditionalGeneration
    )
    check_loadable(adapter, key="--adapter")
    out = claim_output(out_dir, MODEL, force=force, resumable=False)
    try:
        merged = load_model(adapter, model_class, dtype="auto", device_map=None, merge=True)
    except (OSError, ValueError, KeyError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ConfigError(f"--adapter: cannot load {adapter} on its base ({type(exc).__name__}: {first})") from None
    merged.save_pretrained(out)
    transformers.AutoProcessor.from_pretrained(processor_source(adapter)).save_pretrained(out)
    return out


@contextlib.contextmanager
def no_progress_bars(transformers: Any) -> Iterator[None]:
    """transformers' (and huggingface_hub's) progress bars off inside, back as they were after."""
    logging = transformers.utils.logging
    enabled = logging.is_progress_bar_enabled()
    logging.disable_progress_bar()
    try:
        yield
    finally:
        if enabled:
            logging.enable_progress_bar()
