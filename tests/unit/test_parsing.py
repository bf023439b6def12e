"""parse_reply: a table of realistic replies, hypothesis properties, and the reply schema."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.hypothesis_profiles import examples

from plugnav.agent import parsing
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

_NEITHER = "the reply is not a JSON object and not a bare action name (stop, move_forward, turn_left, turn_right)"
_NO_OBJECT = "the reply has no complete JSON object with an 'action' key"

# (reply, the parse error it gets)
BAD_REPLIES: list[tuple[str, str]] = [
    ("", "the reply is empty"),
    ("   \n ", "the reply is empty"),
    ("I am not sure what to do here.", _NEITHER),
    ('{"action": "jump", "reflection": "x"}', "action 'jump' is not one of stop, move_forward, turn_left, turn_right"),
    ('{"action": 1, "reflection": "x"}', "action 1 is not one of stop, move_forward, turn_left, turn_right"),
    ('{"reflection": "no action here"}', _NO_OBJECT),
    ('{"action": "move_for', "the reply has an 'action' key but its value is missing, cut off or not quoted"),
    ("{{{{", _NO_OBJECT),
    ("I will turn left and then move forward to the door.", _NEITHER),
    ("turn" + " " * 23 + "left", _NEITHER),  # 31 characters: prose, not a bare action name
]

# Replies whose reflection holds JSON escapes: only reading the object itself (not the recovery from
# broken text, which keeps the raw characters) gives the decoded reflection.
EXIT = 'the \\"exit\\" sign'  # as the model writes it inside a JSON string
DECODED = 'the "exit" sign'
OBJECT_REPLIES: list[tuple[str, Action, str]] = [
    (f'{{"decision": {{"action": "stop", "reflection": "{EXIT}"}}}}', S, DECODED),
    (f'{{"meta": {{"step": 3}}, "answer": {{"action": "stop", "reflection": "{EXIT}"}}}}', S, DECODED),
    (f'{{"a": {{"b": {{"c": {{"d": {{"action": "stop", "reflection": "{EXIT}"}}}}}}}}}}', S, DECODED),  # 4 deep
    ('{"action": "stop", "reflection": "a \\" } b"}', S, 'a " } b'),  # an escaped quote does not end the string
    (f'{{"action": "turn_left", "reflection": "{EXIT} {{left}}"}}', L, DECODED + " {left}"),  # braces in a string
    (f'{{"action": "stop", "reflection": "{EXIT}"}}.', S, DECODED),
    (f'{{"action": "turn_left", "reflection": "{EXIT}"}} {{"confidence": 0.8}}', L, DECODED),
    ('{"action": "stop", "reflection": "tab\there \\"x\\"", "sure": true}', S, 'tab\there "x"'),  # raw tab, JSON true
    (f'{{"action": "stop", "reflection": "{EXIT}", "sure": true,}}', S, DECODED),  # trailing comma and JSON true
    ("{'action': 'stop', 'reflection': 'I\\'m at the \\'exit\\''}", S, "I'm at the 'exit'"),  # a Python dict
    ("{'reflection': 'I'm lost'\n}\n" + f'{{"action": "turn_left", "reflection": "{EXIT}"}}', L, DECODED),
    ('{"action": "stop", "reflection": null}', S, ""),
    ('{"action": "stop", "reflection": ["door", "café"]}', S, '["door", "café"]'),
    ("{'action': 'stop', 'reflection': {3, 1}}", S, "{1, 3}"),  # a Python set: no JSON for it
]

# Replies cut off or broken, read by recovery; words inside the reflection are not the action.
RECOVERED_REPLIES: list[tuple[str, Action, str | None]] = [
    ('{"action": "stop", "reflection": "at the door", "confid', S, "at the door"),
    ('{"action": "stop", "reflection": "at the door"', S, "at the door"),
    ("{action: stop, reflection: at the door}", S, "at the door"),
    ("{action: stop, reflection: the door marked X}", S, "the door marked X"),
    ("{'action': 'stop', 'reflection': 'the door marked X", S, "the door marked X"),
    ("reflection: the door is ahead\naction: turn left", L, None),  # a newline ends an unquoted reflection
    ('{"action": "move_forward", "reflection": "past the door, next action: stop at the ta', F, None),
    ('{"action": "turn_left", "reflection": "the action: stop is near", "conf', L, "the action: stop is near"),
    ('{"action": "turn_left", "reflection": "action: stop would be too early', L, "action: stop would be too early"),
    ("I looked around the hall. action: turn left", L, ""),
    ("I see the kitchen door. Action: left because the kitchen is there", L, ""),
    ("Final answer: move forward", F, ""),
    ("Decision - stop", S, ""),
    ("```\nturn_left\n```", L, ""),
    ("turn" + " " * 22 + "left", L, ""),  # 30 characters: still a bare action name
    ("*" * 10 + " `move forward` " + "*" * 10, F, ""),  # markdown does not count towards the 30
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
    assert decision.parse_error == why
    assert decision.reflection == ""


@pytest.mark.parametrize(("reply", "action", "reflection"), OBJECT_REPLIES)
def test_the_object_itself_is_read_escapes_decoded(reply: str, action: Action, reflection: str) -> None:
    parsed = parse_reply(reply, fallback=FALLBACK)
    assert (parsed.action, parsed.reflection, parsed.parse_error) == (action, reflection, None)


@pytest.mark.parametrize(("reply", "action", "reflection"), RECOVERED_REPLIES)
def test_broken_replies_are_recovered(reply: str, action: Action, reflection: str | None) -> None:
    parsed = parse_reply(reply, fallback=R)
    assert (parsed.action, parsed.parse_error) == (action, None)
    if reflection is not None:
        assert parsed.reflection == reflection


def test_an_action_nested_deeper_than_four_objects_is_not_looked_for() -> None:
    value = '"st\\u006fp"'  # "stop" with a JSON escape: only the parsed object can read it
    four = '{"a": {"b": {"c": {"d": {"action": VALUE}}}}}'.replace("VALUE", value)
    five = '{"a": {"b": {"c": {"d": {"e": {"action": VALUE}}}}}}'.replace("VALUE", value)
    assert parse_reply(four, fallback=L).action is S
    deep = parse_reply(five, fallback=L)
    assert deep.action is L
    assert deep.parse_error == "the reply has an 'action' key but its value is missing, cut off or not quoted"


def test_a_parser_bug_becomes_a_parse_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(text: str, fallback: Action) -> object:
        raise RuntimeError("boom")

    monkeypatch.setattr(parsing, "_parse", broken)
    parsed = parse_reply('{"action": "stop"}', fallback=R)
    assert (parsed.action, parsed.parse_error) == (R, "parser failed: RuntimeError: boom")


@pytest.mark.parametrize(
    ("spelling", "action"),
    [("Move Forward", F), ("MOVE_FORWARD", F), ("go straight", F), ("rotate left", L), ("Turn-Right", R), ("halt", S)],
)
def test_action_spellings(spelling: str, action: Action) -> None:
    assert normalize_action(spelling) is action


def test_unknown_spelling_is_none() -> None:
    assert normalize_action("fly") is None
    assert normalize_action(3) is None


@settings(max_examples=examples(300), deadline=None)
@given(st.text(max_size=400))
def test_never_raises_on_arbitrary_text(text: str) -> None:
    decision = parse_reply(text, fallback=FALLBACK)
    assert isinstance(decision, ParsedReply)
    assert decision.action in Action


@settings(max_examples=examples(100), deadline=None)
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


@settings(max_examples=examples(200), deadline=None)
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


@settings(max_examples=examples(200), deadline=None)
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
    assert schema["type"] == "object"
    assert REPLY_SCHEMA["properties"]["reflection"]["maxLength"] == 300


def test_json_objects_lists_every_parsable_object_in_order() -> None:
    text = 'first {"choice": 2} then ```json\n{"choice": "stop", "why": "here",}\n``` and {bad} {\'a\': 1}'
    assert parsing.json_objects(text) == [{"choice": 2}, {"choice": "stop", "why": "here"}, {"a": 1}]
    assert parsing.json_objects("no object at all") == []


def test_json_objects_reads_only_the_first_characters_of_a_long_reply() -> None:
    inside = '{"choice": 1}'
    assert parsing.json_objects(inside + " " * (parsing.MAX_PARSE_CHARS - len(inside))) == [{"choice": 1}]
    late = " " * parsing.MAX_PARSE_CHARS + '{"choice": 1}'
    assert parsing.json_objects(late) == []
    edge = " " * (parsing.MAX_PARSE_CHARS - len(inside)) + inside  # ends exactly at the limit
    assert parsing.json_objects(edge) == [{"choice": 1}]
    assert parsing.json_objects(" " + edge) == []  # one character past the limit: its closing brace is cut


def test_json_objects_never_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(_text: str) -> list:
        raise RecursionError("deep")

    monkeypatch.setattr(parsing, "_objects", broken)
    assert parsing.json_objects('{"choice": 1}') == []
