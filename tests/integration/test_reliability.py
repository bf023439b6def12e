"""No run lost, no failed run that looks like a result: one writer per folder, SIGTERM, the error breaker."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tests.cli_runner import run_cli

from plugnav.bench.server import free_port
from plugnav.eval.run_folder import LOCK_FILE, read_records
from plugnav.eval.run_summary import read_summary

pytestmark = pytest.mark.miniworld

PLUGNAV = [sys.executable, "-m", "plugnav.cli"]
EPISODES = 6
WAIT_S = 240.0


def _eval(out: Path, *extra: str, episodes: int = EPISODES, steps: int = 60) -> subprocess.Popen:
    args = [
        *PLUGNAV, "eval", "--episodes", f"embedded:val_unseen:{episodes}", "--agent", "random",
        "--max-steps", str(steps), "--save-frames", "on", "--set", "agent.random_stop_prob=0", "--out", str(out),
        *extra,
    ]  # fmt: skip
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_records(process: subprocess.Popen, folder: Path, count: int) -> None:
    deadline = time.monotonic() + WAIT_S
    path = folder / "episodes.jsonl"
    while (not path.exists() or path.read_bytes().count(b"\n") < count) and time.monotonic() < deadline:
        assert process.poll() is None, f"the run ended early: {process.communicate()[1][-2000:]}"
        time.sleep(0.05)


def _check_complete(folder: Path, episodes: int) -> None:
    records = read_records(folder)
    assert len(records) == episodes and len({r.episode_id for r in records}) == episodes
    assert [r.episode_id for r in records if r.error] == []
    for record in records:
        frames = folder / "frames" / record.episode_id
        assert len(list(frames.glob("*.jpg"))) == len(record.positions), record.episode_id


@pytest.mark.slow
def test_a_second_eval_on_a_folder_being_written_is_refused_and_the_first_finishes_intact(tmp_path: Path) -> None:
    first = _eval(tmp_path)
    _wait_for_records(first, tmp_path, 1)
    second = run_cli("eval", "--resume", "--out", str(tmp_path), check=False)
    assert second.returncode == 2
    assert second.stderr.startswith("plugnav: error: ") and "another plugnav process" in second.stderr
    assert second.stderr.count("\n") == 1
    _, err = first.communicate(timeout=WAIT_S)
    assert first.returncode == 0, err
    _check_complete(tmp_path, EPISODES)
    assert not (tmp_path / LOCK_FILE).exists()  # removed at exit


@pytest.mark.slow
def test_sigterm_keeps_the_record_being_written_says_how_to_resume_and_exits_143(tmp_path: Path) -> None:
    process = _eval(tmp_path)
    _wait_for_records(process, tmp_path, 1)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=WAIT_S)
    assert process.returncode == 143, err
    assert "plugnav: terminated." in err and f"plugnav eval --resume --out {tmp_path}" in err
    done = len(read_records(tmp_path))
    assert 1 <= done < EPISODES
    assert read_summary(tmp_path)["episodes"] == done  # the summary was brought up to date
    assert not (tmp_path / LOCK_FILE).exists()
    resumed = run_cli("eval", "--resume", "--out", str(tmp_path), check=False)
    assert resumed.returncode == 0, resumed.stderr
    _check_complete(tmp_path, EPISODES)


def test_a_server_that_is_down_stops_the_run_after_three_errors_in_a_row(tmp_path: Path) -> None:
    url = f"http://127.0.0.1:{free_port()}/v1"
    args = [
        "eval", "--episodes", "embedded:val_unseen:8", "--agent", "vlm", "--vlm", "openai",
        "--base-url", url, "--set", "openai.max_retries=0", "--max-steps", "5", "--save-frames", "off",
        "--out", str(tmp_path),
    ]  # fmt: skip
    done = run_cli(*args, check=False)
    assert done.returncode == 2
    *progress, error = done.stderr.splitlines()  # progress lines off a terminal, then the one error line
    assert error.startswith("plugnav: error: stopped after 3 episodes in a row ended in an error")
    assert url in error and f"plugnav eval --resume --retry-errors --out {tmp_path}" in error
    assert progress[0].startswith("plugnav: starting: 8 episode(s) to run")
    records = read_records(tmp_path)
    assert len(records) == 3 and all(r.end_reason == "error" for r in records)
    summary = read_summary(tmp_path)
    assert (summary["errors"], summary["scored_episodes"], summary["success"]) == (3, 0, None)


def test_a_finished_run_with_errors_says_so_and_exits_non_zero(tmp_path: Path) -> None:
    url = f"http://127.0.0.1:{free_port()}/v1"
    args = [
        "eval", "--episodes", "embedded:val_unseen:2", "--agent", "vlm", "--vlm", "openai",
        "--base-url", url, "--set", "openai.max_retries=0", "--set", "run.max_consecutive_errors=0",
        "--max-steps", "5", "--save-frames", "off", "--out", str(tmp_path),
    ]  # fmt: skip
    done = run_cli(*args, check=False)
    assert done.returncode == 1, done.stderr
    assert "2 of 2 episode(s) ended in an error and are not in the means" in done.stderr
    assert done.stdout.splitlines()[0].rstrip().endswith("| errors |")  # the table's errors column
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["errors"] == 2
