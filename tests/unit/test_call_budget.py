"""Per-call budgets of the built-in strategies and the vLLM flags printed from them."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from plugnav.agent.vlm_agent import VLMAgent
from plugnav.agent.waypoints import WaypointsAgent
from plugnav.bench.serve_args import call_budget, serve_args
from plugnav.config import build_config
from plugnav.core import CallBudget, StatesCallBudget
from plugnav.tables import STRATEGIES, resolve


@pytest.mark.parametrize("name", list(STRATEGIES))
def test_every_built_in_strategy_states_its_budget(name: str) -> None:
    strategy = resolve(STRATEGIES, name, key="agent.strategy")
    assert isinstance(strategy, StatesCallBudget)
    budget = strategy.call_budget(build_config(overrides={"agent.strategy": name}))
    assert isinstance(budget, CallBudget) and budget.images >= 1 and budget.prompt_tokens > 0


@pytest.mark.parametrize(
    ("strategy", "overrides", "images", "videos"),
    [
        (VLMAgent, {"agent.visual_input": "images"}, 2, 0),
        (VLMAgent, {"agent.visual_input": "video"}, 0, 1),
        (VLMAgent, {}, 2, 1),  # auto: either, so both are bounded
        (VLMAgent, {"agent.visual_input": "images", "agent.frames": 4}, 4, 0),
        (VLMAgent, {"agent.visual_input": "images", "agent.look_around": "start"}, 7, 0),  # six views, one frame
        (VLMAgent, {"agent.visual_input": "images", "agent.look_around": "start", "agent.frames": 9}, 9, 0),
        (VLMAgent, {"agent.visual_input": "images", "agent.look_around": "every_decision", "agent.frames": 9}, 7, 0),
        (VLMAgent, {"agent.visual_input": "video", "agent.look_around": "start"}, 6, 1),
        (VLMAgent, {"agent.visual_input": "images", "agent.stop_votes": 3}, 2, 0),
        (WaypointsAgent, {}, 7, 0),  # look-around at the start: six views and the annotated frame
        (WaypointsAgent, {"agent.look_around": "never"}, 1, 0),
        (WaypointsAgent, {"agent.look_around": "never", "agent.stop_votes": 2}, 2, 0),  # the stop check's two
        (WaypointsAgent, {"waypoints.plain_frame": True}, 8, 0),
        (WaypointsAgent, {"spec.panorama_views": 12, "agent.look_around_views": 12}, 13, 0),
        (WaypointsAgent, {"spec.panorama_views": 4, "agent.look_around_views": 12}, 6, 0),  # the panorama has 5
    ],
)
def test_images_and_videos_per_call(strategy: type, overrides: dict, images: int, videos: int) -> None:
    budget = strategy.call_budget(build_config(overrides=overrides))
    assert (budget.images, budget.videos) == (images, videos)


def test_prompt_tokens_grow_with_what_fills_the_prompt() -> None:
    base = VLMAgent.call_budget(build_config()).prompt_tokens
    for key, value in [
        ("agent.history_window", 10),
        ("agent.reflection_max_chars", 600),
        ("agent.max_instruction_words", 800),
        ("agent.parse_retries", 3),
        ("agent.frames", 4),
        ("spec.width", 512),
    ]:
        assert VLMAgent.call_budget(build_config(overrides={key: value})).prompt_tokens > base, key


def test_widest_takes_each_bound_from_either() -> None:
    assert CallBudget(2, 0, 10).widest(CallBudget(1, 1, 30)) == CallBudget(2, 1, 30)


def test_serve_args_for_the_openai_backend_resolve_auto_to_images() -> None:
    assert call_budget(build_config(overrides={"vlm.backend": "openai"})).videos == 0
    flags = serve_args(build_config()).args  # a vLLM server is the openai backend's, whatever vlm.backend says
    assert json.loads(flags[flags.index("--limit-mm-per-prompt") + 1]) == {"image": 2, "video": 0}


def test_serve_args_line_parses_and_caps_at_a_local_checkpoint_context(tmp_path: Path) -> None:
    config = build_config(overrides={"agent.strategy": "waypoints"})
    free = serve_args(config)
    (tmp_path / "config.json").write_text(json.dumps({"text_config": {"max_position_embeddings": 4096}}))
    capped = serve_args(config, model=str(tmp_path))
    args = shlex.split(capped.command_line())
    assert json.loads(args[args.index("--limit-mm-per-prompt") + 1]) == {"image": 7, "video": 0}
    assert int(args[args.index("--max-model-len") + 1]) == 4096 and capped.capped
    assert free.max_model_len >= free.budget.prompt_tokens + config.agent.max_new_tokens and not free.capped
    assert free.max_model_len % 256 == 0
    assert json.loads(args[args.index("--structured-outputs-config") + 1])["backend"] == "xgrammar"
    plain = serve_args(build_config(overrides={"openai.structured_output_style": "none"}))
    assert "--structured-outputs-config" not in plain.args


def test_cli_serve_args_prints_one_line_and_a_note(capsys: pytest.CaptureFixture[str]) -> None:
    from plugnav.cli import main

    code = main(["vlm", "serve-args", "--strategy", "waypoints", "--set", "waypoints.plain_frame=true"])
    captured = capsys.readouterr()
    assert code == 0
    assert captured.out.count("\n") == 1 and """'{"image": 8, "video": 0}'""" in captured.out
    assert "waypoints: at most 8 image(s)" in captured.err


def test_a_strategy_without_a_budget_is_one_config_error(capsys: pytest.CaptureFixture[str]) -> None:
    from plugnav.cli import main

    code = main(["vlm", "serve-args", "--set", "agent.strategy=plugnav.agent.baselines:ZeroAgent"])
    err = capsys.readouterr().err
    assert code == 2 and "does not state its per-call budget" in err and err.count("\n") == 1
