"""Fixtures shared by every test folder."""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Iterator
from types import ModuleType

import pytest
from hypothesis import settings

from tests.habitat_fake import FAKE_MODULES, FAKES_DIR, forget_fake_modules, pythonpath_with_fakes

# `make mutation` runs the suite once per mutant: with the examples drawn the same way every time (and no
# example database carried from run to run), a mutant's verdict, and so the score, does not depend on luck.
settings.register_profile("mutation", derandomize=True, database=None)
settings.load_profile(os.environ.get("PLUGNAV_HYPOTHESIS_PROFILE", "default"))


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
