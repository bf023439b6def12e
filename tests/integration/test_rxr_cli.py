"""RxR-CE end to end on the embedded houses: episodes written in RxR's layout, the rxr preset, the language filter,
a test split without goals, and its leaderboard file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image
from tests.cli_runner import CliResult, run_cli

from plugnav.eval.run_folder import frames_dir, read_records
from plugnav.eval.run_summary import read_summary

pytestmark = pytest.mark.miniworld


def _run(*args: str) -> CliResult:
    return run_cli(*args)


def test_the_rxr_preset_runs_on_embedded_houses_in_rxr_layout(tmp_path: Path) -> None:
    episodes = tmp_path / "RxR_VLNCE_v0" / "val_unseen" / "val_unseen_guide.json.gz"
    episodes.parent.mkdir(parents=True)  # VLN-CE's folder layout; `episodes build` writes into folders that exist
    _run("episodes", "build", "--count", "2", "--layout", "rxr", "--language", "hi-IN", "--out", str(episodes))
    assert (episodes.parent / "val_unseen_guide_gt.json.gz").exists()
    assert "languages: hi-IN 2" in _run("episodes", "info", str(episodes)).stdout
    run = tmp_path / "run"
    out = _run(
        "eval", "--preset", "rxr", "--episodes", str(episodes), "--language", "hi-IN", "--agent", "forward",
        "--max-steps", "3", "--video", "off", "--out", str(run),
    ).stdout  # fmt: skip
    assert out.splitlines()[0].startswith("| run | episodes | nDTW (%) | sDTW (%) | DTG (m) | SR (%) |")
    records = read_records(run)
    assert [r.language for r in records] == ["hi-IN", "hi-IN"] and [r.instruction_id for r in records] == ["0", "1"]
    summary = read_summary(run)
    assert summary["languages"] == {"hi-IN": 2} and summary["breakdowns"]["language"]["hi-IN"]["episodes"] == 2
    with Image.open(frames_dir(run, records[0].episode_id) / "0.jpg") as frame:
        assert frame.size == (640, 480)
    assert all(r.gt_locations for r in records)  # nDTW against the dense gt file found beside the episodes
    spec = json.loads((run / "config.json").read_text(encoding="utf-8"))["config"]["spec"]
    assert (spec["turn_deg"], spec["hfov_deg"], spec["camera_height_m"]) == (30.0, 79.0, 0.88)


def test_a_language_the_file_lacks_is_one_clear_error(tmp_path: Path) -> None:
    episodes = tmp_path / "val_unseen_guide.json"
    _run("episodes", "build", "--count", "1", "--layout", "rxr", "--out", str(episodes))
    done = run_cli(
        "eval", "--episodes", str(episodes), "--language", "te-IN", "--agent", "zero", "--out", str(tmp_path / "run"),
        check=False,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.strip() == f"plugnav: error: {episodes}: no instruction in te-IN; the file holds en-US 1"


def test_a_test_split_runs_unscored_and_exports_leaderboard_predictions(tmp_path: Path) -> None:
    episodes = tmp_path / "test_guide.json.gz"
    _run("episodes", "build", "--count", "2", "--layout", "rxr", "--no-goals", "--out", str(episodes))
    run = tmp_path / "run"
    _run(
        "eval",
        "--episodes",
        str(episodes),
        "--agent",
        "forward",
        "--max-steps",
        "4",
        "--video",
        "off",
        "--out",
        str(run),
    )
    summary = read_summary(run)
    assert summary["scored_episodes"] == 0 and summary["success"] is None and "no goal" in summary["unscored"]
    page = (run / "report.html").read_text(encoding="utf-8")
    assert 'id="unscored"' in page and "no goal (test split): no metrics" in page
    predictions = tmp_path / "predictions.jsonl"
    done = _run("export", "predictions", str(run), "--out", str(predictions))
    assert "in rxr format" in done.stdout and "warning" not in done.stderr
    lines = [json.loads(line) for line in predictions.read_text(encoding="utf-8").splitlines()]
    assert [line["instruction_id"] for line in lines] == [0, 1]
    records = {int(r.instruction_id): r for r in read_records(run)}
    for line in lines:
        positions = [list(p) for p in records[line["instruction_id"]].positions]
        assert line["path"][0] == positions[0] and line["path"][-1] == positions[-1]
