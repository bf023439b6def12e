import json

import pytest

from plugnav.config import (
    PRESETS,
    Config,
    apply_overrides,
    build_config,
    diff_configs,
    from_dict,
    parse_set_args,
    to_dict,
    valid_keys,
)
from plugnav.core import Action
from plugnav.errors import ConfigError


def test_defaults_follow_vlnce_and_the_paper_agent():
    cfg = Config()
    assert cfg.spec.forward_step_m == 0.25 and cfg.spec.turn_deg == 15.0
    assert cfg.run.max_steps == 500
    assert cfg.agent.history_window == 5 and cfg.agent.frames == 2
    assert cfg.agent.fallback_action is Action.TURN_LEFT


def test_overrides_are_parsed_by_field_type():
    cfg = apply_overrides(
        Config(),
        parse_set_args(
            ["run.max_steps=50", "spec.hfov_deg=120", "run.stop_on_success=true", "agent.fallback_action=STOP"]
        ),
    )
    assert cfg.run.max_steps == 50
    assert cfg.spec.hfov_deg == 120.0
    assert cfg.run.stop_on_success is True
    assert cfg.agent.fallback_action is Action.STOP


def test_unknown_key_lists_the_valid_keys():
    with pytest.raises(ConfigError) as err:
        apply_overrides(Config(), {"run.max_step": "5"})
    assert "unknown key 'run.max_step'" in str(err.value)
    assert "run.max_steps" in str(err.value)


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("run.max_steps", "many", "must be an integer"),
        ("run.max_steps", "2.5", "must be an integer"),
        ("spec.hfov_deg", "nan", "finite number"),
        ("run.stop_on_success", "maybe", "true or false"),
        ("sim.backend", "unity", "must be one of house, habitat, habitat-lab"),
        ("agent.fallback_action", "jump", "must be one of stop, move_forward"),
    ],
)
def test_bad_values_say_what_was_expected(key, value, expected):
    with pytest.raises(ConfigError, match=expected):
        apply_overrides(Config(), {key: value})


def test_set_requires_key_value():
    with pytest.raises(ConfigError, match="key=value"):
        parse_set_args(["run.max_steps"])


def test_paper_preset_then_file_then_set(tmp_path):
    path = tmp_path / "cfg.toml"
    path.write_text("[run]\nmax_steps = 40\n[agent]\nhistory_window = 3\n")
    cfg = build_config(preset="paper", config_file=path, overrides={"agent.history_window": "2"})
    assert cfg.spec.hfov_deg == 120.0 and cfg.run.limit == 20
    assert cfg.run.max_steps == 40
    assert cfg.agent.history_window == 2


def test_unknown_preset_and_bad_file(tmp_path):
    with pytest.raises(ConfigError, match="Known: paper, vlnce"):
        build_config(preset="fast")
    bad = tmp_path / "cfg.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match=r"cfg\.json: not valid JSON"):
        build_config(config_file=bad)


def test_to_dict_round_trips_through_json():
    cfg = build_config(preset="paper", overrides={"agent.fallback_action": "stop"})
    data = json.loads(json.dumps(to_dict(cfg)))
    assert from_dict(data) == cfg
    # The paper preset changes HFOV (90 -> 120), the step limit and the episode limit.
    assert diff_configs(data, to_dict(Config())) == [
        "agent.fallback_action",
        "run.limit",
        "run.max_steps",
        "spec.hfov_deg",
    ]
    assert set(PRESETS["paper"]) <= set(valid_keys())


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("run.limit", "-1", "'run.limit' must be at least 0; got -1"),
        ("run.max_steps", "0", "'run.max_steps' must be at least 1; got 0"),
        ("run.batch", "0", "'run.batch' must be at least 1"),
        ("agent.random_stop_prob", "2", "'agent.random_stop_prob' must be between 0 and 1; got 2.0"),
        ("vlm.jpeg_quality", "101", "between 1 and 100"),
        ("spec.hfov_deg", "180", "between 1 and 179"),
    ],
)
def test_values_out_of_range_name_the_key_and_the_range(key, value, expected):
    with pytest.raises(ConfigError) as err:
        apply_overrides(Config(), {key: value})
    assert expected in str(err.value)


def test_every_ranged_key_exists():
    from plugnav.config import RANGES

    assert set(RANGES) <= set(valid_keys())
