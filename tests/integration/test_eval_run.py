"""Whole evaluations on the embedded houses: every agent, resume after SIGKILL, a model server that is down."""

from __future__ import annotations

import importlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from tests.cli_runner import run_cli
from tests.old_configs import save_with_old_key_names

from plugnav.config import build_config
from plugnav.eval.components import DEFAULT_COMPONENTS, Components, make_simulator
from plugnav.eval.evaluation import evaluate
from plugnav.eval.run_folder import read_records
from plugnav.eval.run_summary import read_summary
from plugnav.report.html import write_report
from plugnav.scoring.metrics import METRIC_KEYS

pytestmark = pytest.mark.miniworld

os.environ["HF_HUB_OFFLINE"] = "1"  # nothing may come from the hub in tests

PLUGNAV = [sys.executable, "-m", "plugnav.cli"]
KILL_EPISODES = 6  # the kill test's run: long enough to be killed in the middle
KILL_STEPS = 120


def _config(agent: str, *, episodes: str = "embedded:val_unseen:3", **extra: object):
    overrides = {"run.episodes": episodes, "agent.kind": agent, "run.save_frames": "on", "run.video": "off", **extra}
    return build_config(preset="paper", overrides=overrides)


def _check_run(run_dir: Path, *, episodes: int, max_steps: int) -> list:
    records = read_records(run_dir)
    assert sorted(r.episode_id for r in records) == sorted({r.episode_id for r in records})
    assert len(records) == episodes
    errors = {r.episode_id: r.error for r in records if r.end_reason == "error"}
    assert not errors, f"episodes that ended in an error: {errors}"
    for record in records:
        assert set(record.metrics) == set(METRIC_KEYS)
        assert 1 <= record.steps <= max_steps
        assert len(record.positions) == len(record.headings) == len(record.distances)
        assert record.scene_id.startswith("house/")
        assert (run_dir / "frames" / record.episode_id / "0.jpg").exists()
    summary = read_summary(run_dir)
    assert summary["episodes"] == episodes
    assert summary["end_reasons"] == dict(Counter(r.end_reason for r in records))
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert page.count('class="episode-row"') == episodes
    return records


@pytest.mark.parametrize("agent", ["zero", "random", "forward", "oracle"])
def test_baseline_runs_three_episodes(agent: str, tmp_path: Path) -> None:
    result = evaluate(_config(agent), tmp_path, command=["test"], progress=False)
    records = _check_run(tmp_path, episodes=3, max_steps=50)
    if agent == "zero":
        assert all(r.steps == 1 and r.end_reason == "stopped" and r.metrics["path_length"] == 0 for r in records)
    if agent == "forward":
        assert all(r.end_reason == "max_steps" and not r.stop_called for r in records)
    assert result.summary["success"] == pytest.approx(sum(r.metrics["success"] for r in records) / 3)


@pytest.mark.hf
def test_tiny_vlm_runs_three_episodes(tiny_checkpoint: Path, tmp_path: Path) -> None:
    # In this process, after other tests made simulators: the backend blocks triton, whose import segfaults
    # once Mesa's llvmpipe is loaded.
    args = ["--episodes", "embedded:val_unseen:3", "--agent", "vlm", "--vlm", "hf", "--model", str(tiny_checkpoint)]
    run_cli("eval", "--preset", "paper", *args, "--max-steps", "10", "--save-frames", "on", "--out", str(tmp_path))
    records = _check_run(tmp_path, episodes=3, max_steps=10)
    decisions = [d for r in records for d in r.decisions]
    assert all(d.prompt_tokens and d.prompt_tokens > 0 for d in decisions)
    assert all(d.latency_s > 0 for d in decisions)
    summary = read_summary(tmp_path)
    assert summary["tokens_per_step"] > 0
    assert summary["parse_error_share"] == 0.0  # decoding under the reply schema: every reply parses


@pytest.mark.hf
@pytest.mark.slow
def test_tiny_vlm_lockstep_equals_one_at_a_time(tiny_checkpoint: Path, tmp_path: Path) -> None:
    args = ["--episodes", "embedded:val_unseen:2", "--agent", "vlm", "--model", str(tiny_checkpoint)]
    args += ["--max-steps", "4"]
    for k in (1, 2):
        run_cli("eval", *args, "--batch", str(k), "--save-frames", "off", "--out", str(tmp_path / f"k{k}"))
    one, two = ({r.episode_id: r for r in read_records(tmp_path / f"k{k}")} for k in (1, 2))
    assert one.keys() == two.keys()
    for episode_id, record in one.items():
        assert two[episode_id].actions == record.actions
        assert [d.raw_text for d in two[episode_id].decisions] == [d.raw_text for d in record.decisions]
        assert two[episode_id].metrics == record.metrics


@pytest.mark.slow
def test_oracle_reaches_the_goal(tmp_path: Path) -> None:
    config = build_config(
        overrides={"run.episodes": "embedded:val_unseen:20", "agent.kind": "oracle", "run.save_frames": "off"}
    )
    summary = evaluate(config, tmp_path, command=["test"], progress=False).summary
    assert summary["episodes"] == 20
    assert summary["success"] >= 0.95, summary["end_reasons"]


def test_an_oracle_that_keeps_no_frames_steps_undrawn_and_acts_the_same(tmp_path: Path) -> None:
    """sim.render = auto skips drawing for an agent that never looks; the records equal a drawn run's."""
    drawn_pixels: dict[str, list[bool]] = {}

    def spying(config):
        simulator = make_simulator(config)
        seen = drawn_pixels.setdefault(config.sim.render, [])
        reset, step = simulator.reset, simulator.step
        simulator.reset = lambda episode: _seen(reset(episode), seen)
        simulator.step = lambda action: _seen(step(action), seen)
        return simulator

    components = Components(simulator=spying, model=DEFAULT_COMPONENTS.model, agent=DEFAULT_COMPONENTS.agent)
    settings = {"run.episodes": "embedded:val_unseen:3", "agent.kind": "oracle", "run.max_steps": "40"}
    undrawn, drawn = tmp_path / "auto", tmp_path / "on"
    evaluate(build_config(overrides={**settings, "run.save_frames": "off"}), undrawn, command=["t"], progress=False,
             components=components)  # fmt: skip
    evaluate(build_config(overrides={**settings, "run.save_frames": "off", "sim.render": "on"}), drawn,
             command=["t"], progress=False, components=components)  # fmt: skip
    assert set(drawn_pixels) == {"off", "on"}
    assert not any(drawn_pixels["off"]) and all(drawn_pixels["on"])
    views = [[(r.episode_id, r.actions, r.positions, r.metrics) for r in read_records(run)] for run in (undrawn, drawn)]
    assert views[0] == views[1]
    # Drawn or not is how a run executes: the folder resumes with the other setting, and nothing is left to run.
    again = evaluate(build_config(overrides={**settings, "run.save_frames": "off", "sim.render": "on"}), undrawn,
                     command=["t"], progress=False)  # fmt: skip
    assert (again.ran, again.skipped) == (0, 3)
    assert json.loads((undrawn / "config.json").read_text())["config"]["sim"]["render"] == "auto"


def _seen(observation, seen: list[bool]):
    seen.append(bool(observation.rgb.any()))
    return observation


def _eval_args(out: Path) -> list[str]:
    return [
        "eval",
        "--episodes",
        f"embedded:val_unseen:{KILL_EPISODES}",
        "--agent",
        "oracle",
        "--max-steps",
        str(KILL_STEPS),
        "--save-frames",
        "off",
        "--out",
        str(out),
    ]


def _run_cli(out: Path) -> subprocess.Popen:
    args = [*PLUGNAV, *_eval_args(out)]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _metrics(run_dir: Path) -> dict[str, dict[str, float]]:
    return {r.episode_id: r.metrics for r in read_records(run_dir)}


@pytest.mark.slow
def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    killed = tmp_path / "killed"
    process = _run_cli(killed)
    deadline = time.monotonic() + 240
    while _lines(killed / "episodes.jsonl") < 2 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, "the run ended before it could be killed: make it longer"
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert 2 <= len(read_records(killed)) < KILL_EPISODES

    resumed = run_cli(*_eval_args(killed), "--resume")  # in this process: only the kill needs a real one
    assert "| killed |" in resumed.stdout

    straight = tmp_path / "straight"
    run_cli(*_eval_args(straight))

    ids = [json.loads(line)["episode_id"] for line in (killed / "episodes.jsonl").read_text().splitlines()]
    assert sorted(ids) == sorted(set(ids)) and len(ids) == KILL_EPISODES
    assert _metrics(killed) == _metrics(straight)
    a, b = read_summary(killed), read_summary(straight)
    for key in (*METRIC_KEYS, "episodes", "sr_ci95", "end_reasons", "mean_steps"):
        assert a[key] == b[key], key


def test_resume_refuses_another_configuration(tmp_path: Path) -> None:
    evaluate(_config("zero", episodes="embedded:val_unseen:1"), tmp_path, command=["t"], progress=False)
    done = run_cli("eval", "--resume", "--max-steps", "77", "--out", str(tmp_path), check=False)
    assert done.returncode == 2
    assert "run.max_steps: 50 in the folder, 77 now" in done.stderr


def test_resume_a_folder_whose_config_has_the_old_key_names(tmp_path: Path) -> None:
    evaluate(_config("zero", episodes="embedded:val_unseen:2"), tmp_path, command=["t"], progress=False)
    episodes = tmp_path / "episodes.jsonl"
    first, _ = episodes.read_text().splitlines()
    episodes.write_text(first + "\n")  # one episode is left to run
    old = save_with_old_key_names(tmp_path)
    assert "base_url" in old["vlm"] and "ray_workers" in old["run"]
    done = run_cli("eval", "--resume", "--out", str(tmp_path), check=False)
    assert done.returncode == 0, done.stderr
    assert len(read_records(tmp_path)) == 2 and read_summary(tmp_path)["episodes"] == 2
    assert json.loads((tmp_path / "config.json").read_text())["config"] == old  # kept as the folder was made
    page = write_report(tmp_path).read_text(encoding="utf-8")
    assert page.count('class="episode-row"') == 2 and "openai.base_url" in page  # the config under today's names


def test_a_renamed_set_key_names_the_new_one(tmp_path: Path) -> None:
    done = run_cli("eval", "--set", "run.ray_workers=2", "--out", str(tmp_path / "x"), check=False)
    assert done.returncode == 2
    assert "'run.ray_workers' is now 'ray.workers'" in done.stderr
    assert not (tmp_path / "x").exists()


def test_unknown_set_key_lists_the_valid_keys(tmp_path: Path) -> None:
    done = run_cli("eval", "--set", "run.max_stpes=3", "--out", str(tmp_path / "x"), check=False)
    assert done.returncode == 2
    assert "unknown key 'run.max_stpes'" in done.stderr and "run.max_steps" in done.stderr


def test_model_server_down_records_errors_and_summarizes(tmp_path: Path) -> None:
    importlib.import_module("openai")
    with socket.socket() as sock:  # a loopback port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    config = _config(
        "vlm",
        episodes="embedded:val_unseen:2",
        **{
            "vlm.backend": "openai",
            "vlm.model": "nobody",
            "openai.base_url": f"http://127.0.0.1:{port}/v1",
            "openai.max_retries": 1,
            "openai.retry_backoff_s": 0.01,
            "openai.timeout_s": 2.0,
        },
    )
    result = evaluate(config, tmp_path, command=["t"], progress=False)
    assert result.summary["end_reasons"] == {"error": 2}
    assert result.summary["success"] is None and result.summary["scored_episodes"] == 0  # counted, not scored
    records = read_records(tmp_path)
    # The first model call fails: the episode ends before any decision, at its start.
    assert all(r.steps == 0 and r.decisions == () and len(r.positions) == 1 for r in records)
    for record in records:
        assert f"openai.base_url http://127.0.0.1:{port}/v1" in record.error, record.error
        assert "connection failed" in record.error, record.error
    assert read_summary(tmp_path)["end_reasons"] == {"error": 2}  # the summary on disk, not only the one returned


def test_lockstep_batch_gives_the_same_records(tmp_path: Path) -> None:
    single = evaluate(_config("oracle", episodes="embedded:val_unseen:4"), tmp_path / "k1", progress=False)
    batched = evaluate(
        _config("oracle", episodes="embedded:val_unseen:4", **{"run.batch": 3}), tmp_path / "k3", progress=False
    )
    assert batched.ran == single.ran == 4
    assert _metrics(tmp_path / "k1") == _metrics(tmp_path / "k3")
    by_id = {r.episode_id: r for r in read_records(tmp_path / "k3")}
    for record in read_records(tmp_path / "k1"):
        assert by_id[record.episode_id].positions == record.positions
        assert by_id[record.episode_id].actions == record.actions


def test_ctrl_c_saves_the_finished_episodes_and_hints_resume(tmp_path: Path) -> None:
    process = _run_cli(tmp_path)
    deadline = time.monotonic() + 240
    while _lines(tmp_path / "episodes.jsonl") < 1 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, "the run ended before it could be interrupted"
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130
    assert f"Resume with: plugnav eval --resume --out {tmp_path}" in err
    records = read_records(tmp_path)  # every line on disk is whole
    assert 1 <= len(records) < KILL_EPISODES
    assert read_summary(tmp_path)["episodes"] == len(records)
