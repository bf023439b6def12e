"""Where a reply's decision sits: the characters of the value that decides what the agent does.

A reply is the strategy's JSON (``{"action": "move_forward", ...}``, ``{"choice": 2, ...}``, a stop check's
``{"reached": false, ...}``); its decision is the value of the first of :data:`DECISION_KEYS` in the text,
without the quotes of a string. ``train sft --decision-weight K`` weights the tokens that overlap it.
"""

from __future__ import annotations

import re

DECISION_KEYS = ("action", "choice", "reached")
"""The keys whose value decides: the seed strategy's, the waypoints strategy's, a stop check's."""

_VALUE = re.compile(r'"(?P<key>action|choice|reached)"\s*:\s*(?:"(?P<text>[^"\\]*)"|(?P<bare>[-\w.]+))')


def decision_span(reply: str) -> tuple[int, int] | None:
    """``[start, end)`` of the first decision value in ``reply`` (a string's content, or a number/true/false).

    ``None`` when the reply names none of :data:`DECISION_KEYS` (such a row is learned with weight 1 throughout).
    """
    match = _VALUE.search(reply)
    if match is None:
        return None
    group = "text" if match.group("text") is not None else "bare"
    start, end = match.span(group)
    return (start, end) if end > start else None
