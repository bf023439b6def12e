"""Every subcommand answers a bad path or a bad number with one line on stderr and exit status 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from plugnav.cli import main


@pytest.fixture
def places(tmp_path: Path) -> dict[str, str]:
    a_file = tmp_path / "a_file.txt"
    a_file.write_text("x")
    full = tmp_path / "full"
    full.mkdir()
    (full / "config.json").write_text("{}")
    return {
        "FILE": str(a_file),
        "DIR": str(tmp_path),
        "FULL": str(full),
        "MISSING": str(tmp_path / "missing" / "deeper"),
        "UNCREATABLE": "/proc/plugnav-cannot-be-made",
    }


CASES = [
    ("eval --agent zero --out FILE", "is a file"),
    ("eval --agent zero --out UNCREATABLE", "cannot create the run folder"),
    ("eval --agent zero --limit -1 --out DIR/r", "argument --limit: must be between 0 and 1000000; got -1"),
    ("eval --agent zero --max-steps 0 --out DIR/r", "argument --max-steps: must be at least 1; got 0"),
    ("eval --agent zero --batch zero --out DIR/r", "argument --batch: expected an integer; got 'zero'"),
    ("eval --agent zero --workers -2 --out DIR/r", "argument --workers: must be at least 0"),
    ("eval --agent zero --episodes MISSING/e.json --out DIR/r", "MISSING/e.json"),
    ("eval --agent zero --set run.batchh=2 --out DIR/r", "unknown key 'run.batchh'. Did you mean 'run.batch'"),
    ("eval --agent zero --model m --out DIR/r", "--model: only used with --agent vlm; this run's agent is zero"),
    ("eval --agent vlm --vlm hf --base-url http://h:1/v1 --out DIR/r", "--base-url: only used with --vlm openai"),
    ("eval --agent vlm --vlm openai --base-url localhost:8000 --out DIR/r", "is not an http(s) URL"),
    ("eval --agent vlm --vlm hf --model DIR --out DIR/r", "holds files plugnav did not write"),
    ("scenes show house/1 --size 100000 --out DIR/m.png", "argument --size: must be between 64 and 8192"),
    ("scenes show house/1 --out DIR", "is a folder"),
    ("scenes show house/1 --out FILE", "exists; pass --force"),
    ("scenes view embedded:val_unseen#0 --width 0 --out DIR/f.png", "argument --width: must be between 1 and 4096"),
    ("scenes view embedded:val_unseen#0 --hfov 500 --out DIR/f.png", "argument --hfov: must be between 1 and 179"),
    ("vlm make-tiny --out FULL", "holds files plugnav did not write (config.json)"),
    ("vlm make-tiny --out FILE", "is a file"),
    ("vlm make-tiny --seed -1 --out DIR/t", "argument --seed: must be at least 0"),
    ("vlm check --max-new-tokens 0", "argument --max-new-tokens: must be at least 1"),
    ("episodes build --count 0 --out DIR/e.json", "argument --count: must be between 1 and 1000000"),
    ("episodes build --out FILE", "exists; pass --force"),
    ("episodes info MISSING/e.json", "MISSING/e.json"),
    ("merge MISSING --out DIR/merged", "MISSING"),
    (
        "train sft --data DIR --model m --out DIR/c --val-fraction 0.9",
        "argument --val-fraction: must be between 0 and 0.5; got 0.9",
    ),
    ("data export --episodes embedded:val_unseen:1 --dagger-rate 1 --out DIR/d", "dagger_rate must be within [0, 1)"),
    ("data export --episodes embedded:val_unseen:1 --strategy two-call --out DIR/d", "argument --strategy: invalid"),
    ("report MISSING", "MISSING"),
    ("compare MISSING", "MISSING"),
]


@pytest.mark.parametrize(("command", "expected"), CASES)
def test_bad_input_is_one_line_and_status_2(
    command: str, expected: str, places: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    argv = command.split()
    for name, path in places.items():
        argv = [a.replace(name, path) for a in argv]
        expected = expected.replace(name, path)
    code = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if not line.startswith(("plugnav: warning:", "plugnav: starting"))]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("plugnav: error: "), err
    assert expected in lines[0]
    assert "Traceback" not in err
