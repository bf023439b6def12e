"""The generated configuration page: current, complete, and stale as soon as a key or a range changes."""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from plugnav.cli import build_parser
from plugnav.config import Config, RunConfig, config_keys
from plugnav.config.reference import FIX, main, render_markdown, stale
from plugnav.knobs import knob

PAGE = Path(__file__).resolve().parents[2] / "docs" / "configuration.md"


@dataclass(frozen=True)
class NarrowerRun(RunConfig):
    __doc__ = RunConfig.__doc__

    max_steps: int = knob(500, "step limit per episode (VLN-CE's; the seed paper used 50)", range=(1, 1000))


@dataclass(frozen=True)
class RenamedMetrics:
    """How the metrics are computed."""

    dtw_kind: Literal["exact", "fastdtw"] = knob("exact", "DTW inside nDTW/sDTW")


@dataclass(frozen=True)
class ChangedRange(Config):
    run: NarrowerRun = field(default_factory=NarrowerRun)


@dataclass(frozen=True)
class RenamedKey(Config):
    metrics: RenamedMetrics = field(default_factory=RenamedMetrics)  # type: ignore[assignment]


def test_the_committed_page_is_what_the_code_generates():
    problem = stale(PAGE.read_text(encoding="utf-8"), render_markdown())
    assert problem is None, problem


@pytest.mark.parametrize(
    ("variant", "line"),
    [
        (ChangedRange, "| `run.max_steps` | int | `500` | 1 – 1000 |"),
        (RenamedKey, "| `metrics.dtw_kind` | str |"),
    ],
)
def test_a_changed_range_or_a_renamed_key_makes_the_page_stale_and_says_how_to_fix_it(variant, line):
    generated = render_markdown(variant)
    assert line in generated
    problem = stale(PAGE.read_text(encoding="utf-8"), generated)
    assert problem is not None and problem.endswith(f"run {FIX}")
    assert re.search(r"docs/configuration\.md is out of date at line \d+ \(expected: " + re.escape(line), problem)


def test_every_key_has_one_row_under_its_section_with_its_default_and_description():
    page = render_markdown()
    rows = [line for line in page.splitlines() if re.match(r"\| `[a-z_]+\.[a-z_]+` \| (?!`)", line)]
    assert [row.split("`")[1] for row in rows] == [k.key for k in config_keys()]
    for key in config_keys():
        section_start = page.index(f"## `{key.section}`")
        row = page.index(f"| `{key.key}` |")
        next_section = page.find("\n## ", section_start + 1)
        assert section_start < row < next_section, key.key
    assert "| `run.max_steps` | int | `500` | ≥ 1 | step limit per episode" in page
    assert '| `agent.kind` | str | `"vlm"` | `vlm`, `zero`, `random`, `forward`, `oracle`, `waypoints-oracle`' in page
    assert "| `vlm.top_p` | float | `1.0` | 0 – 1 |" in page and "| `agent.random_seed` | int | `0` | any |" in page
    assert "| `rxr` | `spec.turn_deg=30.0`" in page and "| `vlm.base_url` | `openai.base_url` |" in page


def test_the_entry_point_writes_the_page_and_check_reports_a_stale_one(tmp_path, capsys):
    out = tmp_path / "docs" / "configuration.md"
    assert main(["--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == render_markdown()
    assert main(["--check", "--out", str(out)]) == 0
    out.write_text(render_markdown().replace("| ≥ 1 |", "| ≥ 2 |", 1), encoding="utf-8")
    assert main(["--check", "--out", str(out)]) == 1
    assert f"run {FIX}" in capsys.readouterr().err


def test_the_pages_example_commands_parse():
    page = render_markdown()
    commands = [line for line in page.splitlines() if line.startswith("plugnav ")]
    assert commands
    for command in commands:
        args = build_parser().parse_args(shlex.split(command)[1:])
        assert args.preset == "paper"
