"""The README and the docs site cannot drift from the code: every command line shown parses with the real parser,
every configuration key shown exists, every choice list shown is complete, and the generated pages are current."""

from __future__ import annotations

import argparse
import re
import shlex
from collections.abc import Iterator
from pathlib import Path

import pytest

from plugnav.cli import build_parser
from plugnav.cli.commands_page import render_markdown
from plugnav.config import Config, flatten, to_dict
from plugnav.tables import is_target

ROOT = Path(__file__).resolve().parents[2]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_./:#,-]*$|\.\.\.|…")
FENCE = re.compile(r"```[a-z]*\n(.*?)```", re.S)
INLINE = re.compile(r"(?<!`)`([^`\n]+)`(?!`)")


def _shown_commands(text: str) -> Iterator[tuple[str, bool]]:
    """``(command, complete)``: command lines of code blocks (complete) and inline ``plugnav ...`` spans."""
    for block in FENCE.findall(text):
        joined = re.sub(r"\\\n\s*", " ", block)
        for line in joined.splitlines():
            line = line.split(" #")[0].strip()
            match = re.search(r"(?:^|\s|/|\$\()plugnav (.*)$", line)
            if match and not line.startswith("#"):
                command = match.group(1)
                if "$(" in line[: match.start() + 2]:  # a command substitution: the command ends at its ")"
                    command = command.split(")")[0]
                yield "plugnav " + command.split("&&")[0].split(">")[0].split(" &")[0].strip(), True
    for line in FENCE.sub("", text).splitlines():  # indented code blocks
        if line.startswith("    ") and line.strip().startswith(("plugnav ", ".venv/bin/plugnav ")):
            yield line.strip().removeprefix(".venv/bin/"), True
    for span in INLINE.findall(FENCE.sub("", text)):
        span = span.strip()
        if span.startswith(("plugnav ", ".venv/bin/plugnav ")):
            yield span.removeprefix(".venv/bin/"), False


def _leaf(parser: argparse.ArgumentParser, words: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The subcommand's parser a command line reaches, and the words after the subcommand's name."""
    while True:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or not words or words[0] not in subs[0].choices:
            return parser, words
        parser, words = subs[0].choices[words[0]], words[1:]


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {name: action for action in parser._actions for name in action.option_strings}


CONFIG_KEYS = set(flatten(to_dict(Config())))
SHOWN = [
    (page.relative_to(ROOT).as_posix(), command, complete)
    for page in PAGES
    for command, complete in _shown_commands(page.read_text(encoding="utf-8"))
]


def test_the_pages_show_commands() -> None:
    assert len({page for page, _, _ in SHOWN}) >= 8
    assert sum(complete for _, _, complete in SHOWN) >= 20


def _problems(page: str, command: str, complete: bool) -> list[str]:
    """What is wrong with a command line shown on ``page``: it does not parse, a flag, key or choice is unknown."""
    problems = []
    words = shlex.split(command)[1:]
    parser, rest = _leaf(build_parser(), words)
    if complete and not any(PLACEHOLDER.search(w) for w in words):
        try:
            build_parser().parse_args(words)
        except SystemExit as exc:
            problems.append(f"{page}: `{command}` does not parse (exit {exc.code})")
    options = _options(parser)
    for i, word in enumerate(rest):
        if not word.startswith("--"):
            continue
        flag, _, inline = word.partition("=")
        if flag not in options:
            problems.append(f"{page}: `{command}`: {flag} is not a flag of `{parser.prog}`")
            continue
        action = options[flag]
        value = inline or (rest[i + 1] if i + 1 < len(rest) else "")
        if flag == "--set" and "=" in value and not PLACEHOLDER.search(value.split("=")[0]):
            key = value.split("=")[0]
            if key not in CONFIG_KEYS:
                problems.append(f"{page}: `{command}`: --set {key} is not a configuration key")
        if action.choices and value and not PLACEHOLDER.search(value) and action.nargs != 0 and not is_target(value):
            shown = set(value.split("|")) if "|" in value else set(value.split(",")) if "," in value else {value}
            choices = set(map(str, action.choices))
            if not shown <= choices or ("|" in value and shown != choices):
                problems.append(f"{page}: `{command}`: {flag} {value}; its choices are {'|'.join(sorted(choices))}")
    return problems


@pytest.mark.parametrize(("page", "command", "complete"), SHOWN, ids=[f"{p}:{c[:60]}" for p, c, _ in SHOWN])
def test_a_shown_command_parses(page: str, command: str, complete: bool) -> None:
    assert _problems(page, command, complete) == []


@pytest.mark.parametrize(
    ("command", "why"),
    [
        ("plugnav eval --max-step 5 --out runs/x", "--max-step is not a flag"),
        ("plugnav eval --set vlm.min_pixels=28224 --out runs/x", "vlm.min_pixels is not a configuration key"),
        ("plugnav eval --vlm hf|openai --out runs/x", "its choices are hf|openai|random"),
        ("plugnav eval --strategy seeds --out runs/x", "does not parse"),
        ("plugnav data export --episodes embedded:train --out d --preset paperr", "does not parse"),
    ],
)
def test_a_renamed_flag_key_or_choice_is_caught(command: str, why: str) -> None:
    problems = _problems("page.md", command, True)
    assert any(why in problem for problem in problems), problems


def test_every_set_key_shown_anywhere_exists() -> None:
    for page in PAGES:
        for key in re.findall(r"--set[ =]([a-z_]+\.[a-z_.]+)=", page.read_text(encoding="utf-8")):
            assert key in CONFIG_KEYS, f"{page.relative_to(ROOT)}: --set {key} is not a configuration key"


def test_the_command_reference_is_generated_from_the_parser() -> None:
    committed = (ROOT / "docs" / "commands.md").read_text(encoding="utf-8")
    assert committed == render_markdown(), (
        "docs/commands.md is stale: python -m plugnav.cli.commands_page > docs/commands.md"
    )


def test_the_command_reference_names_every_command_and_flag() -> None:
    page = render_markdown()
    for command in ("eval", "sweep", "data export", "train sft", "vlm check", "episodes build", "export predictions"):
        assert f"## `plugnav {command}`" in page
    assert "`--max-steps MAX_STEPS`" in page and "--strategy {seed,waypoints" in page


def test_no_page_refers_to_issue_numbers() -> None:
    others = r"(?<!habitat-sim )(?<!habitat-lab )(?<!VLN-CE )(?<!vLLM )(?<!transformers )"
    pattern = re.compile(others + r"\b[Ii]ssues? #?\d+|\bthe issue\b")
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        assert not pattern.search(text), f"{page.relative_to(ROOT)}: {pattern.search(text).group(0)!r}"


def test_the_readme_is_short() -> None:
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= 300
