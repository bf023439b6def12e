"""Configurations as the version before the renames in ``plugnav.config.RENAMED`` wrote them."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from plugnav.config import RENAMED, flatten


def with_old_key_names(nested: Mapping[str, Any]) -> dict[str, Any]:
    """``nested`` with every renamed key under its old name (``openai.base_url`` -> ``vlm.base_url``)."""
    old_name = {new: old for old, new in RENAMED.items()}
    out: dict[str, Any] = {}
    for key, value in flatten(nested).items():
        section, name = old_name.get(key, key).split(".")
        out.setdefault(section, {})[name] = value
    return out


def save_with_old_key_names(run_dir: Path, **changes: Any) -> dict[str, Any]:
    """Rewrite a run folder's ``config.json`` with the old key names, plus ``changes`` (old dotted key: value)."""
    path = Path(run_dir) / "config.json"
    document = json.loads(path.read_text(encoding="utf-8"))
    old = with_old_key_names(document["config"])
    for key, value in changes.items():
        section, name = key.split(".")
        old[section][name] = value
    path.write_text(json.dumps({**document, "config": old}), encoding="utf-8")
    return old
