"""The run folder: ``config.json``, ``episodes.jsonl``, frames, one writer at a time, repair after a crash.

A run folder holds:

* ``config.json`` — the full resolved configuration, the plugnav version and the command line;
* ``episodes.jsonl`` — one :class:`~plugnav.scoring.records.EpisodeRecord` per line, appended, flushed and
  fsynced per episode;
* ``summary.json`` — written by :mod:`plugnav.scoring.summary` from ``episodes.jsonl`` alone;
* ``frames/<episode_id>/<step>.jpg`` — the agent's view after every step (step 0 = the start).

Rerunning into the same folder resumes: finished episode ids are skipped, a line cut short by a crash
is dropped (and its episode run again), and a different configuration is refused with the keys named.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from PIL import Image

from plugnav import __version__
from plugnav.config import Config, diff_configs, flatten, from_dict, migrate_keys, to_dict
from plugnav.core import TopDownMap
from plugnav.errors import ConfigError, PlugnavError, Terminated
from plugnav.folders import FILE, FOREIGN, KINDS, MISSING, RUN, check_input, claim_output, folder_kind, read_json_file
from plugnav.scoring.records import END_ERROR, EpisodeRecord

CONFIG_FILE = "config.json"
EPISODES_FILE = "episodes.jsonl"
LOCK_FILE = "run.lock"  # held while a process appends to episodes.jsonl
SUMMARY_FILE = "summary.json"
FRAMES_DIR = "frames"
MAPS_DIR = "maps"  # the simulator's top-down map of each episode: <id>.png and <id>.json (the transform)

# Leaf config names that could hold a secret. Matched on the end of the name so that `api_key_env`
# (the *name* of an environment variable) and `max_new_tokens` (a count) are kept.
_SECRET_NAME = re.compile(r"(key|token|secret|password)$", re.IGNORECASE)
_URL_CREDENTIALS = re.compile(r"(?P<scheme>[a-z][a-z0-9+.-]*://)[^/@\s:]+(:[^/@\s]*)?@", re.IGNORECASE)
_REDACTED = "<redacted>"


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
    """A run folder's ``config.json``, its ``config`` section under today's key names (see :func:`migrate_keys`).

    So folders written before a key was renamed still resume, merge, compare and report.

    Raises:
        PlugnavError: the file is missing or not a config document.
    """
    kind = folder_kind(run_dir)
    if kind in (*KINDS, MISSING, FILE) or (kind == FOREIGN and not (Path(run_dir) / CONFIG_FILE).exists()):
        check_input(run_dir, (RUN,))  # a damaged run's own files get the messages below
    path = Path(run_dir) / CONFIG_FILE
    unreadable = f"{path}: cannot read the run's configuration ({{reason}}); not a run folder?"
    data = read_json_file(path, unreadable=unreadable)
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise PlugnavError(f"{path}: expected an object with a 'config' section")
    return {**data, "config": migrate_keys(data["config"])}


def load_run_config(run_dir: str | Path) -> Config:
    """The ``Config`` a run folder was made with (for ``--resume`` without repeating the flags)."""
    path = Path(run_dir) / CONFIG_FILE
    return from_dict(read_config_document(run_dir)["config"], source=str(path), legacy=True)


# Keys that say how episodes are executed, not what is evaluated: a run may be resumed (and shards merged)
# with other values. Lockstep batches and simulator processes give the same records (tested).
EXECUTION_KEYS: tuple[str, ...] = (
    "run.episode_ids",
    "run.max_consecutive_errors",
    "run.executor",
    "ray.address",
    "ray.workers",
    "ray.actor_cpus",
    "ray.actor_gpus",
    "ray.episode_retries",
    "run.batch",
    "run.retry_errors",
    "sim.workers",
    "sim.render",  # drawn or not, an agent that does not look acts the same
)


def make_run_dir(run_dir: str | Path) -> Path:
    """Create the run folder (and its parents) if needed, or say in one line why it cannot be one.

    Raises:
        PlugnavError: the path is empty, a file or a folder of another kind, or cannot be created or written.
    """
    return claim_output(run_dir, RUN)


def _extends(saved_limit: Any, new_limit: int) -> bool:
    """A new ``run.limit`` that takes in more of the same episode list (0 = all of it)."""
    old = int(saved_limit or 0)
    return old != 0 and (new_limit == 0 or new_limit > old)


def _added_since_at_its_default(key: str, saved: Mapping[str, Any], current: Mapping[str, Any]) -> bool:
    """A key the folder's (older) plugnav did not have, set to its default now: the folder ran with that behaviour."""
    old, new = flatten(saved), flatten(current)
    return key not in old and new.get(key) == flatten(to_dict(Config())).get(key)


def config_changes(saved: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """The dotted keys, sorted, whose difference between two nested config dicts changes what is evaluated: not
    :data:`EXECUTION_KEYS`, nor a key the saved config's (older) plugnav did not have, at its default now."""
    return [
        k
        for k in diff_configs(saved, current)
        if k not in EXECUTION_KEYS and not _added_since_at_its_default(k, saved, current)
    ]


def prepare_run_folder(
    run_dir: str | Path, config: Config, command: Sequence[str] | None = None, *, label: str = ""
) -> None:
    """Create the folder and ``config.json``, or check that an existing run used the same configuration.

    The check ignores :data:`EXECUTION_KEYS` and compares today's key names (an older folder's renamed keys are
    read under their new names); ``config.json`` keeps the values, and names, of the session that made it.
    Two changes extend a run instead of changing it, and are written into ``config.json``: a larger
    ``run.limit`` (or 0, all episodes: the folder's episodes are the first ones of the longer list) and a new
    ``label``. A folder without any finished episode (a start that failed) takes the new configuration.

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
        saved_document = read_config_document(run_dir)
        saved = saved_document["config"]
        differing = config_changes(saved, document["config"])
        extended = "run.limit" in differing and _extends(flatten(saved).get("run.limit"), config.run.limit)
        if extended:
            differing.remove("run.limit")
        if differing:
            old, new = flatten(saved), flatten(document["config"])
            changes = "; ".join(f"{k}: {old.get(k)!r} in the folder, {new.get(k)!r} now" for k in differing)
            raise ConfigError(
                f"{path}: this run folder was made with a different configuration, so it cannot be resumed "
                f"({len(differing)} key(s) differ: {changes}). Use another --out folder, or the folder's settings."
            )
        relabelled = bool(label) and label != saved_document.get("label")
        if extended or relabelled:
            on_disk = json.loads(path.read_text(encoding="utf-8"))  # as written: older key names stay as they were
            if extended:
                on_disk["config"].setdefault("run", {})["limit"] = config.run.limit
            if relabelled:
                on_disk["label"] = label
            write_atomic(path, json.dumps(on_disk, indent=2, ensure_ascii=False) + "\n")
        return
    write_atomic(path, json.dumps(document, indent=2, ensure_ascii=False) + "\n")


# --- episodes.jsonl ---------------------------------------------------------------------------------


def read_records(run_dir: str | Path, *, repair: bool = False, lock: RunLock | None = None) -> list[EpisodeRecord]:
    """The finished episodes of a run, in file order.

    A last line that is cut short (no newline, or not valid JSON: a crash in the middle of a write) is
    ignored; with ``repair`` the file is rewritten without it so that appending can go on, under ``lock``
    when the caller holds the folder's lock (else a lock taken for the rewrite).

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
        with _held(run_dir, lock):
            write_atomic(path, data[:kept_bytes].decode("utf-8"))
    return records


def drop_error_records(run_dir: str | Path, *, lock: RunLock | None = None) -> list[str]:
    """Rewrite ``episodes.jsonl`` without the episodes that ended in an error; return their ids."""
    records = read_records(run_dir, repair=True, lock=lock)
    return drop_records(run_dir, {r.episode_id for r in records if r.end_reason == END_ERROR}, lock=lock)


def drop_records(run_dir: str | Path, episode_ids: set[str], *, lock: RunLock | None = None) -> list[str]:
    """Rewrite ``episodes.jsonl`` without the records of ``episode_ids`` (to run them again); return those dropped."""
    path = Path(run_dir) / EPISODES_FILE
    records = read_records(run_dir, repair=True, lock=lock)
    dropped = [r.episode_id for r in records if r.episode_id in episode_ids]
    if dropped:
        with _held(run_dir, lock):
            write_atomic(path, "".join(r.to_json() + "\n" for r in records if r.episode_id not in episode_ids))
    return dropped


@contextlib.contextmanager
def _held(run_dir: str | Path, lock: RunLock | None) -> Iterator[None]:
    """The folder's lock for the block: the caller's, or one taken and released here."""
    if lock is not None:
        yield
        return
    own = RunLock(run_dir)
    try:
        yield
    finally:
        own.release()


class RunLock:
    """An exclusive lock on a run folder (``run.lock``), so two processes never write one folder.

    POSIX ``flock``; where ``fcntl`` does not exist (Windows) there is no lock. The lock file is removed
    when the lock is released; a lock taken on a file that another process removed meanwhile is
    retaken on the new file, so two holders can never each own a different ``run.lock``.

    Raises:
        PlugnavError: another process holds the folder (for example a requeued job whose first run still lives).
    """

    def __init__(self, run_dir: str | Path) -> None:
        self._fd: int | None = None
        self._path = Path(run_dir) / LOCK_FILE
        try:
            import fcntl
        except ImportError:
            return
        while True:
            fd = os.open(self._path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise PlugnavError(
                    f"{Path(run_dir)}: another plugnav process is writing this run folder ({self._path} is locked); "
                    "wait for it to finish or stop it"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self._path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder before us removed the file after we opened it: lock the new one
        self._fd = fd

    def release(self) -> None:
        """Remove ``run.lock`` and let go of it (safe to call twice)."""
        if self._fd is not None:
            with contextlib.suppress(FileNotFoundError):
                self._path.unlink()
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None


class RecordWriter:
    """Appends records to ``episodes.jsonl``: one line each, flushed and fsynced before returning.

    A Ctrl-C or SIGTERM that arrives while a line is written is held back until the line is on disk.
    ``lock``: the folder's lock when the caller holds it (it stays held after :meth:`close`); else the
    writer takes its own.
    """

    def __init__(self, run_dir: str | Path, *, lock: RunLock | None = None) -> None:
        self.path = Path(run_dir) / EPISODES_FILE
        self._own_lock = lock is None
        self._lock = lock if lock is not None else RunLock(run_dir)
        self._file: TextIO = self.path.open("a", encoding="utf-8")

    def append(self, record: EpisodeRecord) -> None:
        line = record.to_json() + "\n"
        with _sigint_deferred():
            self._file.write(line)
            self._file.flush()
            os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()
        if self._own_lock:
            self._lock.release()

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold SIGINT (and SIGTERM, where a handler turns it into an exception) during the block (main thread only).

    After the block a held SIGINT raises ``KeyboardInterrupt`` and a held SIGTERM ``Terminated``. SIGTERM is held
    only when the process installed a handler for it (``plugnav`` does), so a library user's default stays.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    held = [signal.SIGINT]
    if signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, signal.SIG_IGN, None):
        held.append(signal.SIGTERM)
    previous = {signum: signal.signal(signum, lambda number, frame: caught.append(number)) for signum in held}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if signal.SIGTERM in caught:
        raise Terminated
    if caught:
        raise KeyboardInterrupt


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader sees the old file or the new one, never half of it."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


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


def save_episode_map(run_dir: str | Path, episode_id: str, top_down: TopDownMap) -> None:
    """Write an episode's top-down map and its world-to-pixel transform into the run folder."""
    folder = Path(run_dir) / MAPS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    name = safe_name(episode_id)
    Image.fromarray(np.ascontiguousarray(top_down.image)).save(folder / f"{name}.png")
    transform = {
        "scale": top_down.scale,
        "origin_x": top_down.origin_x,
        "origin_z": top_down.origin_z,
        "path_color": list(top_down.path_color),
    }
    write_atomic(folder / f"{name}.json", json.dumps(transform) + "\n")


def load_episode_map(run_dir: str | Path, episode_id: str) -> TopDownMap | None:
    """The map :func:`save_episode_map` wrote for an episode, or ``None`` when there is none (or it is unreadable)."""
    folder = Path(run_dir) / MAPS_DIR
    name = safe_name(episode_id)
    try:
        transform = json.loads((folder / f"{name}.json").read_text(encoding="utf-8"))
        with Image.open(folder / f"{name}.png") as image:
            pixels = np.asarray(image.convert("RGB"))
        color = tuple(int(c) for c in transform.get("path_color", TopDownMap.path_color))
        return TopDownMap(
            pixels, float(transform["scale"]), float(transform["origin_x"]), float(transform["origin_z"]), color
        )  # type: ignore[arg-type]
    except (OSError, ValueError, KeyError, TypeError):
        return None
