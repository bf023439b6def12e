"""``plugnav eval --sim habitat`` end to end through the habitat-sim stand-in, against ``--sim house``: never skipped.

The stand-in (``tests/fakes/habitat_sim``) walks the embedded houses' free space, so on embedded episodes
the two backends must give the same metrics; it refuses a second simulator in a process, so a lockstep
batch that completes ran each Habitat simulator in its own worker process.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tests.habitat_fake import write_scenes

from plugnav.cli import main
from plugnav.scoring.metrics import METRIC_KEYS
from plugnav.sim.house.episodes import make_episodes

pytestmark = pytest.mark.miniworld

EPISODES = 10  # the cross-check's size: 10 embedded episodes
HOUSES = 11  # embedded val_unseen episode i lives in house i % 11
METRIC_TOL = 1e-4  # float32 positions (habitat-sim) against float64 (house): agreement to ~1e-5 m per step
COMMON = ["--set", "spec.width=48", "--set", "spec.height=48", "--set", "run.save_frames=off"]


def _eval(out: Path, *args: str) -> int:
    return main(["eval", *COMMON, *args, "--out", str(out)])


def read_records(run_dir: Path) -> list[dict]:
    """The run folder's ``episodes.jsonl``, one dict per finished episode (the documented run-folder format)."""
    lines = (run_dir / "episodes.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def read_summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))


def _metrics(run_dir: Path) -> dict[str, dict[str, float]]:
    return {r["episode_id"]: dict(r["metrics"]) for r in read_records(run_dir)}


def _assert_same_metrics(ours: Path, theirs: Path, count: int) -> None:
    a, b = _metrics(ours), _metrics(theirs)
    assert sorted(a) == sorted(b) and len(a) == count
    for episode_id in a:
        for key in METRIC_KEYS:
            assert a[episode_id][key] == pytest.approx(b[episode_id][key], abs=METRIC_TOL), (episode_id, key)
    sa, sb = read_summary(ours), read_summary(theirs)
    for key in METRIC_KEYS:
        assert sa[key] == pytest.approx(sb[key], abs=METRIC_TOL), key


@pytest.fixture
def scenes(tmp_path: Path) -> Path:
    folder = tmp_path / "scenes"
    write_scenes(folder, [e.scene_id for e in make_episodes("val_unseen", HOUSES)])
    return folder


@pytest.mark.parametrize(("agent", "steps"), [("random", 60), ("oracle", 150)])
def test_habitat_and_house_give_equal_metrics_on_10_embedded_episodes(fake_habitat_sim, scenes, tmp_path, agent, steps):
    run = ["--episodes", f"embedded:val_unseen:{EPISODES}", "--agent", agent, "--max-steps", str(steps)]
    assert _eval(tmp_path / "house", *run, "--sim", "house") == 0
    assert _eval(tmp_path / "habitat", *run, "--sim", "habitat", "--set", f"sim.scenes_dir={scenes}") == 0
    _assert_same_metrics(tmp_path / "habitat", tmp_path / "house", EPISODES)
    if agent == "oracle":
        assert read_summary(tmp_path / "habitat")["success"] > 0.5  # the comparison covers successes and SPL


def test_a_lockstep_batch_runs_one_habitat_simulator_per_process(fake_habitat_sim, scenes, tmp_path):
    run = ["--episodes", "embedded:val_unseen:5", "--agent", "random", "--max-steps", "40"]
    assert _eval(tmp_path / "house", *run, "--sim", "house") == 0
    # sim.workers = 0: one worker process per slot; in one process the stand-in would refuse the second simulator.
    habitat = [*run, "--sim", "habitat", "--set", f"sim.scenes_dir={scenes}", "--batch", "2"]
    assert _eval(tmp_path / "habitat", *habitat) == 0
    _assert_same_metrics(tmp_path / "habitat", tmp_path / "house", 5)


def test_fewer_habitat_workers_than_the_batch_is_refused(fake_habitat_sim, scenes, tmp_path, capsys):
    run = ["--episodes", "embedded:val_unseen:4", "--agent", "zero", "--sim", "habitat", "--batch", "4"]
    assert _eval(tmp_path / "run", *run, "--set", f"sim.scenes_dir={scenes}", "--set", "sim.workers=2") == 2
    err = capsys.readouterr().err
    assert "sim.workers = 2 with run.batch = 4" in err and "one simulator per process" in err
    assert not (tmp_path / "run" / "config.json").exists()


def test_habitat_lab_refuses_a_lockstep_batch(fake_habitat_sim, scenes, tmp_path, capsys):
    run = ["--episodes", "embedded:val_unseen:2", "--agent", "zero", "--sim", "habitat-lab", "--batch", "2"]
    assert _eval(tmp_path / "run", *run, "--set", f"sim.scenes_dir={scenes}") == 2
    assert "run.batch = 2: --sim habitat-lab runs one episode at a time" in capsys.readouterr().err


def test_a_missing_navmesh_stops_the_run_before_it_starts(fake_habitat_sim, tmp_path, capsys):
    episode = make_episodes("val_unseen", 1)[0]
    [scene] = write_scenes(tmp_path / "scenes", [episode.scene_id], navmesh=False)
    run = ["--episodes", "embedded:val_unseen:1", "--agent", "zero", "--sim", "habitat"]
    assert _eval(tmp_path / "run", *run, "--set", f"sim.scenes_dir={tmp_path / 'scenes'}") == 2
    err = capsys.readouterr().err
    assert f"{scene}.navmesh" in err and "Traceback" not in err


def test_habitat_order_groups_episodes_by_scene_before_the_limit(fake_habitat_sim, scenes, tmp_path):
    count = 2 * HOUSES + 1  # the first house holds episodes 0, 11 and 22
    run = ["--episodes", f"embedded:val_unseen:{count}", "--agent", "zero", "--sim", "habitat"]
    limited = [*run, "--limit", "3", "--set", f"sim.scenes_dir={scenes}", "--set", "run.order=habitat"]
    assert _eval(tmp_path / "run", *limited) == 0
    records = read_records(tmp_path / "run")
    assert [r["episode_id"] for r in sorted(records, key=lambda r: r["index"])] == ["0", "11", "22"]  # file: 0, 1, 2
    summary = read_summary(tmp_path / "run")
    assert summary["protocol"]["order"] == "habitat" and summary["protocol"]["dtw"] == "exact"


def test_habitat_lab_cross_check_agrees_with_plugnav_and_the_house_backend(fake_habitat_sim, scenes, tmp_path):
    run = ["--episodes", "embedded:val_unseen:5", "--agent", "oracle", "--max-steps", "150"]
    assert _eval(tmp_path / "house", *run, "--sim", "house") == 0
    assert _eval(tmp_path / "lab", *run, "--sim", "habitat-lab", "--set", f"sim.scenes_dir={scenes}") == 0
    _assert_same_metrics(tmp_path / "lab", tmp_path / "house", 5)
    for record in read_records(tmp_path / "lab"):
        lab, ours = record["backend_metrics"], record["metrics"]  # habitat-lab's own measures, at 3 m
        assert lab["success"] == ours["success"]
        assert lab["spl"] == pytest.approx(ours["spl"], abs=1e-3)
        assert lab["distance_to_goal"] == pytest.approx(ours["distance_to_goal"], abs=1e-3)
