import dataclasses
import json
import re
import typing

import pytest
from tests.old_configs import with_old_key_names

from plugnav.cli import build_parser
from plugnav.config import (
    PRESET_NAMES,
    PRESETS,
    RENAMED,
    SECTIONS,
    Config,
    HFConfig,
    OpenAIConfig,
    RayConfig,
    RunConfig,
    VLMConfig,
    apply_overrides,
    build_config,
    config_keys,
    diff_configs,
    from_dict,
    migrate_keys,
    parse_set_args,
    to_dict,
    valid_keys,
)
from plugnav.config.keys import key_bounds, key_info
from plugnav.config.rules import choices_of, doc_of, range_missed, range_of, table_of
from plugnav.config.sections import _Validated
from plugnav.core import Action
from plugnav.errors import ConfigError
from plugnav.knobs import UNBOUNDED, knob
from plugnav.tables import AGENTS, EXECUTORS, SIMULATORS, STRATEGIES, VLM_BACKENDS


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
        ("openai.jpeg_quality", "101", "between 1 and 100"),
        ("ray.workers", "-2", "'ray.workers' must be at least 0; got -2"),
        ("spec.hfov_deg", "180", "between 1 and 179"),
    ],
)
def test_values_out_of_range_name_the_key_and_the_range(key, value, expected):
    with pytest.raises(ConfigError) as err:
        apply_overrides(Config(), {key: value})
    assert expected in str(err.value)


def test_every_key_is_a_field_with_its_rules():
    assert [k.key for k in config_keys()] == valid_keys()


def test_every_section_of_config_is_validated_under_its_own_name():
    for f in dataclasses.fields(Config):
        if f.name != "spec":  # core.AgentSpec: apply_overrides checks its ranges
            assert SECTIONS[type(getattr(Config(), f.name)).__name__] == f.name


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda: VLMConfig(top_p=1.5), "'vlm.top_p' must be between 0 and 1; got 1.5"),
        (lambda: HFConfig(min_pixels=0), "'hf.min_pixels' must be at least 1; got 0"),
        (lambda: HFConfig(cpu_threads=-1), "'hf.cpu_threads' must be at least 0; got -1"),
        (lambda: HFConfig(repetition_penalty=0.0), "'hf.repetition_penalty' must be at least 0.001; got 0.0"),
        (lambda: HFConfig(dtype="fp8"), "'hf.dtype' must be one of auto, bfloat16, float16, float32; got 'fp8'"),
        (lambda: OpenAIConfig(concurrency=0), "'openai.concurrency' must be at least 1; got 0"),
        (lambda: OpenAIConfig(jpeg_quality=101), "'openai.jpeg_quality' must be between 1 and 100; got 101"),
        (lambda: OpenAIConfig(timeout_s=0.0), "'openai.timeout_s' must be at least 0.001; got 0.0"),
        (lambda: OpenAIConfig(max_retries=-1), "'openai.max_retries' must be at least 0; got -1"),
        (lambda: OpenAIConfig(retry_backoff_s=-0.5), "'openai.retry_backoff_s' must be at least 0; got -0.5"),
        (lambda: OpenAIConfig(structured_output_style="xml"), "'openai.structured_output_style' must be one of"),
        (lambda: RayConfig(workers=-1), "'ray.workers' must be at least 0; got -1"),
        (lambda: RayConfig(actor_cpus=-0.5), "'ray.actor_cpus' must be at least 0; got -0.5"),
        (lambda: RayConfig(actor_gpus=-1.0), "'ray.actor_gpus' must be at least 0; got -1.0"),
        (lambda: RayConfig(episode_retries=-1), "'ray.episode_retries' must be at least 0; got -1"),
        (
            lambda: RunConfig(executor="slurm"),
            "'run.executor' must be one of local, ray, or a module:Class of your own; got 'slurm'",
        ),
    ],
)
def test_constructing_an_invalid_config_directly_names_the_key(make, expected):
    with pytest.raises(ConfigError) as err:
        make()
    assert expected in str(err.value)


def test_the_ends_of_a_range_are_valid():
    assert OpenAIConfig(jpeg_quality=1).jpeg_quality == 1 and OpenAIConfig(jpeg_quality=100).jpeg_quality == 100
    assert RayConfig(workers=0, actor_cpus=0.0, actor_gpus=0.0, episode_retries=0).workers == 0
    assert VLMConfig(top_p=0.0).top_p == 0.0


def test_renamed_keys_point_at_keys_that_exist():
    assert not set(RENAMED) & set(valid_keys())
    assert set(RENAMED.values()) <= set(valid_keys())
    assert len(set(RENAMED.values())) == len(RENAMED)


@pytest.mark.parametrize(("old", "new"), sorted(RENAMED.items()))
def test_a_renamed_key_in_set_names_the_new_one(old, new):
    with pytest.raises(ConfigError, match=f"--set: '{old}' is now '{new}'$"):
        apply_overrides(Config(), {old: "1"})


def test_a_renamed_key_in_a_config_file_names_the_new_one(tmp_path):
    path = tmp_path / "cfg.toml"
    path.write_text('[vlm]\nbase_url = "http://gpu1:8000/v1"\n')
    with pytest.raises(ConfigError, match=r"cfg\.toml: 'vlm\.base_url' is now 'openai\.base_url'"):
        build_config(config_file=path)
    path.write_text('[openai]\nbase_url = "http://gpu1:8000/v1"\n')
    assert build_config(config_file=path).openai.base_url == "http://gpu1:8000/v1"


def test_a_saved_configuration_with_the_old_names_loads_only_as_legacy():
    cfg = build_config(
        overrides={"openai.base_url": "http://a/v1", "hf.dtype": "bfloat16", "ray.workers": "3", "vlm.top_p": "0.9"}
    )
    old = with_old_key_names(to_dict(cfg))
    assert old["vlm"]["base_url"] == "http://a/v1" and old["run"]["ray_workers"] == 3 and "ray" not in old
    assert migrate_keys(old) == to_dict(cfg)
    assert from_dict(old, source="runs/x/config.json", legacy=True) == cfg
    with pytest.raises(ConfigError, match=r"runs/x/config\.json: 'vlm\.(device|base_url)' is now"):
        from_dict(old, source="runs/x/config.json")


def test_migrating_keeps_a_new_name_given_alongside_its_old_one():
    migrated = migrate_keys({"vlm": {"base_url": "http://old/v1"}, "openai": {"base_url": "http://new/v1"}})
    assert migrated == {"openai": {"base_url": "http://new/v1"}}


def test_a_misspelt_key_gets_a_did_you_mean() -> None:
    from plugnav.config import Config, apply_overrides

    with pytest.raises(ConfigError, match=r"unknown key 'run.max_step'\. Did you mean 'run.max_steps'\?"):
        apply_overrides(Config(), {"run.max_step": "5"})
    with pytest.raises(ConfigError) as info:
        apply_overrides(Config(), {"zzz.qqq": "5"})
    assert "Did you mean" not in str(info.value)


# --- the rules in each field's metadata -----------------------------------------------------------------------

NUMBERS = (int, float)


def _numeric(hint) -> bool:
    args = [a for a in typing.get_args(hint) if a is not type(None)] if typing.get_origin(hint) else [hint]
    return any(a in NUMBERS for a in args)


def test_every_key_has_a_one_line_description():
    for k in config_keys():
        doc = doc_of(k.field)
        assert doc and "\n" not in doc and len(doc) <= 240, k.key


def test_every_numeric_key_has_a_range_or_says_it_is_unbounded_and_no_other_key_has_one():
    for k in config_keys():
        bounds = range_of(k.field)
        if _numeric(k.hint):
            assert bounds is not None, f"{k.key}: a number needs range=(low, high) or range=UNBOUNDED"
            low, high = bounds
            assert low is None or high is None or low <= high, k.key
            assert key_bounds(k.key) == bounds
        else:
            assert bounds is None, k.key
    assert range_of(key_info("agent.random_seed").field) == UNBOUNDED


def test_descriptions_do_not_repeat_the_range():
    for k in config_keys():
        assert not re.search(r"(>=|<=|≥|≤)\s*\d|\b\d+\s*-\s*\d+$", doc_of(k.field)), k.key


def _bounded_ends():
    for k in config_keys():
        bounds = range_of(k.field)
        if bounds is None:
            continue
        for end, outside in ((bounds[0], -1), (bounds[1], +1)):
            if end is not None:
                yield k.key, k.hint, bounds, end, outside


@pytest.mark.parametrize(("key", "hint", "bounds", "end", "outside"), list(_bounded_ends()))
def test_every_range_end_is_valid_and_one_past_it_names_the_key_and_the_range(key, hint, bounds, end, outside):
    step = 1 if hint is int else max(abs(end) * 0.5, 1e-3)
    assert _value(apply_overrides(Config(), {key: str(end)}), key) == end
    bad = end + outside * step
    with pytest.raises(ConfigError) as err:
        apply_overrides(Config(), {key: str(bad)})
    expected = range_missed(bad, *bounds)
    assert expected is not None
    assert str(err.value) == f"--set: '{key}' must be {expected}; got {hint(bad)!r}"


def _value(cfg, key):
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def test_range_missed_phrases_each_kind_of_range():
    assert range_missed(0, 1, None) == "at least 1"
    assert range_missed(5, None, 4) == "at most 4"
    assert range_missed(2.5, 0.0, 1.0) == "between 0 and 1"
    assert range_missed(0.0001, 1e-3, None) == "at least 0.001"
    assert range_missed(2_000_000, 1, 1_000_000) == "between 1 and 1000000"
    assert range_missed(7, None, None) is None and range_missed(1, 1, 1) is None


def test_table_choices_come_from_the_fields_and_take_a_module_class():
    tables = {k.key: table_of(k.field) for k in config_keys() if table_of(k.field) is not None}
    assert tables == {
        "sim.backend": SIMULATORS,
        "agent.kind": AGENTS,
        "agent.strategy": STRATEGIES,
        "vlm.backend": VLM_BACKENDS,
        "run.executor": EXECUTORS,
    }
    for key, table in tables.items():
        with pytest.raises(ConfigError, match=f"'{key}' must be one of {', '.join(table)}, or a module:Class"):
            apply_overrides(Config(), {key: "no-such-name"})
        assert _value(apply_overrides(Config(), {key: "my_pkg.mod:Thing"}), key) == "my_pkg.mod:Thing"


def test_literal_and_enum_choices_come_from_the_type():
    info = key_info("run.order")
    assert choices_of(info.field, info.hint) == ("file", "habitat")
    info = key_info("agent.fallback_action")
    assert choices_of(info.field, info.hint) == tuple(a.value for a in Action)
    with pytest.raises(ConfigError, match=r"^--set: 'run.order' must be one of file, habitat; got 'random'$"):
        apply_overrides(Config(), {"run.order": "random"})


def test_knob_refuses_a_field_without_its_rules():
    with pytest.raises(TypeError, match="one-line description"):
        knob(1)
    with pytest.raises(TypeError, match="range=UNBOUNDED"):
        knob(1, "a count")
    with pytest.raises(TypeError, match="range= is for numbers"):
        knob("x", "a name", range=(0, 1))
    f = knob(0.5, "a share", range=(0.0, 1.0))
    assert f.default == 0.5 and f.metadata == {"doc": "a share", "range": (0.0, 1.0)}


def test_a_tuple_of_choices_is_checked_at_construction():
    @dataclasses.dataclass(frozen=True)
    class Colours(_Validated):
        colour: str = knob("red", "a colour", choices=("red", "blue"))

    SECTIONS["Colours"] = "colours"
    try:
        assert Colours("blue").colour == "blue"
        with pytest.raises(ConfigError, match=r"^'colours.colour' must be one of red, blue; got 'green'$"):
            Colours("green")
    finally:
        del SECTIONS["Colours"]


def test_key_bounds_refuses_unknown_and_non_numeric_keys():
    assert key_bounds("run.max_steps") == (1, None) and key_bounds("spec.hfov_deg") == (1.0, 179.0)
    with pytest.raises(ConfigError, match=r"unknown config key 'run\.nope'"):
        key_bounds("run.nope")
    with pytest.raises(ConfigError, match=r"'run\.episodes' is not a number"):
        key_bounds("run.episodes")


def test_every_preset_is_a_literal_of_valid_keys_and_the_cli_offers_them_all():
    assert PRESET_NAMES == tuple(PRESETS) == ("paper", "vlnce", "rxr")
    for name, overrides in PRESETS.items():
        assert set(overrides) <= set(valid_keys()), name
        build_config(preset=name)
    commands = build_parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    data_export = commands["data"]._subparsers._group_actions[0].choices["export"]  # type: ignore[union-attr]
    for parser in (commands["eval"], commands["sweep"], data_export):
        (preset,) = [a for a in parser._actions if a.dest == "preset"]
        assert tuple(preset.choices) == PRESET_NAMES
