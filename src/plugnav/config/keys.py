"""Dotted keys (``run.max_steps``): which exist, their fields and rules, nested <-> flat dicts, renamed keys."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from plugnav.config.rules import range_of, table_of
from plugnav.config.sections import Config, type_hints
from plugnav.core import Action
from plugnav.errors import ConfigError
from plugnav.knobs import Bound


@dataclasses.dataclass(frozen=True)
class Key:
    """One dotted key with the dataclass field that holds it.

    Attributes:
        key: ``section.name``.
        section: the section's name in ``Config`` (``run``).
        owner: the section's dataclass.
        field: the dataclass field, whose metadata holds the description and the range or choices.
        hint: the field's resolved type.
    """

    key: str
    section: str
    owner: type
    field: dataclasses.Field[Any]
    hint: Any


def config_keys(root: type = Config) -> list[Key]:
    """Every key of ``root`` (a class of sections, ``Config`` but in tests), in declaration order."""
    out: list[Key] = []
    sections = type_hints(root)
    for section in dataclasses.fields(root):
        owner = sections[section.name]
        hints = type_hints(owner)
        for f in dataclasses.fields(owner):
            out.append(Key(f"{section.name}.{f.name}", section.name, owner, f, hints[f.name]))
    return out


def key_info(key: str) -> Key:
    """The :class:`Key` of a dotted key.

    Raises:
        ConfigError: no such key.
    """
    for known in config_keys():
        if known.key == key:
            return known
    raise ConfigError(f"unknown config key '{key}'")


def key_bounds(key: str) -> tuple[Bound, Bound]:
    """``(lowest, highest)`` of a numeric key, from its field's metadata; ``(None, None)``: unbounded.

    Raises:
        ConfigError: no such key, or the key is not a number.
    """
    bounds = range_of(key_info(key).field)
    if bounds is None:
        raise ConfigError(f"config key '{key}' is not a number and has no range")
    return bounds


def _table_choices() -> dict[str, Mapping[str, Any]]:
    return {k.key: table for k in config_keys() if (table := table_of(k.field)) is not None}


CHOICES: dict[str, Mapping[str, Any]] = _table_choices()
"""Keys whose value must be a name in one of the lazy tables (read from the fields' metadata)."""


def valid_keys(cfg: Any = None) -> list[str]:
    """Every dotted key that ``--set`` accepts, in declaration order."""
    return [key for key, _ in _leaves(cfg if cfg is not None else Config(), "")]


def _leaves(obj: Any, prefix: str) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            out.extend(_leaves(value, key + "."))
        else:
            out.append((key, value))
    return out


def value_at(cfg: Any, key: str) -> Any:
    """The value of a dotted key in a config."""
    value: Any = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


def to_dict(cfg: Any) -> dict[str, Any]:
    """Nested plain-JSON dict of a config (enums as their values)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, Action):
            out[f.name] = value.value
        else:
            out[f.name] = value
    return out


def flatten(nested: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out: dict[str, Any] = {}
    for key, value in nested.items():
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def diff_configs(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """Dotted keys whose values differ between two nested config dicts."""
    fa, fb = flatten(a), flatten(b)
    return sorted(k for k in set(fa) | set(fb) if fa.get(k) != fb.get(k))


RENAMED: dict[str, str] = {
    "vlm.device": "hf.device",
    "vlm.dtype": "hf.dtype",
    "vlm.min_pixels": "hf.min_pixels",
    "vlm.max_pixels": "hf.max_pixels",
    "vlm.cpu_threads": "hf.cpu_threads",
    "vlm.repetition_penalty": "hf.repetition_penalty",
    "vlm.base_url": "openai.base_url",
    "vlm.api_key_env": "openai.api_key_env",
    "vlm.timeout_s": "openai.timeout_s",
    "vlm.max_retries": "openai.max_retries",
    "vlm.concurrency": "openai.concurrency",
    "vlm.jpeg_quality": "openai.jpeg_quality",
    "vlm.retry_backoff_s": "openai.retry_backoff_s",
    "vlm.structured_output_style": "openai.structured_output_style",
    "run.ray_address": "ray.address",
    "run.ray_workers": "ray.workers",
    "run.ray_actor_cpus": "ray.actor_cpus",
    "run.ray_actor_gpus": "ray.actor_gpus",
    "run.ray_episode_retries": "ray.episode_retries",
}
"""Keys of earlier versions (old dotted key -> its new name): an error in ``--set`` and config files, read
silently from a run folder's ``config.json`` (:func:`migrate_keys`)."""


def migrate_keys(nested: Mapping[str, Any]) -> dict[str, Any]:
    """``nested`` with the keys in ``RENAMED`` under their new names (a new name given as well wins).

    For configurations saved by earlier versions (a run folder's ``config.json``), which must stay readable.
    """
    flat = flatten(nested)
    migrated = {RENAMED.get(key, key): value for key, value in flat.items() if key not in RENAMED}
    for key, value in flat.items():
        if key in RENAMED:
            migrated.setdefault(RENAMED[key], value)
    out: dict[str, Any] = {}
    for key, value in migrated.items():
        *sections, name = key.split(".")
        node = out
        for section in sections:
            node = node.setdefault(section, {})
        node[name] = value
    return out
