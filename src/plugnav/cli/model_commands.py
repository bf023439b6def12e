"""``plugnav vlm`` and ``plugnav train``: check a backend, build tiny checkpoints, fine-tune and merge."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

from plugnav.cli.flags import MAX_BATCH, MAX_EPOCHS, MAX_LORA_RANK, MAX_STEPS, bounded, command_group, key_range
from plugnav.tables import STRATEGIES, VLM_BACKENDS, names


def add_vlm(sub: argparse._SubParsersAction) -> None:
    cmds = command_group(sub, "vlm", "check a vision-language model backend; build the tiny offline checkpoint")
    tiny = cmds.add_parser("make-tiny", help="write a tiny random Qwen2.5-VL checkpoint (a pipeline check, no skill)")
    tiny.add_argument("--out", required=True, help="folder to write the checkpoint to")
    tiny.add_argument("--seed", type=bounded(0, None), default=0, help="weight initialisation seed (default: 0)")
    tiny.add_argument("--force", action="store_true", help="overwrite a checkpoint already in --out")
    tiny.add_argument(
        "--size",
        choices=("tiny", "small", "base", "7b-shape"),
        default="tiny",
        help="0.3 M, 1.1 M or 6.2 M parameters; 7b-shape: Qwen2.5-VL-7B's shape, random weights built on the GPU",
    )
    tiny.add_argument("--allow-cpu", action="store_true", help="write a 7b-shape folder where no CUDA device is seen")
    tiny.set_defaults(handler=_cmd_vlm_make_tiny)
    check = cmds.add_parser("check", help="one step of the VLM agent on two frames; print reply, tokens, latency")
    check.add_argument("--vlm", choices=names(VLM_BACKENDS), default=None, help="backend (default: vlm.backend)")
    check.add_argument("--model", default=None, help="hub id, local folder, or the server's model name")
    check.add_argument("--base-url", default=None, help="OpenAI-compatible endpoint(s), comma-separated")
    check.add_argument("--image", action="append", default=[], help="a frame file; give it twice (default: synthetic)")
    check.add_argument("--visual-input", choices=("auto", "video", "images"), default="auto", help="how frames go")
    check.add_argument("--no-structured", action="store_true", help="do not send the reply JSON schema")
    check.add_argument(
        "--max-new-tokens",
        type=key_range("agent.max_new_tokens"),
        default=None,
        help="completion budget (default: 128)",
    )
    check.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (any key)")
    check.set_defaults(handler=_cmd_vlm_check)
    serve = cmds.add_parser("serve-args", help="the vllm serve flags this configuration's strategy needs")
    serve.add_argument("--strategy", choices=names(STRATEGIES), default=None, help="(default: agent.strategy)")
    serve.add_argument("--model", default=None, help="a local checkpoint folder: caps --max-model-len at its context")
    serve.add_argument("--config", default=None, help="a config file (JSON or TOML) to read first")
    serve.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (any key)")
    serve.set_defaults(handler=_cmd_vlm_serve_args)


def _cmd_vlm_serve_args(args: argparse.Namespace) -> int:
    from plugnav.bench.serve_args import format_note, serve_args
    from plugnav.config import build_config, command_overrides

    overrides = command_overrides(args.set, {"agent.strategy": args.strategy})
    result = serve_args(build_config(config_file=args.config, overrides=overrides), model=args.model)
    print(format_note(result), file=sys.stderr)
    print(result.command_line())
    return 0


def _cmd_vlm_make_tiny(args: argparse.Namespace) -> int:
    from plugnav.vlm.tiny import make_tiny_checkpoint

    print(make_tiny_checkpoint(args.out, seed=args.seed, size=args.size, force=args.force, allow_cpu=args.allow_cpu))
    return 0


def _cmd_vlm_check(args: argparse.Namespace) -> int:
    from plugnav.bench.vlm_check import check_vlm, format_check, load_frame
    from plugnav.config import build_config, command_overrides
    from plugnav.errors import ConfigError

    flags = {"vlm.backend": args.vlm, "vlm.model": args.model, "openai.base_url": args.base_url}
    cfg = build_config(overrides=command_overrides(args.set, flags))
    if args.image and len(args.image) != 2:
        raise ConfigError(f"--image: give exactly two frames (before the last action, now); got {len(args.image)}")
    frames = (load_frame(args.image[0]), load_frame(args.image[1])) if args.image else None
    result = check_vlm(
        cfg,
        frames=frames,
        visual_input=args.visual_input,
        structured=not args.no_structured,
        max_new_tokens=args.max_new_tokens,
    )
    print(format_check(result))
    return 0


def add_train(sub: argparse._SubParsersAction) -> None:
    from plugnav.train.sft import SFTSettings

    d = SFTSettings(data="", model="", out="")
    cmds = command_group(sub, "train", "fine-tune a VLM on exported expert data; merge a LoRA adapter")
    sft = cmds.add_parser("sft", help="supervised fine-tuning with TRL (LoRA, or full with --lora-rank 0); resumable")
    sft.add_argument("--data", required=True, help="an export folder (plugnav data export --out)")
    sft.add_argument("--model", required=True, help="the base model: hub id or local checkpoint folder")
    sft.add_argument("--out", required=True, help="the checkpoint folder to write")
    sft.add_argument(
        "--lora-rank", type=bounded(0, MAX_LORA_RANK), default=d.lora_rank, help=f"0 = full fine-tuning ({d.lora_rank})"
    )
    sft.add_argument(
        "--lora-alpha", type=bounded(0, 1e6, kind=float), default=d.lora_alpha, help="0 = twice the rank (default: 0)"
    )
    sft.add_argument(
        "--epochs",
        type=bounded(1e-6, MAX_EPOCHS, kind=float),
        default=d.epochs,
        help=f"passes over the data ({d.epochs:g})",
    )
    sft.add_argument(
        "--max-steps", type=bounded(0, MAX_STEPS), default=d.max_steps, help="optimizer steps; 0 = from --epochs"
    )
    sft.add_argument(
        "--batch-size", type=bounded(1, MAX_BATCH), default=d.batch_size, help=f"examples per step ({d.batch_size})"
    )
    sft.add_argument(
        "--grad-accum", type=bounded(1, MAX_BATCH), default=d.grad_accum, help=f"gradient accumulation ({d.grad_accum})"
    )
    sft.add_argument(
        "--lr",
        type=bounded(1e-12, 1.0, kind=float),
        default=d.learning_rate,
        help=f"peak learning rate ({d.learning_rate:g})",
    )
    sft.add_argument(
        "--val-fraction",
        type=bounded(0, 0.5, kind=float),
        default=d.val_fraction,
        help="episodes held out for val loss",
    )
    sft.add_argument(
        "--decision-weight",
        type=bounded(0, 1000, kind=float),
        default=d.decision_weight,
        help="loss weight of the reply's decision tokens (action, waypoint, stop verdict) vs 1 for the rest "
        f"(default: {d.decision_weight:g}, all alike)",
    )
    sft.add_argument("--train-vision", action="store_true", help="also train the vision tower (frozen by default)")
    sft.add_argument(
        "--logging-steps", type=bounded(1, MAX_STEPS), default=d.logging_steps, help="train loss every N steps"
    )
    sft.add_argument(
        "--eval-steps", type=bounded(1, MAX_STEPS), default=d.eval_steps, help="validation loss every N steps"
    )
    sft.add_argument("--save-steps", type=bounded(1, MAX_STEPS), default=d.save_steps, help="checkpoint every N steps")
    sft.add_argument("--seed", type=bounded(0, None), default=d.seed, help="data order, split, adapter init (0)")
    sft.add_argument("--force", action="store_true", help="replace a checkpoint already in --out (only a checkpoint)")
    sft.set_defaults(handler=_cmd_train_sft)
    merge = cmds.add_parser("merge", help="write a LoRA adapter merged into its base model (for vLLM)")
    merge.add_argument("--adapter", required=True, help="the adapter folder (plugnav train sft --out)")
    merge.add_argument("--out", required=True, help="the merged checkpoint folder to write")
    merge.add_argument("--force", action="store_true", help="replace a model already in --out (only a model)")
    merge.set_defaults(handler=_cmd_train_merge)


def _cmd_train_sft(args: argparse.Namespace) -> int:
    if os.path.isdir(args.model):
        os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a local base needs nothing from the hub
    from plugnav.train.sft import SFTSettings, train_sft

    names = {f.name: "lr" if f.name == "learning_rate" else f.name for f in dataclasses.fields(SFTSettings)}
    settings = SFTSettings(**{field: getattr(args, flag) for field, flag in names.items()})
    print(train_sft(settings, log=lambda line: print(line, file=sys.stderr), force=args.force))
    return 0


def _cmd_train_merge(args: argparse.Namespace) -> int:
    from plugnav.train.merge import merge_checkpoint

    print(merge_checkpoint(args.adapter, args.out, force=args.force))
    return 0
