"""The project's given test data: ``../shared/`` beside the repository (the contract), else the copy in tests/data/."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COPY_DIR = REPO / "tests" / "data"


def shared_dir() -> Path | None:
    """The shared folder beside the repository, or ``$PLUGNAV_SHARED``, where it exists."""
    for folder in (Path(os.environ.get("PLUGNAV_SHARED", "")), REPO.parent / "shared"):
        if str(folder) and (folder / "metric_vectors.json").is_file():
            return folder
    return None


def shared_file(name: str) -> Path:
    folder = shared_dir()
    if folder is not None and (folder / name).is_file():
        return folder / name
    return COPY_DIR / name
