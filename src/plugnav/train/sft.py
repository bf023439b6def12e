"""``plugnav train sft``: supervised fine-tuning on an export with TRL's ``SFTTrainer`` and peft LoRA.

The loss is on the assistant reply only, its decision tokens weighted by ``--decision-weight``
(:func:`plugnav.vlm.hf_train.encode_for_training` masks every prompt token), the prompts are tokenised with
the processor settings the export's configuration evaluates with, and
the vision tower stays frozen unless asked. LoRA (rank > 0) trains adapters on the language model's linear
layers; rank 0 trains every weight of the language model. On a GPU: bf16 and gradient checkpointing.

The output folder holds the adapter (or the full model), the processor, ``plugnav_checkpoint.json`` (strategy,
prompt template hash, base model: an evaluation with other settings warns), ``training_log.json`` (train and
validation loss per logged step) and ``loss.png``. Intermediate checkpoints go to ``OUT/checkpoints/``; a rerun
of the same command after a kill resumes from the latest one.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from plugnav._optional import require
from plugnav.errors import ConfigError, PlugnavError
from plugnav.folders import CHECKPOINT, EXPORT, check_input, claim_output
from plugnav.train.decision import decision_span
from plugnav.train.export import check_shards, read_manifest
from plugnav.train.limits import check_fits, check_lora_rank, example_tokens, read_model_dims
from plugnav.train.rows import quiet_datasets, row_conversation
from plugnav.train.training_log import progress_callback
from plugnav.vlm.checkpoint_note import write_note

FEATURE = "fine-tuning (plugnav train sft)"
HINT = "pip install 'plugnav[hf,train]'"
LANGUAGE_LINEAR = r"^(?!.*visual).*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)$"
"""peft target modules: the language model's attention and MLP projections, never the vision tower's."""
LOG_FILE = "training_log.json"
CURVE_FILE = "loss.png"
CHECKPOINTS_DIR = "checkpoints"


@dataclass(frozen=True)
class SFTSettings:
    """What ``plugnav train sft`` was asked for."""

    data: str  # an export folder (plugnav data export --out)
    model: str  # the base model: hub id or local checkpoint folder
    out: str  # the checkpoint folder to write
    lora_rank: int = 16  # LoRA rank; 0 = full fine-tuning of the language model
    lora_alpha: float = 0.0  # LoRA scaling numerator; 0 = twice the rank
    epochs: float = 1.0  # passes over the training split (ignored when max_steps > 0)
    max_steps: int = 0  # optimizer steps; 0 = as many as the epochs take
    batch_size: int = 4  # examples per device step
    grad_accum: int = 1  # device steps per optimizer step
    learning_rate: float = 2e-4  # AdamW peak learning rate (linear decay, warmup 3 %)
    val_fraction: float = 0.1  # share of the export's episodes held out for validation loss; [0, 0.5]
    train_vision: bool = False  # also train the vision tower (frozen by default)
    logging_steps: int = 5  # log the train loss every N optimizer steps
    eval_steps: int = 25  # validation loss every N optimizer steps
    save_steps: int = 50  # checkpoint every N optimizer steps (resumable)
    seed: int = 0  # data order, split and initialisation of the adapters
    # Loss weight of the reply's decision tokens (the action, the waypoint number, the stop verdict: see
    # train/decision.py) against 1 for the reply's other tokens; > 0. 1 = every reply token alike (the default):
    # the action is 1-2 of ~60 reply tokens, so without it the loss mostly teaches the reflection's wording.
    decision_weight: float = 1.0

    def __post_init__(self) -> None:
        checks = (
            ("lora_rank", self.lora_rank >= 0, ">= 0"),
            ("lora_alpha", self.lora_alpha >= 0, ">= 0"),
            ("epochs", self.epochs > 0, "> 0"),
            ("max_steps", self.max_steps >= 0, ">= 0"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("grad_accum", self.grad_accum >= 1, ">= 1"),
            ("learning_rate", self.learning_rate > 0, "> 0"),
            ("val_fraction", 0.0 <= self.val_fraction <= 0.5, "within [0, 0.5]"),
            ("logging_steps", self.logging_steps >= 1, ">= 1"),
            ("eval_steps", self.eval_steps >= 1, ">= 1"),
            ("save_steps", self.save_steps >= 1, ">= 1"),
            ("decision_weight", self.decision_weight > 0 and math.isfinite(self.decision_weight), "> 0"),
        )
        for name, ok, expected in checks:
            if not ok:
                flag = "--lr" if name == "learning_rate" else f"--{name.replace('_', '-')}"
                raise ConfigError(
                    f"train sft {flag} (SFTSettings.{name}) must be {expected}; got {getattr(self, name)!r}"
                )


def split_episodes(episode_ids: Sequence[str], val_fraction: float, seed: int) -> tuple[set[str], set[str]]:
    """Train and validation episode ids: whole episodes are held out, so no validation step has a training twin."""
    ids = sorted(set(episode_ids))
    random.Random(seed).shuffle(ids)
    n_val = math.ceil(val_fraction * len(ids)) if val_fraction > 0 and len(ids) > 1 else 0
    n_val = min(n_val, len(ids) - 1)
    return set(ids[n_val:]), set(ids[:n_val])


class ReplyOnlyCollator:
    """Rows of an export -> padded model inputs whose labels keep only the replies (see ``encode_for_training``)."""

    def __init__(self, processor: Any, *, min_pixels: int, max_pixels: int, decision_weight: float = 1.0) -> None:
        self.processor = processor
        self.min_pixels = min_pixels
        self.max_pixels = max_pixels
        self.decision_weight = decision_weight

    def __call__(self, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
        from plugnav.vlm.hf_train import encode_for_training

        pairs = [row_conversation(row) for row in rows]
        replies = [reply for _, reply in pairs]
        return encode_for_training(
            self.processor,
            [messages for messages, _ in pairs],
            replies,
            min_pixels=self.min_pixels,
            max_pixels=self.max_pixels,
            decision_spans=[decision_span(reply) for reply in replies],
            decision_weight=self.decision_weight,
        )


@quiet_datasets()
def load_export(data: str | Path) -> tuple[dict[str, Any], Any]:
    """The export's manifest (checked) and its rows as one ``datasets.Dataset``."""
    check_input(data, (EXPORT,), flag="--data")
    manifest = read_manifest(data, require_complete=False)
    # A complete export's missing shard is named before "empty export" is said; a half-written one says so.
    shards = check_shards(data, manifest) if manifest.get("complete") else []
    manifest = read_manifest(data)
    datasets = require("datasets", feature=FEATURE, hint=HINT)
    try:
        return manifest, datasets.Dataset.from_parquet([str(p) for p in shards])
    except Exception as exc:  # pyarrow and datasets raise many types for a damaged Parquet file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PlugnavError(f"--data {data}: a shard cannot be read ({type(exc).__name__}: {first})") from None


@quiet_datasets()
def train_sft(settings: SFTSettings, *, log: Any = print, force: bool = False) -> Path:
    """Fine-tune ``settings.model`` on the export ``settings.data`` into ``settings.out``; resumes a killed run.

    Raises:
        PlugnavError: the export is missing, empty, half-written or of another format version.
        ConfigError: bad settings, or a base model that cannot be loaded.
    """
    local_only = _check_model(settings.model)  # first: a model that is not here is said within seconds
    manifest, rows = load_export(settings.data)
    vlm_cfg = _pixel_section(manifest["config"])
    dims = read_model_dims(settings.model)
    if settings.lora_rank > 0:
        check_lora_rank(settings.lora_rank, dims)
    claim_output(
        settings.out, CHECKPOINT, force=force, settings=resume_settings(settings, manifest), compare=RESUME_KEYS
    )
    from plugnav.vlm.triton_guard import block_triton_if_mesa_llvm_loaded

    block_triton_if_mesa_llvm_loaded()
    torch = require("torch", feature=FEATURE, hint=HINT)
    cuda = torch.cuda.is_available()  # decides the memory the estimate is held against
    tokens = example_tokens(rows["prompt"], rows["frame_ids"], int(vlm_cfg["max_pixels"]))
    check_fits(dims, batch=settings.batch_size, tokens=tokens, lora_rank=settings.lora_rank, cuda=cuda)
    train_ids, val_ids = split_episodes(rows["episode_id"], settings.val_fraction, settings.seed)
    train_rows = rows.filter(lambda r: r["episode_id"] in train_ids, input_columns=None)
    val_rows = rows.filter(lambda r: r["episode_id"] in val_ids) if val_ids else None
    transformers = require("transformers", feature=FEATURE, hint=HINT)
    trl = require("trl", feature=FEATURE, hint=HINT)
    from plugnav.vlm.checkpoints import build_random_model, checkpoint_kind, has_random_weights, no_progress_bars

    if checkpoint_kind(settings.model, key="--model") == "adapter":
        raise ConfigError(f"--model: {settings.model} is a LoRA adapter; train from its base or a merged checkpoint")
    base = str(Path(settings.model).expanduser().resolve()) if Path(settings.model).is_dir() else settings.model
    model_class = getattr(transformers, "AutoModelForImageTextToText", None) or (
        transformers.Qwen2_5_VLForConditionalGeneration
    )
    if has_random_weights(base) and not cuda:
        raise ConfigError(f"--model: {settings.model} is the 7B-shaped random model; it trains on a CUDA device only")
    try:
        with no_progress_bars(transformers):  # a "Loading weights" bar per load is only noise
            processor = transformers.AutoProcessor.from_pretrained(base, local_files_only=local_only)
            if has_random_weights(base):  # built on the GPU in bf16, as the Trainer would move it there
                model = build_random_model(base, model_class, dtype=torch.bfloat16, device="cuda")
            else:
                model = model_class.from_pretrained(
                    base, dtype=torch.bfloat16 if cuda else torch.float32, local_files_only=local_only
                )
    except (OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ConfigError(f"--model: cannot load '{settings.model}' ({type(exc).__name__}: {first})") from None
    if not settings.train_vision:
        for parameter in _vision_tower(model).parameters():
            parameter.requires_grad_(False)
    peft_config = None
    if settings.lora_rank > 0:
        peft = require("peft", feature=FEATURE, hint=HINT)
        peft_config = peft.LoraConfig(
            r=settings.lora_rank,
            lora_alpha=settings.lora_alpha or 2 * settings.lora_rank,
            lora_dropout=0.05,
            target_modules="all-linear" if settings.train_vision else LANGUAGE_LINEAR,
            task_type="CAUSAL_LM",
        )
    out = Path(settings.out)
    checkpoints = out / CHECKPOINTS_DIR
    args = trl.SFTConfig(
        output_dir=str(checkpoints),
        num_train_epochs=settings.epochs,
        max_steps=settings.max_steps or -1,
        per_device_train_batch_size=settings.batch_size,
        per_device_eval_batch_size=settings.batch_size,
        gradient_accumulation_steps=settings.grad_accum,
        learning_rate=settings.learning_rate,
        lr_scheduler_type="linear",
        warmup_steps=0.03,
        logging_steps=settings.logging_steps,
        logging_first_step=True,
        eval_strategy="steps" if val_rows is not None else "no",
        eval_steps=settings.eval_steps,
        save_strategy="steps",
        save_steps=settings.save_steps,
        save_total_limit=2,
        seed=settings.seed,
        bf16=cuda,
        **_checkpointing_argument(trl, cuda),
        use_cpu=not cuda,
        remove_unused_columns=False,
        dataset_kwargs={"skip_prepare_dataset": True},
        max_length=None,
        report_to="none",
        dataloader_num_workers=0,
        disable_tqdm=True,  # the lines of train/training_log.py instead of nested bars
    )
    trainer = _weighted_trainer(trl)(
        model=model,
        args=args,
        train_dataset=train_rows,
        eval_dataset=val_rows,
        data_collator=ReplyOnlyCollator(
            processor,
            min_pixels=vlm_cfg["min_pixels"],
            max_pixels=vlm_cfg["max_pixels"],
            decision_weight=settings.decision_weight,
        ),
        processing_class=processor,
        peft_config=peft_config,
    )
    for noisy in (transformers.ProgressCallback, transformers.PrinterCallback):  # bars and raw dicts
        trainer.remove_callback(noisy)
    progress = progress_callback(transformers, log, settings.batch_size * settings.grad_accum)
    trainer.add_callback(progress)
    last = transformers.trainer_utils.get_last_checkpoint(str(checkpoints)) if checkpoints.is_dir() else None
    if last is not None:
        log(f"resuming from {last}")
    log(
        f"training on {len(train_rows)} examples ({len(train_ids)} episodes), validating on "
        f"{len(val_rows) if val_rows is not None else 0} ({len(val_ids)} episodes); "
        f"{'LoRA rank ' + str(settings.lora_rank) if peft_config else 'full fine-tuning'}, "
        f"vision tower {'trained' if settings.train_vision else 'frozen'}, {'cuda bf16' if cuda else 'cpu fp32'}, "
        f"decision weight {settings.decision_weight:g}"
    )
    trainer.train(resume_from_checkpoint=last)
    if val_rows is not None and trainer.state.global_step % settings.eval_steps != 0:
        trainer.evaluate()  # the last step's validation loss, unless the schedule just took it
    log(progress.summary(trainer.state))
    trainer.save_model(str(out))
    processor.save_pretrained(str(out))
    history = trainer.state.log_history
    (out / LOG_FILE).write_text(json.dumps(history, indent=2) + "\n", encoding="utf-8")
    from plugnav.train.curve import plot_losses

    plot_losses(history, out / CURVE_FILE)
    write_note(
        out,
        {
            "format": 1,
            "kind": "lora" if peft_config else "full",
            "base_model": base,
            "strategy": manifest["strategy"],
            "prompt_template_hash": manifest["prompt_template_hash"],
            "visual_input": manifest.get("visual_input"),
            "export": str(Path(settings.data).resolve()),
            "export_settings": manifest["settings"],
            "min_pixels": vlm_cfg["min_pixels"],
            "max_pixels": vlm_cfg["max_pixels"],
            "train_examples": len(train_rows),
            "val_examples": len(val_rows) if val_rows is not None else 0,
            "settings": asdict(settings),
            "global_step": trainer.state.global_step,
        },
    )
    return out


# The settings a resumed training must repeat (the logging cadence and the output folder may change).
RESUME_KEYS = (
    "data",
    "data_shards",
    "model",
    "lora_rank",
    "lora_alpha",
    "epochs",
    "max_steps",
    "batch_size",
    "grad_accum",
    "learning_rate",
    "val_fraction",
    "train_vision",
    "seed",
)


def resume_settings(settings: SFTSettings, manifest: dict[str, Any]) -> dict[str, Any]:
    """What the checkpoint folder's marker keeps: the settings, the export and its shards' fingerprint."""
    shards = manifest.get("shards")
    fingerprint = (
        hashlib.sha256(json.dumps(shards, sort_keys=True).encode()).hexdigest()[:16]
        if isinstance(shards, dict)
        else f"{manifest.get('episodes')} episodes, {manifest.get('examples')} examples"
    )
    values = asdict(settings)
    values["data"] = str(Path(settings.data).expanduser().resolve())
    if Path(settings.model).expanduser().is_dir():
        values["model"] = str(Path(settings.model).expanduser().resolve())
    values["data_shards"] = fingerprint
    return {k: values[k] for k in RESUME_KEYS}


def _check_model(model: str) -> bool:
    """Check the base model before anything loads; True when it must come from the local cache only."""
    from plugnav.vlm.model_source import resolve_model_source

    local_only = resolve_model_source(model, key="--model")
    if local_only:
        os.environ["HF_HUB_OFFLINE"] = "1"  # transformers retries the hub for minutes otherwise
    return local_only


def _checkpointing_argument(trl: Any, cuda: bool) -> dict[str, bool]:
    """Activation checkpointing on a GPU only, under the name this transformers knows (renamed in 5.x): passing
    the old name at all warns, even as False, and a CPU user can do nothing about it."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(trl.SFTConfig)}
    if "activation_checkpointing" in names:
        return {"activation_checkpointing": cuda}
    return {"gradient_checkpointing": cuda} if cuda or "gradient_checkpointing" not in names else {}


def _pixel_section(config: dict[str, Any]) -> dict[str, Any]:
    """The section of an export's configuration that holds the processor's pixel bounds (``hf``, or older ``vlm``)."""
    for name in ("hf", "vlm"):
        section = config.get(name, {})
        if "min_pixels" in section and "max_pixels" in section:
            return section
    raise ConfigError("the export's configuration has no min_pixels/max_pixels (hf or vlm section); export it again")


def _vision_tower(model: Any) -> Any:
    inner = getattr(model, "model", None)
    tower = getattr(inner, "visual", None) or getattr(model, "visual", None)
    if tower is None:
        raise ConfigError(f"{type(model).__name__} has no vision tower (.visual) to freeze; pass --train-vision")
    return tower


def _weighted_trainer(trl: Any) -> Any:
    """``SFTTrainer`` whose training loss weights each token by the batch's ``loss_weights`` where it has them.

    Validation loss stays the plain mean over reply tokens, so runs with different decision weights compare.
    """

    class WeightedSFTTrainer(trl.SFTTrainer):
        def compute_loss(
            self, model: Any, inputs: Any, return_outputs: bool = False, num_items_in_batch: Any = None
        ) -> Any:
            weights = inputs.pop("loss_weights", None)
            if weights is None or not model.training:
                return super().compute_loss(model, inputs, return_outputs, num_items_in_batch)
            from plugnav.vlm.hf_train import weighted_token_loss

            labels = inputs.pop("labels")
            outputs = model(**inputs)
            loss = weighted_token_loss(outputs.logits, labels, weights)
            if num_items_in_batch is not None and self.model_accepts_loss_kwargs:
                # The Trainer skips its own division by the accumulation steps when the model takes loss kwargs.
                loss = loss / self.current_gradient_accumulation_steps
            return (loss, outputs) if return_outputs else loss

    return WeightedSFTTrainer
