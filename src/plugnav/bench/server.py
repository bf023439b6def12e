"""The server part of ``plugnav bench``: ``transformers serve`` as a subprocess on a free loopback port, or a
server already running (vLLM, SGLang, ...), watched through its Prometheus metrics.
"""

from __future__ import annotations

import contextlib
import http.client
import json
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from plugnav.errors import ConfigError, MissingDependency, PlugnavError

START_TIMEOUT_S = 180.0  # imports FastAPI + torch and loads the model: ~10-25 s on a busy 2-core machine
STOP_TIMEOUT_S = 10.0  # after SIGTERM, then SIGKILL
LOG_TAIL_CHARS = 3000  # of the server log, in error messages
# What transformers 5 logs when it will not batch a model (only text-only LLMs get continuous batching).
NO_BATCHING_LINE = "Falling back to sequential generation"
METRICS_POLL_S = 0.05  # how often /metrics is read while a running server is measured
METRICS_TIMEOUT_S = 5.0  # per read; a CPU-bound server answers slowly while it generates
# vLLM's gauge of the requests in its running batch (SGLang: sglang:num_running_reqs).
RUNNING_GAUGES = ("vllm:num_requests_running", "sglang:num_running_reqs")
_GAUGE_LINE = re.compile(r"^(?P<name>[A-Za-z_:][A-Za-z0-9_:]*)(?:\{[^}]*\})?\s+(?P<value>\S+)")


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


def served_model(base_url: str, *, timeout_s: float = 10.0) -> str:
    """The first model a running OpenAI-compatible server lists at ``BASE_URL/models``.

    Raises:
        ConfigError: the server cannot be reached, or lists no model.
    """
    url = base_url.rstrip("/") + "/models"
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as response:
            page = json.loads(response.read().decode("utf-8"))
    except (urllib.error.URLError, ConnectionError, TimeoutError, ValueError) as exc:
        raise ConfigError(
            f"bench --server-url: cannot list the models at {url} ({exc}); name one with --server-model"
        ) from None
    listed = page.get("data") if isinstance(page, dict) else None
    if not isinstance(listed, list) or not listed or not isinstance(listed[0], dict) or "id" not in listed[0]:
        raise ConfigError(f"bench --server-url: {url} lists no model; name one with --server-model")
    return str(listed[0]["id"])


def running_requests(metrics_text: str) -> int | None:
    """Requests in the running batch, from a Prometheus text page; ``None`` when it has no known gauge."""
    total: float | None = None
    for line in metrics_text.splitlines():
        match = _GAUGE_LINE.match(line)
        if match and match["name"] in RUNNING_GAUGES:
            try:
                value = float(match["value"])
            except ValueError:
                continue
            if math.isfinite(value):
                total = (total or 0.0) + value  # one sample per engine or label set
    return None if total is None else round(total)


class RunningPeak:
    """Polls a running server's ``/metrics`` in a thread and keeps the most requests it saw running at once.

    ``peak`` stays ``None`` when the server exposes no known running-requests gauge (or no ``/metrics``). A
    failed read (a busy server can be slow to answer) is retried at the next poll; ``failed_polls`` counts them.
    """

    def __init__(self, base_url: str, *, poll_s: float = METRICS_POLL_S) -> None:
        root = base_url.rstrip("/")
        self.url = (root[: -len("/v1")] if root.endswith("/v1") else root) + "/metrics"
        self.poll_s = poll_s
        self.peak: int | None = None
        self.failed_polls = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="plugnav-metrics", daemon=True)

    def __enter__(self) -> RunningPeak:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _poll(self) -> None:
        answered = False
        while not self._stop.is_set():
            try:
                with urllib.request.urlopen(self.url, timeout=METRICS_TIMEOUT_S) as response:
                    running = running_requests(response.read().decode("utf-8", errors="replace"))
                answered = True
            except urllib.error.HTTPError as exc:
                if exc.code == 404 and not answered:
                    return  # no metrics page: nothing to watch
                self.failed_polls += 1
                running = None
            except (urllib.error.URLError, OSError, http.client.HTTPException):
                self.failed_polls += 1
                running = None
            if running is not None:
                self.peak = running if self.peak is None else max(self.peak, running)
            self._stop.wait(self.poll_s)
