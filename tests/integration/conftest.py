"""Fixtures the integration tests share."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest


def _make_tiny(factory: pytest.TempPathFactory, name: str, seed: int) -> Path:
    """A tiny random Qwen2.5-VL checkpoint, built in a subprocess through the CLI as the runs that load it are,
    so this process never imports transformers for it. The tests only read it."""
    importlib.import_module("transformers")
    out = factory.mktemp(name)
    command = [sys.executable, "-m", "plugnav.cli", "vlm", "make-tiny", "--out", str(out), "--seed", str(seed)]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    return out


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny checkpoint of seed 0."""
    return _make_tiny(tmp_path_factory, "tiny-qwen", 0)


@pytest.fixture(scope="session")
def tiny_seed2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny checkpoint of seed 2, the one the pinned seed records were made with."""
    return _make_tiny(tmp_path_factory, "tiny-seed2", 2)
