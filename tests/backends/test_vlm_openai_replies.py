"""Malformed server replies through the real openai client over loopback sockets: each costs one call, never the run.

Hypothesis draws reply shapes (bodies that break the chat completion format at every level, bodies that are not
JSON or are cut off); every shape the backend must survive is also an explicit example. A usable reply gives its
text; any other ends in one ``PlugnavError`` line naming the server and the reason, after the configured retries.
"""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from vlm_stub_server import RawReply, chat_reply, error_reply, stub_server

from plugnav.config import OpenAIConfig, VLMConfig
from plugnav.core import GenerationSettings, Message
from plugnav.errors import PlugnavError, ServerLimitError

pytestmark = pytest.mark.server

pytest.importorskip("openai")

RETRIES = 1  # two tries per call
TIMEOUT_S = 1.0  # per try; a drip-fed body is still arriving after it
DEFAULT_EXAMPLES = 30
THOROUGH_EXAMPLES = 1000
SETTINGS = GenerationSettings(max_new_tokens=8, temperature=0.0)
CONVERSATION = [Message("user", ("Which way?",))]

Case = tuple[RawReply, "str | None"]  # the reply, and the text a usable one must give (None: it is malformed)


def _model(base_url: str, **overrides: Any):
    from plugnav.vlm.openai_compat import OpenAIVisionLanguageModel

    fields = {"base_url": base_url, "retry_backoff_s": 0.0, "max_retries": RETRIES, "timeout_s": TIMEOUT_S}
    return OpenAIVisionLanguageModel(VLMConfig(backend="openai", model="stub"), OpenAIConfig(**{**fields, **overrides}))


def _body(value: Any) -> RawReply:
    return RawReply(json.dumps(value).encode())


def _completion(choices: Any = None, **extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {"id": "x", "object": "chat.completion", "model": "stub", **extra}
    if choices is not None:
        body["choices"] = choices
    return body


def _with_message(message: Any) -> dict[str, Any]:
    return _completion([{"index": 0, "message": message, "finish_reason": "stop"}])


VALID = json.dumps(chat_reply("turn left")[1]).encode()
NAMED: dict[str, Case] = {
    "empty choices": (_body(_completion([])), None),
    "missing choices": (_body(_completion()), None),
    "null message": (_body(_with_message(None)), None),
    "absent message": (_body(_completion([{"index": 0, "finish_reason": "stop"}])), None),
    "null content": (_body(_with_message({"role": "assistant", "content": None})), None),
    "absent content": (_body(_with_message({"role": "assistant"})), None),
    "choices not a list": (_body(_completion("the answer")), None),
    "choice not an object": (_body(_completion([7])), None),
    "content a number": (_body(_with_message({"role": "assistant", "content": 3})), None),
    "body a JSON array": (_body([1, 2]), None),
    "non-JSON 200 body": (RawReply(b"<html>502 Bad Gateway</html>"), None),
    "truncated body": (RawReply(VALID[: len(VALID) // 2]), None),
    "cut-off connection": (RawReply(VALID[: len(VALID) // 2], content_length=len(VALID)), None),
    "body over 10 MB": (RawReply(b" " * (10 * 1024 * 1024 + 1) + VALID), None),
    "drip-fed past the timeout": (RawReply(VALID, drip_s=0.1, drip_bytes=4), None),
    "usage of wrong types": (_body({**chat_reply("ok")[1], "usage": {"prompt_tokens": "9"}}), "ok"),
    "content as text parts": (_body(_with_message({"content": [{"type": "text", "text": "a"}, {"text": "b"}]})), "ab"),
}

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=8,
)
not_text = json_values.filter(lambda v: not isinstance(v, (str, list)))
texts = st.text(max_size=40)


@st.composite
def cases(draw: st.DrawFn) -> Case:
    """A reply body broken (or not) at one level of the chat completion format, with the text it must give."""
    level = draw(st.sampled_from(["valid", "top", "choices", "choice", "message", "content", "usage", "bytes"]))
    text = draw(texts)
    if level == "valid":
        return _body(chat_reply(text)[1]), text
    if level == "top":
        value = draw(json_values.filter(lambda v: not isinstance(v, dict) or not isinstance(v.get("choices"), list)))
        return _body(value), None
    if level == "choices":
        choices = draw(st.just([]) | json_values.filter(lambda v: not isinstance(v, list)))
        return _body(_completion(choices) if choices is not None else _completion()), None
    if level == "choice":
        return _body(_completion([draw(json_values.filter(lambda v: not isinstance(v, dict)))])), None
    if level == "message":
        message = draw(json_values.filter(lambda v: not isinstance(v, dict)))
        return _body(_with_message(message)), None
    if level == "content":
        message = draw(st.dictionaries(st.sampled_from(["role", "refusal"]), json_values, max_size=2))
        if draw(st.booleans()):
            message["content"] = draw(not_text)
        return _body(_with_message(message)), None
    if level == "usage":
        usage = draw(json_values)
        return _body({**chat_reply(text)[1], "usage": usage}), text
    raw = VALID[: draw(st.integers(0, len(VALID) - 1))] if draw(st.booleans()) else draw(st.binary(max_size=64))
    promised = len(VALID) if draw(st.booleans()) and len(raw) < len(VALID) else None
    return RawReply(raw, content_length=promised), None


def _check(case: Case, state: dict[str, Any]) -> None:
    reply, expected = case
    state["reply"] = reply
    before = len(state["recorded"].bodies)
    try:
        (completion,) = state["model"].generate([CONVERSATION], SETTINGS)
    except PlugnavError as exc:
        message = str(exc)
        assert expected is None, f"a usable reply was refused: {message}"
        assert "\n" not in message and state["url"] in message and "after 2 tries" in message
        assert "malformed reply" in message or "timed out" in message
        assert len(state["recorded"].bodies) - before == 1 + RETRIES  # retried per the policy
        return
    assert expected is not None, f"a malformed reply was taken: {completion.text!r}"
    assert completion.text == expected
    assert len(state["recorded"].bodies) - before == 1


def _fuzz(examples: int) -> None:
    state: dict[str, Any] = {"reply": RawReply(VALID), "cases": 0}
    with stub_server(lambda body: state["reply"]) as stub:
        state.update(model=_model(stub.base_url), recorded=stub.recorded, url=stub.base_url)

        @settings(max_examples=examples, deadline=None, suppress_health_check=list(HealthCheck))
        @given(case=cases())
        def run(case: Case) -> None:
            state["cases"] += 1
            _check(case, state)

        for case in NAMED.values():  # each named shape, whatever Hypothesis draws
            run = example(case=case)(run)
        try:
            run()
        finally:
            state["model"].close()
    assert state["cases"] >= examples + len(NAMED)


def test_malformed_replies_cost_one_call_each() -> None:
    _fuzz(DEFAULT_EXAMPLES)


@pytest.mark.thorough
def test_malformed_replies_cost_one_call_each_thorough() -> None:
    _fuzz(THOROUGH_EXAMPLES)


@pytest.mark.parametrize("name", ["empty choices", "non-JSON 200 body", "body over 10 MB", "drip-fed past the timeout"])
def test_each_named_shape_names_its_reason(name: str) -> None:
    reasons = {
        "empty choices": "no choices",
        "non-JSON 200 body": "the body is not JSON",
        "body over 10 MB": "larger than 10 MB",
        "drip-fed past the timeout": "timed out after 1 s",
    }
    reply, _ = NAMED[name]
    with stub_server(lambda body: reply) as stub:
        model = _model(stub.base_url)
        with pytest.raises(PlugnavError, match=reasons[name]):
            model.generate([CONVERSATION], SETTINGS)
        model.close()


def test_a_malformed_reply_then_a_good_one_recovers() -> None:
    replies = iter([NAMED["empty choices"][0], RawReply(VALID)])
    with stub_server(lambda body: next(replies)) as stub:
        (completion,) = _model(stub.base_url).generate([CONVERSATION], SETTINGS)
    assert completion.text == "turn left" and len(stub.recorded.bodies) == 2


@pytest.mark.parametrize(
    ("detail", "flag"),
    [
        ("At most 2 image(s) may be provided in one prompt.", "--limit-mm-per-prompt"),
        ("At most 1 video(s) may be provided in one prompt.", "--limit-mm-per-prompt"),
        ("This model's maximum context length is 4096 tokens. However, you requested 5000 tokens", "--max-model-len"),
        ("The decoder prompt (length 5000) is longer than the maximum model length of 4096.", "--max-model-len"),
    ],
)
@pytest.mark.parametrize("style", ["vllm", "none"])
def test_a_limit_refusal_is_one_config_error_naming_the_flag_and_is_not_retried(
    detail: str, flag: str, style: str
) -> None:
    schema = {"type": "object", "properties": {"action": {"type": "string"}}}
    with stub_server(lambda body: error_reply(400, detail)) as stub:
        model = _model(stub.base_url, structured_output_style=style, max_retries=3)
        with pytest.raises(ServerLimitError) as info:
            model.generate([CONVERSATION], GenerationSettings(max_new_tokens=8, temperature=0.0, json_schema=schema))
    message = str(info.value)
    assert flag in message and "plugnav vlm serve-args" in message and "\n" not in message
    assert len(stub.recorded.bodies) == 1  # neither retried nor re-sent without the schema
    assert model.structured_output_degraded is False


def _eval_args(url: str, out: Any, *extra: str) -> list[str]:
    return [
        "eval", "--episodes", "embedded:val_unseen:3", "--agent", "vlm", "--vlm", "openai", "--base-url", url,
        "--set", "openai.max_retries=1", "--set", "openai.retry_backoff_s=0", "--max-steps", "3",
        "--save-frames", "off", "--out", str(out), *extra,
    ]  # fmt: skip


@pytest.mark.miniworld
@pytest.mark.slow
def test_a_run_against_a_server_answering_empty_choices_finishes_with_that_episode_s_error(
    tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    from plugnav.cli import main
    from plugnav.eval.run_folder import read_records

    answered: list[int] = []

    def answer(body: dict[str, Any]) -> RawReply:
        answered.append(1)  # the first episode's first call, both tries, gets no choices; every later call a turn
        reply = _completion([]) if len(answered) <= 1 + RETRIES else chat_reply('{"action": "turn_left"}')[1]
        return _body(reply)

    with stub_server(answer) as stub:
        code = main(_eval_args(stub.base_url, tmp_path))
    err = capsys.readouterr().err
    assert code == 1, err  # finished, with an episode in error
    assert "Traceback" not in err
    records = read_records(tmp_path)
    assert len(records) == 3
    failed = [r for r in records if r.end_reason == "error"]
    assert len(failed) == 1 and "malformed reply: no choices" in failed[0].error and stub.base_url in failed[0].error
    assert all(r.end_reason == "max_steps" for r in records if r is not failed[0])


@pytest.mark.miniworld
def test_a_run_against_a_server_refusing_for_its_image_limit_stops_at_the_first_call(
    tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    from plugnav.cli import main

    refusal = "At most 2 image(s) may be provided in one prompt."
    with stub_server(lambda body: error_reply(400, refusal)) as stub:
        code = main(_eval_args(stub.base_url, tmp_path, "--set", "openai.structured_output_style=vllm"))
    err = capsys.readouterr().err
    assert code == 2
    line = err.splitlines()[-1]
    assert line.startswith("plugnav: error: ") and "--limit-mm-per-prompt" in line and refusal in line
    assert "Traceback" not in err
    assert len(stub.recorded.bodies) == 1  # one call, then the run stopped
    records = (tmp_path / "episodes.jsonl").read_text() if (tmp_path / "episodes.jsonl").exists() else ""
    assert records == ""  # no episode was recorded as an error
