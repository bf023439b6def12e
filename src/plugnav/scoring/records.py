"""The run record: ``EpisodeRecord`` (one JSON line per finished episode) and its per-step ``StepDecision``.

A record holds everything needed to recompute its metrics and to draw and replay the episode: poses,
distances, and per step the decision with every model call that led to it (:class:`~plugnav.core.CallTrace`).
``from_dict`` reads every format in ``READABLE_FORMATS`` and converts older ones. The folder a run
writes is :mod:`plugnav.eval.run_folder`; its summary :mod:`plugnav.scoring.summary`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from plugnav.core import CallTrace, Point
from plugnav.scoring.metrics import DistanceFn, DtwMethod, episode_metrics, euclidean

END_STOPPED = "stopped"  # the agent called stop
END_MAX_STEPS = "max_steps"  # the step budget ran out without a stop (VLN-CE: no stop, no success)
END_ERROR = "error"  # the simulator or the model raised; the message is in `error`
END_REACHED_GOAL = "reached_goal"  # stop_on_success ended it within the success distance (privileged)
END_REASONS = (END_STOPPED, END_MAX_STEPS, END_ERROR, END_REACHED_GOAL)
RECORD_FORMAT = 2  # bumped when a field of EpisodeRecord changes meaning; 2: per-call traces in decisions
READABLE_FORMATS = (1, 2)  # formats from_dict reads (1: one reply per decision)


@dataclass(frozen=True)
class StepDecision:
    """What the agent decided at one step and every model call that led there (one per decision, stop included)."""

    action: str  # an Action value: "move_forward", "turn_left", "turn_right", "stop"
    reflection: str = ""
    collided: bool = False  # the move was blocked (move_forward only)
    calls: tuple[CallTrace, ...] = ()  # every model call of the step, in order, failed replies included
    extras: Mapping[str, Any] = field(default_factory=dict)  # what the strategy kept (a chosen waypoint, ...)

    @property
    def raw_text(self) -> str:
        """The last reply of the step ("" for a step without a model call)."""
        return self.calls[-1].reply if self.calls else ""

    @property
    def parse_error(self) -> str | None:
        """Why the last reply could not be used (the action is then the fallback)."""
        return self.calls[-1].parse_error if self.calls else None

    @property
    def retries(self) -> int:
        """Re-asks after a reply that did not parse."""
        return sum(call.tag == RETRY_TAG for call in self.calls) + int(self.extras.get(FORMAT1_RETRIES, 0))

    @property
    def prompt_tokens(self) -> int | None:
        return _token_sum(call.prompt_tokens for call in self.calls)

    @property
    def completion_tokens(self) -> int | None:
        return _token_sum(call.completion_tokens for call in self.calls)

    @property
    def latency_s(self) -> float:
        """Model time of the step's calls (a batch's wall time each, when batched)."""
        return sum(call.latency_s for call in self.calls)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StepDecision:
        """A decision as written by this version, or by format 1 (one reply per decision, no traces)."""
        if "calls" not in data:
            return _format1_decision(data)
        return cls(
            action=data["action"],
            reflection=data.get("reflection", ""),
            collided=bool(data.get("collided", False)),
            calls=tuple(CallTrace(**call) for call in data["calls"]),
            extras=dict(data.get("extras", {})),
        )


RETRY_TAG = "retry"  # the tag of a re-ask after an unusable reply
FORMAT1_RETRIES = "format1_retries"  # a format-1 decision's retry count (its re-asked replies were not kept)


def _format1_decision(data: Mapping[str, Any]) -> StepDecision:
    """Format 1 kept one reply per decision, with tokens and latency summed over its attempts: one trace."""
    calls: tuple[CallTrace, ...] = ()
    if data.get("raw_text") or data.get("prompt_tokens") is not None or data.get("parse_error") is not None:
        calls = (
            CallTrace(
                tag="decide",
                prompt="",
                reply=data.get("raw_text", ""),
                prompt_tokens=data.get("prompt_tokens"),
                completion_tokens=data.get("completion_tokens"),
                latency_s=float(data.get("latency_s", 0.0)),
                parse_error=data.get("parse_error"),
            ),
        )
    retries = int(data.get("retries", 0))
    return StepDecision(
        action=data["action"],
        reflection=data.get("reflection", ""),
        collided=bool(data.get("collided", False)),
        calls=calls,
        extras={FORMAT1_RETRIES: retries} if retries else {},
    )


def _token_sum(values: Iterable[int | None]) -> int | None:
    """The sum of the counts a backend reported; ``None`` when it reported none."""
    known = [v for v in values if v is not None]
    return sum(known) if known else None


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished episode, with everything needed to recompute its metrics and draw it.

    ``positions``, ``headings`` and ``distances`` start with the start pose and get one entry after
    every moving action (a stop does not move, so it adds none); ``decisions`` has one entry per
    decision, stop included, so ``steps == len(decisions)``.
    """

    episode_id: str
    scene_id: str
    instruction: str
    goal_position: Point
    end_reason: str  # one of END_REASONS
    stop_called: bool  # True for "stopped" and "reached_goal"
    steps: int  # decisions made, stop included
    positions: tuple[Point, ...] = ()  # metres, Habitat convention, start first
    headings: tuple[float, ...] = ()  # radians, Habitat yaw, aligned with positions
    distances: tuple[float | None, ...] = ()  # geodesic metres to the goal, aligned with positions
    decisions: tuple[StepDecision, ...] = ()
    success_distance: float = 3.0  # metres
    shortest_distance: float | None = None  # geodesic start -> goal measured at reset (SPL's denominator)
    reference_path: tuple[Point, ...] = ()
    gt_locations: tuple[Point, ...] = ()  # dense ground-truth path for nDTW, when the episode has one
    error: str | None = None  # "where: ExceptionType: message" for end_reason "error"
    metrics: Mapping[str, float] = field(default_factory=dict)  # episode_metrics(...) of this record
    # The simulator's own scores where it keeps them (habitat-lab: distance_to_goal, success, spl).
    backend_metrics: Mapping[str, float | str] = field(default_factory=dict)
    index: int = 0  # the episode's position in the run's episode list (report order)
    has_goal: bool = True  # False: the episode had no goal (a test split); distances and metrics are then empty
    instruction_id: str | None = None  # RxR-CE: the instruction's id, the key of its leaderboard prediction
    language: str | None = None  # RxR-CE: the instruction's language
    started_at: float = 0.0  # unix seconds
    wall_time_s: float = 0.0  # reset to the last step, seconds
    format: int = RECORD_FORMAT

    @property
    def actions(self) -> tuple[str, ...]:
        return tuple(d.action for d in self.decisions)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (tuples become lists, ``actions`` is added for readers of the file)."""
        out = asdict(self)
        out["metrics"] = dict(self.metrics)
        out["backend_metrics"] = dict(self.backend_metrics)
        out["actions"] = list(self.actions)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeRecord:
        """A record of any readable format, converted to the current one."""
        version = data.get("format", 1)
        if version not in READABLE_FORMATS:
            raise ValueError(f"record format {version!r}; this plugnav reads formats {READABLE_FORMATS}")
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        values["goal_position"] = _point(values["goal_position"])
        for name in ("positions", "reference_path", "gt_locations"):
            values[name] = tuple(_point(p) for p in values.get(name, ()))
        values["headings"] = tuple(float(h) for h in values.get("headings", ()))
        values["distances"] = tuple(None if d is None else float(d) for d in values.get("distances", ()))
        values["decisions"] = tuple(StepDecision.from_dict(d) for d in values.get("decisions", ()))
        values["metrics"] = dict(values.get("metrics", {}))
        values["format"] = RECORD_FORMAT
        values["backend_metrics"] = dict(values.get("backend_metrics", {}))
        return cls(**values)

    def to_json(self) -> str:
        """One line of JSON (non-finite numbers become null: JSON has no inf)."""
        return json.dumps(finite_json(self.to_dict()), ensure_ascii=False, separators=(",", ":"), allow_nan=False)

    @classmethod
    def from_json(cls, line: str) -> EpisodeRecord:
        return cls.from_dict(json.loads(line))


def _point(value: Sequence[float]) -> Point:
    x, y, z = (float(v) for v in value)
    return (x, y, z)


def finite_json(value: Any) -> Any:
    """``value`` with non-finite floats as ``None`` (JSON has no inf or nan), nested containers included."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


# --- metrics of a record ---------------------------------------------------------------------------


def compute_metrics(record: EpisodeRecord, *, dtw: DtwMethod = "exact") -> dict[str, float]:
    """``episode_metrics`` of a recorded episode: a pure function of the record's fields (and ``dtw``).

    A record's own ``metrics`` use exact DTW; ``summary.json`` recomputes them with the run's ``metrics.dtw``.
    """
    if not record.has_goal:
        return {}
    reference = record.gt_locations or record.reference_path or (record.goal_position,)
    return episode_metrics(
        list(record.positions),
        record.goal_position,
        record.stop_called,
        list(reference),
        distance=recorded_distance(record),
        shortest_distance=record.shortest_distance,
        success_distance=record.success_distance,
        dtw=dtw,
    )


def recorded_distance(record: EpisodeRecord) -> DistanceFn:
    """The geodesic distances measured during the episode, as a distance function of its positions.

    A position whose distance was measured unreachable (``None`` in the record) is ``inf``; a pair
    the run never measured (a simulator error before it could) falls back to the episode's start -> goal
    geodesic from the file for the start, and to the straight line otherwise.
    """
    goal = record.goal_position
    table = {
        position: (math.inf if d is None else d)
        for position, d in zip(record.positions, record.distances, strict=False)
    }

    if record.positions and _point(record.positions[0]) not in table and record.shortest_distance is not None:
        table[_point(record.positions[0])] = record.shortest_distance  # reset failed: the file's start -> goal

    def distance(a: Point, b: Point) -> float:
        known = table.get(_point(a)) if _point(b) == goal else None
        return known if known is not None else euclidean(a, b)

    return distance
