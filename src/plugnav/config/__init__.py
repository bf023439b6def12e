"""Configuration: one frozen dataclass per component and per backend, file loading, presets, ``--set a.b=c``.

Every field has a default that works offline on a laptop, and carries its own rules: it is written with
:func:`~plugnav.knobs.knob`, which puts a one-line description and the valid values in the field's metadata::

    max_steps: int = knob(500, "step limit per episode", range=(1, None))         # >= 1
    top_p: float = knob(1.0, "nucleus sampling; 1.0 = off", range=(0.0, 1.0))    # both ends inclusive
    random_seed: int = knob(0, "the random baseline's seed", range=UNBOUNDED)    # any number, said explicitly
    backend: str = knob("house", "the simulator", choices=SIMULATORS)             # a lazy table's names or module:Class
    order: Literal["file", "habitat"] = knob("file", "episode order")            # the Literal's values are the choices

Validation at construction (``sections._Validated``), the error messages, the CLI's flag types
(:func:`key_bounds`) and the generated reference page (``python -m plugnav.config.reference`` writes
``docs/configuration.md``) all read that metadata. A new section is a ``_Validated`` dataclass of knobs in
``sections.py``, a line in ``SECTIONS`` and a field of ``Config``. A configuration file (TOML or JSON) holds the
same nested keys as the dataclasses; unknown keys are errors that list the valid ones, and a renamed key is an
error that names the new one (``RENAMED``).

Modules: ``rules`` (what metadata says is valid), ``sections`` (the dataclasses), ``keys`` (dotted keys),
``presets``, ``overrides`` (files, ``--set``, flags), ``reference`` (the generated page).
"""

from __future__ import annotations

from plugnav.config.keys import (
    CHOICES,
    RENAMED,
    Key,
    config_keys,
    diff_configs,
    flatten,
    key_bounds,
    key_info,
    migrate_keys,
    to_dict,
    valid_keys,
)
from plugnav.config.overrides import (
    apply_overrides,
    build_config,
    command_overrides,
    from_dict,
    load_config_file,
    parse_set_args,
)
from plugnav.config.presets import PRESET_NAMES, PRESETS
from plugnav.config.rules import range_missed
from plugnav.config.sections import (
    SECTIONS,
    AblationConfig,
    AgentConfig,
    Config,
    GraphConfig,
    HFConfig,
    MetricsConfig,
    OpenAIConfig,
    RayConfig,
    RunConfig,
    SimConfig,
    VLMConfig,
    WaypointsConfig,
)
from plugnav.core import Action, AgentSpec
from plugnav.errors import ConfigError
from plugnav.knobs import UNBOUNDED, knob

__all__ = [
    "CHOICES",
    "PRESETS",
    "PRESET_NAMES",
    "RENAMED",
    "SECTIONS",
    "UNBOUNDED",
    "AblationConfig",
    "Action",
    "AgentConfig",
    "AgentSpec",
    "Config",
    "ConfigError",
    "GraphConfig",
    "HFConfig",
    "Key",
    "MetricsConfig",
    "OpenAIConfig",
    "RayConfig",
    "RunConfig",
    "SimConfig",
    "VLMConfig",
    "WaypointsConfig",
    "apply_overrides",
    "build_config",
    "command_overrides",
    "config_keys",
    "diff_configs",
    "flatten",
    "from_dict",
    "key_bounds",
    "key_info",
    "knob",
    "load_config_file",
    "migrate_keys",
    "parse_set_args",
    "range_missed",
    "to_dict",
    "valid_keys",
]
