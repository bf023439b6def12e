"""Model text -> ``ParsedReply``. Lenient about form, strict about meaning, and never raises.

What is accepted, in the order it is tried:

1. A JSON object anywhere in the text (also inside code fences, after chatty prose), parsed
   strictly, then with trailing commas removed, then as a Python dict literal (single quotes,
   ``True``/``None``: Duan and Tang's prompt showed a Python-dict example, so models answer that
   way). Keys match in any letter case; extra keys are ignored; an object nested in another one
   is found. When several objects carry an action, the last one wins (models that think aloud or
   echo the example give their answer last).
2. A broken or cut-off object (``max_new_tokens`` reached inside the reflection) whose ``action``
   value is complete: the action is read with a pattern, the reflection is whatever was written.
3. A bare action name and nothing else (``turn left``, ``**STOP**``, ``Action: move_forward``).

Action values are matched after lower-casing and dropping everything but letters, so
``"Move Forward"``, ``"move-forward"``, ``"TURN_RIGHT"`` and ``"forward"`` all work.
Anything else becomes ``ParsedReply(action=fallback, parse_error=<why>)``.
"""

from __future__ import annotations

import ast
import json
import re
import warnings
from dataclasses import dataclass
from typing import Any

from plugnav.core import Action


@dataclass(frozen=True)
class ParsedReply:
    """What a reply says: the action (``fallback`` when nothing usable was found) and the reflection."""

    action: Action
    reflection: str = ""
    parse_error: str | None = None  # why the fallback was used; None when the reply named an action


DEFAULT_REFLECTION_MAX_CHARS = 300
"""Default schema cap on the reflection; ``AgentConfig.reflection_max_chars`` sets it per run."""

MAX_PARSE_CHARS = 20_000
"""Replies longer than this are cut before parsing, which bounds the parser's time on any input."""

_MAX_NESTING = 4  # how deep inside nested objects an "action" key is looked for

# Spellings seen in VLM replies, keyed by the letters-only lower-case form.
_ACTION_SPELLINGS: dict[str, Action] = {}
for _action, _spellings in {
    Action.MOVE_FORWARD: (
        "move forward",
        "move forwards",
        "forward",
        "forwards",
        "go forward",
        "go forwards",
        "walk forward",
        "step forward",
        "move ahead",
        "go ahead",
        "ahead",
        "go straight",
        "move straight",
        "straight",
    ),
    Action.TURN_LEFT: ("turn left", "left", "rotate left", "go left", "look left", "left turn"),
    Action.TURN_RIGHT: ("turn right", "right", "rotate right", "go right", "look right", "right turn"),
    Action.STOP: ("stop", "halt", "stop here", "done", "finish", "finished"),
}.items():
    for _spelling in _spellings:
        _ACTION_SPELLINGS[_spelling.replace(" ", "")] = _action

_ACTION_NAMES = ", ".join(a.value for a in Action)
_FENCE = re.compile(r"```[A-Za-z0-9_-]*")
_TRAILING_COMMA = re.compile(r",(\s*[}\]])")
# `action` key followed by a complete quoted value, or by one or two unquoted words.
_ACTION_VALUE = re.compile(
    r"""["']?\baction\b["']?\s*[:=]\s*"""
    r"""(?:"([^"\n]{0,60})"|'([^'\n]{0,60})'|([A-Za-z][\w-]*(?:[ \t]+[A-Za-z][\w-]*)?))""",
    re.IGNORECASE,
)
_ACTION_KEY = re.compile(r"""["']?\baction\b["']?\s*[:=]""", re.IGNORECASE)
_REFLECTION_VALUE = re.compile(r"""["']?\breflection\b["']?\s*[:=]\s*["']?""", re.IGNORECASE)
_BARE_PREFIX = re.compile(r"^\s*(?:final\s+)?(?:action|answer|decision)\s*[:=-]\s*", re.IGNORECASE)


def reply_schema(max_reflection_chars: int = DEFAULT_REFLECTION_MAX_CHARS) -> dict[str, Any]:
    """JSON schema of a reply, for constrained decoding.

    ``action`` comes first so that a reply cut off by ``max_new_tokens`` still has its action, and
    the reflection is capped so that constrained replies can finish within the token budget.
    """
    return {
        "type": "object",
        "properties": {
            "action": {"enum": [a.value for a in Action]},
            "reflection": {"type": "string", "maxLength": max_reflection_chars},
        },
        "required": ["action", "reflection"],
        "additionalProperties": False,
    }


REPLY_SCHEMA: dict[str, Any] = reply_schema()
"""The reply schema with the default reflection cap."""


def normalize_action(value: object) -> Action | None:
    """The action a spelling names (``"Move Forward"`` -> ``MOVE_FORWARD``), or ``None``."""
    if not isinstance(value, str):
        return None
    return _ACTION_SPELLINGS.get(re.sub(r"[^a-z]", "", value.lower()))


def parse_reply(text: str, *, fallback: Action) -> ParsedReply:
    """Read the model's reply; never raises on any string.

    Args:
        text: the model's raw reply.
        fallback: the action taken when nothing usable is found.

    Returns:
        A ``ParsedReply``; its ``parse_error`` says why when ``fallback`` was used.
    """
    try:
        return _parse(text, fallback)
    except Exception as exc:  # a parser bug must not end an episode; say what happened instead
        return ParsedReply(action=fallback, parse_error=f"parser failed: {type(exc).__name__}: {exc}")


def _parse(text: str, fallback: Action) -> ParsedReply:
    body = _FENCE.sub(" ", text[:MAX_PARSE_CHARS])
    if not body.strip():
        return ParsedReply(action=fallback, parse_error="the reply is empty")

    bad_values: list[str] = []
    for obj in reversed(_objects(body)):
        found = _find_action(obj, 0)
        if found is None:
            continue
        raw_action, reflection = found
        action = normalize_action(raw_action)
        if action is not None:
            return ParsedReply(action=action, reflection=_as_text(reflection))
        bad_values.append(repr(raw_action))
    if bad_values:
        return ParsedReply(
            action=fallback,
            parse_error=f"action {bad_values[0]} is not one of {_ACTION_NAMES}",
        )

    recovered = _recover(body)
    if recovered is not None:
        action, reflection = recovered
        return ParsedReply(action=action, reflection=reflection)

    action = _bare_action(body)
    if action is not None:
        return ParsedReply(action=action)

    return ParsedReply(action=fallback, parse_error=_explain(body))


def _objects(text: str) -> list[dict[str, Any]]:
    """Every top-level ``{...}`` span that parses as a mapping, in order of appearance."""
    out: list[dict[str, Any]] = []
    for span in _brace_spans(text):
        obj = _load_object(span)
        if obj is not None:
            out.append(obj)
    return out


def _brace_spans(text: str) -> list[str]:
    """Balanced top-level ``{...}`` spans; quotes are tracked only inside braces (prose has apostrophes)."""
    spans: list[str] = []
    depth = 0
    start = 0
    quote = ""
    escaped = False
    for i, ch in enumerate(text):
        if depth == 0:
            if ch == "{":
                depth, start, quote = 1, i, ""
            continue
        if quote:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == quote or ch == "\n":  # a newline ends a runaway string: objects are short
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth == 0:
                spans.append(text[start : i + 1])
    return spans


def _load_object(span: str) -> dict[str, Any] | None:
    candidates = (span, _TRAILING_COMMA.sub(r"\1", span))
    for candidate in candidates:
        try:
            value = json.loads(candidate, strict=False)  # strict=False: raw control characters in strings
        except (ValueError, RecursionError):
            continue
        if isinstance(value, dict):
            return value
    for candidate in candidates:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # invalid escapes in model text warn; they are not our code's
                value = ast.literal_eval(candidate)
        except Exception:  # literal_eval raises many kinds (SyntaxError, ValueError, MemoryError, ...)
            continue
        if isinstance(value, dict):
            return value
    return None


def _find_action(obj: dict[Any, Any], depth: int) -> tuple[object, object] | None:
    """``(action value, reflection value)`` from the object or one nested in it."""
    lowered = {str(k).strip().lower(): v for k, v in obj.items()}
    if "action" in lowered:
        return lowered["action"], lowered.get("reflection", "")
    if depth >= _MAX_NESTING:
        return None
    for value in obj.values():
        if isinstance(value, dict):
            found = _find_action(value, depth + 1)
            if found is not None:
                return found
    return None


def _as_text(value: object) -> str:
    if isinstance(value, str):
        return value.strip()
    if value is None:
        return ""
    try:
        return json.dumps(value, ensure_ascii=False)
    except (TypeError, ValueError):
        return str(value)


def _recover(text: str) -> tuple[Action, str] | None:
    """Action and partial reflection from a broken or cut-off object; the last complete action wins.

    Words inside a reflection ("next action: stop at the table") are not the reply's action.
    """
    inside = _reflection_spans(text)
    for match in reversed(list(_ACTION_VALUE.finditer(text))):
        if any(start <= match.start() < end for start, end in inside):
            continue
        value = next(g for g in match.groups() if g is not None)
        action = normalize_action(value)
        if action is None and match.group(3) is not None:
            action = normalize_action(value.split()[0])  # unquoted: "action: left because ..." -> "left"
        if action is not None:
            return action, _partial_reflection(text)
    return None


def _reflection_spans(text: str) -> list[tuple[int, int]]:
    """Character spans of every reflection value: to its closing quote, or to the end when cut off.

    A span starts at the opening quote: an ``action`` pattern may start with a quote, so a reflection that
    begins with "action: stop ..." would otherwise start just outside its own span.
    """
    spans = []
    for match in _REFLECTION_VALUE.finditer(text):
        opener = text[match.end() - 1] if text[match.end() - 1] in "\"'" else ""
        end = len(text)
        pattern = rf"(?<!\\){re.escape(opener)}\s*[,}}]" if opener else r"[,}\n]"  # unquoted: to the next field
        close = re.search(pattern, text[match.end() :])
        if close is not None:
            end = match.end() + close.start()
        spans.append((match.end() - len(opener), end))
    return spans


def _partial_reflection(text: str) -> str:
    """The reflection's text up to its closing quote, or up to the end when the reply was cut off."""
    match = _REFLECTION_VALUE.search(text)
    if match is None:
        return ""
    rest = text[match.end() :]
    opener = text[match.end() - 1] if text[match.end() - 1] in "\"'" else ""
    if opener:
        end = re.search(rf"(?<!\\){re.escape(opener)}\s*[,}}]", rest)
        if end is not None:
            rest = rest[: end.start()]
    return rest.strip().rstrip("}").rstrip().rstrip("\"'").strip()


def _bare_action(text: str) -> Action | None:
    """The action when the whole reply is just an action name (markdown, quotes and punctuation aside)."""
    stripped = _BARE_PREFIX.sub("", text.strip())
    stripped = stripped.strip(" \t\r\n`*_\"'.!:;,()[]<>")
    if len(stripped) > 30:
        return None
    return normalize_action(stripped)


def _explain(text: str) -> str:
    if "{" in text and _ACTION_KEY.search(text):
        return "the reply has an 'action' key but its value is missing, cut off or not quoted"
    if "{" in text:
        return "the reply has no complete JSON object with an 'action' key"
    return f"the reply is not a JSON object and not a bare action name ({_ACTION_NAMES})"


def json_objects(text: str) -> list[dict[str, Any]]:
    """Every ``{...}`` object in a reply that parses (strict JSON, trailing commas, Python literals), in order."""
    try:
        return _objects(_FENCE.sub(" ", text[:MAX_PARSE_CHARS]))
    except Exception:  # never raise on model text
        return []
