"""``--vlm random``: a blind chooser that answers from the reply schema, in any strategy's action space."""

from __future__ import annotations

import json

import pytest

from plugnav.agent.choice import choice_schema, parse_choice
from plugnav.agent.options import parse_verdict, verify_schema
from plugnav.agent.parsing import parse_reply, reply_schema
from plugnav.config import build_config
from plugnav.core import Action, GenerationSettings, Message
from plugnav.errors import ConfigError
from plugnav.testing import check_vlm_backend
from plugnav.vlm import make_vlm
from plugnav.vlm.blind import RandomChooser


def _ask(model: RandomChooser, schema: dict, steps: int = 400) -> list[str]:
    settings = GenerationSettings(max_new_tokens=32, temperature=0.0, json_schema=schema)
    batch = [(Message("user", (f"step {k}",)),) for k in range(steps)]
    return [c.text for c in model.generate(batch, settings)]


def test_it_keeps_the_backend_contract() -> None:
    check_vlm_backend(RandomChooser())


def test_a_waypoint_answer_is_an_offered_number_and_rarely_stop() -> None:
    replies = _ask(RandomChooser(stop_prob=0.05), choice_schema([1, 2, 0], 300))
    choices = [parse_choice(r, [1, 2, 0]).choice for r in replies]
    assert set(choices) == {1, 2, 0, "stop"}
    assert 0.01 < choices.count("stop") / len(choices) < 0.12
    assert all(list(json.loads(r)) == ["choice", "reflection"] for r in replies)


def test_a_seed_answer_is_an_action_and_a_stop_check_is_confirmed() -> None:
    actions = [parse_reply(r, fallback=Action.STOP) for r in _ask(RandomChooser(stop_prob=0.0), reply_schema(300))]
    assert all(a.parse_error is None for a in actions)
    assert {a.action for a in actions} == {Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT}
    (verdict,) = _ask(RandomChooser(), verify_schema(["move_forward"], 300), steps=1)
    assert parse_verdict(verdict, lambda v: v).reached is True


def test_the_same_conversation_gets_the_same_answer_and_the_seed_changes_it() -> None:
    schema = choice_schema(list(range(1, 8)), 300)
    assert _ask(RandomChooser(seed=1), schema) == _ask(RandomChooser(seed=1), schema)
    assert _ask(RandomChooser(seed=1), schema) != _ask(RandomChooser(seed=2), schema)


def test_it_is_a_configured_backend_and_refuses_to_run_without_the_schema() -> None:
    config = build_config(overrides={"vlm.backend": "random", "agent.random_seed": 3})
    model = make_vlm(config)
    assert isinstance(model, RandomChooser) and model.seed == 3
    with pytest.raises(ConfigError, match=r"needs agent\.structured_output = true"):
        make_vlm(build_config(overrides={"vlm.backend": "random", "agent.structured_output": False}))
    unconstrained = model.generate([(Message("user", ("hi",)),)], GenerationSettings(8, 0.0))
    assert [c.text for c in unconstrained] == [""]  # nothing to draw from: an empty reply


def test_the_same_text_with_other_frames_gets_another_draw() -> None:
    import numpy as np

    from plugnav.core import ImagePart

    schema = choice_schema(list(range(1, 8)), 300)
    settings = GenerationSettings(max_new_tokens=32, temperature=0.0, json_schema=schema)
    frames = [np.full((4, 4, 3), k, dtype=np.uint8) for k in range(40)]
    batch = [(Message("user", ("the same words", ImagePart(frame))),) for frame in frames]
    replies = {c.text for c in RandomChooser().generate(batch, settings)}
    assert len(replies) > 3  # the pixels, not only the text, seed the draw


def test_a_schema_it_cannot_answer_is_one_clear_error() -> None:
    settings = GenerationSettings(8, 0.0, json_schema={"properties": {"steps": {"type": "integer"}}})
    with pytest.raises(ConfigError, match=r"cannot answer the reply schema's 'steps' \('integer'\)"):
        RandomChooser().generate([(Message("user", ("hi",)),)], settings)
    empty = GenerationSettings(8, 0.0, json_schema={"properties": {"choice": {"enum": []}}})
    with pytest.raises(ConfigError, match="'choice' allows no value"):
        RandomChooser().generate([(Message("user", ("hi",)),)], empty)
