"""Options every VLM strategy can turn on: looking around before deciding, and verifying a stop.

Look-around (``agent.look_around``): before a decision the agent turns a full circle, ``360 / spec.turn_deg``
turns, each a counted step with no model call, and the decision's prompt gets a strip of
``agent.look_around_views`` of the frames it saw, labelled with their headings relative to the agent's
heading now. When observations carry a panorama (``spec.panorama_views``) the strip is taken from it and
costs no step.

Stop verification (``agent.stop_votes``): when the model chooses stop, ``stop_votes - 1`` further calls
(tag ``verify_stop``) show the current view, the instruction and the history and ask whether the end of the
instruction has been reached; the first "no" vetoes the stop, which is replaced by the alternative that
reply names. A reply that cannot be read lets the stop stand (the record says why).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

import jinja2
import numpy as np

from plugnav.agent.parsing import json_objects
from plugnav.core import (
    Action,
    AgentSpec,
    CallTrace,
    Completion,
    ContentPart,
    ImagePart,
    ModelCall,
    Observation,
    trace_call,
)
from plugnav.errors import ConfigError
from plugnav.geometry import wrap_angle

LOOK_NEVER = "never"
LOOK_START = "start"
LOOK_EVERY = "every_decision"
LOOK_MODES = (LOOK_NEVER, LOOK_START, LOOK_EVERY)
VERIFY_TAG = "verify_stop"
OPTIONS_DIR = Path(__file__).parent / "prompts" / "options"

T = TypeVar("T")


def resolve_look_around(value: str, strategy_default: str) -> str:
    """``agent.look_around`` with ``auto`` replaced by the strategy's default."""
    mode = strategy_default if value == "auto" else value
    if mode not in LOOK_MODES:
        raise ConfigError(f"agent.look_around must be auto, {', '.join(LOOK_MODES)}; got {value!r}")
    return mode


@dataclass(frozen=True, eq=False)
class AroundView:
    """One view of a look-around strip."""

    offset_deg: float  # heading relative to the agent's heading at the decision, left adds, in (-180, 180]
    rgb: np.ndarray  # (H, W, 3) uint8
    frame: int | None = None  # the episode frame it is (None for a panorama view)
    depth: np.ndarray | None = None

    @property
    def label(self) -> str:
        """``ahead``, ``60 deg left``, ``behind``, ``120 deg right``."""
        degrees = round(self.offset_deg)
        if degrees == 0:
            return "ahead"
        if abs(degrees) == 180:
            return "behind"
        return f"{abs(degrees)} deg {'left' if degrees > 0 else 'right'}"


def look_around_turns(spec: AgentSpec) -> int:
    """Turns in a full circle: 24 at 15 degrees."""
    return max(1, round(360.0 / spec.turn_deg))


class LookAround:
    """Runs the look-around turns and hands the strip of views to the next decision.

    Call :meth:`turn` at every point where the agent would decide: it returns the turn to make while a
    look-around runs, ``None`` when the agent should decide now; then :meth:`take_views` gives the strip of a
    look-around that has just finished (once), or ``()``.
    """

    def __init__(self, mode: str, views: int, spec: AgentSpec) -> None:
        if mode not in LOOK_MODES:
            raise ConfigError(f"agent.look_around must be one of {', '.join(LOOK_MODES)}; got {mode!r}")
        self.mode = mode
        self.views = views
        self.spec = spec
        self._seen: list[AroundView] = []
        self._running = False
        self._started = False
        self._fresh: tuple[AroundView, ...] = ()

    def reset(self, spec: AgentSpec) -> None:
        self.spec = spec
        self._seen, self._running, self._started, self._fresh = [], False, False, ()

    def turn(self, observation: Observation, frame: int) -> Action | None:
        if self.mode == LOOK_NEVER:
            return None
        due = self.mode == LOOK_EVERY or not self._started
        if not self._running and not (due and not self._fresh):
            return None
        if not self._running and observation.panorama:
            self._started = True
            self._fresh = self._from_panorama(observation)
            return None
        turns = look_around_turns(self.spec)
        if not self._running:
            self._running, self._started = True, True
            self._seen = [AroundView(0.0, observation.rgb, frame, observation.depth)]
            return Action.TURN_LEFT
        self._seen.append(AroundView(len(self._seen) * self.spec.turn_deg, observation.rgb, frame, observation.depth))
        if len(self._seen) <= turns:
            return Action.TURN_LEFT
        self._running = False
        self._fresh = self._strip(self._seen[:turns])
        return None

    def take_views(self) -> tuple[AroundView, ...]:
        views, self._fresh = self._fresh, ()
        return views

    @property
    def running(self) -> bool:
        return self._running

    def _strip(self, seen: Sequence[AroundView]) -> tuple[AroundView, ...]:
        picked = []
        for j in range(min(self.views, len(seen))):
            view = seen[round(j * len(seen) / self.views) % len(seen)]
            offset = math.degrees(wrap_angle(math.radians(view.offset_deg)))
            picked.append(AroundView(offset, view.rgb, view.frame, view.depth))
        return tuple(picked)

    def _from_panorama(self, observation: Observation) -> tuple[AroundView, ...]:
        seen = [AroundView(0.0, observation.rgb, None, observation.depth)] + [
            AroundView(math.degrees(v.yaw_offset_rad), v.rgb, None, v.depth)
            for v in observation.panorama
            if abs(wrap_angle(v.yaw_offset_rad)) > 1e-6
        ]
        seen.sort(key=lambda v: v.offset_deg % 360.0)
        return self._strip(seen)


def strip_parts(views: Sequence[AroundView], spec: AgentSpec) -> list[ContentPart]:
    """The look-around strip as prompt parts: an introduction, then each view's label and image."""
    parts: list[ContentPart] = [
        render_option("views.j2", turns=look_around_turns(spec), turn_deg=round(spec.turn_deg), count=len(views))
    ]
    for view in views:
        parts.append(f"View {view.label}:")
        parts.append(ImagePart(view.rgb, view.frame))
    return parts


@dataclass(frozen=True)
class Verdict(Generic[T]):
    """What a verify_stop reply says."""

    reached: bool  # the end of the instruction has been reached: the stop stands
    alternative: T | None  # what to do instead when it has not
    reflection: str = ""
    parse_error: str | None = None


def verify_schema(alternatives: Sequence[Any], max_reflection_chars: int) -> dict[str, Any]:
    """The JSON schema of a verify_stop reply: ``reached`` first, then what to do instead, then why."""
    return {
        "type": "object",
        "properties": {
            "reached": {"type": "boolean"},
            "alternative": {"enum": list(alternatives)},
            "reflection": {"type": "string", "maxLength": max_reflection_chars},
        },
        "required": ["reached", "alternative", "reflection"],
        "additionalProperties": False,
    }


_YES = {"true", "yes", "y", "reached", "1"}
_NO = {"false", "no", "n", "not reached", "0"}


def parse_verdict(text: str, read_alternative: Callable[[object], T | None]) -> Verdict[T]:
    """Read a verify_stop reply; never raises. Unreadable replies confirm the stop (the model chose it once)."""
    for obj in reversed(json_objects(text)):
        lowered = {str(k).strip().lower(): v for k, v in obj.items()}
        if "reached" not in lowered:
            continue
        raw = lowered["reached"]
        word = str(raw).strip().lower()
        reached = raw if isinstance(raw, bool) else True if word in _YES else False if word in _NO else None
        reflection = str(lowered.get("reflection", "") or "").strip()
        if reached is None:
            return Verdict(True, None, reflection, f"'reached' is {raw!r}, not true or false")
        alternative = read_alternative(lowered.get("alternative"))
        if not reached and alternative is None:
            return Verdict(True, None, reflection, f"'alternative' {lowered.get('alternative')!r} is not an option")
        return Verdict(reached, alternative, reflection)
    return Verdict(True, None, "", "the reply has no JSON object with a 'reached' key")


@dataclass(frozen=True)
class StopChecked(Generic[T]):
    """The outcome of the stop check."""

    veto: Verdict[T] | None  # the first verdict that vetoed the stop; None: the stop stands
    traces: tuple[CallTrace, ...]  # the verify_stop calls, in order
    unreadable: tuple[str, ...] = ()  # why replies could not be read (they let the stop stand)

    def extras(self) -> dict[str, Any]:
        """What a decision's record keeps of the check (``vetoed_stop``, ``verify_stop_unreadable``)."""
        out: dict[str, Any] = {}
        if self.veto is not None:
            out["vetoed_stop"] = True
        if self.unreadable:
            out["verify_stop_unreadable"] = list(self.unreadable)
        return out


StopCheck = Generator[list[ModelCall], list[Completion], StopChecked[T]]


def confirm_stop(
    votes: int, make_call: Callable[[], ModelCall], read_alternative: Callable[[object], T | None]
) -> StopCheck[T]:
    """Ask ``votes - 1`` verify_stop calls in turn, until one vetoes the stop.

    An unreadable reply is kept in ``unreadable``, not as the trace's ``parse_error``: that field says why a
    decision fell back to its fallback action, and a stop check never makes it fall back.
    """
    traces: list[CallTrace] = []
    unreadable: list[str] = []
    for _ in range(votes - 1):
        call = make_call()
        (completion,) = yield [call]
        verdict = parse_verdict(completion.text, read_alternative)
        traces.append(trace_call(call, completion))
        if verdict.parse_error is not None:
            unreadable.append(verdict.parse_error)
        if not verdict.reached:
            return StopChecked(verdict, tuple(traces), tuple(unreadable))
    return StopChecked(None, tuple(traces), tuple(unreadable))


@functools.cache
def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(OPTIONS_DIR)),
        undefined=jinja2.StrictUndefined,
        autoescape=False,  # plain-text prompts
        trim_blocks=True,
        lstrip_blocks=True,
    )


def option_templates(look_around_mode: str, stop_votes: int) -> list[tuple[str, Path]]:
    """The ``(name, path)`` of each option template a strategy renders with these settings, for its prompt hash."""
    files = []
    if look_around_mode != LOOK_NEVER:
        files.append(("options/views.j2", OPTIONS_DIR / "views.j2"))
    if stop_votes > 1:
        files.append(("options/verify_stop.j2", OPTIONS_DIR / "verify_stop.j2"))
    return files


def render_option(name: str, **context: Any) -> str:
    """Render ``prompts/options/<name>`` (``views.j2``, ``verify_stop.j2``)."""
    try:
        return _environment().get_template(name).render(**context).strip()
    except jinja2.TemplateError as exc:
        raise ConfigError(f"prompt template {OPTIONS_DIR / name}: {exc}") from None
