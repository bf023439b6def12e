"""``plugnav eval --shard I/N`` then ``plugnav merge``: the merged run equals the unsharded run.

Six embedded episodes, the oracle (deterministic), a 60-step budget so that some episodes stop and
some run out of steps. Frames and videos are saved (``auto`` for a run this small) and must be merged too.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from tests.built_once import built_once
from tests.old_configs import save_with_old_key_names

from plugnav.cli import main
from plugnav.config import build_config
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.evaluation import evaluate
from plugnav.eval.run_folder import CONFIG_FILE, FRAMES_DIR, SUMMARY_FILE, read_config_document, read_records
from plugnav.eval.writers import VIDEOS_DIR
from plugnav.runs.merge_shards import TIMING_KEYS, merge_runs, without_timing

# One worker runs the module: its fixture is built once, and the other worker never waits for it.
pytestmark = [pytest.mark.miniworld, pytest.mark.slow, pytest.mark.xdist_group("merge")]

EPISODES = "embedded:val_unseen:6"
FLAGS = ["--episodes", EPISODES, "--agent", "oracle", "--max-steps", "60"]
FLAGS += ["--set", "spec.width=64", "--set", "spec.height=64"]  # small frames: merging, not pictures, is tested


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One unsharded run and its three shards, made through the CLI once per test run."""
    return built_once(tmp_path_factory, "merge-shards", _make_runs)


def _make_runs(root: Path) -> None:
    root.mkdir(parents=True)
    assert main(["eval", *FLAGS, "--out", str(root / "full")]) == 0
    for i in (1, 2, 3):
        assert main(["eval", *FLAGS, "--shard", f"{i}/3", "--out", str(root / f"shard{i}")]) == 0


def _shards(root: Path, *numbers: int) -> list[Path]:
    return [root / f"shard{i}" for i in numbers]


def test_each_shard_holds_its_contiguous_block(runs: Path) -> None:
    full_ids = [r.episode_id for r in read_records(runs / "full")]
    assert len(full_ids) == 6
    held = [[r.episode_id for r in read_records(shard)] for shard in _shards(runs, 1, 2, 3)]
    assert held == [full_ids[0:2], full_ids[2:4], full_ids[4:6]]
    assert read_config_document(runs / "shard2")["config"]["run"]["shard"] == "2/3"


def test_merge_equals_the_unsharded_run(runs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = runs / "merged"
    # Shards given out of order: the merged file is still in episode-list order.
    assert main(["merge", *map(str, _shards(runs, 3, 1, 2)), "--out", str(out)]) == 0
    assert "report: " in capsys.readouterr().out
    assert (out / "report.html").exists()

    full, merged = read_records(runs / "full"), read_records(out)
    assert [r.episode_id for r in merged] == [r.episode_id for r in full]
    assert [r.index for r in merged] == list(range(6))
    for a, b in zip(full, merged, strict=True):
        assert (a.positions, a.actions, a.end_reason, a.metrics) == (b.positions, b.actions, b.end_reason, b.metrics)

    full_summary = json.loads((runs / "full" / SUMMARY_FILE).read_text())
    merged_summary = json.loads((out / SUMMARY_FILE).read_text())
    assert set(TIMING_KEYS) <= set(merged_summary)
    assert without_timing(merged_summary) == without_timing(full_summary)
    assert set(merged_summary["end_reasons"]) == {"stopped", "max_steps"}  # both kinds of ending are covered

    assert (
        json.loads((out / CONFIG_FILE).read_text())["config"]
        == json.loads((runs / "full" / CONFIG_FILE).read_text())["config"]
    )
    frames = sorted(p.relative_to(out / FRAMES_DIR) for p in (out / FRAMES_DIR).rglob("*.jpg"))
    assert frames == sorted(
        p.relative_to(runs / "full" / FRAMES_DIR) for p in (runs / "full" / FRAMES_DIR).rglob("*.jpg")
    )
    assert len(frames) == sum(len(r.positions) for r in full)
    videos = sorted(p.name for p in (out / VIDEOS_DIR).glob("*.mp4"))  # each shard's videos, merged too
    assert videos == sorted(p.name for p in (runs / "full" / VIDEOS_DIR).glob("*.mp4")) and len(videos) == 6


def test_merge_refuses_missing_episodes_and_names_them(runs: Path, tmp_path: Path) -> None:
    ids = [r.episode_id for r in read_records(runs / "shard2")]
    with pytest.raises(PlugnavError) as err:
        merge_runs(_shards(runs, 1, 3), tmp_path / "merged")
    message = str(err.value)
    assert "2 of the 6 episode(s)" in message and "in no shard" in message
    for episode_id in ids:
        assert episode_id in message
    assert not (tmp_path / "merged" / "episodes.jsonl").exists()


def test_merge_refuses_overlapping_shards_and_names_episodes_and_shards(runs: Path, tmp_path: Path) -> None:
    copy = tmp_path / "shard2-again"
    shutil.copytree(runs / "shard2", copy)
    with pytest.raises(PlugnavError) as err:
        merge_runs([*_shards(runs, 1, 2, 3), copy], tmp_path / "merged")
    message = str(err.value)
    assert "more than one shard" in message
    for record in read_records(copy):
        assert f"{record.episode_id} (in {runs / 'shard2'}, {copy})" in message


def test_cli_merge_reports_the_problem_as_an_error(runs: Path, tmp_path: Path, capsys) -> None:
    assert main(["merge", str(runs / "shard1"), "--out", str(tmp_path / "merged")]) == 2
    assert "in no shard" in capsys.readouterr().err


def test_merge_refuses_shards_of_different_configurations(runs: Path, tmp_path: Path) -> None:
    other = tmp_path / "other3"
    config = build_config(
        overrides={"run.episodes": EPISODES, "agent.kind": "oracle", "run.max_steps": "40", "run.shard": "3/3"}
    )
    evaluate(config, other, command=["test"], progress=False)
    with pytest.raises(ConfigError) as err:
        merge_runs([*_shards(runs, 1, 2), other], tmp_path / "merged")
    message = str(err.value)
    assert "run.max_steps: 60 vs 40" in message
    assert "run.shard" not in message  # shards differ in it by design


def test_merge_reads_a_shard_saved_with_the_old_key_names(runs: Path, tmp_path: Path) -> None:
    old_shard = tmp_path / "shard1"
    shutil.copytree(runs / "shard1", old_shard)
    # How it was executed, under an old name, is ignored as ray.workers is.
    old = save_with_old_key_names(old_shard, **{"run.ray_workers": 4})
    assert "base_url" in old["vlm"] and "openai" not in old and "ray" not in old
    out = tmp_path / "merged"
    summary = merge_runs([old_shard, *_shards(runs, 2, 3)], out)
    assert without_timing(summary) == without_timing(json.loads((runs / "full" / SUMMARY_FILE).read_text()))
    merged = json.loads((out / CONFIG_FILE).read_text())["config"]
    assert "base_url" not in merged["vlm"] and merged["openai"]["base_url"] == "http://127.0.0.1:8000/v1"


def test_merge_refuses_an_output_folder_that_holds_a_run(runs: Path) -> None:
    with pytest.raises(PlugnavError, match="already holds episodes"):
        merge_runs(_shards(runs, 1, 2, 3), runs / "full")
    with pytest.raises(ConfigError, match="is one of the shards"):
        merge_runs(_shards(runs, 1, 2, 3), runs / "shard1")
