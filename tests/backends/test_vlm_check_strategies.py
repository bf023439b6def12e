"""``plugnav vlm check`` runs the configured strategy's own calls, and a server's limit refusal is one line."""

from __future__ import annotations

import json
from typing import Any

import pytest
from vlm_stub_server import chat_reply, error_reply, stub_server

from plugnav.bench.serve_args import call_budget
from plugnav.config import build_config

pytestmark = pytest.mark.server

pytest.importorskip("openai")

IMAGE_LIMIT = 2  # what `--limit-mm-per-prompt '{"image": 2, "video": 1}'` allows


def _images(body: dict[str, Any]) -> int:
    parts = [p for m in body["messages"] if isinstance(m["content"], list) for p in m["content"]]
    return sum(p["type"] == "image_url" for p in parts)


def _limited(body: dict[str, Any]):
    """vLLM's answer to a prompt over its image limit; a usable reply (for either strategy) otherwise."""
    if _images(body) > IMAGE_LIMIT:
        return error_reply(400, f"At most {IMAGE_LIMIT} image(s) may be provided in one prompt.")
    return chat_reply(json.dumps({"action": "turn_left", "choice": 0, "reflection": "turning"}), 50, 5)


def _check(url: str, *sets: str) -> list[str]:
    args = ["vlm", "check", "--vlm", "openai", "--base-url", url, "--set", "openai.max_retries=0"]
    return args + [item for key_value in sets for item in ("--set", key_value)]


def test_check_of_waypoints_defaults_against_a_two_image_server_fails_in_one_line_naming_the_flag(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from plugnav.cli import main

    with stub_server(_limited) as stub:
        code = main(_check(stub.base_url, "agent.strategy=waypoints"))
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("plugnav: error: ")
    assert "--limit-mm-per-prompt" in err and "plugnav vlm serve-args" in err and "images per prompt" in err
    assert len(stub.recorded.bodies) == 1 and _images(stub.recorded.bodies[0]) == 7  # the strip of six, the view


@pytest.mark.parametrize(
    "sets",
    [
        ("agent.strategy=waypoints",),
        ("agent.strategy=graph",),
        ("agent.strategy=graph", "agent.stop_votes=2"),
        ("agent.strategy=waypoints", "agent.stop_votes=2", "waypoints.plain_frame=true"),
        ("agent.strategy=waypoints", "spec.panorama_views=12", "agent.look_around_views=12"),
        ("agent.strategy=seed", "agent.look_around=start", "agent.stop_votes=2"),
        ("agent.strategy=seed", "agent.frames=3"),
    ],
)
def test_check_sends_the_configured_strategy_s_calls_within_its_budget(
    sets: tuple[str, ...], capsys: pytest.CaptureFixture[str]
) -> None:
    from plugnav.cli import main

    with stub_server(
        lambda body: chat_reply(json.dumps({"action": "turn_left", "choice": 0, "reflection": "x"}))
    ) as stub:
        code = main(_check(stub.base_url, *sets))
    out = capsys.readouterr().out
    assert code == 0, out
    config = build_config(overrides=dict(s.split("=", 1) for s in sets) | {"vlm.backend": "openai"})
    budget = call_budget(config)
    sent = [_images(body) for body in stub.recorded.bodies]
    assert max(sent) == budget.images  # the budget is reached by a real call, and never exceeded
    assert f"strategy:    {config.agent.strategy}" in out
    verify = [b for b in stub.recorded.bodies if "reached" in json.dumps(b.get("response_format", {}))]
    assert bool(verify) == (config.agent.stop_votes > 1)
    assert ("stop check:" in out) == (config.agent.stop_votes > 1)
    assert out.count("\ncall ") == len(stub.recorded.bodies)
