"""The OpenAI-compatible backend against a real ``transformers serve`` of the tiny checkpoint on loopback."""

from __future__ import annotations

import dataclasses
import importlib
import logging

import numpy as np
import pytest

from plugnav.config import HFConfig, OpenAIConfig, VLMConfig
from plugnav.core import GenerationSettings, ImagePart, Message
from plugnav.testing import check_vlm_backend

# One xdist worker runs these: the session's `transformers serve` then starts once, not once per worker.
pytestmark = [pytest.mark.server, pytest.mark.hf, pytest.mark.xdist_group("tiny-server")]

importlib.import_module("openai")

SIDE = 256


def _model(server, **overrides):
    from plugnav.vlm.openai_compat import OpenAIVisionLanguageModel

    fields = {"base_url": server.base_url, "retry_backoff_s": 0.05}
    return OpenAIVisionLanguageModel(
        VLMConfig(backend="openai", model=server.model), OpenAIConfig(**fields, **overrides)
    )


def _conversation(i: int) -> list[Message]:
    # Smooth frames: their JPEG round trip keeps the size, so the server sees what the in-process model sees.
    y, x = np.mgrid[0:SIDE, 0:SIDE]
    frames = [np.stack([(x + 16 * i + k) % 256, y, np.full_like(x, 60 * k)], -1).astype(np.uint8) for k in range(2)]
    return [
        Message("system", ("You navigate a house.",)),
        Message("user", (f"Step {i}: walk to the door.", ImagePart(frames[0]), ImagePart(frames[1]))),
    ]


def test_twenty_two_frame_requests_return_text_and_usage(tiny_server, tiny_checkpoint) -> None:
    from plugnav.vlm.hf import HFVisionLanguageModel

    model = _model(tiny_server, concurrency=4)
    batch = [_conversation(i) for i in range(20)]
    completions = model.generate(batch, GenerationSettings(max_new_tokens=4, temperature=0.0))
    model.close()
    assert len(completions) == 20
    for c in completions:
        assert isinstance(c.text, str) and c.text
        assert c.completion_tokens is not None and 1 <= c.completion_tokens <= 4
        assert c.latency_s > 0
    # The server applies the checkpoint's chat template and processor settings, as the in-process backend does
    # with the default pixel bounds (the checkpoint's): the same prompt tokens, one- and two-digit step numbers.
    local = HFVisionLanguageModel(VLMConfig(model=str(tiny_checkpoint)), HFConfig())
    for i in (0, 10):
        (expected,) = local.generate([batch[i]], GenerationSettings(max_new_tokens=1, temperature=0.0))
        assert completions[i].prompt_tokens == expected.prompt_tokens


def test_response_format_is_accepted(tiny_server, caplog: pytest.LogCaptureFixture) -> None:
    from plugnav.agent.parsing import REPLY_SCHEMA

    model = _model(tiny_server)
    with caplog.at_level(logging.WARNING, logger="plugnav.vlm.openai_compat"):
        (c,) = model.generate(
            [_conversation(0)], GenerationSettings(max_new_tokens=8, temperature=0.0, json_schema=REPLY_SCHEMA)
        )
    # transformers serve takes response_format but ignores it: the request is well formed, the reply is random.
    assert c.completion_tokens is not None
    assert model.structured_output_degraded is False
    assert not caplog.records


def test_vllm_structured_outputs_rejected_by_transformers_serve_degrades_once(
    tiny_server, caplog: pytest.LogCaptureFixture
) -> None:
    from plugnav.agent.parsing import REPLY_SCHEMA

    model = _model(tiny_server, structured_output_style="vllm")
    with caplog.at_level(logging.WARNING, logger="plugnav.vlm.openai_compat"):
        for _ in range(2):
            completions = model.generate(
                [_conversation(1), _conversation(2)],
                GenerationSettings(max_new_tokens=4, temperature=0.0, json_schema=REPLY_SCHEMA),
            )
            assert all(c.completion_tokens for c in completions)
    assert model.structured_output_degraded is True
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1


@pytest.mark.slow
@pytest.mark.miniworld
def test_bench_measures_a_running_server_given_by_url(tiny_server) -> None:
    from plugnav.bench import QUICK, format_bench, run_bench

    # One timed step per batch size, short replies: the numbers are checked for shape here, not for speed.
    settings = dataclasses.replace(QUICK, lockstep_steps=(1, 1, 1), max_new_tokens=8)
    result = run_bench(quick=True, only="server", server_url=tiny_server.base_url, settings=settings)
    assert result["e2e_max_new_tokens"] == 8
    for k in (1, 4, 8):
        assert result[f"server_steps_per_s_k{k}"] > 0
        assert result[f"server_model_ms_per_step_k{k}"] > 0
    assert result["server_speedup_k8"] > 0
    assert result["server_name"] == f"{tiny_server.base_url} ({tiny_server.model})"  # the model it lists
    # transformers serve has no running-requests gauge: whether it batched is unknown, and said so.
    assert result["server_continuous_batching"] is None
    assert "server_peak_running" not in result
    assert not any(key.startswith(("inprocess_", "prompt_tokens_", "sim_")) for key in result)
    line = next(line for line in format_bench(result).splitlines() if "server batched the VLM requests" in line)
    assert line.split()[-1] == "unknown"


def test_the_openai_backend_against_transformers_serve_passes_the_conformance_check(tiny_server) -> None:
    # transformers serve accepts a JSON schema and ignores it, so constrained replies are not required to parse.
    check_vlm_backend(_model(tiny_server), structured_output=False)
