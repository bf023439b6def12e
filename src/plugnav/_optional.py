"""The one place that imports optional dependencies and says how to install them."""

from __future__ import annotations

import importlib
from types import ModuleType

from plugnav.errors import MissingDependency

EXTRA_OF_MODULE = {
    "torch": "hf",
    "torchvision": "hf",
    "transformers": "hf",
    "xgrammar": "hf",
    "openai": "serve",
    "ray": "ray",
    "quaternion": "habitat",
    "fastdtw": "habitat",
    "miniworld": "core",
    "pyglet": "core",
    "skfmm": "core",
}


def require(module: str, *, feature: str, hint: str | None = None) -> ModuleType:
    """Import ``module`` or raise ``MissingDependency`` naming the extra (or ``hint``) to install."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if hint is None:
            extra = EXTRA_OF_MODULE.get(module.split(".")[0])
            if extra is None or extra == "core":
                hint = "pip install plugnav  (reinstall: it is a core dependency)"
            else:
                hint = f"pip install 'plugnav[{extra}]'"
        message = f"{feature} needs the Python package '{module}' ({exc}). Install it with: {hint}"
        raise MissingDependency(message) from exc
