"""``plugnav eval``, ``report``, ``compare``, ``demo``, ``merge``, ``sweep``, ``export`` and ``bench``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from plugnav.cli.flags import (
    add_ablation,
    add_config_sources,
    add_key_flags,
    bounded,
    command_group,
    key_overrides,
    refuse_ignored_flags,
    swept_flags,
)
from plugnav.cli.status import EXIT_EPISODE_ERRORS, EXIT_INTERRUPTED, EXIT_TERMINATED
from plugnav.errors import Terminated


def add_evaluation(sub: argparse._SubParsersAction) -> None:
    ev = sub.add_parser(
        "eval",
        help="evaluate an agent on R2R VLN-CE episodes into a run folder (resumable)",
        description="Flags override the configuration: defaults < --preset < --config < --set < flags.",
    )
    add_key_flags(ev, "eval")
    add_config_sources(ev)
    add_ablation(ev)
    ev.add_argument(
        "--workers",
        type=bounded(0, None),
        help="worker processes: Ray actors with --executor ray (0 = as many as fit), else simulator processes "
        "for --batch K (default: 0, simulators in this process)",
    )
    ev.add_argument("--resume", action="store_true", help="continue the run in --out with its saved configuration")
    ev.add_argument("--label", default="", help="the run's name in tables and reports (default: the folder name)")
    ev.add_argument("--out", required=True, help="the run folder, e.g. runs/NAME")
    ev.set_defaults(handler=_cmd_eval)

    rep = sub.add_parser("report", help="(re)write summary.json and report.html of a run from episodes.jsonl")
    rep.add_argument("run", help="a run folder")
    rep.set_defaults(handler=_cmd_report)

    cmp = sub.add_parser(
        "compare",
        help="print one Markdown results table, a row per run; with two or more runs, each against the first, "
        "paired by episode (95%% bootstrap intervals, McNemar's exact test on SR)",
    )
    cmp.add_argument("runs", nargs="+", metavar="RUN", help="run folders")
    cmp.add_argument("--published", action="store_true", help="add peers' published R2R-CE rows (not measured)")
    cmp.set_defaults(handler=_cmd_compare)

    demo = sub.add_parser("demo", help="the paper's protocol offline: zero, oracle and the tiny VLM on 20 episodes")
    demo.add_argument("--out", default="runs/demo", help="folder for the runs and reports (default: runs/demo)")
    demo.set_defaults(handler=_cmd_demo)


def _cmd_eval(args: argparse.Namespace) -> int:
    from plugnav.agent.ablation import ablate_overrides
    from plugnav.config import command_overrides
    from plugnav.eval.evaluation import evaluate, resolve_run_config, resume_hint
    from plugnav.report.html import write_report
    from plugnav.report.table import compare

    overrides = command_overrides(args.set, key_overrides(args, "eval"))
    overrides.update(ablate_overrides(args.ablate))
    cfg = resolve_run_config(
        args.out,
        preset=args.preset,
        config_file=args.config_file,
        overrides=overrides,
        resume=args.resume,
        workers=args.workers,
    )
    refuse_ignored_flags(
        cfg, {"--strategy": args.strategy, "--vlm": args.vlm, "--model": args.model, "--base-url": args.base_url}
    )
    try:
        result = evaluate(cfg, args.out, command=sys.argv, label=args.label)
    except Terminated:
        print(f"\nplugnav: terminated. {resume_hint(args.out)}", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print(f"\nplugnav: interrupted. {resume_hint(args.out)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(compare([args.out]))
    print(f"report: {write_report(args.out)}")
    errors = int(result.summary.get("errors", 0))
    if errors:
        print(
            f"plugnav: {errors} of {result.summary['episodes']} episode(s) ended in an error and are not in the means "
            f"(see report.html); run them again with: plugnav eval --resume --retry-errors --out {args.out}",
            file=sys.stderr,
        )
        return EXIT_EPISODE_ERRORS
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from plugnav.report.html import write_report

    print(write_report(args.run))
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from plugnav.report.paired import compare_pairs
    from plugnav.report.table import compare

    print(compare(args.runs, published=args.published))
    if len(args.runs) > 1:
        print()
        print(compare_pairs(args.runs))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from plugnav.runs.demo import run_demo

    try:
        print(run_demo(args.out))
    except KeyboardInterrupt:
        print(f"\nplugnav: interrupted; episodes done are kept: rerun plugnav demo --out {args.out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


# --- merge ----------------------------------------------------------------------------------------


def add_merge(sub: argparse._SubParsersAction) -> None:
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
    from plugnav.report.html import write_report
    from plugnav.report.table import compare
    from plugnav.runs.merge_shards import merge_runs

    merge_runs(args.shards, args.out, command=sys.argv, label=args.label)
    print(compare([args.out]))
    print(f"report: {write_report(args.out)}")
    return 0


# --- sweep ----------------------------------------------------------------------------------------


def add_sweep(sub: argparse._SubParsersAction) -> None:
    sweep = sub.add_parser(
        "sweep",
        help="an ablation sweep: the Cartesian product of --grid values, one resumable run folder per cell, "
        "then one table and plots with 95%% intervals (DIR/report.html, DIR/sweep.md)",
        description="Every cell is an ordinary run folder DIR/<settings>; rerunning the same command resumes the "
        "unfinished cells only. --agent, --strategy, --model, --max-steps and --language take comma-separated "
        "values as one more grid axis.",
    )
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2", help="a swept key, repeatable")
    add_key_flags(sweep, "sweep")
    add_config_sources(sweep)
    add_ablation(sweep, swept=True)
    sweep.add_argument("--workers", type=bounded(0, None), help="worker processes per cell, as for eval")
    sweep.add_argument("--out", required=True, help="the sweep folder, e.g. runs/sweep-NAME")
    sweep.set_defaults(handler=_cmd_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from plugnav.config import parse_set_args
    from plugnav.report.html import write_report
    from plugnav.report.sweep_page import write_sweep_report
    from plugnav.runs.sweep import CellResult, parse_axis, plan_sweep, run_sweep

    axes = [parse_axis(item) for item in args.grid]
    overrides: dict[str, str] = dict(parse_set_args(args.set))
    swept_keys = {flag.key for flag in swept_flags()}
    for key, value in key_overrides(args, "sweep").items():
        if key in swept_keys and "," in str(value):
            axes.append(parse_axis(f"{key}={value}"))
        else:
            overrides[key] = str(value)
    from plugnav.agent.ablation import ablate_overrides

    for key, value in ablate_overrides(args.ablate).items():
        if "," in value:
            axes.append(parse_axis(f"{key}={value}"))
        else:
            overrides[key] = value
    swept = {axis.key for axis in axes}
    overrides = {k: v for k, v in overrides.items() if k not in swept}
    plan = plan_sweep(
        args.out,
        axes,
        preset=args.preset,
        config_file=args.config_file,
        overrides=overrides,
        workers=args.workers,
    )

    def finished(result: CellResult) -> None:
        write_report(result.run_dir)
        state = f"ran {result.ran}" + (f", resumed past {result.skipped}" if result.skipped else "")
        print(f"cell {result.cell.name}: {state} episode(s)", file=sys.stderr)

    try:
        run_sweep(plan, command=sys.argv, on_cell=finished)
    except KeyboardInterrupt:
        print(f"\nplugnav: interrupted; rerun the same command to resume the sweep in {args.out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    report = write_sweep_report(args.out)
    print((Path(args.out) / "sweep.md").read_text(encoding="utf-8"))
    print(f"report: {report}")
    return 0


def add_export(sub: argparse._SubParsersAction) -> None:
    cmds = command_group(sub, "export", "write a run's results in other tools' formats")
    predictions = cmds.add_parser(
        "predictions",
        help="the leaderboard file VLN-CE's inference writes: r2r (JSON per episode: position, heading, stop) "
        "or rxr (JSON lines: instruction_id, path)",
    )
    predictions.add_argument("run", help="a run folder (a test-split run: episodes without goals)")
    predictions.add_argument("--out", required=True, help="file to write (FILE.json for r2r, FILE.jsonl for rxr)")
    predictions.add_argument(
        "--format", choices=("r2r", "rxr"), default=None, help="default: rxr for RxR-CE runs, else r2r"
    )
    predictions.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    predictions.set_defaults(handler=_cmd_export_predictions)


def _cmd_export_predictions(args: argparse.Namespace) -> int:
    from plugnav.runs.predictions import export_predictions

    result = export_predictions(args.run, args.out, format=args.format, overwrite=args.force)
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"wrote {result.episodes} episode prediction(s) in {result.format} format to {result.path}")
    return 0


def add_bench(sub: argparse._SubParsersAction) -> None:
    bench = sub.add_parser("bench", help="measure simulator speed, loop overhead, batched throughput and tokens")
    bench.add_argument("--quick", action="store_true", help="a smaller run (under two minutes on 2 CPU cores)")
    bench.add_argument("--json", dest="json_path", default=None, metavar="PATH", help="also write the result as JSON")
    bench.add_argument(
        "--only",
        default=None,
        metavar="SECTIONS",
        help="comma-separated subset of sim,overhead,inprocess,server,tokens,strategies (default: all)",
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
