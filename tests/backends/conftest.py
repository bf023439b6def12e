"""Fixtures for the VLM backend tests: an in-process model and a real ``transformers serve`` on the tiny checkpoint."""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from pathlib import Path

import pytest

from plugnav.bench.server import Server, serve_checkpoint

SERVER_START_TIMEOUT_S = 240.0  # transformers serve imports FastAPI + torch, loads the model: ~11 s, ~80 s loaded
SERVER_LOG_TAIL = 4000  # characters of the server log attached to a failing server test

_server_log: Path | None = None


HF_TEST_MIN_PIXELS = 224 * 224  # below the checkpoint's 256*28*28: 256x256 frames keep their size (252x252)


@pytest.fixture(scope="session")
def hf_model(tiny_checkpoint: Path):
    """The transformers backend on the tiny checkpoint, with a lower min_pixels than the checkpoint's (faster)."""
    from plugnav.config import HFConfig, VLMConfig
    from plugnav.vlm.hf import HFVisionLanguageModel

    return HFVisionLanguageModel(
        VLMConfig(backend="hf", model=str(tiny_checkpoint)), HFConfig(min_pixels=HF_TEST_MIN_PIXELS)
    )


@pytest.fixture(scope="session")
def tiny_server(tiny_checkpoint: Path) -> Iterator[Server]:
    """``transformers serve <tiny dir>`` on a free loopback port, stopped after the session."""
    global _server_log
    importlib.import_module("fastapi")
    with serve_checkpoint(tiny_checkpoint, continuous_batching=False, start_timeout_s=SERVER_START_TIMEOUT_S) as server:
        _server_log = server.log
        yield server


def _tail(log: Path) -> str:
    return log.read_text(errors="replace")[-SERVER_LOG_TAIL:] if log.exists() else "(no log)"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """Attach the server log to a failing test that used the real server."""
    outcome = yield
    report = outcome.get_result()
    if report.failed and "tiny_server" in getattr(item, "fixturenames", ()) and _server_log is not None:
        report.sections.append(("transformers serve log (tail)", _tail(_server_log)))
