"""Asking a VLM again after a reply it could not use: the retry loop every strategy's decision shares."""

from __future__ import annotations

from collections.abc import Callable, Generator
from typing import Protocol, TypeVar

from plugnav.core import CallTrace, Completion, ModelCall, trace_call


class Parsed(Protocol):
    @property
    def parse_error(self) -> str | None:
        """Why the reply cannot be used; ``None`` when it can."""
        ...


P = TypeVar("P", bound=Parsed)


def ask_until_usable(
    call: ModelCall,
    read: Callable[[str], P],
    retry: Callable[[ModelCall, str, str], ModelCall],
    retries: int,
) -> Generator[list[ModelCall], list[Completion], tuple[P, list[CallTrace]]]:
    """Ask ``call``; while ``read`` finds the reply unusable, ask ``retry(call, reply, error)`` (``retries`` at most).

    Returns:
        the last reply as ``read`` it, and a trace of every call made (failed replies included).
    """
    traces: list[CallTrace] = []
    while True:
        (completion,) = yield [call]
        parsed = read(completion.text)
        traces.append(trace_call(call, completion, parse_error=parsed.parse_error))
        if parsed.parse_error is None or len(traces) > retries:
            return parsed, traces
        call = retry(call, completion.text, parsed.parse_error)
