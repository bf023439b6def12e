"""The ``plugnav`` command: parse arguments, make one library call, return an exit code.

No evaluation logic lives here. Any ``PlugnavError`` becomes ``plugnav: error: <message>`` on
stderr and exit status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from plugnav import __version__
from plugnav.errors import PlugnavError


def main(argv: Sequence[str] | None = None) -> int:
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
    return parser


# --- episodes -------------------------------------------------------------------------------------


def _add_episodes(sub: argparse._SubParsersAction) -> None:
    group = sub.add_parser("episodes", help="inspect and build R2R VLN-CE episode files")
    cmds = group.add_subparsers(title="episodes commands", metavar="COMMAND")
    info = cmds.add_parser("info", help="count, scenes, geodesic distances and instruction lengths of a file")
    info.add_argument("file", help="an R2R VLN-CE episode file (.json or .json.gz)")
    info.add_argument("--gt", default=None, help="the split's *_gt.json.gz (default: none)")
    info.set_defaults(handler=_cmd_episodes_info)


def _cmd_episodes_info(args: argparse.Namespace) -> int:
    from plugnav.data.r2r import format_summary, load_episodes, summarize_episodes

    episodes = load_episodes(args.file, gt_path=args.gt)
    print(format_summary(args.file, summarize_episodes(episodes)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
