"""The project's given test data: the ``shared`` folder beside the repository, else the copy in tests/data."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COPY_DIR = REPO / "tests" / "data"
MARKER = "metric_vectors.json"  # a folder holding it is a copy of the shared contract


def shared_dir() -> Path | None:
    """``$PLUGNAV_SHARED`` when it is set, else the shared folder beside the repository where it exists.

    Raises:
        FileNotFoundError: ``$PLUGNAV_SHARED`` is set but holds no shared contract (a typo must not
            silently fall back to the copy in tests/data).
    """
    configured = os.environ.get("PLUGNAV_SHARED", "")
    if configured:
        folder = Path(configured)
        if not (folder / MARKER).is_file():
            raise FileNotFoundError(f"PLUGNAV_SHARED={configured!r} has no {MARKER}")
        return folder
    beside = REPO.parent / "shared"
    return beside if (beside / MARKER).is_file() else None


def shared_file(name: str) -> Path:
    folder = shared_dir()
    if folder is not None and (folder / name).is_file():
        return folder / name
    return COPY_DIR / name
