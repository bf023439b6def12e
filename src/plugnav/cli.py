"""The ``plugnav`` command: parse arguments, make one library call, return an exit code.

No evaluation logic lives here. Any ``PlugnavError`` becomes ``plugnav: error: <message>`` on
stderr and exit status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from plugnav import __version__
from plugnav.errors import PlugnavError, Terminated
from plugnav.tables import AGENTS, EXPERTS, SIMULATORS, STRATEGIES, VLM_BACKENDS, describe, names

# Process settings the library never changes itself, read by libraries when they load: no Ray usage reports from
# evaluation jobs; nothing from the Hugging Face hub for a local checkpoint folder (the bench and the demo build
# theirs); OpenMP threads that wait passively instead of spinning against the renderer on a small CPU machine
# (a tiny-model step took 24-40 s spinning and 0.4-1.8 s passive on a loaded 2-core machine). A user's value wins.
PROCESS_DEFAULTS = {"RAY_USAGE_STATS_ENABLED": "0", "OMP_WAIT_POLICY": "PASSIVE"}


def main(argv: Sequence[str] | None = None) -> int:
    for name, value in PROCESS_DEFAULTS.items():
        os.environ.setdefault(name, value)
    _log_warnings_to_stderr()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a bad flag (already said in one line)
        return int(exc.code or 0)
    if not hasattr(args, "handler"):
        parser.print_help()
        return 2
    previous = _terminate_like_interrupt()
    try:
        return int(args.handler(args) or 0)
    except PlugnavError as exc:
        print(f"plugnav: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (plugnav ... | head): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except Terminated:
        print("plugnav: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("plugnav: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class _LineFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"plugnav: {record.levelname.lower()}: {record.getMessage()}"


def _log_warnings_to_stderr() -> None:
    """plugnav's warnings as ``plugnav: warning: ...`` lines on stderr (once per process)."""
    logger = logging.getLogger("plugnav")
    if not any(getattr(h, "plugnav_cli", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_LineFormatter())
        handler.setLevel(logging.WARNING)
        handler.plugnav_cli = True  # type: ignore[attr-defined]
        logger.addHandler(handler)


EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it
EXIT_TERMINATED = 143  # 128 + SIGTERM, what SLURM and Kubernetes expect after they send it
EXIT_EPISODE_ERRORS = 1  # the run finished, but some episodes ended in an error


def _terminate_like_interrupt() -> Any:
    """SIGTERM raises ``Terminated`` (a ``KeyboardInterrupt``), so a run stops as on Ctrl-C; the old handler."""

    def terminated(signum: int, frame: Any) -> None:
        raise Terminated

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, terminated)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other plugnav error, with exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"plugnav: error: {self.prog.removeprefix('plugnav ')}: {message} (see {self.prog} --help)\n")


def bounded(low: float | None, high: float | None, *, kind: type = int) -> Callable[[str], Any]:
    """An argparse type: a number of ``kind`` within ``[low, high]`` (``None``: unbounded); argparse names the flag."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            expected = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {expected}; got {text!r}") from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number; got {text!r}")
        from plugnav.config import range_missed

        missed = range_missed(value, low, high)
        if missed is not None:
            raise argparse.ArgumentTypeError(f"must be {missed}; got {text}")
        return value

    parse.__name__ = kind.__name__  # argparse's messages name the type
    return parse


def key_range(key: str, *, kind: type = int, high: float | None = None) -> Callable[[str], Any]:
    """The argparse type of a flag that sets config ``key``: the key's range from ``config.RANGES``."""
    from plugnav.config import RANGES

    low, key_high = RANGES.get(key, (None, None))
    return bounded(low, key_high if high is None else min(high, key_high or high), kind=kind)


MAX_EPISODES = 1_000_000  # --count, --limit: more than any split (R2R train has 10,819), so a typo stays small
MAX_MAP_PX = 8192  # scenes show --size: pixels of the longer side (a map of 100000 px took 24 GB)
MAX_FRAME_PX = 4096  # scenes view --width/--height


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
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
    _add_export(sub)
    _add_sweep(sub)
    _add_bench(sub)
    _add_data(sub)
    _add_train(sub)
    return parser


def refuse_ignored_flags(cfg: Any, model_flags: dict[str, str | None]) -> None:
    """Flags that the configured run would not use are errors, not silently dropped settings."""
    given = [flag for flag, value in model_flags.items() if value is not None]
    if given and cfg.agent.kind != "vlm":
        raise PlugnavError(f"{', '.join(given)}: only used with --agent vlm; this run's agent is {cfg.agent.kind}")
    if model_flags.get("--base-url") is not None and cfg.vlm.backend != "openai":
        raise PlugnavError(f"--base-url: only used with --vlm openai; this run's backend is {cfg.vlm.backend}")


def output_file(path: str | Path, *, force: bool) -> Path:
    """Where a command may write a file, or a ``PlugnavError`` that says in one line why not."""
    out = Path(path)
    if not str(path).strip():
        raise PlugnavError("--out: the path is empty")
    if out.is_dir():
        raise PlugnavError(f"--out {out}: is a folder; give a file name")
    if out.exists() and not force:
        raise PlugnavError(f"--out {out}: exists; pass --force to overwrite it")
    if not out.parent.is_dir():
        raise PlugnavError(f"--out {out}: the folder {out.parent} does not exist")
    if not os.access(out.parent, os.W_OK):
        raise PlugnavError(f"--out {out}: the folder {out.parent} is not writable")
    return out


def output_folder(path: str, *, force: bool) -> Path:
    """A folder a command may fill, or a ``PlugnavError``: not a file, not already holding files unless ``force``."""
    out = Path(path)
    if not path.strip():
        raise PlugnavError("--out: the path is empty")
    if out.exists() and not out.is_dir():
        raise PlugnavError(f"--out {out}: is a file; give a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise PlugnavError(f"--out {out}: already holds files; pass --force to overwrite them")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PlugnavError(f"--out {out}: cannot create the folder ({exc.strerror})") from None
    if not os.access(out, os.W_OK):
        raise PlugnavError(f"--out {out}: the folder is not writable")
    return out


# --- episodes -------------------------------------------------------------------------------------


def _add_episodes(sub: argparse._SubParsersAction) -> None:
    group = sub.add_parser("episodes", help="inspect and build R2R VLN-CE episode files")
    cmds = group.add_subparsers(title="episodes commands", metavar="COMMAND")
    info = cmds.add_parser("info", help="count, scenes, geodesic distances and instruction lengths of a file")
    info.add_argument("file", help="an R2R VLN-CE episode file (.json or .json.gz), or embedded:SPLIT[:COUNT]")
    info.add_argument("--gt", default=None, help="the split's *_gt.json.gz (default: none)")
    info.set_defaults(handler=_cmd_episodes_info)
    build = cmds.add_parser("build", help="write an embedded split (procedural houses) as an R2R VLN-CE file")
    build.add_argument("--split", choices=("train", "val_seen", "val_unseen"), default="val_unseen", help="which split")
    build.add_argument(
        "--count", type=bounded(1, MAX_EPISODES), default=None, help="episodes to write (default: the split's default)"
    )
    build.add_argument("--seed", type=bounded(0, None), default=0, help="episode sampling seed (default: 0)")
    build.add_argument("--out", required=True, help="episode file to write (.json or .json.gz)")
    build.add_argument("--no-gt", action="store_true", help="do not write the *_gt file with the dense paths")
    build.add_argument("--force", action="store_true", help="overwrite FILE (and its _gt file) if it exists")
    build.add_argument(
        "--layout",
        choices=("r2r", "rxr"),
        default="r2r",
        help="R2R-CE's file layout, or RxR-CE's (name it SPLIT_guide.json.gz, as VLN-CE does) (default: r2r)",
    )
    build.add_argument(
        "--language", choices=("en-US", "en-IN", "hi-IN", "te-IN"), default="en-US", help="rxr layout: the label"
    )
    build.add_argument(
        "--no-goals", action="store_true", help="leave goals and reference paths out, as in a test split"
    )
    build.set_defaults(handler=_cmd_episodes_build)


def _cmd_episodes_build(args: argparse.Namespace) -> int:
    import dataclasses

    from plugnav.data.r2r import default_gt_path
    from plugnav.data.rxr import save_rxr_episodes
    from plugnav.eval.expert import write_embedded_split
    from plugnav.sim.house.episodes import DEFAULT_COUNTS, make_episodes

    count = DEFAULT_COUNTS[args.split] if args.count is None else args.count
    gt_path = None if args.no_gt or args.no_goals else default_gt_path(args.out)
    for path in (args.out, gt_path):
        if path is not None:
            output_file(path, force=args.force)
    episodes = make_episodes(args.split, count, seed=args.seed)
    if args.no_goals:
        episodes = [
            dataclasses.replace(
                e,
                has_goal=False,
                goal_position=e.start_position,
                reference_path=(),
                gt_locations=(),
                geodesic_distance=None,
            )
            for e in episodes
        ]
    if args.layout == "rxr":
        save_rxr_episodes(episodes, args.out, gt_path=gt_path, language=args.language)
    else:
        write_embedded_split(episodes, args.out, gt_path=gt_path)
    print(f"wrote {count} {args.split} episodes to {args.out}" + (f" (dense paths: {gt_path})" if gt_path else ""))
    return 0


def _cmd_episodes_info(args: argparse.Namespace) -> int:
    from plugnav.data.r2r import format_summary, summarize_episodes
    from plugnav.eval.sources import load_episode_source

    episodes = load_episode_source(args.file, gt_path=args.gt)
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
    show.add_argument(
        "--size", type=bounded(64, MAX_MAP_PX), default=768, help="length of the map's longer side in pixels (64-8192)"
    )
    show.add_argument("--force", action="store_true", help="overwrite the PNG if it exists")
    show.set_defaults(handler=_cmd_scenes_show)
    view = cmds.add_parser("view", help="save the RGB frame an episode's agent sees at its start")
    view.add_argument("target", metavar="EPISODE", help="SOURCE#EPISODE_ID, e.g. embedded:val_unseen#3")
    view.add_argument("--out", required=True, help="PNG file to write")
    spec = AgentSpec()
    pixels = bounded(1, MAX_FRAME_PX)
    view.add_argument("--width", type=pixels, default=spec.width, help=f"pixels, 1-4096 (default: {spec.width})")
    view.add_argument("--height", type=pixels, default=spec.height, help=f"pixels, 1-4096 (default: {spec.height})")
    view.add_argument(
        "--hfov",
        type=key_range("spec.hfov_deg", kind=float),
        default=spec.hfov_deg,
        help="degrees, 1-179 (default: 90)",
    )
    view.add_argument("--force", action="store_true", help="overwrite the PNG if it exists")
    view.set_defaults(handler=_cmd_scenes_view)


def _cmd_scenes_show(args: argparse.Namespace) -> int:
    from plugnav.eval.sources import scene_or_episode
    from plugnav.sim.house.pictures import scene_map

    out = output_file(args.out, force=args.force)
    scene_map(scene_or_episode(args.target), size=args.size).save(out)
    print(f"wrote {args.out}")
    return 0


def _cmd_scenes_view(args: argparse.Namespace) -> int:
    from plugnav.core import AgentSpec
    from plugnav.eval.sources import find_episode
    from plugnav.sim.house.pictures import first_frame

    spec = AgentSpec(width=args.width, height=args.height, hfov_deg=args.hfov)
    out = output_file(args.out, force=args.force)
    first_frame(find_episode(args.target), spec).save(out)
    print(f"wrote {args.out}")
    return 0


# --- vlm ------------------------------------------------------------------------------------------


def _add_vlm(sub: argparse._SubParsersAction) -> None:
    group = sub.add_parser("vlm", help="check a vision-language model backend; build the tiny offline checkpoint")
    cmds = group.add_subparsers(title="vlm commands", metavar="COMMAND")
    tiny = cmds.add_parser("make-tiny", help="write a tiny random Qwen2.5-VL checkpoint (a pipeline check, no skill)")
    tiny.add_argument("--out", required=True, help="folder to write the checkpoint to")
    tiny.add_argument("--seed", type=bounded(0, None), default=0, help="weight initialisation seed (default: 0)")
    tiny.add_argument("--force", action="store_true", help="overwrite a checkpoint already in --out")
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
        "--max-new-tokens",
        type=key_range("agent.max_new_tokens"),
        default=None,
        help="completion budget (default: 128)",
    )
    check.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (any key)")
    check.set_defaults(handler=_cmd_vlm_check)


def _cmd_vlm_make_tiny(args: argparse.Namespace) -> int:
    from plugnav.vlm.tiny import make_tiny_checkpoint

    print(make_tiny_checkpoint(output_folder(args.out, force=args.force), seed=args.seed, size=args.size))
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


# --- eval, report, compare, demo ------------------------------------------------------------------


def _add_evaluation(sub: argparse._SubParsersAction) -> None:
    from plugnav.config import AgentConfig, OpenAIConfig, RunConfig, VLMConfig

    run, agent, vlm, openai = RunConfig(), AgentConfig(), VLMConfig(), OpenAIConfig()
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
    ev.add_argument("--base-url", help=f"OpenAI-compatible endpoint(s), comma-separated (default: {openai.base_url})")
    ev.add_argument(
        "--limit", type=bounded(0, MAX_EPISODES), help="evaluate the first N episodes; 0 = all (default: 0; paper: 20)"
    )
    ev.add_argument(
        "--max-steps", type=key_range("run.max_steps"), help=f"step limit per episode (default: {run.max_steps})"
    )
    ev.add_argument(
        "--preset",
        choices=("paper", "vlnce", "rxr"),
        help="the paper's, VLN-CE's R2R-CE or VLN-CE's RxR-CE protocol (default: none)",
    )
    ev.add_argument("--config", dest="config_file", help="a TOML or JSON file of config sections (default: none)")
    ev.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any config key, repeatable")
    ev.add_argument(
        "--batch",
        type=key_range("run.batch"),
        help=f"K episodes in lockstep, one batched model call (default: {run.batch})",
    )
    ev.add_argument(
        "--save-frames", choices=("auto", "on", "off"), help="JPEG per step; auto = up to 200 episodes (default: auto)"
    )
    ev.add_argument(
        "--video", choices=("auto", "on", "off"), help="MP4 per episode; auto = up to 20 episodes (default: auto)"
    )
    ev.add_argument(
        "--language",
        choices=("all", "en-US", "en-IN", "hi-IN", "te-IN"),
        help="RxR-CE: only instructions in this language (default: all)",
    )
    ev.add_argument("--shard", metavar="I/N", help="run only shard I of N (contiguous blocks); join with `merge`")
    ev.add_argument("--executor", choices=("local", "ray"), help=f"where episodes run (default: {run.executor})")
    ev.add_argument("--ray-address", help="Ray: auto = the `ray start` cluster, or HOST:PORT (default: a private Ray)")
    ev.add_argument(
        "--workers",
        type=bounded(0, None),
        help="worker processes: Ray actors with --executor ray (0 = as many as fit), else simulator processes "
        "for --batch K (default: 0, simulators in this process)",
    )
    ev.add_argument("--resume", action="store_true", help="continue the run in --out with its saved configuration")
    ev.add_argument(
        "--retry-errors", action="store_true", help="run again the episodes that ended in an error (default: keep)"
    )
    ev.add_argument(
        "--episode-ids", metavar="ID,ID,...", help="run only these episodes; run them again if the folder holds them"
    )
    ev.add_argument(
        "--allow-off-map", action="store_true", help="run episodes whose start or goal is off the navigable floor"
    )
    ev.add_argument("--label", default="", help="the run's name in tables and reports (default: the folder name)")
    ev.add_argument(
        "--ablate",
        action="append",
        default=[],
        metavar="PART=MODE",
        help="show the model ablated input: vision=blank|shuffle|noise, language=empty|shuffle (repeatable; "
        "keys ablate.*; default: none)",
    )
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
        "openai.base_url": args.base_url,
        "run.limit": args.limit,
        "run.max_steps": args.max_steps,
        "run.batch": args.batch,
        "run.save_frames": args.save_frames,
        "run.video": args.video,
        "run.language": args.language,
        "run.shard": args.shard,
        "run.executor": args.executor,
        "ray.address": args.ray_address,
        "run.retry_errors": True if args.retry_errors else None,
        "run.allow_off_map": True if args.allow_off_map else None,
        "run.episode_ids": args.episode_ids,
    }
    overrides = command_overrides(args.set, flags)
    overrides.update(ablate_overrides(args.ablate))
    cfg = resolve_run_config(
        args.out,
        preset=args.preset,
        config_file=args.config_file,
        overrides=overrides,
        resume=args.resume,
        workers=args.workers,
    )
    refuse_ignored_flags(cfg, {"--vlm": args.vlm, "--model": args.model, "--base-url": args.base_url})
    try:
        result = evaluate_with_executor(cfg, args.out, command=sys.argv, label=args.label)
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


# --- sweep ----------------------------------------------------------------------------------------

# Sweep flags that set one config key each; those marked True take comma-separated values as a grid axis.
SWEEP_FLAGS: dict[str, tuple[str, bool]] = {
    "episodes": ("run.episodes", False),
    "sim": ("sim.backend", False),
    "agent": ("agent.kind", True),
    "strategy": ("agent.strategy", True),
    "vlm": ("vlm.backend", False),
    "model": ("vlm.model", True),
    "base_url": ("openai.base_url", False),
    "limit": ("run.limit", False),
    "max_steps": ("run.max_steps", True),
    "batch": ("run.batch", False),
    "save_frames": ("run.save_frames", False),
    "video": ("run.video", False),
    "language": ("run.language", True),
    "executor": ("run.executor", False),
    "ray_address": ("ray.address", False),
}


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    sweep = sub.add_parser(
        "sweep",
        help="an ablation sweep: the Cartesian product of --grid values, one resumable run folder per cell, "
        "then one table and plots with 95%% intervals (DIR/report.html, DIR/sweep.md)",
        description="Every cell is an ordinary run folder DIR/<settings>; rerunning the same command resumes the "
        "unfinished cells only. --agent, --strategy, --model, --max-steps and --language take comma-separated "
        "values as one more grid axis.",
    )
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2", help="a swept key, repeatable")
    sweep.add_argument("--episodes", help="an R2R-CE or RxR-CE file, or embedded:SPLIT[:COUNT]")
    sweep.add_argument("--sim", choices=names(SIMULATORS), help="simulator backend (default: house)")
    sweep.add_argument("--agent", help=f"who acts, or several comma-separated: {', '.join(names(AGENTS))}")
    sweep.add_argument("--strategy", help=f"how --agent vlm decides, or several: {', '.join(names(STRATEGIES))}")
    sweep.add_argument("--vlm", choices=names(VLM_BACKENDS), help="VLM backend (default: hf)")
    sweep.add_argument("--model", help="hub id, local folder or server model name (comma-separated: swept)")
    sweep.add_argument("--base-url", help="OpenAI-compatible endpoint(s), comma-separated (not swept)")
    sweep.add_argument("--limit", help="evaluate the first N episodes; 0 = all")
    sweep.add_argument("--max-steps", help="step limit per episode (comma-separated: swept)")
    sweep.add_argument("--preset", choices=("paper", "vlnce", "rxr"), help="a protocol preset (default: none)")
    sweep.add_argument("--config", dest="config_file", help="a TOML or JSON file of config sections")
    sweep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any config key, repeatable")
    sweep.add_argument("--batch", help="K episodes in lockstep per cell")
    sweep.add_argument("--save-frames", choices=("auto", "on", "off"), help="JPEG per step (default: auto)")
    sweep.add_argument("--video", choices=("auto", "on", "off"), help="MP4 per episode (default: auto)")
    sweep.add_argument("--language", help="RxR-CE language filter (comma-separated: swept)")
    sweep.add_argument("--executor", choices=("local", "ray"), help="where each cell's episodes run")
    sweep.add_argument("--ray-address", help="Ray: auto, or HOST:PORT (default: a private Ray)")
    sweep.add_argument("--workers", type=bounded(0, None), help="worker processes per cell, as for eval")
    sweep.add_argument(
        "--ablate",
        action="append",
        default=[],
        metavar="PART=MODE",
        help="as for eval; comma-separated modes are one more grid axis (vision=none,shuffle)",
    )
    sweep.add_argument("--out", required=True, help="the sweep folder, e.g. runs/sweep-NAME")
    sweep.set_defaults(handler=_cmd_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from plugnav.agent.ablation import ablate_overrides
    from plugnav.config import parse_set_args
    from plugnav.eval.sweep import CellResult, parse_axis, plan_sweep, run_sweep
    from plugnav.report.html import write_report
    from plugnav.report.sweep import write_sweep_report

    axes = [parse_axis(item) for item in args.grid]
    overrides: dict[str, str] = dict(parse_set_args(args.set))
    for flag, (key, sweepable) in SWEEP_FLAGS.items():
        value = getattr(args, flag)
        if value is None:
            continue
        if sweepable and "," in str(value):
            axes.append(parse_axis(f"{key}={value}"))
        else:
            overrides[key] = str(value)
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
        return 130
    report = write_sweep_report(args.out)
    print((Path(args.out) / "sweep.md").read_text(encoding="utf-8"))
    print(f"report: {report}")
    return 0


# --- export ---------------------------------------------------------------------------------------


def _add_export(sub: argparse._SubParsersAction) -> None:
    group = sub.add_parser("export", help="write a run's results in other tools' formats")
    cmds = group.add_subparsers(title="export commands", metavar="COMMAND")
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
    from plugnav.eval.export import export_predictions

    result = export_predictions(args.run, args.out, format=args.format, overwrite=args.force)
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"wrote {result.episodes} episode prediction(s) in {result.format} format to {result.path}")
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
    export.add_argument(
        "--strategy",
        default="seed",
        choices=names(EXPERTS),
        help="the agent strategy whose prompts are exported and whose expert labels them (default: seed)",
    )
    export.add_argument("--out", required=True, help="the export folder (a Hugging Face dataset of Parquet shards)")
    export.add_argument(
        "--limit", type=bounded(0, MAX_EPISODES), default=0, help="the first N episodes; 0 = all (default: 0)"
    )
    export.add_argument(
        "--dagger-rate",
        type=bounded(0, 1, kind=float),
        default=0.0,
        help="chance per decision of following a random offered answer instead of the expert's, [0, 1) (default: 0)",
    )
    export.add_argument("--seed", type=bounded(0, None), default=0, help="seed of the DAgger draws (default: 0)")
    export.add_argument(
        "--dagger-model", default="", help="DAgger decisions follow this checkpoint's answer (default: a random one)"
    )
    export.add_argument("--sim", choices=names(SIMULATORS), help="simulator backend (default: house)")
    export.add_argument("--vlm", choices=names(VLM_BACKENDS), help="the backend the model will be evaluated with")
    export.add_argument("--max-steps", type=key_range("run.max_steps"), help="step limit per episode, as in the eval")
    export.add_argument("--preset", choices=("paper", "vlnce"), help="the eval's protocol preset")
    export.add_argument("--config", dest="config_file", help="a TOML or JSON file of config sections")
    export.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any config key, repeatable")
    export.set_defaults(handler=_cmd_data_export)


def _cmd_data_export(args: argparse.Namespace) -> int:
    from plugnav.config import build_config, command_overrides
    from plugnav.train.export import ExportSettings, export_dataset

    flags = {
        "sim.backend": args.sim,
        "vlm.backend": args.vlm,
        "run.max_steps": args.max_steps,
        "agent.strategy": args.strategy,
    }
    overrides = command_overrides(args.set, flags)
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
    sft.add_argument(
        "--decision-weight",
        type=float,
        default=d.decision_weight,
        help="loss weight of the reply's decision tokens (action, waypoint, stop verdict) vs 1 for the rest "
        f"(default: {d.decision_weight:g}, all alike)",
    )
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
        decision_weight=args.decision_weight,
    )
    print(train_sft(settings, log=lambda line: print(line, file=sys.stderr)))
    return 0


def _cmd_train_merge(args: argparse.Namespace) -> int:
    from plugnav.train.merge import merge_checkpoint

    print(merge_checkpoint(args.adapter, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
