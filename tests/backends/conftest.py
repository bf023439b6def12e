"""Fixtures for the VLM backend tests: the tiny checkpoint, an in-process model, a real ``transformers serve``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from vlm_stub_server import free_port

# Nothing may come from the hub in tests; set before huggingface_hub is imported and reads its constants.
os.environ["HF_HUB_OFFLINE"] = "1"

SERVER_START_TIMEOUT_S = 240.0  # transformers serve imports FastAPI + torch, loads the model: ~11 s, ~80 s loaded
SERVER_LOG_TAIL = 4000  # characters of the server log attached to a failing server test

_server_log: Path | None = None


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny random Qwen2.5-VL checkpoint, built once per session (seed 0)."""
    pytest.importorskip("transformers")
    from plugnav.vlm.tiny import make_tiny_checkpoint

    return make_tiny_checkpoint(tmp_path_factory.mktemp("tiny-qwen2.5-vl"), seed=0)


HF_TEST_MIN_PIXELS = 224 * 224  # below the checkpoint's 256*28*28: 256x256 frames keep their size (252x252)


@pytest.fixture(scope="session")
def hf_model(tiny_checkpoint: Path):
    """The transformers backend on the tiny checkpoint, with a lower min_pixels than the checkpoint's (faster)."""
    from plugnav.config import VLMConfig
    from plugnav.vlm.hf import HFVisionLanguageModel

    return HFVisionLanguageModel(VLMConfig(backend="hf", model=str(tiny_checkpoint), min_pixels=HF_TEST_MIN_PIXELS))


@dataclass(frozen=True)
class ServedModel:
    base_url: str  # ends in /v1
    model: str  # the name requests must use: the checkpoint folder
    log: Path


@pytest.fixture(scope="session")
def tiny_server(tiny_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServedModel]:
    """``transformers serve <tiny dir>`` on a free loopback port, stopped after the session."""
    global _server_log
    pytest.importorskip("fastapi")
    executable = shutil.which("transformers", path=str(Path(sys.executable).parent)) or shutil.which("transformers")
    if executable is None:
        pytest.fail("the `transformers` command is not installed (pip install 'transformers[serving]')")
    port = free_port()
    log = tmp_path_factory.mktemp("serve") / "transformers-serve.log"
    _server_log = log
    with log.open("wb") as out:
        process = subprocess.Popen(
            [executable, "serve", str(tiny_checkpoint), "--host", "127.0.0.1", "--port", str(port), "--device", "cpu"],
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, "HF_HUB_OFFLINE": "1"},
        )
    try:
        _wait_healthy(f"http://127.0.0.1:{port}/health", process, log)
        yield ServedModel(base_url=f"http://127.0.0.1:{port}/v1", model=str(tiny_checkpoint), log=log)
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _wait_healthy(url: str, process: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + SERVER_START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            pytest.fail(f"transformers serve exited with {process.returncode}:\n{_tail(log)}")
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                if response.status == 200:
                    return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            pass
        time.sleep(0.25)
    pytest.fail(f"transformers serve did not answer {url} within {SERVER_START_TIMEOUT_S:g} s:\n{_tail(log)}")


def _tail(log: Path) -> str:
    return log.read_text(errors="replace")[-SERVER_LOG_TAIL:] if log.exists() else "(no log)"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """Attach the server log to a failing test that used the real server."""
    outcome = yield
    report = outcome.get_result()
    if report.failed and "tiny_server" in getattr(item, "fixturenames", ()) and _server_log is not None:
        report.sections.append(("transformers serve log (tail)", _tail(_server_log)))
