"""`plugnav sweep` with the tiny VLM: 2x2 cells over 3 embedded episodes, killed in the middle, resumed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tests.cli_runner import run_cli

from plugnav.eval.run_folder import read_records

pytestmark = [pytest.mark.miniworld, pytest.mark.hf, pytest.mark.slow]

PLUGNAV = [sys.executable, "-m", "plugnav.cli"]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}
CELLS = ("history_window-0__frames-1", "history_window-0__frames-2", "history_window-2__frames-1")
LAST = "history_window-2__frames-2"
# A reply that fits the reply schema in half the default budget: the tiny random model writes to its budget.
REPLY_BUDGET = ("--set", "agent.max_new_tokens=64", "--set", "agent.reflection_max_chars=120")


def _sweep(checkpoint: Path, out: Path) -> list[str]:
    return [
        *PLUGNAV,
        "sweep",
        "--episodes",
        "embedded:val_unseen:3",
        "--agent",
        "vlm",
        "--vlm",
        "hf",
        "--model",
        str(checkpoint),
        "--max-steps",
        "3",
        "--set",
        "hf.cpu_threads=1",
        *REPLY_BUDGET,
        "--video",
        "off",
        "--grid",
        "agent.history_window=0,2",
        "--grid",
        "agent.frames=1,2",
        "--out",
        str(out),
    ]


def test_a_sweep_resumes_after_a_kill_and_writes_the_table_and_plots(tiny_checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    first = subprocess.Popen(_sweep(tiny_checkpoint, out), env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 400
    while not (out / CELLS[0] / "report.html").exists():  # the first cell is finished and reported
        assert first.poll() is None, first.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "the first cell did not finish in time"
        time.sleep(0.2)
    os.kill(first.pid, signal.SIGKILL)
    first.wait()
    done_before = (out / CELLS[0] / "episodes.jsonl").read_bytes()

    second = run_cli(*_sweep(tiny_checkpoint, out)[len(PLUGNAV) :])  # in this process: only the kill needs one
    assert f"cell {CELLS[0]}: ran 0, resumed past 3 episode(s)" in second.stderr
    assert (out / CELLS[0] / "episodes.jsonl").read_bytes() == done_before  # the finished cell was not rerun
    for cell in (*CELLS, LAST):
        records = read_records(out / cell)
        assert sorted(r.episode_id for r in records) == ["0", "1", "2"], cell
    table = (out / "sweep.md").read_text(encoding="utf-8")
    assert table.count("\n| 0 | 1 | 3 |") == 1 and table.count("\n| 2 | 2 | 3 |") == 1
    assert (out / "report.html").exists()
    assert (out / "plots" / "success__agent.frames.png").exists()
    assert (out / "plots" / "ndtw__agent.history_window.png").exists()
