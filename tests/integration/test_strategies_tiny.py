"""Every strategy and option end to end with the tiny checkpoint, single and lockstep: no crash, honest records.

Records must show the zero-call steps of a plan being played out and of a look-around, a verify_stop call
for every stop the model chose, and the annotated frame of every waypoints and graph decision in the run folder and in
the HTML report.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from tests.cli_runner import run_cli

from plugnav.eval.run_folder import frames_dir, read_records
from plugnav.scoring.calls import is_decision

pytestmark = [pytest.mark.hf, pytest.mark.miniworld, pytest.mark.slow]

RUNS = {  # each lockstep run has 2 episodes, the single run 1
    "waypoints-single": ["--strategy", "waypoints", "--batch", "1", "--set", "agent.stop_votes=2"],
    "waypoints-lockstep": [
        "--strategy", "waypoints", "--batch", "2", "--set", "agent.look_around=every_decision",
        "--set", "waypoints.plain_frame=true", "--set", "agent.stop_votes=2",
    ],
    "graph-lockstep": ["--strategy", "graph", "--batch", "2", "--set", "agent.stop_votes=2"],
    "seed-options-lockstep": [
        "--strategy", "seed", "--batch", "2", "--set", "agent.look_around=start", "--set", "agent.stop_votes=2",
    ],
}  # fmt: skip


@pytest.mark.parametrize("name", list(RUNS))
def test_strategy_runs_end_to_end(name: str, tiny_seed2: Path, tmp_path: Path) -> None:
    episodes = 1 if name.endswith("single") else 2
    command = [
        "eval", "--episodes", f"embedded:val_unseen:{episodes}", "--agent", "vlm", "--vlm", "hf",
        "--model", str(tiny_seed2), "--max-steps", "30", "--save-frames", "on",
        "--set", "agent.max_new_tokens=48", "--set", "agent.reflection_max_chars=60", *RUNS[name],
        "--out", str(tmp_path),
    ]  # fmt: skip
    assert run_cli(*command).returncode == 0
    records = read_records(tmp_path)
    assert len(records) == episodes and [r.error for r in records if r.error] == []
    steps = [d for r in records for d in r.decisions]
    assert any(not d.calls and not is_decision(d) for d in steps)  # planned primitives or look-around turns
    for step in steps:  # every run has stop_votes = 2: no stop of the model's goes unchecked
        if step.calls and (step.action == "stop" or step.extras.get("vetoed_stop")):
            assert step.calls[-1].tag == "verify_stop"
    if name.startswith(("waypoints", "graph")):
        record = records[0]
        decisions = [(i, d) for i, d in enumerate(record.decisions) if d.extras.get("decision")]
        assert decisions and all(d.extras["proposals"] for _, d in decisions)
        for i, _ in decisions:
            assert (frames_dir(tmp_path, record.episode_id) / f"{i}_overlay.jpg").is_file()
            if name.startswith("graph"):  # the map picture the model was sent
                assert (frames_dir(tmp_path, record.episode_id) / f"{i}_graph.jpg").is_file()
        report = (tmp_path / "report.html").read_text(encoding="utf-8")
        assert "_overlay.jpg" in report
    if "look_around" in " ".join(RUNS[name]):
        assert any(d.extras.get("look_around") for d in steps)
