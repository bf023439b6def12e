"""A checkpoint evaluated unlike it was trained is warned about wherever the result is read."""

from __future__ import annotations

import json
from pathlib import Path

from plugnav.config import AgentConfig, Config, VLMConfig
from plugnav.eval.components import checkpoint_warnings
from plugnav.eval.run_summary import WARNINGS_FILE
from plugnav.report.html import visible_controls, write_report
from plugnav.report.table import compare
from plugnav.vlm.checkpoint_note import dagger_model_warnings, prompt_template_hash, write_note


def _checkpoint(tmp_path: Path, **note: object) -> tuple[Path, Config]:
    folder = tmp_path / "ckpt"
    folder.mkdir()
    config = Config(agent=AgentConfig(kind="vlm", strategy="seed"), vlm=VLMConfig(backend="hf", model=str(folder)))
    write_note(folder, {"strategy": "seed", "prompt_template_hash": prompt_template_hash(config), **note})
    return folder, config


def test_a_video_trained_checkpoint_evaluated_with_images_is_warned_about(tmp_path: Path) -> None:
    _, config = _checkpoint(tmp_path, visual_input="video")
    assert checkpoint_warnings(config) == []
    images = Config(agent=AgentConfig(kind="vlm", visual_input="images"), vlm=config.vlm)
    (warning,) = checkpoint_warnings(images)
    assert "trained on frames sent as video, evaluated with images" in warning


def test_a_dagger_model_of_another_strategy_is_warned_about(tmp_path: Path) -> None:
    folder, _ = _checkpoint(tmp_path)
    (warning,) = dagger_model_warnings(str(folder), "waypoints")
    assert "trained for strategy 'seed'" in warning and "'waypoints'" in warning
    assert dagger_model_warnings(str(folder), "seed") == []


def _run_folder(path: Path, warnings: list[str]) -> Path:
    from runner_doubles import GoalSeekingAgent, make_episode

    from plugnav.eval.run_folder import RecordWriter, prepare_run_folder
    from plugnav.eval.runner import run_episode
    from plugnav.testing import PlaneSimulator

    config = Config()
    prepare_run_folder(path, config, ["t"])
    with RecordWriter(path) as writer:
        writer.append(run_episode(PlaneSimulator(), GoalSeekingAgent(), make_episode(0), config.run, index=0))
    (path / WARNINGS_FILE).write_text(json.dumps(warnings))
    return path


def test_report_html_and_compare_show_the_warnings(tmp_path: Path) -> None:
    run = _run_folder(tmp_path / "run", ["ckpt: the checkpoint was trained for strategy 'seed', evaluated with 'x'"])
    page = write_report(run).read_text(encoding="utf-8")
    assert 'id="warnings"' in page and "trained for strategy &#39;seed&#39;" in page
    assert "warning: run: ckpt: the checkpoint was trained for strategy 'seed'" in compare([run])
    assert json.loads((run / "summary.json").read_text())["warnings"]


def test_control_characters_of_a_reply_never_reach_the_page() -> None:
    assert visible_controls("go\x1b[31m left\x00\x7f\tok\n") == "go\\x1b[31m left\\x00\\x7f\tok\n"
    assert visible_controls(3) == 3
