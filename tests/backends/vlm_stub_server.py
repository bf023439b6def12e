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

SHUTDOWN_POLL_S = 0.02  # how often the serving loop looks for shutdown (the default 0.5 s is waited out at every stop)
Reply = tuple[int, dict[str, Any]]  # HTTP status, JSON body


@dataclass(frozen=True)
class RawReply:
    """A reply written byte for byte: any body, a Content-Length that may promise more, a body sent slowly."""

    body: bytes
    status: int = 200
    content_length: int | None = None  # None = len(body); larger = the connection closes before the body is complete
    drip_s: float = 0.0  # wait between chunks of drip_bytes (a body that keeps arriving)
    drip_bytes: int = 1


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
def stub_server(answer: Callable[[dict[str, Any]], Reply | RawReply], *, delay_s: float = 0.0) -> Iterator[StubServer]:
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
            counted = True
            try:
                time.sleep(delay_s)
                reply = answer(body)
                raw = reply if isinstance(reply, RawReply) else RawReply(json.dumps(reply[1]).encode(), reply[0])
                # Counted out before the reply goes: a client that has read it may send its next request at
                # once, and that one must not overlap this one in the count.
                with recorded.lock:
                    recorded.in_flight -= 1
                counted = False
                self.send_response(raw.status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(raw.content_length or len(raw.body)))
                self.end_headers()
                if raw.drip_s <= 0:
                    self.wfile.write(raw.body)
                    return
                for start in range(0, len(raw.body), raw.drip_bytes):
                    self.wfile.write(raw.body[start : start + raw.drip_bytes])
                    self.wfile.flush()
                    time.sleep(raw.drip_s)
            except (BrokenPipeError, ConnectionResetError):
                pass  # the client gave up (a timeout test)
            finally:
                if counted:
                    with recorded.lock:
                        recorded.in_flight -= 1

        def log_message(self, format: str, *args: Any) -> None:
            pass  # keep test output clean

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": SHUTDOWN_POLL_S}, daemon=True)
    thread.start()
    try:
        yield StubServer(base_url=f"http://127.0.0.1:{server.server_address[1]}/v1", recorded=recorded)
    finally:
        server.shutdown()
        server.server_close()
