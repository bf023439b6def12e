"""`plugnav episodes info`: the summary of a good file, a clean exit 2 on a bad one."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from tests.shared_files import shared_file

from plugnav.cli import main
from plugnav.data.r2r import load_episodes, save_gt
from plugnav.errors import EpisodeFormatError


def plugnav_executable() -> str:
    """The installed console script of the interpreter running the tests."""
    beside = Path(sys.executable).parent / "plugnav"
    found = str(beside) if beside.is_file() else shutil.which("plugnav")
    if found is None:
        pytest.fail(f"the plugnav console script is neither beside {sys.executable} nor on PATH; pip install -e .")
    return found


@pytest.fixture
def example() -> Path:
    return shared_file("r2r_vlnce_example.json")


@pytest.fixture
def bad_file(tmp_path: Path, example: Path) -> Path:
    document = json.loads(example.read_text())
    document["episodes"][0]["start_rotation"] = [0.0, 0.0, 0.0, 3.0]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(document))
    return path


def expected_error(path: Path, gt: Path | None = None) -> str:
    with pytest.raises(EpisodeFormatError) as caught:
        load_episodes(path, gt_path=gt)
    return str(caught.value)


def test_info_prints_count_and_scenes(example: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["episodes", "info", str(example)]) == 0
    out = capsys.readouterr().out
    assert "episodes: 1" in out
    assert "scenes: 1" in out
    assert "mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb" in out
    assert "geodesic distance (m): mean 6.43" in out
    assert "instruction length (words)" in out


def test_info_on_a_bad_file_exits_2_with_the_message(bad_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["episodes", "info", str(bad_file)]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip() == f"plugnav: error: {expected_error(bad_file)}"
    assert "Traceback" not in captured.err + captured.out


def test_info_with_a_gt_file_that_does_not_match(
    tmp_path: Path, example: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt = tmp_path / "other_gt.json.gz"
    (episode,) = load_episodes(example)
    save_gt([replace(episode, episode_id="999")], gt)
    assert main(["episodes", "info", str(example), "--gt", str(gt)]) == 2
    assert "do not match" in capsys.readouterr().err


def test_installed_command(example: Path, bad_file: Path) -> None:
    command = plugnav_executable()
    good = subprocess.run([command, "episodes", "info", str(example)], capture_output=True, text=True, timeout=60)
    assert good.returncode == 0, good.stderr
    assert "episodes: 1" in good.stdout
    bad = subprocess.run([command, "episodes", "info", str(bad_file)], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert expected_error(bad_file) in bad.stderr
    assert "Traceback" not in bad.stderr
