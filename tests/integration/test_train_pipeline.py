"""The fine-tuning path end to end on the tiny model: export -> sft (LoRA and full) -> merge -> eval of each.

Seconds-sized (a few dozen examples, a few optimizer steps, 2-episode evaluations), run through the CLI as a
user runs it (MiniWorld renders the export, transformers trains and evaluates), in this process; the killed
training is a real process.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from tests.built_once import built_once
from tests.cli_runner import CliResult, run_cli

from plugnav.train import learn_check

# One worker runs the module: its fixture is built once, and the other worker never waits for it.
pytestmark = [pytest.mark.hf, pytest.mark.miniworld, pytest.mark.slow, pytest.mark.xdist_group("train-pipeline")]

PLUGNAV = [sys.executable, "-m", "plugnav.cli"]
SETS = ["--set", "agent.prompt=compact", "--set", "hf.min_pixels=3136", "--set", "hf.max_pixels=3136"]
SETS += ["--set", "spec.width=64", "--set", "spec.height=64"]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


def _run(*args: str, check: bool = True) -> CliResult:
    return run_cli(*args, check=check)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory, tiny_checkpoint: Path) -> Path:
    importlib.import_module("trl")
    return built_once(tmp_path_factory, "finetune", lambda root: _train(root, tiny_checkpoint))


def _train(root: Path, tiny_checkpoint: Path) -> None:
    """An export, a LoRA and a full fine-tuning of it, and the LoRA merged (each test only reads them)."""
    root.mkdir(parents=True)
    (root / "base").symlink_to(tiny_checkpoint)  # `vlm make-tiny`'s default (seed 0), which the tests only read
    _run("data", "export", "--episodes", "embedded:train:3", "--max-steps", "10", "--out", str(root / "data"), *SETS)
    common = [
        "--data",
        str(root / "data"),
        "--model",
        str(root / "base"),
        "--batch-size",
        "4",
        "--val-fraction",
        "0.34",
    ]
    _run("train", "sft", *common, "--out", str(root / "lora"), "--lora-rank", "4", "--max-steps", "3")
    full = ("--lora-rank", "0", "--max-steps", "2", "--decision-weight", "3")  # the weighted loss, end to end
    _run("train", "sft", *common, "--out", str(root / "full"), *full)
    _run("train", "merge", "--adapter", str(root / "lora"), "--out", str(root / "merged"))


def test_export_writes_a_dataset_with_a_card(trained: Path) -> None:
    manifest = json.loads((trained / "data" / "plugnav_export.json").read_text())
    assert manifest["complete"] and manifest["episodes"] == 3 and 10 <= manifest["examples"] <= 30
    assert manifest["scenes"] and all(s.startswith("house/") for s in manifest["scenes"])
    assert "prompt template hash" in (trained / "data" / "README.md").read_text()


@pytest.mark.parametrize("checkpoint", ["lora", "full", "merged"])
def test_each_checkpoint_evaluates_and_records_what_it_was_trained_with(trained: Path, checkpoint: str) -> None:
    folder = trained / checkpoint
    note = json.loads((folder / "plugnav_checkpoint.json").read_text())
    assert note["strategy"] == "seed" and len(note["prompt_template_hash"]) == 16
    assert (folder / ("adapter_config.json" if checkpoint == "lora" else "config.json")).is_file()
    if checkpoint != "merged":
        log = json.loads((folder / "training_log.json").read_text())
        assert any("loss" in e for e in log) and any("eval_loss" in e for e in log)
        assert (folder / "loss.png").stat().st_size > 1000
    run = trained / f"eval-{checkpoint}"
    _run(
        "eval",
        "--episodes",
        "embedded:val_unseen:2",
        "--max-steps",
        "3",
        "--agent",
        "vlm",
        "--vlm",
        "hf",
        "--model",
        str(folder),
        *SETS,
        "--out",
        str(run),
    )
    summary = json.loads((run / "summary.json").read_text())
    assert summary["episodes"] == 2 and "warnings" not in summary


def test_an_eval_with_another_prompt_warns_in_the_log_and_the_summary(trained: Path) -> None:
    run = trained / "eval-other-prompt"
    other = SETS[2:]  # the same, but the default prompt instead of the compact one the model was trained on
    result = _run(
        "eval",
        "--episodes",
        "embedded:val_unseen:1",
        "--max-steps",
        "1",
        "--agent",
        "vlm",
        "--vlm",
        "hf",
        "--model",
        str(trained / "lora"),
        *other,
        "--out",
        str(run),
    )
    assert "trained on prompt templates" in result.stderr
    (warning,) = json.loads((run / "summary.json").read_text())["warnings"]
    assert "trained on prompt templates" in warning


def test_bad_folders_give_one_line(trained: Path, tmp_path: Path) -> None:
    (tmp_path / "neither").mkdir()
    (tmp_path / "neither" / "notes.txt").write_text("hello")
    result = _run(
        "eval",
        "--episodes",
        "embedded:val_unseen:1",
        "--agent",
        "vlm",
        "--vlm",
        "hf",
        "--model",
        str(tmp_path / "neither"),
        "--out",
        str(tmp_path / "run"),
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "holds files plugnav did not write (notes.txt)" in result.stderr
    manifest = json.loads((trained / "data" / "plugnav_export.json").read_text())
    half = tmp_path / "half"
    half.mkdir()
    (half / "plugnav_export.json").write_text(json.dumps({**manifest, "complete": False}))
    result = _run(
        "train", "sft", "--data", str(half), "--model", str(trained / "base"), "--out", str(tmp_path / "x"), check=False
    )
    assert result.returncode == 2
    assert "half-written export" in result.stderr and result.stderr.strip().count("\n") == 0


def test_full_fine_tuning_keeps_the_vision_tower_frozen(trained: Path) -> None:
    from safetensors.numpy import load_file

    base, full = load_file(trained / "base" / "model.safetensors"), load_file(trained / "full" / "model.safetensors")
    visual = [k for k in base if ".visual." in k or k.startswith("visual.")]
    language = [k for k in base if ".layers." in k and k not in visual]
    assert visual and language
    assert all((base[k] == full[k]).all() for k in visual)
    assert any((base[k] != full[k]).any() for k in language)


def test_a_killed_training_resumes_from_its_last_checkpoint(trained: Path, tmp_path: Path) -> None:
    import signal
    import time

    out = tmp_path / "killed"
    args = [*PLUGNAV, "train", "sft", "--data", str(trained / "data"), "--model", str(trained / "base")]
    args += ["--out", str(out), "--lora-rank", "4", "--max-steps", "8", "--save-steps", "2", "--batch-size", "2"]
    process = subprocess.Popen(args, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    state = out / "checkpoints" / "checkpoint-2" / "trainer_state.json"
    deadline = time.monotonic() + 300
    while not state.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert state.exists() and not (out / "plugnav_checkpoint.json").exists()
    result = _run(*args[len(PLUGNAV) :])  # the resume in this process: only the kill needs a real one
    assert "resuming from" in result.stderr
    assert json.loads((out / "plugnav_checkpoint.json").read_text())["global_step"] == 8


def test_a_waypoints_export_trains_a_checkpoint_that_chooses_waypoints(trained: Path, tmp_path: Path) -> None:
    waypoints = ["--strategy", "waypoints", *SETS, "--set", "agent.look_around=never"]
    data, lora = tmp_path / "data", tmp_path / "lora"
    _run("data", "export", "--episodes", "embedded:train:2", "--max-steps", "40", "--out", str(data), *waypoints)
    manifest = json.loads((data / "plugnav_export.json").read_text())
    assert manifest["strategy"] == "waypoints" and manifest["calls_by_tag"]["decide"] == manifest["examples"] >= 4
    _run("train", "sft", "--data", str(data), "--model", str(trained / "base"), "--out", str(lora), "--max-steps", "2")
    note = json.loads((lora / "plugnav_checkpoint.json").read_text())
    assert (note["strategy"], note["prompt_template_hash"]) == ("waypoints", manifest["prompt_template_hash"])
    assert not importlib.import_module("datasets").are_progress_bars_disabled()  # the export and sft ran here
    evaluate = ["eval", "--episodes", "embedded:val_unseen:1", "--max-steps", "6", "--agent", "vlm", "--vlm", "hf"]
    _run(*evaluate, "--model", str(lora), *waypoints, "--out", str(tmp_path / "run"))
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["episodes"] == 1 and "warnings" not in summary
    result = _run(*evaluate, "--model", str(lora), *SETS, "--out", str(tmp_path / "seed-run"))
    assert "trained for strategy 'waypoints', evaluated with 'seed'" in result.stderr


def test_a_ci_sized_learning_check_pairs_the_model_with_its_shuffled_twin_and_the_blind_rows(trained: Path) -> None:
    """The learning check's rows and tables at 2 episodes: fine-tuned, its vision-shuffled twin, blind, zero."""
    common = ["--episodes", "embedded:val_unseen:2", "--max-steps", "3", *SETS]
    model = ["--agent", "vlm", "--vlm", "hf", "--model", str(trained / "full")]
    rows = {
        "ckpt": model,
        "ckpt-shuffle": [*model, "--ablate", "vision=shuffle", "--set", "ablate.pool=2"],
        "blind": ["--agent", "vlm", "--vlm", "random"],
        "zero": ["--agent", "zero"],
    }
    for name, args in rows.items():
        _run("eval", *common, *args, "--out", str(trained / "lc" / name))
    runs = [str(trained / "lc" / name) for name in rows]
    table = _run("compare", *runs).stdout
    assert "ckpt-shuffle (ablated: vision=shuffle)" in table and "zero" in table
    assert "Vision reliance (ckpt minus its vision=shuffle twin ckpt-shuffle): SR" in table
    assert table.count("McNemar exact test on SR") == 3
    shown = json.loads((trained / "lc" / "ckpt-shuffle" / "episodes.jsonl").read_text().splitlines()[0])
    assert all(d["extras"]["ablation"]["vision"] == "shuffle" for d in shown["decisions"])
    paired = learn_check.report(runs[0], runs[1:])
    assert "| ckpt-shuffle | 2 |" in paired and "| blind | 2 |" in paired
