"""The ``plugnav`` command: parse arguments, make one library call, return an exit code.

No evaluation logic lives here. Any ``PlugnavError`` becomes ``plugnav: error: <message>`` on
stderr and exit status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from plugnav import __version__
from plugnav.errors import PlugnavError
from plugnav.tables import AGENTS, SIMULATORS, STRATEGIES, VLM_BACKENDS, describe, names

# Process settings the library never changes itself, read by libraries when they load: no Ray usage reports from
# evaluation jobs; nothing from the Hugging Face hub for a local checkpoint folder (the bench and the demo build
# theirs); OpenMP threads that wait passively instead of spinning against the renderer on a small CPU machine
# (a tiny-model step took 24-40 s spinning and 0.4-1.8 s passive on a loaded 2-core machine). A user's value wins.
PROCESS_DEFAULTS = {"RAY_USAGE_STATS_ENABLED": "0", "OMP_WAIT_POLICY": "PASSIVE"}


def main(argv: Sequence[str] | None = None) -> int:
    for name, value in PROCESS_DEFAULTS.items():
        os.environ.setdefault(name, value)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "handler"):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except PlugnavError as exc:
        print(f"plugnav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("plugnav: interrupted", file=sys.stderr)
        return 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plugnav",
        description="Vision-and-language navigation with a frozen VLM: evaluate agents on R2R VLN-CE episodes.",
    )
    parser.add_argument("--version", action="version", version=f"plugnav {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    _add_episodes(sub)
    _add_vlm(sub)
    _add_scenes(sub)
    _add_evaluation(sub)
    _add_merge(sub)
    _add_bench(sub)
    _add_data(sub)
    _add_train(sub)
    return parser


# --- episodes -------------------------------------------------------------------------------------


def _add_episodes(sub: argparse._SubParsersAction) -> None:
    group = sub.add_parser("episodes", help="inspect and build R2R VLN-CE episode files")
    cmds = group.add_subparsers(title="episodes commands", metavar="COMMAND")
    info = cmds.add_parser("info", help="count, scenes, geodesic distances and instruction lengths of a file")
    info.add_argument("file", help="an R2R VLN-CE episode file (.json or .json.gz)")
    info.add_argument("--gt", default=None, help="the split's *_gt.json.gz (default: none)")
    info.set_defaults(handler=_cmd_episodes_info)
    build = cmds.add_parser("build", help="write an embedded split (procedural houses) as an R2R VLN-CE file")
    build.add_argument("--split", choices=("train", "val_seen", "val_unseen"), default="val_unseen", help="which split")
    build.add_argument("--count", type=int, default=None, help="episodes to write (default: the split's default)")
    build.add_argument("--seed", type=int, default=0, help="episode sampling seed (default: 0)")
    build.add_argument("--out", required=True, help="episode file to write (.json or .json.gz)")
    build.add_argument("--no-gt", action="store_true", help="do not write the *_gt file with the dense paths")
    build.set_defaults(handler=_cmd_episodes_build)


def _cmd_episodes_build(args: argparse.Namespace) -> int:
    from plugnav.data.r2r import default_gt_path, save_episodes
    from plugnav.sim.house.episodes import DEFAULT_COUNTS, make_episodes

    count = DEFAULT_COUNTS[args.split] if args.count is None else args.count
    gt_path = None if args.no_gt else default_gt_path(args.out)
    save_episodes(make_episodes(args.split, count, seed=args.seed), args.out, gt_path=gt_path)
    print(f"wrote {count} {args.split} episodes to {args.out}" + (f" (dense paths: {gt_path})" if gt_path else ""))
    return 0


def _cmd_episodes_info(args: argparse.Namespace) -> int:
    from plugnav.data.r2r import format_summary, load_episodes, summarize_episodes

    episodes = load_episodes(args.file, gt_path=args.gt)
    print(format_summary(args.file, summarize_episodes(episodes)))
    return 0


# --- scenes ---------------------------------------------------------------------------------------


def _add_scenes(sub: argparse._SubParsersAction) -> None:
    from plugnav.core import AgentSpec

    group = sub.add_parser("scenes", help="pictures of the embedded houses: maps and first frames")
    cmds = group.add_subparsers(title="scenes commands", metavar="COMMAND")
    ref_help = "a scene id (house/12) or an episode: SOURCE#EPISODE_ID, e.g. embedded:val_unseen#3 or FILE.json.gz#3"
    show = cmds.add_parser("show", help="draw a house top-down, with an episode's start, goal and reference path")
    show.add_argument("target", metavar="SCENE_OR_EPISODE", help=ref_help)
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--size", type=int, default=768, help="length of the map's longer side in pixels")
    show.set_defaults(handler=_cmd_scenes_show)
    view = cmds.add_parser("view", help="save the RGB frame an episode's agent sees at its start")
    view.add_argument("target", metavar="EPISODE", help="SOURCE#EPISODE_ID, e.g. embedded:val_unseen#3")
    view.add_argument("--out", required=True, help="PNG file to write")
    spec = AgentSpec()
    view.add_argument("--width", type=int, default=spec.width, help=f"pixels (default: {spec.width})")
    view.add_argument("--height", type=int, default=spec.height, help=f"pixels (default: {spec.height})")
    view.add_argument("--hfov", type=float, default=spec.hfov_deg, help=f"degrees (default: {spec.hfov_deg:g})")
    view.set_defaults(handler=_cmd_scenes_view)


def _cmd_scenes_show(args: argparse.Namespace) -> int:
    from plugnav.eval.sources import scene_or_episode
    from plugnav.sim.house.pictures import scene_map

    scene_map(scene_or_episode(args.target), size=args.size).save(args.out)
    print(f"wrote {args.out}")
    return 0


def _cmd_scenes_view(args: argparse.Namespace) -> int:
    from plugnav.core import AgentSpec
    from plugnav.eval.sources import find_episode
    from plugnav.sim.house.pictures import first_frame

    spec = AgentSpec(width=args.width, height=args.height, hfov_deg=args.hfov)
    first_frame(find_episode(args.target), spec).save(args.out)
    print(f"wrote {args.out}")
    return 0


# --- vlm ------------------------------------------------------------------------------------------


def _add_vlm(sub: argparse._SubParsersAction) -> None:
    group = sub.add_parser("vlm", help="check a vision-language model backend; build the tiny offline checkpoint")
    cmds = group.add_subparsers(title="vlm commands", metavar="COMMAND")
    tiny = cmds.add_parser("make-tiny", help="write a tiny random Qwen2.5-VL checkpoint (a pipeline check, no skill)")
    tiny.add_argument("--out", required=True, help="folder to write the checkpoint to")
    tiny.add_argument("--seed", type=int, default=0, help="weight initialisation seed (default: 0)")
    tiny.add_argument(
        "--size", choices=("tiny", "small", "base"), default="tiny", help="0.3 M, 1.1 M or 6.2 M parameters"
    )
    tiny.set_defaults(handler=_cmd_vlm_make_tiny)
    check = cmds.add_parser("check", help="one step of the VLM agent on two frames; print reply, tokens, latency")
    check.add_argument("--vlm", choices=names(VLM_BACKENDS), default=None, help="backend (default: vlm.backend)")
    check.add_argument("--model", default=None, help="hub id, local folder, or the server's model name")
    check.add_argument("--base-url", default=None, help="OpenAI-compatible endpoint(s), comma-separated")
    check.add_argument("--image", action="append", default=[], help="a frame file; give it twice (default: synthetic)")
    check.add_argument("--visual-input", choices=("auto", "video", "images"), default="auto", help="how frames go")
    check.add_argument("--no-structured", action="store_true", help="do not send the reply JSON schema")
    check.add_argument(
        "--max-new-tokens", type=int, default=None, help="completion budget (default: agent.max_new_tokens)"
    )
    check.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (any key)")
    check.set_defaults(handler=_cmd_vlm_check)


def _cmd_vlm_make_tiny(args: argparse.Namespace) -> int:
    from plugnav.vlm.tiny import make_tiny_checkpoint

    print(make_tiny_checkpoint(args.out, seed=args.seed, size=args.size))
    return 0


def _cmd_vlm_check(args: argparse.Namespace) -> int:
    from plugnav.bench.vlm_check import check_vlm, format_check, load_frame
    from plugnav.config import build_config, parse_set_args
    from plugnav.errors import ConfigError

    flags = {"vlm.backend": args.vlm, "vlm.model": args.model, "vlm.base_url": args.base_url}
    cfg = build_config(overrides={**parse_set_args(args.set), **{k: v for k, v in flags.items() if v is not None}})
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


# --- eval, report, compare, demo ------------------------------------------------------------------


def _add_evaluation(sub: argparse._SubParsersAction) -> None:
    from plugnav.config import AgentConfig, RunConfig, VLMConfig

    run, agent, vlm = RunConfig(), AgentConfig(), VLMConfig()
    ev = sub.add_parser(
        "eval",
        help="evaluate an agent on R2R VLN-CE episodes into a run folder (resumable)",
        description="Flags override the configuration: defaults < --preset < --config < --set < flags.",
    )
    ev.add_argument("--episodes", help=f"an R2R VLN-CE file or embedded:SPLIT[:COUNT] (default: {run.episodes})")
    ev.add_argument(
        "--sim", choices=names(SIMULATORS), help=f"simulator backend: {describe(SIMULATORS)} (default: house)"
    )
    ev.add_argument("--agent", choices=names(AGENTS), help=f"who acts: {describe(AGENTS)} (default: {agent.kind})")
    ev.add_argument(
        "--strategy", choices=names(STRATEGIES), help=f"how --agent vlm decides: {describe(STRATEGIES)} (default: seed)"
    )
    ev.add_argument("--vlm", choices=names(VLM_BACKENDS), help=f"VLM backend: {describe(VLM_BACKENDS)} (default: hf)")
    ev.add_argument("--model", help=f"hub id, local folder or the server's model name (default: {vlm.model})")
    ev.add_argument("--base-url", help=f"OpenAI-compatible endpoint(s), comma-separated (default: {vlm.base_url})")
    ev.add_argument("--limit", type=int, help="evaluate the first N episodes; 0 = all (default: 0; paper: 20)")
    ev.add_argument("--max-steps", type=int, help=f"step limit per episode (default: {run.max_steps}; paper: 50)")
    ev.add_argument("--preset", choices=("paper", "vlnce"), help="the paper's or VLN-CE's protocol (default: none)")
    ev.add_argument("--config", dest="config_file", help="a TOML or JSON file of config sections (default: none)")
    ev.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any config key, repeatable")
    ev.add_argument("--batch", type=int, help=f"K episodes in lockstep, one batched model call (default: {run.batch})")
    ev.add_argument(
        "--save-frames", choices=("auto", "on", "off"), help="JPEG per step; auto = up to 200 episodes (default: auto)"
    )
    ev.add_argument("--shard", metavar="I/N", help="run only shard I of N (contiguous blocks); join with `merge`")
    ev.add_argument("--executor", choices=("local", "ray"), help=f"where episodes run (default: {run.executor})")
    ev.add_argument("--ray-address", help="Ray: auto = the `ray start` cluster, or HOST:PORT (default: a private Ray)")
    ev.add_argument(
        "--workers",
        type=int,
        help="worker processes: Ray actors with --executor ray (0 = as many as fit), else simulator processes "
        "for --batch K (default: 0, simulators in this process)",
    )
    ev.add_argument("--resume", action="store_true", help="continue the run in --out with its saved configuration")
    ev.add_argument(
        "--retry-errors", action="store_true", help="run again the episodes that ended in an error (default: keep)"
    )
    ev.add_argument("--label", default="", help="the run's name in tables and reports (default: the folder name)")
    ev.add_argument("--out", required=True, help="the run folder, e.g. runs/NAME")
    ev.set_defaults(handler=_cmd_eval)

    rep = sub.add_parser("report", help="(re)write summary.json and report.html of a run from episodes.jsonl")
    rep.add_argument("run", help="a run folder")
    rep.set_defaults(handler=_cmd_report)

    cmp = sub.add_parser("compare", help="print one Markdown results table, a row per run")
    cmp.add_argument("runs", nargs="+", metavar="RUN", help="run folders")
    cmp.add_argument("--published", action="store_true", help="add peers' published R2R-CE rows (not measured)")
    cmp.set_defaults(handler=_cmd_compare)

    demo = sub.add_parser("demo", help="the paper's protocol offline: zero, oracle and the tiny VLM on 20 episodes")
    demo.add_argument("--out", default="runs/demo", help="folder for the runs and reports (default: runs/demo)")
    demo.set_defaults(handler=_cmd_demo)


def _cmd_eval(args: argparse.Namespace) -> int:
    from plugnav.config import parse_set_args
    from plugnav.eval.evaluation import resolve_run_config, resume_hint
    from plugnav.eval.executors import evaluate_with_executor
    from plugnav.report.html import write_report
    from plugnav.report.table import compare

    flags = {
        "run.episodes": args.episodes,
        "sim.backend": args.sim,
        "agent.kind": args.agent,
        "agent.strategy": args.strategy,
        "vlm.backend": args.vlm,
        "vlm.model": args.model,
        "vlm.base_url": args.base_url,
        "run.limit": args.limit,
        "run.max_steps": args.max_steps,
        "run.batch": args.batch,
        "run.save_frames": args.save_frames,
        "run.shard": args.shard,
        "run.executor": args.executor,
        "run.ray_address": args.ray_address,
        "run.retry_errors": True if args.retry_errors else None,
    }
    overrides = {**parse_set_args(args.set), **{k: v for k, v in flags.items() if v is not None}}
    cfg = resolve_run_config(
        args.out,
        preset=args.preset,
        config_file=args.config_file,
        overrides=overrides,
        resume=args.resume,
        workers=args.workers,
    )
    try:
        evaluate_with_executor(cfg, args.out, command=sys.argv, label=args.label)
    except KeyboardInterrupt:
        print(f"\nplugnav: interrupted. {resume_hint(args.out)}", file=sys.stderr)
        return 130
    print(compare([args.out]))
    print(f"report: {write_report(args.out)}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from plugnav.report.html import write_report

    print(write_report(args.run))
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from plugnav.report.table import compare

    print(compare(args.runs, published=args.published))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from plugnav.report.demo import run_demo

    try:
        print(run_demo(args.out))
    except KeyboardInterrupt:
        print(f"\nplugnav: interrupted; episodes done are kept: rerun plugnav demo --out {args.out}", file=sys.stderr)
        return 130
    return 0


# --- merge ----------------------------------------------------------------------------------------


def _add_merge(sub: argparse._SubParsersAction) -> None:
    merge = sub.add_parser(
        "merge",
        help="join the run folders of `eval --shard 1/N ... N/N` into one run folder, summary and report",
        description="Checks that the shards share one configuration and hold every episode exactly once.",
    )
    merge.add_argument("shards", nargs="+", metavar="RUN_SHARD", help="the shards' run folders")
    merge.add_argument("--out", required=True, help="the merged run folder (must hold no episodes yet)")
    merge.add_argument("--label", default="", help="the run's name in tables and reports (default: the folder name)")
    merge.set_defaults(handler=_cmd_merge)


def _cmd_merge(args: argparse.Namespace) -> int:
    from plugnav.eval.merge import merge_runs
    from plugnav.report.html import write_report
    from plugnav.report.table import compare

    merge_runs(args.shards, args.out, command=sys.argv, label=args.label)
    print(compare([args.out]))
    print(f"report: {write_report(args.out)}")
    return 0


# --- bench ----------------------------------------------------------------------------------------


def _add_bench(sub: argparse._SubParsersAction) -> None:
    bench = sub.add_parser("bench", help="measure simulator speed, loop overhead, batched throughput and tokens")
    bench.add_argument("--quick", action="store_true", help="a smaller run (under two minutes on 2 CPU cores)")
    bench.add_argument("--json", dest="json_path", default=None, metavar="PATH", help="also write the result as JSON")
    bench.add_argument(
        "--only",
        default=None,
        metavar="SECTIONS",
        help="comma-separated subset of sim,overhead,inprocess,server,tokens (default: all)",
    )
    bench.add_argument(
        "--server-url",
        default=None,
        metavar="URL",
        help="measure this running OpenAI-compatible server (.../v1) instead of starting transformers serve",
    )
    bench.add_argument(
        "--server-model", default=None, metavar="NAME", help="model to request there (default: the first it lists)"
    )
    bench.set_defaults(handler=_cmd_bench)


def _cmd_bench(args: argparse.Namespace) -> int:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # the bench's checkpoints are local folders
    from plugnav.bench import format_bench, run_bench

    result = run_bench(
        quick=args.quick,
        json_path=args.json_path,
        only=args.only,
        server_url=args.server_url,
        server_model=args.server_model,
        log=lambda line: print(line, file=sys.stderr),
    )
    print(format_bench(result))
    return 0


# --- data export, train ---------------------------------------------------------------------------


def _add_data(sub: argparse._SubParsersAction) -> None:
    group = sub.add_parser("data", help="export expert trajectories as fine-tuning data")
    cmds = group.add_subparsers(title="data commands", metavar="COMMAND")
    export = cmds.add_parser(
        "export",
        help="roll out the expert and write the agent's own conversations with the expert's replies (resumable)",
        description="The prompts are the agent's own, rendered from the same configuration an evaluation uses: "
        "pass the same --preset/--set/--max-steps/--vlm as the eval that will test the model.",
    )
    export.add_argument("--episodes", required=True, help="an R2R VLN-CE file or embedded:SPLIT[:COUNT]")
    export.add_argument("--strategy", default="seed", help="the agent strategy whose prompts are exported (seed)")
    export.add_argument("--out", required=True, help="the export folder (a Hugging Face dataset of Parquet shards)")
    export.add_argument("--limit", type=int, default=0, help="the first N episodes; 0 = all (default: 0)")
    export.add_argument(
        "--dagger-rate", type=float, default=0.0, help="chance per step of a random move instead (default: 0)"
    )
    export.add_argument("--seed", type=int, default=0, help="seed of the DAgger draws (default: 0)")
    export.add_argument(
        "--dagger-model", default="", help="DAgger steps follow this checkpoint's action (default: a random move)"
    )
    export.add_argument("--sim", choices=names(SIMULATORS), help="simulator backend (default: house)")
    export.add_argument("--vlm", choices=names(VLM_BACKENDS), help="the backend the model will be evaluated with")
    export.add_argument("--max-steps", type=int, help="step limit per episode, as in the eval")
    export.add_argument("--preset", choices=("paper", "vlnce"), help="the eval's protocol preset")
    export.add_argument("--config", dest="config_file", help="a TOML or JSON file of config sections")
    export.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any config key, repeatable")
    export.set_defaults(handler=_cmd_data_export)


def _cmd_data_export(args: argparse.Namespace) -> int:
    from plugnav.config import build_config, parse_set_args
    from plugnav.train.export import ExportSettings, export_dataset

    flags = {
        "sim.backend": args.sim,
        "vlm.backend": args.vlm,
        "run.max_steps": args.max_steps,
        "agent.strategy": args.strategy,
    }
    overrides = {**parse_set_args(args.set), **{k: v for k, v in flags.items() if v is not None}}
    cfg = build_config(preset=args.preset, config_file=args.config_file, overrides=overrides)
    settings = ExportSettings(
        episodes=args.episodes,
        strategy=args.strategy,
        limit=args.limit,
        dagger_rate=args.dagger_rate,
        seed=args.seed,
        dagger_model=args.dagger_model,
    )
    result = export_dataset(settings, cfg, args.out, log=lambda line: print(line, file=sys.stderr))
    print(f"{result.out_dir}: {result.examples} examples from {result.episodes} episodes ({result.exported} new)")
    return 0


def _add_train(sub: argparse._SubParsersAction) -> None:
    from plugnav.train.sft import SFTSettings

    d = SFTSettings(data="", model="", out="")
    group = sub.add_parser("train", help="fine-tune a VLM on exported expert data; merge a LoRA adapter")
    cmds = group.add_subparsers(title="train commands", metavar="COMMAND")
    sft = cmds.add_parser("sft", help="supervised fine-tuning with TRL (LoRA, or full with --lora-rank 0); resumable")
    sft.add_argument("--data", required=True, help="an export folder (plugnav data export --out)")
    sft.add_argument("--model", required=True, help="the base model: hub id or local checkpoint folder")
    sft.add_argument("--out", required=True, help="the checkpoint folder to write")
    sft.add_argument("--lora-rank", type=int, default=d.lora_rank, help=f"0 = full fine-tuning ({d.lora_rank})")
    sft.add_argument("--lora-alpha", type=float, default=d.lora_alpha, help="0 = twice the rank (default: 0)")
    sft.add_argument("--epochs", type=float, default=d.epochs, help=f"passes over the data ({d.epochs:g})")
    sft.add_argument("--max-steps", type=int, default=d.max_steps, help="optimizer steps; 0 = from --epochs")
    sft.add_argument("--batch-size", type=int, default=d.batch_size, help=f"examples per step ({d.batch_size})")
    sft.add_argument("--grad-accum", type=int, default=d.grad_accum, help=f"gradient accumulation ({d.grad_accum})")
    sft.add_argument("--lr", type=float, default=d.learning_rate, help=f"peak learning rate ({d.learning_rate:g})")
    sft.add_argument("--val-fraction", type=float, default=d.val_fraction, help="episodes held out for val loss")
    sft.add_argument("--train-vision", action="store_true", help="also train the vision tower (frozen by default)")
    sft.add_argument("--logging-steps", type=int, default=d.logging_steps, help="train loss every N steps")
    sft.add_argument("--eval-steps", type=int, default=d.eval_steps, help="validation loss every N steps")
    sft.add_argument("--save-steps", type=int, default=d.save_steps, help="checkpoint every N steps")
    sft.add_argument("--seed", type=int, default=d.seed, help="data order, split, adapter init (default: 0)")
    sft.set_defaults(handler=_cmd_train_sft)
    merge = cmds.add_parser("merge", help="write a LoRA adapter merged into its base model (for vLLM)")
    merge.add_argument("--adapter", required=True, help="the adapter folder (plugnav train sft --out)")
    merge.add_argument("--out", required=True, help="the merged checkpoint folder to write")
    merge.set_defaults(handler=_cmd_train_merge)


def _cmd_train_sft(args: argparse.Namespace) -> int:
    if os.path.isdir(args.model):
        os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a local base needs nothing from the hub
    from plugnav.train.sft import SFTSettings, train_sft

    settings = SFTSettings(
        data=args.data,
        model=args.model,
        out=args.out,
        lora_rank=args.lora_rank,
        lora_alpha=args.lora_alpha,
        epochs=args.epochs,
        max_steps=args.max_steps,
        batch_size=args.batch_size,
        grad_accum=args.grad_accum,
        learning_rate=args.lr,
        val_fraction=args.val_fraction,
        train_vision=args.train_vision,
        logging_steps=args.logging_steps,
        eval_steps=args.eval_steps,
        save_steps=args.save_steps,
        seed=args.seed,
    )
    print(train_sft(settings, log=lambda line: print(line, file=sys.stderr)))
    return 0


def _cmd_train_merge(args: argparse.Namespace) -> int:
    from plugnav.train.merge import merge_checkpoint

    print(merge_checkpoint(args.adapter, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
