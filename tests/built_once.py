"""Expensive test inputs built once per test run, also under pytest-xdist, in a folder every worker shares.

The first worker to need one builds it under a file lock; the others wait for it and read it.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from filelock import FileLock

BUILT_SUFFIX = ".built"  # a file beside the folder, written last: without it the build died half-way


def shared_build_dir(factory: pytest.TempPathFactory) -> Path:
    """A folder shared by all workers of this test run (the run's own base folder without xdist)."""
    base = factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def built_once(factory: pytest.TempPathFactory, name: str, build: Callable[[Path], object]) -> Path:
    """``build(folder)`` once per test run whatever the workers, into a folder every worker shares.

    For the fixtures tests only read (or write beside, under names of their own). A build that died half-way
    (no marker beside the folder) is thrown away and made again.
    """
    out = shared_build_dir(factory) / name
    built = out.with_name(out.name + BUILT_SUFFIX)
    with FileLock(f"{out}.lock"):
        if not built.exists():
            shutil.rmtree(out, ignore_errors=True)
            build(out)
            built.touch()
    return out
