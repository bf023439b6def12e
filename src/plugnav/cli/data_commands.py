"""``plugnav episodes``, ``scenes`` and ``data``: episode files, pictures of houses, fine-tuning data."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from plugnav.cli.flags import (
    MAX_EPISODES,
    MAX_FRAME_PX,
    MAX_MAP_PX,
    add_config_sources,
    add_key_flags,
    bounded,
    command_group,
    key_overrides,
    key_range,
)
from plugnav.cli.paths import output_file
from plugnav.errors import PlugnavError


def add_episodes(sub: argparse._SubParsersAction) -> None:
    cmds = command_group(sub, "episodes", "inspect and build R2R VLN-CE episode files")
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
        "--language", choices=("en-US", "en-IN", "hi-IN", "te-IN"), default=None, help="rxr layout: the label (en-US)"
    )
    build.add_argument(
        "--no-goals", action="store_true", help="leave goals and reference paths out, as in a test split"
    )
    build.set_defaults(handler=_cmd_episodes_build)


def _cmd_episodes_build(args: argparse.Namespace) -> int:
    import dataclasses

    from plugnav.data.r2r import default_gt_path
    from plugnav.data.rxr import save_rxr_episodes
    from plugnav.runs.embedded_split import write_embedded_split
    from plugnav.sim.house.episodes import DEFAULT_COUNTS, make_episodes

    if args.language is not None and args.layout != "rxr":
        raise PlugnavError(f"--language {args.language}: only used with --layout rxr; this file's layout is r2r")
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
        save_rxr_episodes(episodes, args.out, gt_path=gt_path, language=args.language or "en-US")
    else:
        write_embedded_split(episodes, args.out, gt_path=gt_path)
    print(f"wrote {count} {args.split} episodes to {args.out}" + (f" (dense paths: {gt_path})" if gt_path else ""))
    return 0


def _cmd_episodes_info(args: argparse.Namespace) -> int:
    from plugnav.data.episode_stats import format_summary, summarize_episodes
    from plugnav.eval.selection import load_episode_source

    episodes = load_episode_source(args.file, gt_path=args.gt)
    print(format_summary(args.file, summarize_episodes(episodes)))
    return 0


def add_scenes(sub: argparse._SubParsersAction) -> None:
    from plugnav.core import AgentSpec

    cmds = command_group(sub, "scenes", "pictures of the embedded houses: maps and first frames")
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


def _save_picture(args: argparse.Namespace, draw: Callable[[], Any]) -> int:
    """``draw()``'s picture into ``--out``, claimed before anything is drawn."""
    out = output_file(args.out, force=args.force)
    draw().save(out)
    print(f"wrote {args.out}")
    return 0


def _cmd_scenes_show(args: argparse.Namespace) -> int:
    from plugnav.eval.selection import scene_or_episode
    from plugnav.sim.house.pictures import scene_map

    return _save_picture(args, lambda: scene_map(scene_or_episode(args.target), size=args.size))


def _cmd_scenes_view(args: argparse.Namespace) -> int:
    from plugnav.core import AgentSpec
    from plugnav.eval.selection import find_episode
    from plugnav.sim.house.pictures import first_frame

    spec = AgentSpec(width=args.width, height=args.height, hfov_deg=args.hfov)
    return _save_picture(args, lambda: first_frame(find_episode(args.target), spec))


def add_data(sub: argparse._SubParsersAction) -> None:
    cmds = command_group(sub, "data", "export expert trajectories as fine-tuning data")
    export = cmds.add_parser(
        "export",
        help="roll out the expert and write the agent's own conversations with the expert's replies (resumable)",
        description="The prompts are the agent's own, rendered from the same configuration an evaluation uses: "
        "pass the same --preset/--set/--max-steps/--vlm as the eval that will test the model.",
    )
    export.add_argument("--episodes", required=True, help="an R2R VLN-CE file or embedded:SPLIT[:COUNT]")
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
    add_key_flags(export, "data export")
    add_config_sources(export)
    export.add_argument("--force", action="store_true", help="replace an export already in --out (only an export)")
    export.set_defaults(handler=_cmd_data_export)


def _cmd_data_export(args: argparse.Namespace) -> int:
    from plugnav.config import build_config, command_overrides
    from plugnav.train.export import ExportSettings, export_dataset

    overrides = command_overrides(args.set, key_overrides(args, "data export"))
    cfg = build_config(preset=args.preset, config_file=args.config_file, overrides=overrides)
    settings = ExportSettings(
        episodes=args.episodes,
        strategy=cfg.agent.strategy,
        limit=args.limit,
        dagger_rate=args.dagger_rate,
        seed=args.seed,
        dagger_model=args.dagger_model,
    )
    result = export_dataset(settings, cfg, args.out, log=lambda line: print(line, file=sys.stderr), force=args.force)
    print(f"{result.out_dir}: {result.examples} examples from {result.episodes} episodes ({result.exported} new)")
    return 0
