"""A tiny OpenAI-style chat server on loopback whose answers a test scripts, and which records every request.

It speaks real HTTP, so the backend's client, timeouts and retries run exactly as against a real server.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

Reply = tuple[int, dict[str, Any]]  # HTTP status, JSON body


@dataclass
class Recorded:
    """What the stub saw: request bodies and headers, arrival times, the most requests in flight at once."""

    bodies: list[dict[str, Any]] = field(default_factory=list)
    headers: list[dict[str, str]] = field(default_factory=list)
    times: list[float] = field(default_factory=list)  # time.monotonic() at arrival
    in_flight: int = 0
    max_in_flight: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


def chat_reply(text: str, prompt_tokens: int = 11, completion_tokens: int = 7) -> Reply:
    """A 200 chat completion carrying ``text`` and usage counts."""
    body = {
        "id": "chatcmpl-stub",
        "object": "chat.completion",
        "created": 0,
        "model": "stub",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }
    return 200, body


def error_reply(status: int, message: str) -> Reply:
    return status, {"error": {"message": message, "type": "stub_error", "code": status}}


@dataclass
class StubServer:
    base_url: str  # ends in /v1
    recorded: Recorded


@contextmanager
def stub_server(answer: Callable[[dict[str, Any]], Reply], *, delay_s: float = 0.0) -> Iterator[StubServer]:
    """Serve ``answer(body)`` for every POST, after ``delay_s`` (to make requests overlap or time out)."""
    recorded = Recorded()

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:
            length = int(self.headers.get("Content-Length", 0))
            body = json.loads(self.rfile.read(length) or b"{}")
            with recorded.lock:
                recorded.bodies.append(body)
                recorded.headers.append({k.lower(): v for k, v in self.headers.items()})
                recorded.times.append(time.monotonic())
                recorded.in_flight += 1
                recorded.max_in_flight = max(recorded.max_in_flight, recorded.in_flight)
            try:
                time.sleep(delay_s)
                status, payload = answer(body)
                data = json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)
            except (BrokenPipeError, ConnectionResetError):
                pass  # the client gave up (a timeout test)
            finally:
                with recorded.lock:
                    recorded.in_flight -= 1

        def log_message(self, format: str, *args: Any) -> None:
            pass  # keep test output clean

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield StubServer(base_url=f"http://127.0.0.1:{server.server_address[1]}/v1", recorded=recorded)
    finally:
        server.shutdown()
        server.server_close()
