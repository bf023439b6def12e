"""``habitat.config.default.get_config`` for ``benchmark/nav/vln_r2r.yaml`` only, with Hydra's override rules.

The composed config below is habitat-lab v0.3.3's ``vln_r2r.yaml`` after its defaults (habitat_config_base,
task vln_r2r, sensor setup rgbd_agent, dataset mp3d_r2r), reduced to the keys this stand-in reads or plugnav
overrides, with the defaults of ``default_structured_configs.py``.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Sequence
from typing import Any

BENCHMARK = "benchmark/nav/vln_r2r.yaml"


class ConfigCompositionException(Exception):
    """``hydra.errors.ConfigCompositionException``: an override the composed config does not allow."""


class DictConfig(dict):
    """Attribute access to a nested config, as OmegaConf's ``DictConfig`` gives."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(f"Missing key {name}") from None

    def __setattr__(self, name: str, value: Any) -> None:
        if name not in self:
            raise AttributeError(f"Key '{name}' is not in struct")
        self[name] = value


def _sensor(kind: str, **extra: Any) -> dict[str, Any]:
    return {
        "type": kind,
        "height": 256,
        "width": 256,
        "position": [0.0, 1.25, 0.0],
        "orientation": [0.0, 0.0, 0.0],
        "hfov": 90,
        "sensor_subtype": "PINHOLE",
        "noise_model": "None",
        **extra,
    }


_COMPOSED: dict[str, Any] = {
    "habitat": {
        "seed": 100,
        "environment": {
            "max_episode_steps": 500,
            "max_episode_seconds": 10000000,
            "iterator_options": {
                "cycle": True,
                "shuffle": True,
                "group_by_scene": True,
                "num_episode_sample": -1,
                "max_scene_repeat_episodes": -1,
                "max_scene_repeat_steps": 10000,
                "step_repetition_range": 0.2,
            },
        },
        "simulator": {
            "type": "Sim-v0",
            "forward_step_size": 0.25,
            "turn_angle": 15,
            "scene": "data/scene_datasets/habitat-test-scenes/van-gogh-room.glb",
            "scene_dataset": "default",
            "default_agent_navmesh": True,
            "agents_order": ["main_agent"],
            "agents": {
                "main_agent": {
                    "height": 1.5,
                    "radius": 0.1,
                    "max_climb": 0.2,
                    "max_slope": 45.0,
                    "is_set_start_state": False,
                    "start_position": [0, 0, 0],
                    "start_rotation": [0, 0, 0, 1],
                    "sim_sensors": {
                        "rgb_sensor": _sensor("HabitatSimRGBSensor"),
                        "depth_sensor": _sensor(
                            "HabitatSimDepthSensor", min_depth=0.0, max_depth=10.0, normalize_depth=True
                        ),
                    },
                },
            },
            "habitat_sim_v0": {
                "gpu_device_id": 0,
                "gpu_gpu": False,
                "allow_sliding": True,
                "frustum_culling": True,
                "enable_physics": False,
                "enable_hbao": False,
                "physics_config_file": "./data/default.physics_config.json",
                "leave_context_with_background_renderer": False,
                "enable_gfx_replay_save": False,
            },
        },
        "task": {
            "type": "VLN-v0",
            "actions": {
                "stop": {"type": "StopAction"},
                "move_forward": {"type": "MoveForwardAction"},
                "turn_left": {"type": "TurnLeftAction"},
                "turn_right": {"type": "TurnRightAction"},
            },
            "measurements": {
                "distance_to_goal": {"type": "DistanceToGoal", "distance_to": "POINT"},
                "success": {"type": "Success", "success_distance": 0.2},
                "spl": {"type": "SPL"},
            },
            "lab_sensors": {"instruction_sensor": {"type": "InstructionSensor"}},
        },
        "dataset": {
            "type": "R2RVLN-v1",
            "split": "train",
            "data_path": "data/datasets/vln/mp3d/r2r/v1/{split}/{split}.json.gz",
            "scenes_dir": "data/scene_datasets/",
        },
    }
}


def get_config(config_path: str, overrides: Sequence[str] | None = None, configs_dir: str = "") -> DictConfig:
    """The composed config of ``config_path`` with ``overrides`` applied (``key=value``, ``~key``, ``+key=value``).

    Raises:
        ConfigCompositionException: an unknown key, a missing key to delete, or a value of the wrong type.
        FileNotFoundError: a config other than ``benchmark/nav/vln_r2r.yaml`` (the only one this stand-in has).
    """
    if config_path != BENCHMARK:
        raise FileNotFoundError(f"habitat-lab stand-in: only {BENCHMARK} is composed here, not {config_path}")
    config = copy.deepcopy(_COMPOSED)
    for override in overrides or []:
        if not isinstance(override, str):
            raise ConfigCompositionException(f"overrides must be strings, got {override!r}")
        _apply(config, override)
    return _wrap(config)


def _apply(config: dict[str, Any], override: str) -> None:
    if override.startswith("~"):
        *parents, leaf = override[1:].split(".")
        node = _node(config, parents, override)
        if leaf not in node:
            raise ConfigCompositionException(f"Could not delete from config. '{override[1:]}' does not exist.")
        del node[leaf]
        return
    key, sep, text = override.partition("=")
    if not sep:
        raise ConfigCompositionException(f"Error parsing override '{override}': expected key=value")
    append = key.startswith("+")
    *parents, leaf = key.lstrip("+").split(".")
    node = _node(config, parents, override)
    value = _parse(text)
    if append:  # every node of this config is a structured (struct-mode) one
        where = f"An item is already at '{key[1:]}'" if leaf in node else f"Key '{leaf}' is not in struct"
        raise ConfigCompositionException(f"Could not append to config. {where}")
    if leaf not in node:
        raise ConfigCompositionException(
            f"Could not override '{key}'.\nTo append to your config use +{key}={text}\nKey '{leaf}' is not in struct"
        )
    node[leaf] = _typed(node[leaf], value, key, text)


def _node(config: dict[str, Any], parents: list[str], override: str) -> dict[str, Any]:
    node: Any = config
    for part in parents:
        if not isinstance(node, dict) or part not in node:
            raise ConfigCompositionException(f"Could not override '{override}': Key '{part}' is not in struct")
        node = node[part]
    return node


def _parse(text: str) -> Any:
    """A Hydra override value: bool, null, int, float, a flat list, else a string."""
    text = text.strip()
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    if text.lower() == "null":
        return None
    if re.fullmatch(r"[+-]?\d+", text):
        return int(text)
    if re.fullmatch(r"[+-]?(\d+\.\d*|\.\d+|\d+)([eE][+-]?\d+)?", text):
        return float(text)
    if text.startswith("[") and text.endswith("]"):
        inner = text[1:-1].strip()
        return [_parse(part) for part in inner.split(",")] if inner else []
    return text


def _typed(current: Any, value: Any, key: str, text: str) -> Any:
    """``value`` as the structured config's type of ``current`` (OmegaConf's validation), or an error."""
    wrong = ConfigCompositionException(
        f"Error merging override {key}={text}: Value '{text}' of type '{type(value).__name__}' could not be "
        f"converted to {type(current).__name__}"
    )
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise wrong
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise wrong
        return float(value)
    if isinstance(current, list):
        if not isinstance(value, list):
            raise wrong
        return value
    if isinstance(current, dict):
        raise wrong
    return text.strip() if isinstance(current, str) else value


def _wrap(value: Any) -> Any:
    if isinstance(value, dict):
        return DictConfig({k: _wrap(v) for k, v in value.items()})
    return value
