"""The command reference page (``docs/commands.md``), generated from the parser ``plugnav`` itself uses.

``python -m plugnav.cli.commands_page > docs/commands.md`` writes it; a test fails when the committed page
differs from what the parser gives, so the page cannot drift from the commands.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator

from plugnav.cli.main import build_parser

INTRO = """# Commands

Every `plugnav` command and its flags, generated from the command's own parser by
`python -m plugnav.cli.commands_page > docs/commands.md`. Flags that set a configuration key show its default and range;
the keys themselves are on the [configuration page](configuration.md). Bad input is one line on stderr and exit
status 2.
"""


def render_markdown() -> str:
    parts = [INTRO]
    for path, parser, summary in _commands(build_parser(), (), ""):
        parts.append(_command(path, parser, summary))
    return "\n".join(parts)


def _commands(
    parser: argparse.ArgumentParser, path: tuple[str, ...], summary: str
) -> Iterator[tuple[str, argparse.ArgumentParser, str]]:
    """Every leaf command: its words after ``plugnav``, its parser and its one-line help."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs and path:
        yield " ".join(path), parser, summary
    for sub in subs:
        helps = {choice.dest: choice.help or "" for choice in sub._choices_actions}
        for name, child in sub.choices.items():
            yield from _commands(child, (*path, name), helps.get(name, ""))


def _command(path: str, parser: argparse.ArgumentParser, summary: str) -> str:
    lines = [f"## `plugnav {path}`", ""]
    for text in (summary, parser.description):
        if text:
            lines += [_escape(text), ""]
    lines += ["| flag | what it does |", "|---|---|"]
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = ", ".join(action.option_strings) or action.metavar or action.dest
        if action.choices is not None and not isinstance(action, argparse._SubParsersAction):
            name += " {" + ",".join(map(str, action.choices)) + "}"
        elif action.option_strings and action.nargs != 0:
            name += f" {action.metavar or action.dest.upper()}"
        if action.required and action.option_strings:
            name += " (required)"
        lines.append(f"| `{name}` | {_escape(action.help or '')} |")
    return "\n".join(lines) + "\n"


def _escape(text: str) -> str:
    return " ".join(text.replace("%%", "%").replace("|", "\\|").split())


if __name__ == "__main__":
    sys.stdout.write(render_markdown())
