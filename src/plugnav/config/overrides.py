"""Building a ``Config``: presets, TOML/JSON files, ``--set a.b=c`` and flags, each value parsed by its field's type."""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from plugnav.config.keys import RENAMED, flatten, key_info, migrate_keys, valid_keys, value_at
from plugnav.config.presets import PRESETS
from plugnav.config.rules import check_field
from plugnav.config.sections import Config, type_hints
from plugnav.core import Action
from plugnav.errors import ConfigError


def from_dict(nested: Mapping[str, Any], *, source: str = "config", legacy: bool = False) -> Config:
    """Build a ``Config`` from nested values (as in a config file or a run's config.json).

    Args:
        nested: sections of keys, as :func:`to_dict` writes them.
        source: where the values come from, for error messages.
        legacy: accept the old names in ``RENAMED`` (a run folder's saved configuration); otherwise they are errors.
    """
    return apply_overrides(Config(), flatten(migrate_keys(nested) if legacy else nested), source=source)


def apply_overrides(cfg: Config, overrides: Mapping[str, Any], *, source: str = "--set") -> Config:
    """A copy of ``cfg`` with dotted keys replaced; string values are parsed by the field's type.

    Raises:
        ConfigError: an unknown or renamed key (see ``RENAMED``), a value of the wrong type, or one out of its
            range (the field's ``knob``).
    """
    keys = valid_keys(cfg)
    for key, raw in overrides.items():
        if key in RENAMED:
            raise ConfigError(f"{source}: '{key}' is now '{RENAMED[key]}'")
        if key not in keys:
            close = difflib.get_close_matches(key, keys, n=3, cutoff=0.6)
            hint = f" Did you mean {' or '.join(repr(k) for k in close)}?" if close else ""
            raise ConfigError(f"{source}: unknown key '{key}'.{hint} Valid keys: {', '.join(keys)}")
        try:
            cfg = _replace_path(cfg, key.split("."), raw, key, source)
        except ConfigError as exc:
            message = str(exc)
            raise ConfigError(message if message.startswith(f"{source}: ") else f"{source}: {message}") from None
    for key in overrides:
        if key.startswith("spec."):
            # core.AgentSpec has no checks of its own (core knows no config), so its keys are checked here.
            info = key_info(key)
            check_field(key, value_at(cfg, key), info.field, info.hint, source=source)
    return cfg


def _replace_path(obj: Any, parts: list[str], raw: Any, key: str, source: str) -> Any:
    name = parts[0]
    if len(parts) > 1:
        return dataclasses.replace(obj, **{name: _replace_path(getattr(obj, name), parts[1:], raw, key, source)})
    hint = type_hints(type(obj))[name]
    return dataclasses.replace(obj, **{name: _coerce(raw, hint, key, source)})


def _coerce(raw: Any, hint: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(hint)
    if origin is Literal:
        choices = typing.get_args(hint)
        if raw in choices:
            return raw
        raise ConfigError(f"{source}: '{key}' must be one of {', '.join(map(str, choices))}; got {raw!r}")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if raw is None or (isinstance(raw, str) and raw.lower() in ("none", "null", "")):
            return None
        return _coerce(raw, args[0], key, source)
    if isinstance(hint, type) and issubclass(hint, Action):
        try:
            return Action(str(raw).lower())
        except ValueError:
            names = ", ".join(a.value for a in Action)
            raise ConfigError(f"{source}: '{key}' must be one of {names}; got {raw!r}") from None
    if hint is bool:
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, str) and raw.lower() in ("1", "true", "yes", "on"):
            return True
        if isinstance(raw, str) and raw.lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{source}: '{key}' must be true or false; got {raw!r}")
    if hint is int:
        if isinstance(raw, bool):
            raise ConfigError(f"{source}: '{key}' must be an integer; got {raw!r}")
        try:
            value = int(raw) if not isinstance(raw, float) or raw.is_integer() else None
        except (TypeError, ValueError):
            value = None
        if value is None:
            raise ConfigError(f"{source}: '{key}' must be an integer; got {raw!r}")
        return value
    if hint is float:
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: '{key}' must be a number; got {raw!r}") from None
        if isinstance(raw, bool) or not math.isfinite(value):
            raise ConfigError(f"{source}: '{key}' must be a finite number; got {raw!r}")
        return value
    if hint is str:
        if not isinstance(raw, str):
            raise ConfigError(f"{source}: '{key}' must be a string; got {raw!r}")
        return raw
    raise ConfigError(f"{source}: '{key}' has a type plugnav cannot parse ({hint!r})")


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Flat dotted overrides from a TOML or JSON file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config file ({exc.strerror})") from None
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            import tomllib

            data = tomllib.loads(text)
    except ValueError as exc:
        raise ConfigError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'}: {exc}") from None
    if not isinstance(data, dict):
        sections = ", ".join(f.name for f in dataclasses.fields(Config))
        raise ConfigError(f"{path}: expected a table of sections ({sections})")
    return flatten(data)


def parse_set_args(items: list[str]) -> dict[str, str]:
    """``["a.b=c", ...]`` -> ``{"a.b": "c"}``."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects key=value (for example run.max_steps=50); got {item!r}")
        out[key.strip()] = value.strip()
    return out


def command_overrides(set_items: list[str], flags: Mapping[str, Any]) -> dict[str, Any]:
    """A command's overrides: its ``--set`` items, then the flags it was given (``None``: not given; flags win)."""
    return {**parse_set_args(set_items), **{k: v for k, v in flags.items() if v is not None}}


def build_config(
    *,
    preset: str | None = None,
    config_file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    base: Config | None = None,
) -> Config:
    """``base`` (default: the defaults), then the preset, then the file, then explicit overrides (later wins)."""
    cfg = base if base is not None else Config()
    if preset:
        if preset not in PRESETS:
            raise ConfigError(f"--preset: unknown preset '{preset}'. Known: {', '.join(PRESETS)}")
        cfg = apply_overrides(cfg, PRESETS[preset], source=f"preset {preset}")
    if config_file:
        cfg = apply_overrides(cfg, load_config_file(config_file), source=str(config_file))
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    return cfg
