"""A waypoints reply -> the chosen number or ``"stop"``. Lenient about form, never raises.

Accepted: a JSON object (or Python dict literal) with a ``choice`` key whose value is an offered number (an
int, or a string of digits, "#2", "option 2") or "stop"; a cut-off object whose ``choice`` value is complete;
a bare number or "stop" and nothing else.
"""

from __future__ import annotations

import re
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

from plugnav.agent.parsing import MAX_PARSE_CHARS, json_objects

STOP = "stop"
Choice = int | str  # an offered number, or STOP

_CHOICE_VALUE = re.compile(r"""["']?\bchoice\b["']?\s*[:=]\s*["']?\s*(?:#|option\s*|number\s*)?(\d+|stop)""", re.I)
_BARE = re.compile(r"^\s*[\"'*`#(\[]*\s*(?:choice|option|number)?\s*[:#=-]?\s*(\d+|stop)\s*[\"'*`.)\]!]*\s*$", re.I)
_REFLECTION = re.compile(r"""["']?\breflection\b["']?\s*[:=]\s*["']?(.*)""", re.I | re.S)


@dataclass(frozen=True)
class ParsedChoice:
    choice: Choice | None  # None when nothing usable was found
    reflection: str = ""
    parse_error: str | None = None


def choice_schema(numbers: Collection[int], max_reflection_chars: int) -> dict[str, Any]:
    """JSON schema of a reply: ``choice`` (one of ``numbers`` or "stop") first, then a capped reflection."""
    return {
        "type": "object",
        "properties": {
            "choice": {"enum": [*numbers, STOP]},
            "reflection": {"type": "string", "maxLength": max_reflection_chars},
        },
        "required": ["choice", "reflection"],
        "additionalProperties": False,
    }


def read_choice(value: object, numbers: Collection[int]) -> Choice | None:
    """The offered choice ``value`` names, or ``None``."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float) and float(value).is_integer():
        return int(value) if int(value) in numbers else None
    if isinstance(value, str):
        match = _BARE.match(value)
        if match is None:
            return None
        word = match.group(1).lower()
        if word == STOP:
            return STOP
        return int(word) if int(word) in numbers else None
    return None


def parse_choice(text: str, numbers: Collection[int]) -> ParsedChoice:
    """Read a waypoints reply; never raises on any string."""
    try:
        return _parse(text[:MAX_PARSE_CHARS], numbers)
    except Exception as exc:  # a parser bug must not end an episode
        return ParsedChoice(None, parse_error=f"parser failed: {type(exc).__name__}: {exc}")


def _parse(text: str, numbers: Collection[int]) -> ParsedChoice:
    offered = ", ".join([*map(str, numbers), STOP])
    if not text.strip():
        return ParsedChoice(None, parse_error="the reply is empty")
    bad: list[str] = []
    for obj in reversed(json_objects(text)):
        lowered = {str(k).strip().lower(): v for k, v in obj.items()}
        if "choice" not in lowered:
            continue
        choice = read_choice(lowered["choice"], numbers)
        reflection = str(lowered.get("reflection", "") or "").strip()
        if choice is not None:
            return ParsedChoice(choice, reflection)
        bad.append(repr(lowered["choice"]))
    if bad:
        return ParsedChoice(None, parse_error=f"choice {bad[0]} is not one of {offered}")
    match = _CHOICE_VALUE.search(text)
    if match is not None:
        choice = read_choice(match.group(1), numbers)
        if choice is not None:
            rest = _REFLECTION.search(text)
            reflection = rest.group(1).strip().rstrip("}").rstrip().rstrip("\"'") if rest else ""
            return ParsedChoice(choice, reflection)
    choice = read_choice(text.strip(), numbers)
    if choice is not None:
        return ParsedChoice(choice)
    return ParsedChoice(None, parse_error=f"the reply names no offered choice ({offered}) under a 'choice' key")
