"""The graph strategy's pages: every command line in them parses with plugnav's own parser."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from plugnav.cli import build_parser

DOCS = Path(__file__).resolve().parents[2] / "docs"
PAGES = [DOCS / "strategy-graph.md", DOCS / "results" / "graph.md"]


def _commands(page: Path) -> list[str]:
    lines = [line.strip().strip("`") for line in page.read_text(encoding="utf-8").splitlines()]
    return [line for line in lines if line.startswith("plugnav ")]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_command_on_the_page_parses(page: Path) -> None:
    commands = _commands(page)
    assert commands, f"{page} shows no command"
    parser = build_parser()
    for command in commands:
        parser.parse_args(shlex.split(command)[1:])
