"""Watching a running server for the benchmark: its model list, and the requests its metrics say run at once."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from plugnav.bench.server import RunningPeak, free_port, running_requests, served_model
from plugnav.errors import ConfigError

SHUTDOWN_POLL_S = 0.02  # how often the serving loop looks for shutdown (the default 0.5 s is waited out at every stop)
VLLM_PAGE = """# HELP vllm:num_requests_running Number of requests in model execution batches.
# TYPE vllm:num_requests_running gauge
vllm:num_requests_running{engine="0",model_name="tiny"} 3.0
vllm:num_requests_running{engine="1",model_name="tiny"} 2.0
vllm:num_requests_waiting{engine="0",model_name="tiny"} 7.0
"""


@contextmanager
def get_server(pages: Callable[[str], tuple[int, str]]) -> Iterator[str]:
    """Serve ``pages(path) -> (status, body)`` for GETs on loopback; yields the base URL (``.../v1``)."""

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            status, body = pages(self.path)
            data = body.encode()
            self.send_response(status)
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *args: object) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": SHUTDOWN_POLL_S}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/v1"
    finally:
        server.shutdown()
        server.server_close()


def test_running_requests_adds_up_engines_and_knows_sglang() -> None:
    assert running_requests(VLLM_PAGE) == 5
    assert running_requests("sglang:num_running_reqs 4\n") == 4
    assert running_requests("# only comments\nother_metric 3\n") is None
    assert running_requests("") is None


def test_served_model_is_the_first_listed() -> None:
    models = json.dumps({"object": "list", "data": [{"id": "Qwen/Qwen2.5-VL-7B-Instruct"}, {"id": "other"}]})
    with get_server(lambda path: (200, models) if path == "/v1/models" else (404, "")) as url:
        assert served_model(url) == "Qwen/Qwen2.5-VL-7B-Instruct"
    for page in (json.dumps({"data": []}), "[1, 2]", json.dumps({"data": ["name"]})):
        with get_server(lambda path, page=page: (200, page)) as url, pytest.raises(ConfigError, match="no model"):
            served_model(url)


def test_served_model_names_the_url_it_cannot_reach() -> None:
    url = f"http://127.0.0.1:{free_port()}/v1"
    with pytest.raises(ConfigError, match=f"{url}/models"):
        served_model(url, timeout_s=2.0)


def test_running_peak_keeps_the_most_requests_seen_at_once() -> None:
    counts = iter([0, 3, 8, 2])
    last = [0]

    def page(path: str) -> tuple[int, str]:
        assert path == "/metrics"  # the server root, not under /v1
        last[0] = next(counts, last[0])
        return 200, f'vllm:num_requests_running{{engine="0"}} {last[0]}.0\n'

    with get_server(page) as url, RunningPeak(url, poll_s=0.01) as peak:
        deadline = time.monotonic() + 10.0
        while peak.peak != 8 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert peak.peak == 8


def test_running_peak_keeps_polling_through_failed_reads() -> None:
    replies = iter([(500, "busy"), (200, "vllm:num_requests_running 2\n"), (503, "")])

    def page(path: str) -> tuple[int, str]:
        return next(replies, (200, "vllm:num_requests_running 6\n"))

    with get_server(page) as url, RunningPeak(url, poll_s=0.01) as peak:
        deadline = time.monotonic() + 10.0
        while peak.peak != 6 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert peak.peak == 6 and peak.failed_polls == 2


def test_running_requests_skips_values_it_cannot_use() -> None:
    assert running_requests("vllm:num_requests_running NaN\nvllm:num_requests_running 3\n") == 3
    assert running_requests("vllm:num_requests_running abc\n") is None


def test_running_peak_is_none_without_a_metrics_page() -> None:
    with get_server(lambda path: (404, "not found")) as url, RunningPeak(url, poll_s=0.01) as peak:
        time.sleep(0.1)
    assert peak.peak is None
