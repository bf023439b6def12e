"""What a run leaves on disk: ``EpisodeRecord`` (one JSON line per finished episode) and the run folder.

A run folder holds:

* ``config.json`` — the full resolved configuration, the plugnav version and the command line;
* ``episodes.jsonl`` — one :class:`EpisodeRecord` per line, appended, flushed and fsynced per episode;
* ``summary.json`` — the means of the episode metrics and the run's timing and token figures,
  recomputed from ``episodes.jsonl`` alone by :func:`write_summary`;
* ``frames/<episode_id>/<step>.jpg`` — the agent's view after every step (step 0 = the start).

Rerunning into the same folder resumes: finished episode ids are skipped, a line cut short by a crash
is dropped (and its episode run again), and a different configuration is refused with the keys named.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, TextIO

from plugnav import __version__
from plugnav.config import Config, diff_configs, flatten, from_dict, to_dict
from plugnav.core import Point
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.metrics import DistanceFn, DtwMethod, aggregate, episode_metrics, euclidean

CONFIG_FILE = "config.json"
EPISODES_FILE = "episodes.jsonl"
LOCK_FILE = "run.lock"  # held while a process appends to episodes.jsonl
SUMMARY_FILE = "summary.json"
FRAMES_DIR = "frames"

END_STOPPED = "stopped"  # the agent called stop
END_MAX_STEPS = "max_steps"  # the step budget ran out without a stop (VLN-CE: no stop, no success)
END_ERROR = "error"  # the simulator or the model raised; the message is in `error`
END_REACHED_GOAL = "reached_goal"  # stop_on_success ended it within the success distance (privileged)
END_REASONS = (END_STOPPED, END_MAX_STEPS, END_ERROR, END_REACHED_GOAL)

RECORD_FORMAT = 1  # bumped when a field of EpisodeRecord changes meaning

# Leaf config names that could hold a secret. Matched on the end of the name so that `api_key_env`
# (the *name* of an environment variable) and `max_new_tokens` (a count) are kept.
_SECRET_NAME = re.compile(r"(key|token|secret|password)$", re.IGNORECASE)
_URL_CREDENTIALS = re.compile(r"(?P<scheme>[a-z][a-z0-9+.-]*://)[^/@\s:]+(:[^/@\s]*)?@", re.IGNORECASE)
_REDACTED = "<redacted>"


@dataclass(frozen=True)
class StepDecision:
    """What the agent decided at one step and how it got there (one per decision, stop included)."""

    action: str  # an Action value: "move_forward", "turn_left", "turn_right", "stop"
    reflection: str = ""
    raw_text: str = ""  # the model's reply, untrusted
    parse_error: str | None = None
    retries: int = 0  # re-asks after a reply that did not parse
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    latency_s: float = 0.0  # model time for this decision (a batch's wall time when batched)
    collided: bool = False  # the move was blocked (move_forward only)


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
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        values["goal_position"] = _point(values["goal_position"])
        for name in ("positions", "reference_path", "gt_locations"):
            values[name] = tuple(_point(p) for p in values.get(name, ()))
        values["headings"] = tuple(float(h) for h in values.get("headings", ()))
        values["distances"] = tuple(None if d is None else float(d) for d in values.get("distances", ()))
        values["decisions"] = tuple(StepDecision(**d) for d in values.get("decisions", ()))
        values["metrics"] = dict(values.get("metrics", {}))
        values["backend_metrics"] = dict(values.get("backend_metrics", {}))
        return cls(**values)

    def to_json(self) -> str:
        """One line of JSON (non-finite numbers become null: JSON has no inf)."""
        return json.dumps(_finite(self.to_dict()), ensure_ascii=False, separators=(",", ":"), allow_nan=False)

    @classmethod
    def from_json(cls, line: str) -> EpisodeRecord:
        return cls.from_dict(json.loads(line))


def _point(value: Sequence[float]) -> Point:
    x, y, z = (float(v) for v in value)
    return (x, y, z)


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


# --- metrics of a record ---------------------------------------------------------------------------


def compute_metrics(record: EpisodeRecord, *, dtw: DtwMethod = "exact") -> dict[str, float]:
    """``episode_metrics`` of a recorded episode: a pure function of the record's fields (and ``dtw``).

    A record's own ``metrics`` use exact DTW; ``summary.json`` recomputes them with the run's ``metrics.dtw``.
    """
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


# --- config.json -----------------------------------------------------------------------------------


def scrub_secrets(value: Any) -> Any:
    """A copy with secret-looking leaves redacted: names ending in key/token/secret/password, URL credentials."""
    if isinstance(value, Mapping):
        return {
            k: (_REDACTED if _SECRET_NAME.search(str(k)) and isinstance(v, str) and v else scrub_secrets(v))
            for k, v in value.items()
        }
    if isinstance(value, list | tuple):
        return [scrub_secrets(v) for v in value]
    if isinstance(value, str):
        return _URL_CREDENTIALS.sub(r"\g<scheme>" + _REDACTED + "@", value)
    return value


def config_document(config: Config, command: Sequence[str] | None, *, label: str = "") -> dict[str, Any]:
    """What ``config.json`` holds: the resolved config (scrubbed), the version, the command line, a label."""
    return {
        "label": label,  # the run's name in tables and reports; "" = the folder's name
        "plugnav_version": __version__,
        "command": scrub_secrets(list(command) if command is not None else list(sys.argv)),
        "created_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "config": scrub_secrets(to_dict(config)),
    }


def read_config_document(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise PlugnavError(f"{path}: cannot read the run's configuration ({exc.strerror}); not a run folder?") from None
    except ValueError as exc:
        raise PlugnavError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise PlugnavError(f"{path}: expected an object with a 'config' section")
    return data


def load_run_config(run_dir: str | Path) -> Config:
    """The ``Config`` a run folder was made with (for ``--resume`` without repeating the flags)."""
    path = Path(run_dir) / CONFIG_FILE
    return from_dict(read_config_document(run_dir)["config"], source=str(path))


# Keys that say how episodes are executed, not what is evaluated: a run may be resumed (and shards merged)
# with other values. Lockstep batches and simulator processes give the same records (tested).
EXECUTION_KEYS: tuple[str, ...] = (
    "run.executor",
    "run.ray_address",
    "run.ray_workers",
    "run.ray_actor_cpus",
    "run.ray_actor_gpus",
    "run.ray_episode_retries",
    "run.batch",
    "run.retry_errors",
    "sim.workers",
)


def prepare_run_folder(
    run_dir: str | Path, config: Config, command: Sequence[str] | None = None, *, label: str = ""
) -> None:
    """Create the folder and ``config.json``, or check that an existing run used the same configuration.

    The check ignores :data:`EXECUTION_KEYS`; ``config.json`` keeps the values of the session that made it.
    A folder without any finished episode (a start that failed) takes the new configuration.

    Raises:
        ConfigError: the folder holds a run with a different configuration (the keys are listed).
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / CONFIG_FILE
    document = config_document(config, command, label=label)
    episodes_file = run_dir / EPISODES_FILE
    holds_records = episodes_file.exists() and episodes_file.stat().st_size > 0
    if path.exists() and holds_records:
        saved = read_config_document(run_dir)["config"]
        differing = [k for k in diff_configs(saved, document["config"]) if k not in EXECUTION_KEYS]
        if differing:
            old, new = flatten(saved), flatten(document["config"])
            changes = "; ".join(f"{k}: {old.get(k)!r} in the folder, {new.get(k)!r} now" for k in differing)
            raise ConfigError(
                f"{path}: this run folder was made with a different configuration, so it cannot be resumed "
                f"({len(differing)} key(s) differ: {changes}). Use another --out folder, or the folder's settings."
            )
        return
    _write_atomic(path, json.dumps(document, indent=2, ensure_ascii=False) + "\n")


# --- episodes.jsonl ---------------------------------------------------------------------------------


def read_records(run_dir: str | Path, *, repair: bool = False) -> list[EpisodeRecord]:
    """The finished episodes of a run, in file order.

    A last line that is cut short (no newline, or not valid JSON: a crash in the middle of a write) is
    ignored; with ``repair`` the file is rewritten without it so that appending can go on.

    Raises:
        PlugnavError: a line other than the last is not a valid record, or an episode id appears twice.
    """
    path = Path(run_dir) / EPISODES_FILE
    if not path.exists():
        return []
    data = path.read_bytes()
    lines = data.split(b"\n")
    complete, tail = lines[:-1], lines[-1]  # after the final newline `tail` is b"" for an intact file
    records: list[EpisodeRecord] = []
    kept_bytes = 0
    for number, raw in enumerate(complete, start=1):
        if not raw.strip():
            kept_bytes += len(raw) + 1
            continue
        try:
            records.append(EpisodeRecord.from_json(raw.decode("utf-8")))
        except (ValueError, KeyError, TypeError) as exc:
            if number == len(complete) and not tail:
                tail = raw  # the last line is broken even though its newline made it to disk
                break
            raise PlugnavError(f"{path}: line {number} is not a valid episode record ({exc})") from None
        kept_bytes += len(raw) + 1
    seen: Counter[str] = Counter(r.episode_id for r in records)
    duplicated = sorted(k for k, n in seen.items() if n > 1)
    if duplicated:
        raise PlugnavError(f"{path}: episode id(s) recorded more than once: {', '.join(duplicated[:20])}")
    if tail.strip() and repair:
        lock = RunLock(run_dir)
        try:
            _write_atomic(path, data[:kept_bytes].decode("utf-8"))
        finally:
            lock.release()
    return records


def drop_error_records(run_dir: str | Path) -> list[str]:
    """Rewrite ``episodes.jsonl`` without the episodes that ended in an error; return their ids."""
    path = Path(run_dir) / EPISODES_FILE
    records = read_records(run_dir, repair=True)
    dropped = [r.episode_id for r in records if r.end_reason == END_ERROR]
    if dropped:
        lock = RunLock(run_dir)
        try:
            _write_atomic(path, "".join(r.to_json() + "\n" for r in records if r.end_reason != END_ERROR))
        finally:
            lock.release()
    return dropped


class RunLock:
    """An exclusive lock on a run folder (``run.lock``), so two processes never write one ``episodes.jsonl``.

    POSIX ``flock``; where ``fcntl`` does not exist (Windows) there is no lock.

    Raises:
        PlugnavError: another process holds the folder (for example a requeued job whose first run still lives).
    """

    def __init__(self, run_dir: str | Path) -> None:
        self._fd: int | None = None
        try:
            import fcntl
        except ImportError:
            return
        path = Path(run_dir) / LOCK_FILE
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise PlugnavError(
                f"{Path(run_dir)}: another plugnav process is writing this run folder ({path} is locked); "
                "wait for it to finish or stop it"
            ) from None
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None


class RecordWriter:
    """Appends records to ``episodes.jsonl``: one line each, flushed and fsynced before returning.

    A Ctrl-C that arrives while a line is written is held back until the line is on disk.
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.path = Path(run_dir) / EPISODES_FILE
        self._lock = RunLock(run_dir)
        self._file: TextIO = self.path.open("a", encoding="utf-8")

    def append(self, record: EpisodeRecord) -> None:
        line = record.to_json() + "\n"
        with _sigint_deferred():
            self._file.write(line)
            self._file.flush()
            os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()
        self._lock.release()

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold SIGINT during the block and raise KeyboardInterrupt after it (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# --- summary.json -----------------------------------------------------------------------------------


def summarize(records: Sequence[EpisodeRecord], config: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The run's summary: metric means (fractions 0-1 and metres), counts, timing and token figures.

    Metrics are recomputed from each record, so a summary always matches the records it came from.
    ``config`` is the nested config dict of the run (for the protocol and the privileged-stop flag).
    """
    ordered = sorted(records, key=lambda r: (r.index, r.episode_id))
    dtw = dict((config or {}).get("metrics", {})).get("dtw", "exact")
    summary: dict[str, Any] = dict(aggregate([compute_metrics(r, dtw=dtw) for r in ordered]))
    summary["episodes"] = len(ordered)
    summary["end_reasons"] = {reason: n for reason, n in Counter(r.end_reason for r in ordered).items()}
    summary.update(_timing(ordered))
    run = dict((config or {}).get("run", {}))
    summary["stop_on_success"] = bool(run.get("stop_on_success", False))
    if summary["stop_on_success"]:
        summary["privileged"] = "stop_on_success: episodes were ended by the runner once within the success distance"
    summary["protocol"] = {
        "episodes_source": run.get("episodes"),
        "episodes": len(ordered),
        "max_steps": run.get("max_steps"),
        "scenes": len({r.scene_id for r in ordered}),
        "order": run.get("order", "file"),
        "dtw": dtw,  # nDTW/sDTW above: "exact", or "fastdtw" as VLN-CE (never above the exact values)
    }
    return summary


def _timing(records: Sequence[EpisodeRecord]) -> dict[str, float | None]:
    decisions = [d for r in records for d in r.decisions]
    steps = len(decisions)
    busy_s = _union_length((r.started_at, r.started_at + r.wall_time_s) for r in records)
    prompt = [d.prompt_tokens for d in decisions if d.prompt_tokens is not None]
    completion = [d.completion_tokens for d in decisions if d.completion_tokens is not None]
    both = [
        d.prompt_tokens + d.completion_tokens
        for d in decisions
        if d.prompt_tokens is not None and d.completion_tokens is not None
    ]
    return {
        "mean_steps": steps / len(records) if records else None,
        "total_steps": steps,
        "parse_error_share": sum(d.parse_error is not None for d in decisions) / steps if steps else None,
        "prompt_tokens_per_step": sum(prompt) / len(prompt) if prompt else None,
        "completion_tokens_per_step": sum(completion) / len(completion) if completion else None,
        "tokens_per_step": sum(both) / len(both) if both else None,
        # Model latency a decision waited for: in a lockstep batch every row waits the batch's time, so this is
        # not the amortised cost (s_per_step, from the wall clock, is).
        "model_s_per_step": sum(d.latency_s for d in decisions) / steps if steps else None,
        # Wall time while episodes ran (overlapping lockstep episodes and resume gaps counted once/not at all).
        "wall_time_s": busy_s,
        "s_per_step": busy_s / steps if steps else None,
        "episodes_per_hour": 3600.0 * len(records) / busy_s if busy_s > 0 else None,
    }


def _union_length(intervals: Iterable[tuple[float, float]]) -> float:
    total, end = 0.0, -math.inf
    for lo, hi in sorted(intervals):
        if hi <= end:
            continue
        total += hi - max(lo, end)
        end = hi
    return total


def write_summary(run_dir: str | Path) -> dict[str, Any]:
    """Recompute ``summary.json`` from ``episodes.jsonl`` (and ``config.json``) and write it."""
    run_dir = Path(run_dir)
    if not (run_dir / CONFIG_FILE).exists() and not (run_dir / EPISODES_FILE).exists():
        raise PlugnavError(f"{run_dir}: not a run folder (it has neither {CONFIG_FILE} nor {EPISODES_FILE})")
    config = read_config_document(run_dir)["config"] if (run_dir / CONFIG_FILE).exists() else None
    summary = summarize(read_records(run_dir), config)
    _write_atomic(run_dir / SUMMARY_FILE, json.dumps(_finite(summary), indent=2, allow_nan=False) + "\n")
    return summary


def read_summary(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / SUMMARY_FILE
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError:
        raise PlugnavError(f"{path}: no summary; run `plugnav report {run_dir}` to write it") from None
    except ValueError as exc:
        raise PlugnavError(f"{path}: not valid JSON ({exc})") from None


def frames_dir(run_dir: str | Path, episode_id: str) -> Path:
    """Where an episode's frames go; the id is made safe for a file name."""
    return Path(run_dir) / FRAMES_DIR / safe_name(episode_id)


def clear_frames(run_dir: str | Path, episode_id: str) -> None:
    """Remove what an unfinished attempt at an episode left, so a rerun's frames are its own."""
    shutil.rmtree(frames_dir(run_dir, episode_id), ignore_errors=True)


def safe_name(text: str) -> str:
    """``text`` with anything but letters, digits, ``-``, ``_`` and ``.`` replaced by ``_``."""
    cleaned = re.sub(r"[^A-Za-z0-9_.-]", "_", text).lstrip(".")
    return cleaned or "_"
