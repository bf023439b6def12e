"""Fixtures the integration tests share."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny random Qwen2.5-VL checkpoint (seed 0), read only by the tests that use it.

    Built in a subprocess through the CLI, as the runs that load it are, so this process never imports
    transformers for it.
    """
    importlib.import_module("transformers")
    out = tmp_path_factory.mktemp("tiny-qwen")
    command = [sys.executable, "-m", "plugnav.cli", "vlm", "make-tiny", "--out", str(out)]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    return out
