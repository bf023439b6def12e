"""The OpenAI-compatible backend against a scripted loopback server: payloads, retries, degrading, concurrency."""

from __future__ import annotations

import base64
import importlib
import io
import logging
import time

import numpy as np
import pytest
from PIL import Image
from tests.backends.vlm_stub_server import chat_reply, error_reply, stub_server

from plugnav.bench.server import free_port
from plugnav.config import Config, OpenAIConfig, VLMConfig
from plugnav.core import GenerationSettings, ImagePart, Message, VideoPart
from plugnav.errors import ConfigError, PlugnavError

# One xdist worker runs the stub-server tests: their timing assertions (timeouts, retries) need a core.
pytestmark = [pytest.mark.server, pytest.mark.xdist_group("stub-server")]

importlib.import_module("openai")

SCHEMA = {
    "type": "object",
    "properties": {"action": {"enum": ["move_forward", "turn_left", "turn_right", "stop"]}, "reflection": {}},
    "required": ["action", "reflection"],
}
BACKOFF_S = 0.02  # first retry wait in these tests


def _model(base_url: str, **overrides):
    from plugnav.vlm.openai_compat import OpenAIVisionLanguageModel

    fields = {"base_url": base_url, "retry_backoff_s": BACKOFF_S}
    return OpenAIVisionLanguageModel(
        VLMConfig(backend="openai", model="stub-model"), OpenAIConfig(**fields, **overrides)
    )


def _frames(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Two smooth (48, 64, 3) frames (JPEG keeps smooth images close), different for each seed."""
    y, x = np.mgrid[0:48, 0:64]
    return tuple(  # type: ignore[return-value]
        np.stack([(x * 4 + 10 * seed + k) % 256, y * 5, np.full_like(x, 40 * k)], axis=-1).astype(np.uint8)
        for k in range(2)
    )


def _conversation(visual: str = "images", frames: tuple[np.ndarray, ...] | None = None) -> list[Message]:
    frames = frames or _frames()
    parts = (VideoPart(frames),) if visual == "video" else tuple(ImagePart(f) for f in frames)
    return [Message("system", ("You navigate.",)), Message("user", ("Go to the door.", *parts))]


def _decode_jpeg(b64: str) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(b64))))


def _structured(body: dict) -> bool:
    return "response_format" in body or "structured_outputs" in body


def test_images_request_shape_usage_and_key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PLUGNAV_TEST_KEY", "sk-test-secret")
    with stub_server(lambda body: chat_reply('{"action": "stop"}', 123, 9)) as stub:
        model = _model(stub.base_url, api_key_env="PLUGNAV_TEST_KEY", jpeg_quality=95)
        (completion,) = model.generate([_conversation()], GenerationSettings(max_new_tokens=17, temperature=0.0))
        model.close()
    assert (completion.text, completion.prompt_tokens, completion.completion_tokens) == ('{"action": "stop"}', 123, 9)
    assert completion.latency_s > 0
    (body,) = stub.recorded.bodies
    assert stub.recorded.headers[0]["authorization"] == "Bearer sk-test-secret"
    assert "sk-test-secret" not in repr(vars(model))
    assert body["model"] == "stub-model" and body["max_tokens"] == 17 and body["temperature"] == 0.0
    assert "top_p" not in body and not _structured(body)
    system, user = body["messages"]
    assert system == {"role": "system", "content": "You navigate."}
    assert user["content"][0] == {"type": "text", "text": "Go to the door."}
    for part, frame in zip(user["content"][1:], _frames(), strict=True):
        assert part["type"] == "image_url"
        prefix, b64 = part["image_url"]["url"].split(",", 1)
        assert prefix == "data:image/jpeg;base64"
        decoded = _decode_jpeg(b64)
        assert decoded.shape == frame.shape
        assert np.abs(decoded.astype(int) - frame.astype(int)).mean() < 4  # JPEG is lossy, but close on smooth images


def test_missing_key_sends_a_dummy(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PLUGNAV_TEST_KEY", raising=False)
    with stub_server(lambda body: chat_reply("ok")) as stub:
        _model(stub.base_url, api_key_env="PLUGNAV_TEST_KEY").generate(
            [_conversation()], GenerationSettings(max_new_tokens=4, temperature=0.5)
        )
    assert stub.recorded.headers[0]["authorization"] == "Bearer EMPTY"
    assert stub.recorded.bodies[0]["temperature"] == 0.5 and stub.recorded.bodies[0]["top_p"] == 1.0


def test_video_part_is_one_video_url_with_every_frame(monkeypatch: pytest.MonkeyPatch) -> None:
    from plugnav.vlm import openai_compat

    encodes = []
    real = openai_compat.encode_jpeg_base64
    monkeypatch.setattr(openai_compat, "encode_jpeg_base64", lambda f, q: encodes.append(1) or real(f, q))
    frames = _frames(3)
    # Two conversations share their frames (as consecutive steps' history does): each frame is encoded once.
    batch = [_conversation("video", frames), _conversation("images", frames)]
    with stub_server(lambda body: chat_reply("ok")) as stub:
        _model(stub.base_url).generate(batch, GenerationSettings(max_new_tokens=4, temperature=0.0))
    assert len(encodes) == 2
    video_body = next(b for b in stub.recorded.bodies if b["messages"][1]["content"][1]["type"] == "video_url")
    parts = video_body["messages"][1]["content"]
    assert len(parts) == 2
    url = parts[1]["video_url"]["url"]
    assert url.startswith("data:video/jpeg;base64,")
    chunks = url.removeprefix("data:video/jpeg;base64,").split(",")
    assert len(chunks) == 2
    assert [_decode_jpeg(c).shape for c in chunks] == [f.shape for f in frames]


def test_structured_output_request_forms() -> None:
    with stub_server(lambda body: chat_reply("{}")) as stub:
        _model(stub.base_url).generate(
            [_conversation()], GenerationSettings(max_new_tokens=8, temperature=0.0, json_schema=SCHEMA)
        )
        _model(stub.base_url, structured_output_style="vllm").generate(
            [_conversation()], GenerationSettings(max_new_tokens=8, temperature=0.0, json_schema=SCHEMA)
        )
        _model(stub.base_url, structured_output_style="none").generate(
            [_conversation()], GenerationSettings(max_new_tokens=8, temperature=0.0, json_schema=SCHEMA)
        )
    openai_style, vllm_style, none_style = stub.recorded.bodies
    assert openai_style["response_format"] == {
        "type": "json_schema",
        "json_schema": {"name": "nav_decision", "schema": SCHEMA, "strict": True},
    }
    assert "structured_outputs" not in openai_style
    assert vllm_style["structured_outputs"] == {"json": SCHEMA}  # extra_body keys land at the top level
    assert "response_format" not in vllm_style
    assert not _structured(none_style)


@pytest.mark.parametrize("status", [400, 422])
def test_server_rejecting_structured_output_degrades_with_one_warning(
    status: int, caplog: pytest.LogCaptureFixture
) -> None:
    def answer(body: dict):
        return error_reply(status, "unknown field response_format") if _structured(body) else chat_reply("plain")

    with stub_server(answer) as stub, caplog.at_level(logging.WARNING, logger="plugnav.vlm.openai_compat"):
        model = _model(stub.base_url, concurrency=4)
        first = model.generate(
            [_conversation()] * 4, GenerationSettings(max_new_tokens=8, temperature=0.0, json_schema=SCHEMA)
        )
        second = model.generate(
            [_conversation()] * 2, GenerationSettings(max_new_tokens=8, temperature=0.0, json_schema=SCHEMA)
        )
    assert [c.text for c in first + second] == ["plain"] * 6
    assert model.structured_output_degraded is True
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and str(status) in warnings[0].getMessage()
    assert "EMPTY" not in warnings[0].getMessage()
    later = stub.recorded.bodies[-2:]  # after degrading, the schema is not sent any more
    assert not any(_structured(b) for b in later)


def test_other_4xx_is_not_retried_and_names_url_and_status() -> None:
    with stub_server(lambda body: error_reply(404, "model stub-model not found")) as stub:
        model = _model(stub.base_url, max_retries=3)
        with pytest.raises(PlugnavError) as info:
            model.generate([_conversation()], GenerationSettings(max_new_tokens=8, temperature=0.0))
    assert len(stub.recorded.bodies) == 1
    message = str(info.value)
    assert stub.base_url in message and "404" in message and "not found" in message


def test_structured_request_failing_for_another_reason_is_reported() -> None:
    with stub_server(lambda body: error_reply(400, "too many images")) as stub:
        model = _model(stub.base_url)
        with pytest.raises(PlugnavError, match="400: too many images"):
            model.generate([_conversation()], GenerationSettings(max_new_tokens=8, temperature=0.0, json_schema=SCHEMA))
    assert len(stub.recorded.bodies) == 2  # with the schema, then without it
    assert model.structured_output_degraded is False


@pytest.mark.parametrize("status", [429, 500, 503])
def test_5xx_and_429_are_retried_with_growing_backoff_then_reported(status: int) -> None:
    with stub_server(lambda body: error_reply(status, "overloaded")) as stub:
        model = _model(stub.base_url, max_retries=3)
        with pytest.raises(PlugnavError) as info:
            model.generate([_conversation()], GenerationSettings(max_new_tokens=8, temperature=0.0))
    times = stub.recorded.times
    assert len(times) == 4  # 1 try + 3 retries
    gaps = np.diff(times)
    for i, gap in enumerate(gaps):
        assert gap >= BACKOFF_S * 2**i  # exponential: 0.02, 0.04, 0.08 s at least (plus jitter)
    message = str(info.value)
    assert stub.base_url in message and "4 tries" in message and f"HTTP {status}" in message


def test_transient_5xx_recovers() -> None:
    calls = []

    def answer(body: dict):
        calls.append(1)
        return error_reply(502, "bad gateway") if len(calls) < 3 else chat_reply("recovered")

    with stub_server(answer) as stub:
        (completion,) = _model(stub.base_url, max_retries=3).generate(
            [_conversation()], GenerationSettings(max_new_tokens=8, temperature=0)
        )
    assert completion.text == "recovered" and len(stub.recorded.bodies) == 3


def test_timeout_is_retried_then_reported() -> None:
    answer_after_s = 5.0  # the stub answers far later than the client waits
    with stub_server(lambda body: chat_reply("late"), delay_s=answer_after_s) as stub:
        model = _model(stub.base_url, timeout_s=0.2, max_retries=2)
        with pytest.raises(PlugnavError) as info:
            model.generate([_conversation()], GenerationSettings(max_new_tokens=8, temperature=0.0))
    assert len(stub.recorded.bodies) == 3  # three tries, each given up after the 0.2 s timeout
    assert "timed out after 0.2 s" in str(info.value) and stub.base_url in str(info.value)


def test_connection_refused_is_retried_then_reported() -> None:
    url = f"http://127.0.0.1:{free_port()}/v1"
    model = _model(url, max_retries=2)
    start = time.monotonic()
    with pytest.raises(PlugnavError) as info:
        model.generate([_conversation()], GenerationSettings(max_new_tokens=8, temperature=0.0))
    assert time.monotonic() - start >= BACKOFF_S * (1 + 2)
    message = str(info.value)
    assert url in message and "3 tries" in message and "connection failed" in message


def test_batch_runs_concurrently_up_to_the_limit() -> None:
    delay_s = 0.6  # long enough that all six requests of a batch overlap, even on a loaded machine
    with stub_server(lambda body: chat_reply(body["messages"][0]["content"][0]["text"]), delay_s=delay_s) as stub:
        batch = [[Message("user", (f"request {i}", ImagePart(_frames(i)[0])))] for i in range(6)]
        wide = _model(stub.base_url, concurrency=8)
        completions = wide.generate(batch, GenerationSettings(max_new_tokens=4, temperature=0.0))
        assert [c.text for c in completions] == [f"request {i}" for i in range(6)]  # batch order kept
        assert stub.recorded.max_in_flight == 6  # all six at once, not one after another
        assert stub.recorded.in_flight == 0  # each request was counted out before its reply went
        stub.recorded.max_in_flight = 0
        _model(stub.base_url, concurrency=2).generate(batch, GenerationSettings(max_new_tokens=4, temperature=0.0))
        assert stub.recorded.max_in_flight == 2


def test_base_url_list_is_round_robin() -> None:
    with stub_server(lambda body: chat_reply("a")) as a, stub_server(lambda body: chat_reply("b")) as b:
        model = _model(f"{a.base_url}, {b.base_url}")
        texts = [
            c.text for c in model.generate([_conversation()] * 4, GenerationSettings(max_new_tokens=4, temperature=0.0))
        ]
    assert sorted(texts) == ["a", "a", "b", "b"]
    assert len(a.recorded.bodies) == len(b.recorded.bodies) == 2


def test_make_vlm_builds_the_openai_backend_without_connecting() -> None:
    from plugnav.vlm import make_vlm
    from plugnav.vlm.openai_compat import OpenAIVisionLanguageModel

    model = make_vlm(Config(vlm=VLMConfig(backend="openai"), openai=OpenAIConfig(base_url="http://127.0.0.1:9/v1")))
    assert isinstance(model, OpenAIVisionLanguageModel)
    assert model.prefers_visual_input == "images"


def test_cli_check_against_a_server(capsys: pytest.CaptureFixture[str]) -> None:
    from plugnav.cli import main

    with stub_server(lambda body: chat_reply('{"action": "turn_right", "reflection": "a wall"}', 300, 12)) as stub:
        code = main(["vlm", "check", "--vlm", "openai", "--base-url", stub.base_url, "--model", "m"])
    out = capsys.readouterr().out
    assert code == 0
    assert "frames:      2 as images" in out and "prompt 300, completion 12" in out
    assert "parsed:      turn_right" in out and "strategy:    seed" in out
    first, body = stub.recorded.bodies  # the strategy's first two decisions; the second has history and two frames
    assert [p["type"] for p in first["messages"][1]["content"]].count("image_url") == 1
    types = [p["type"] for p in body["messages"][1]["content"]]
    assert types[0] == "text" and types.count("image_url") == 2  # the agent's own step prompt, two frames
    assert "Walk through the doorway ahead" in body["messages"][0]["content"]
    assert body["response_format"]["json_schema"]["name"] == "nav_decision"


def test_cli_check_reports_an_unreachable_server(capsys: pytest.CaptureFixture[str]) -> None:
    from plugnav.cli import main

    url = f"http://127.0.0.1:{free_port()}/v1"
    assert main(["vlm", "check", "--vlm", "openai", "--base-url", url, "--set", "openai.max_retries=0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("plugnav: error: ") and url in err and err.count("\n") == 1


@pytest.mark.parametrize("url", ["127.0.0.1:8000/v1", "ftp://host/v1", "http:///v1", "localhost"])
def test_a_malformed_base_url_is_refused_before_any_request(url: str) -> None:
    with pytest.raises(ConfigError, match=r"openai\.base_url: .* is not an http\(s\) URL"):
        _model(url)
