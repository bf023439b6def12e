"""``transformers serve`` as a subprocess on a free loopback port, for the server part of ``plugnav bench``."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from plugnav.errors import MissingDependency, PlugnavError

START_TIMEOUT_S = 180.0  # imports FastAPI + torch and loads the model: ~10-25 s on a busy 2-core machine
STOP_TIMEOUT_S = 10.0  # after SIGTERM, then SIGKILL
LOG_TAIL_CHARS = 3000  # of the server log, in error messages
# What transformers 5 logs when it will not batch a model (only text-only LLMs get continuous batching).
NO_BATCHING_LINE = "Falling back to sequential generation"


@dataclass(frozen=True)
class Server:
    base_url: str  # ends in /v1
    model: str  # the name requests use: the checkpoint folder
    log: Path

    def batches(self) -> bool:
        """False once the server logged that it generates requests one after another."""
        return NO_BATCHING_LINE not in self.log.read_text(errors="replace")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on at the time of asking."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextlib.contextmanager
def serve_checkpoint(
    checkpoint: str | Path, *, continuous_batching: bool = True, start_timeout_s: float = START_TIMEOUT_S
) -> Iterator[Server]:
    """Run ``transformers serve CHECKPOINT [--continuous-batching]`` on loopback until the block ends.

    Raises:
        MissingDependency: the ``transformers`` command is not installed.
        PlugnavError: the server exited or did not answer ``/health`` in time (with the log's tail).
    """
    executable = shutil.which("transformers", path=str(Path(sys.executable).parent)) or shutil.which("transformers")
    if executable is None:
        raise MissingDependency("the server benchmark needs the `transformers` command: pip install 'plugnav[serve]'")
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="plugnav-serve-") as scratch:
        log = Path(scratch) / "transformers-serve.log"
        command = [executable, "serve", str(checkpoint), "--host", "127.0.0.1", "--port", str(port), "--device", "cpu"]
        if continuous_batching:
            command.append("--continuous-batching")
        with log.open("wb") as out:
            process = subprocess.Popen(
                command, stdout=out, stderr=subprocess.STDOUT, env={**os.environ, "HF_HUB_OFFLINE": "1"}
            )
        try:
            _wait_healthy(f"http://127.0.0.1:{port}/health", process, log, start_timeout_s)
            yield Server(base_url=f"http://127.0.0.1:{port}/v1", model=str(checkpoint), log=log)
        finally:
            process.terminate()
            try:
                process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def _wait_healthy(url: str, process: subprocess.Popen, log: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise PlugnavError(f"transformers serve exited with status {process.returncode}:\n{_tail(log)}")
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                if response.status == 200:
                    return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            pass
        time.sleep(0.25)
    raise PlugnavError(f"transformers serve did not answer {url} within {timeout_s:g} s:\n{_tail(log)}")


def _tail(log: Path) -> str:
    return log.read_text(errors="replace")[-LOG_TAIL_CHARS:] if log.exists() else "(no log)"
