"""Soak: random-agent episodes interrupted by SIGKILL, SIGTERM and SIGINT at random moments, then resumed,
end in the same folder an uninterrupted run writes.

30 episodes and three strikes (one of each signal) by default, where three strikes take about 10 of them;
200 episodes and six strikes under ``make test-thorough``.
"""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tests.cli_runner import run_cli

from plugnav.eval.run_folder import LOCK_FILE, read_records
from plugnav.eval.run_summary import read_summary
from plugnav.runs.merge_shards import without_timing

pytestmark = [pytest.mark.slow, pytest.mark.miniworld]

PLUGNAV = [sys.executable, "-m", "plugnav.cli"]
# (episodes, signals sent before the run is left to finish): enough episodes that every strike lands first.
DEFAULT = (30, 3)
THOROUGH = (200, 6)
SIGNALS = (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)
EXPECTED_STATUS = {signal.SIGKILL: -signal.SIGKILL, signal.SIGTERM: 143, signal.SIGINT: 130}
RUN_TIMEOUT_S = 600.0


def _command(out: Path, episodes: int) -> list[str]:
    return [
        *PLUGNAV, "eval", "--episodes", f"embedded:val_unseen:{episodes}", "--agent", "random",
        "--max-steps", "50", "--save-frames", "off", "--out", str(out),
    ]  # fmt: skip


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _view(folder: Path) -> list[tuple]:
    return [
        (r.episode_id, r.index, r.end_reason, r.actions, r.positions, r.metrics)
        for r in sorted(read_records(folder), key=lambda r: r.index)
    ]


@pytest.mark.parametrize(
    ("episodes", "interruptions"), [DEFAULT, pytest.param(*THOROUGH, marks=pytest.mark.thorough)], ids=["30", "200"]
)
def test_a_run_interrupted_by_every_kind_of_signal_ends_as_an_uninterrupted_one(
    tmp_path: Path, episodes: int, interruptions: int
) -> None:
    rng = random.Random(20261215)
    straight = tmp_path / "straight"
    # The uninterrupted run goes on beside the interrupted one: each takes about one of CI's two cores.
    reference = subprocess.Popen(
        _command(straight, episodes), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    soaked = tmp_path / "soaked"
    statuses = []
    for number in range(interruptions):
        process = subprocess.Popen(
            _command(soaked, episodes), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        start_lines = _lines(soaked / "episodes.jsonl")
        deadline = time.monotonic() + RUN_TIMEOUT_S
        # Let it get going (at least one new record), then strike at a random moment within the next seconds.
        while _lines(soaked / "episodes.jsonl") == start_lines and process.poll() is None:
            assert time.monotonic() < deadline, "no episode finished in time"
            time.sleep(0.02)
        time.sleep(rng.uniform(0.0, 1.5))
        if process.poll() is not None:
            break  # finished on its own
        chosen = SIGNALS[number % len(SIGNALS)] if number < len(SIGNALS) else rng.choice(SIGNALS)
        process.send_signal(chosen)
        _, err = process.communicate(timeout=RUN_TIMEOUT_S)
        statuses.append((chosen, process.returncode))
        assert process.returncode in (EXPECTED_STATUS[chosen], 0), err[-2000:]
    assert {s for s, code in statuses if code != 0} >= set(SIGNALS), statuses  # each kind struck at least once
    run_cli(*_command(soaked, episodes)[len(PLUGNAV) :])  # the run finished in this process: no signal left

    _, err = reference.communicate(timeout=RUN_TIMEOUT_S)
    assert reference.returncode == 0, err[-2000:]

    assert len(read_records(soaked)) == episodes
    assert _view(soaked) == _view(straight)
    assert without_timing(read_summary(soaked)) == without_timing(read_summary(straight))
    assert not (soaked / LOCK_FILE).exists()
