"""Fixtures shared by every test folder: the Hypothesis profile, the tiny checkpoints, the habitat-sim stand-in.

The expensive objects are session fixtures built at most once per test run, also under pytest-xdist: the first
worker to need one builds it in a folder every worker of the run shares, under a file lock, and the others
wait for it and read it. Tests only read them.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

from tests.built_once import built_once
from tests.habitat_fake import FAKE_MODULES, FAKES_DIR, forget_fake_modules, pythonpath_with_fakes
from tests.hypothesis_profiles import load_profile

# Nothing may come from the hub in tests; set before huggingface_hub is imported and reads its constants.
os.environ["HF_HUB_OFFLINE"] = "1"
# Each pytest-xdist worker (and every process it starts) gets its share of the cores for torch's and OpenMP's
# threads: two workers of two threads each on two cores spin-wait for each other (records are the same).
# Set in the workers only: the controller's environment is the workers', and a value it set would stand.
if "PYTEST_XDIST_WORKER" in os.environ:
    _WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT") or "1")
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // _WORKERS)))

# A test run started in the background (nohup, or `&` in a shell without job control) inherits SIGINT ignored,
# and so would every process it starts: the Ctrl-C tests need it delivered, to this process and to those.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

load_profile()


def tiny_checkpoint_once(factory: pytest.TempPathFactory, seed: int) -> Path:
    """The tiny random Qwen2.5-VL checkpoint of ``seed``, built once per test run whatever the workers.

    Built in this process: ``make_tiny_checkpoint`` blocks triton first where Mesa's llvmpipe is loaded.
    """
    from plugnav.vlm.tiny import make_tiny_checkpoint

    return built_once(factory, f"tiny-qwen-seed{seed}", lambda out: make_tiny_checkpoint(out, seed=seed))


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny checkpoint of seed 0 (``plugnav vlm make-tiny``'s default)."""
    return tiny_checkpoint_once(tmp_path_factory, 0)


@pytest.fixture(scope="session")
def tiny_seed2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny checkpoint of seed 2, the one the pinned seed records were made with."""
    return tiny_checkpoint_once(tmp_path_factory, 2)


@pytest.fixture
def fake_habitat_sim(monkeypatch: pytest.MonkeyPatch) -> Iterator[ModuleType]:
    """The habitat-sim stand-in on ``sys.path`` (and ``PYTHONPATH``, for spawned workers) for one test.

    Never skipped: the stand-in needs numpy-quaternion (the ``dev`` extra), and its absence is a failure.
    Also puts ``habitat`` (the habitat-lab stand-in) within reach. A real habitat-sim or habitat-lab
    already imported by another test is set aside for the test and put back after it.
    """
    forget_fake_modules()
    for name in list(sys.modules):  # a real habitat-sim imported by another test steps aside until teardown
        if name.split(".")[0] in FAKE_MODULES:
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.syspath_prepend(str(FAKES_DIR))
    monkeypatch.setenv("PYTHONPATH", pythonpath_with_fakes())
    module = importlib.import_module("habitat_sim")
    assert str(FAKES_DIR) in str(module.__file__), f"habitat_sim came from {module.__file__}, not the stand-in"
    try:
        yield module
    finally:
        for simulator in list(getattr(module, "_alive", [])):
            simulator.close()
        forget_fake_modules()
        if str(FAKES_DIR) in sys.path:
            sys.path.remove(str(FAKES_DIR))
