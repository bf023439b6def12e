"""parse_reply: a table of realistic replies, hypothesis properties, and the reply schema."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plugnav.agent.parsing import REPLY_SCHEMA, ParsedReply, normalize_action, parse_reply, reply_schema
from plugnav.core import Action

F, L, R, S = Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.STOP
FALLBACK = Action.TURN_LEFT

# (reply, expected action, expected reflection or None when it is not checked)
GOOD_REPLIES: list[tuple[str, Action, str | None]] = [
    ('{"action": "move_forward", "reflection": "I see a hallway."}', F, "I see a hallway."),
    ("{'action': 'move_forward', 'reflection': 'I see the stairs ahead.'}", F, "I see the stairs ahead."),
    ('```json\n{"action": "turn_right", "reflection": "door on the right"}\n```', R, "door on the right"),
    ('```\n{"action": "stop", "reflection": "at the sofa"}\n```', S, "at the sofa"),
    ('Sure! Here is my decision:\n{"action": "turn_left", "reflection": "kitchen is left"}', L, "kitchen is left"),
    ('{"action": "move_forward", "reflection": "corridor",}', F, "corridor"),
    ("{'action': 'stop', 'reflection': 'done',}", S, "done"),
    ('{"ACTION": "TURN_RIGHT", "REFLECTION": "bed ahead"}', R, "bed ahead"),
    ('{"Action": "Move Forward", "Reflection": "walking to the table"}', F, "walking to the table"),
    ('{"action": "forward", "reflection": "go"}', F, "go"),
    ('{"action": "turn left", "reflection": "x"}', L, "x"),
    ('{"action": "TURN_RIGHT", "reflection": "x"}', R, "x"),
    ('{"action": "left", "reflection": "x"}', L, "x"),
    ('{"action": "right", "reflection": "x"}', R, "x"),
    ('{"action": "STOP", "reflection": "x"}', S, "x"),
    ('{"action": "move-forward", "reflection": "x"}', F, "x"),
    ('{"action": "Turn Left.", "reflection": "x"}', L, "x"),
    ('{"action": "move_forward", "reflection": "x", "confidence": 0.9, "target": "door"}', F, "x"),
    ('{"action": "stop"}', S, ""),
    ('{"reflection": "the door is to my right", "action": "turn_right"}', R, "the door is to my right"),
    ('{"decision": {"action": "move_forward", "reflection": "nested"}}', F, "nested"),
    ('{\n  "action": "turn_left",\n  "reflection": "I\'m in the hall."\n}', L, "I'm in the hall."),
    ('{"action": "move_forward", "reflection": "I see the door and the', F, "I see the door and the"),
    ("{'action': 'turn_right', 'reflection': 'cut off here", R, "cut off here"),
    ('{"action": "stop", "reflection": "', S, ""),
    ('{"action": "stop", "reflection": "raw\ttab and \x01 control"}', S, "raw\ttab and \x01 control"),
    ("turn_left", L, ""),
    ("Move Forward", F, ""),
    ("**STOP**", S, ""),
    ("Action: turn right", R, ""),
    ("`move_forward`", F, ""),
    ("forward.", F, ""),
    ('Example: {"action": "turn_left", "reflection": "e"}. My answer: {"action": "stop", "reflection": "a"}', S, "a"),
    ('{action: move_forward, reflection: "unquoted key"}', F, None),
    ("{'action': 'move_forward', 'reflection': 'Python dict with True', 'done': True, 'extra': None}", F, None),
    ('Reasoning first... {"action":"turn_right","reflection":"shelf"} that is all', R, "shelf"),
    # Cut off by max_new_tokens: words inside the reflection are not the reply's action.
    ('{"action": "move_forward", "reflection": "past the door. Next action: stop at the ta', F, None),
    ('{"action": "turn_right", "reflection": "the previous action: left did not help', R, None),
    ('{"reflection": "the action: stop is near", "action": "turn_left"', L, None),
    ("reflection: the door is ahead, action: stop", S, None),
]

BAD_REPLIES: list[tuple[str, str]] = [
    ("", "empty"),
    ("   \n ", "empty"),
    ("I am not sure what to do here.", "not a JSON object"),
    ('{"action": "jump", "reflection": "x"}', "'jump' is not one of"),
    ('{"action": 1, "reflection": "x"}', "is not one of"),
    ('{"reflection": "no action here"}', "no complete JSON object"),
    ('{"action": "move_for', "cut off"),
    ("{{{{", "no complete JSON object"),
    ("I will turn left and then move forward to the door.", "not a JSON object"),
]


@pytest.mark.parametrize(("reply", "action", "reflection"), GOOD_REPLIES)
def test_realistic_replies_parse(reply: str, action: Action, reflection: str | None) -> None:
    decision = parse_reply(reply, fallback=FALLBACK)
    assert decision.parse_error is None, decision.parse_error
    assert decision.action is action
    if reflection is not None:
        assert decision.reflection == reflection


@pytest.mark.parametrize(("reply", "why"), BAD_REPLIES)
def test_unusable_replies_fall_back_with_a_reason(reply: str, why: str) -> None:
    decision = parse_reply(reply, fallback=Action.TURN_RIGHT)
    assert decision.action is Action.TURN_RIGHT
    assert decision.parse_error is not None and why in decision.parse_error


def test_the_table_is_big_enough() -> None:
    assert len(GOOD_REPLIES) + len(BAD_REPLIES) >= 30


@pytest.mark.parametrize(
    ("spelling", "action"),
    [("Move Forward", F), ("MOVE_FORWARD", F), ("go straight", F), ("rotate left", L), ("Turn-Right", R), ("halt", S)],
)
def test_action_spellings(spelling: str, action: Action) -> None:
    assert normalize_action(spelling) is action


def test_unknown_spelling_is_none() -> None:
    assert normalize_action("fly") is None
    assert normalize_action(3) is None


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=400))
def test_never_raises_on_arbitrary_text(text: str) -> None:
    decision = parse_reply(text, fallback=FALLBACK)
    assert isinstance(decision, ParsedReply)
    assert decision.action in Action


@settings(max_examples=100, deadline=None)
@given(st.text(alphabet="{}[]\"':,\\ actionreflectio_\n", max_size=300))
def test_never_raises_on_json_like_noise(text: str) -> None:
    assert parse_reply(text, fallback=FALLBACK).action in Action


_SPELLINGS = {F: ["move_forward", "Move Forward", "forward"], L: ["turn_left", "TURN LEFT", "left"], R: ["turn_right"]}
_SPELLINGS[S] = ["stop", "STOP"]
_REFLECTIONS = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\"'\\{}"), max_size=80
)


@st.composite
def _valid_reply(draw: st.DrawFn) -> tuple[Action, str]:
    action = draw(st.sampled_from(list(Action)))
    spelling = draw(st.sampled_from(_SPELLINGS[action]))
    reflection = draw(_REFLECTIONS)
    text = json.dumps({"action": spelling, "reflection": reflection})
    return action, text


@settings(max_examples=200, deadline=None)
@given(_valid_reply(), st.sampled_from(["fence", "prose", "single", "comma", "case", "cut"]), st.data())
def test_mutated_valid_replies_keep_their_action(reply: tuple[Action, str], mutation: str, data: st.DataObject) -> None:
    action, text = reply
    if mutation == "fence":
        text = f"```json\n{text}\n```"
    elif mutation == "prose":
        text = data.draw(st.sampled_from(["Okay. ", "My answer is: ", "Let me think.\n"])) + text + " Hope that helps."
    elif mutation == "single":
        text = text.replace('"', "'")
    elif mutation == "comma":
        text = text[:-1] + ",}"
    elif mutation == "case":
        text = text.upper()
    elif mutation == "cut":  # max_new_tokens reached somewhere after the action value closed
        opening = text.index('"', text.index(":"))
        after_action = text.index('"', opening + 1) + 1
        text = text[: data.draw(st.integers(min_value=after_action, max_value=len(text)))]
    decision = parse_reply(text, fallback=FALLBACK)
    assert decision.parse_error is None, (text, decision.parse_error)
    assert decision.action is action


@settings(max_examples=200, deadline=None)
@given(_valid_reply(), st.integers(min_value=0, max_value=200), st.text(max_size=5))
def test_randomly_damaged_replies_never_raise(reply: tuple[Action, str], where: int, junk: str) -> None:
    _, text = reply
    where = min(where, len(text))
    for damaged in (text[:where] + junk + text[where:], text[:where] + text[where + 1 :], text[:where]):
        assert parse_reply(damaged, fallback=FALLBACK).action in Action


def test_schema_shape_and_action_first() -> None:
    schema = reply_schema(120)
    assert list(schema["properties"]) == ["action", "reflection"]
    assert schema["properties"]["action"]["enum"] == ["stop", "move_forward", "turn_left", "turn_right"]
    assert schema["properties"]["reflection"] == {"type": "string", "maxLength": 120}
    assert schema["required"] == ["action", "reflection"]
    assert schema["additionalProperties"] is False
    assert REPLY_SCHEMA["properties"]["reflection"]["maxLength"] == 300
