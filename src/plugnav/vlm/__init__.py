"""Vision-language model backends behind ``core.VisionLanguageModel``.

``make_vlm`` is the one place that picks a backend class. Each backend module imports its heavy dependencies
(torch/transformers/xgrammar, openai) itself, so importing this package costs nothing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from plugnav.config import VLMConfig
from plugnav.errors import ConfigError

if TYPE_CHECKING:
    from plugnav.vlm.hf import HFVisionLanguageModel
    from plugnav.vlm.openai_compat import OpenAIVisionLanguageModel


def make_vlm(config: VLMConfig) -> HFVisionLanguageModel | OpenAIVisionLanguageModel:
    """The backend ``config.backend`` names: ``hf`` (in-process transformers) or ``openai`` (a server).

    Both have ``prefers_visual_input`` (``"video"`` / ``"images"``) for resolving ``agent.visual_input = auto``.

    Raises:
        ConfigError: unknown backend, or a model that cannot be loaded offline.
        MissingDependency: the backend's extra is not installed.
    """
    if config.backend == "hf":
        from plugnav.vlm.hf import HFVisionLanguageModel

        return HFVisionLanguageModel(config)
    if config.backend == "openai":
        from plugnav.vlm.openai_compat import OpenAIVisionLanguageModel

        return OpenAIVisionLanguageModel(config)
    raise ConfigError(f"vlm.backend: unknown backend {config.backend!r}. Known: hf, openai")


__all__ = ["make_vlm"]
