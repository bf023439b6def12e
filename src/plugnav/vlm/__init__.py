"""Vision-language model backends behind ``core.VisionLanguageModel``.

The backends are listed in :data:`plugnav.tables.VLM_BACKENDS`. Each backend module imports its heavy
dependencies (torch/transformers/xgrammar, openai) itself, so importing this package costs nothing.
"""

from __future__ import annotations

from plugnav.config import Config
from plugnav.core import VisionLanguageModel
from plugnav.tables import VLM_BACKENDS, resolve


def make_vlm(config: Config) -> VisionLanguageModel:
    """The backend ``config.vlm.backend`` names, built from its configuration.

    Raises:
        ConfigError: unknown backend, or a model that cannot be loaded offline.
        MissingDependency: the backend's extra is not installed.
    """
    return resolve(VLM_BACKENDS, config.vlm.backend, key="vlm.backend").from_config(config)


__all__ = ["make_vlm"]
