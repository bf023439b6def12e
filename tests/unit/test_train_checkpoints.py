"""Training settings, the validation split, checkpoint folders and the warnings of a mismatched evaluation."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from plugnav.agent.prompt import template_hash
from plugnav.config import build_config
from plugnav.errors import ConfigError
from plugnav.eval.components import checkpoint_warnings
from plugnav.eval.run_folder import prepare_run_folder
from plugnav.eval.run_summary import record_warnings, write_summary
from plugnav.train.sft import SFTSettings, split_episodes
from plugnav.vlm.checkpoint_note import prompt_template_hash, write_note
from plugnav.vlm.checkpoints import adapter_base, checkpoint_kind


def test_whole_episodes_are_held_out_the_same_way_for_a_seed() -> None:
    ids = [str(i) for i in range(20) for _ in range(3)]  # three steps per episode
    train, val = split_episodes(ids, 0.1, seed=3)
    assert len(val) == 2 and not train & val and train | val == set(ids)
    assert split_episodes(ids, 0.1, seed=3) == (train, val)
    assert split_episodes(ids, 0.1, seed=4) != (train, val)
    assert split_episodes(["a"], 0.5, seed=0) == ({"a"}, set())  # one episode: nothing to hold out
    assert split_episodes(ids, 0.0, seed=0)[1] == set()


@pytest.mark.parametrize(
    ("field", "value", "flag"),
    [("lora_rank", -1, "--lora-rank"), ("val_fraction", 0.6, "--val-fraction"), ("learning_rate", 0.0, "--lr")],
)
def test_bad_training_settings_name_the_flag_and_the_field(field: str, value: float, flag: str) -> None:
    with pytest.raises(ConfigError, match=rf"^train sft {flag} \(SFTSettings\.{field}\) must be .*; got {value}$"):
        SFTSettings(data="d", model="m", out="o", **{field: value})


def test_checkpoint_folders_are_told_apart_and_a_folder_of_neither_is_one_error(tmp_path: Path) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "config.json").write_text("{}")
    (tmp_path / "lora").mkdir()
    (tmp_path / "lora" / "adapter_config.json").write_text(json.dumps({"base_model_name_or_path": "../full"}))
    (tmp_path / "junk").mkdir()
    assert checkpoint_kind(str(tmp_path / "full")) == "checkpoint"
    assert checkpoint_kind(str(tmp_path / "lora")) == "adapter"
    assert checkpoint_kind("Qwen/Qwen2.5-VL-7B-Instruct") == "hub"
    assert adapter_base(tmp_path / "lora") == str((tmp_path / "full").resolve())
    with pytest.raises(ConfigError, match="neither a model checkpoint"):
        checkpoint_kind(str(tmp_path / "junk"))


def test_an_eval_of_a_checkpoint_trained_otherwise_warns_in_the_summary(tmp_path: Path) -> None:
    checkpoint = tmp_path / "ckpt"
    checkpoint.mkdir()
    config = build_config(overrides={"vlm.model": str(checkpoint)})
    write_note(checkpoint, {"strategy": "seed", "prompt_template_hash": template_hash(config.agent)})
    assert checkpoint_warnings(config) == []
    compact = build_config(overrides={"vlm.model": str(checkpoint), "agent.prompt": "compact"})
    (warning,) = checkpoint_warnings(compact)
    assert "trained on prompt templates" in warning
    write_note(checkpoint, {"strategy": "waypoints", "prompt_template_hash": template_hash(config.agent)})
    (warning,) = checkpoint_warnings(config)
    assert "strategy 'waypoints'" in warning
    run = tmp_path / "run"
    prepare_run_folder(run, config, ["plugnav", "eval"])
    record_warnings(run, [warning])
    assert write_summary(run)["warnings"] == [warning]
    record_warnings(run, [])
    assert "warnings" not in write_summary(run)


def test_the_prompt_hash_is_the_strategys_own_and_follows_the_options_it_renders(tmp_path: Path) -> None:
    checkpoint = tmp_path / "ckpt"
    checkpoint.mkdir()
    waypoints = build_config(overrides={"vlm.model": str(checkpoint), "agent.strategy": "waypoints"})
    seed = build_config(overrides={"vlm.model": str(checkpoint)})
    assert prompt_template_hash(seed) == template_hash(seed.agent)
    assert prompt_template_hash(waypoints) != prompt_template_hash(seed)
    write_note(checkpoint, {"strategy": "waypoints", "prompt_template_hash": prompt_template_hash(waypoints)})
    assert checkpoint_warnings(waypoints) == []
    checked = replace(waypoints, agent=replace(waypoints.agent, stop_votes=3))
    (warning,) = checkpoint_warnings(checked)  # the stop check's template is rendered now
    assert "trained on prompt templates" in warning
    assert prompt_template_hash(replace(seed, agent=replace(seed.agent, look_around="start"))) != template_hash(
        seed.agent
    )
    own = replace(seed, agent=replace(seed.agent, strategy="tests.integration.two_call_strategy:TwoCallStrategy"))
    assert prompt_template_hash(own) == "unhashed:tests.integration.two_call_strategy:TwoCallStrategy"


def test_the_template_digest_changes_with_any_byte_of_a_template(tmp_path: Path) -> None:
    from plugnav.agent.prompt import hash_templates

    path = tmp_path / "system.j2"
    path.write_text("You are an agent.")
    before = hash_templates([("system.j2", path)])
    assert before == hash_templates([("system.j2", path)]) and len(before) == 16
    path.write_text("You are an agent!")
    assert hash_templates([("system.j2", path)]) != before
    assert hash_templates([("user.j2", path)]) != hash_templates([("system.j2", path)])
