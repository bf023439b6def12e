"""Read and write R2R VLN-CE episode files and the split's ``*_gt.json.gz`` ground-truth paths.

The episode file (``.json`` or ``.json.gz``) is what habitat-lab's ``VLNDatasetV1`` reads::

    {"episodes": [{"episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation",
                   "info": {"geodesic_distance"}, "goals": [{"position", "radius"}],
                   "instruction": {"instruction_text", "instruction_tokens"}, "reference_path"}],
     "instruction_vocab": {"word_list": [...]}}

The ground-truth file maps ``"<episode_id>"`` to ``{"actions", "forward_steps", "locations"}``;
``locations`` is the dense (~0.25 m) path nDTW is scored against and fills ``Episode.gt_locations``.

Files are read whole and validated whole before anything is returned, so a bad file never yields a
partial list. File order is kept: results on "the first N episodes" depend on it.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from itertools import pairwise
from pathlib import Path
from typing import Any

from plugnav.core import Episode, Point, Quaternion
from plugnav.data.vocab import vocab_of
from plugnav.errors import EpisodeFormatError

DEFAULT_SUCCESS_DISTANCE = 3.0  # metres; VLN-CE's goal radius, used when a goal gives none
ROTATION_NORM_TOLERANCE = 1e-3  # |‖q‖ - 1| allowed for start_rotation (files store float32-rounded values)
GT_SUFFIX = "_gt"  # VLN-CE names the ground truth of split.json.gz split_gt.json.gz
_GZIP_MAGIC = b"\x1f\x8b"
_REPR_CHARS = 80  # how much of a bad value an error message quotes

PathLike = str | os.PathLike[str]


# --- reading --------------------------------------------------------------------------------------


def load_episodes(path: PathLike, *, gt_path: PathLike | None = None, limit: int | None = None) -> list[Episode]:
    """Read an R2R VLN-CE episode file, in file order.

    Args:
        path: the episode file, ``.json`` or ``.json.gz`` (gzip is recognised by content).
        gt_path: the split's ground-truth file; when given, every episode in ``path`` must have an
            entry there (extra entries are ignored, so a subset file can use the full split's gt) and
            its ``locations`` fill ``gt_locations``. Not looked up by itself: see ``find_gt_path``.
        limit: keep only the first ``limit`` episodes (the whole file is still validated).

    Raises:
        EpisodeFormatError: the file (or the gt file) is unreadable or breaks the format; the message
            names the file, the episode (index and id) and the field, and what was expected.
    """
    if limit is not None and limit < 0:
        raise ValueError(f"limit must be >= 0 or None, got {limit}")
    source = Path(path)
    episodes = parse_document(source, _read_json(source))
    if gt_path is not None:
        episodes = attach_gt(source, episodes, Path(gt_path))
    return episodes if limit is None else episodes[:limit]


def parse_document(source: Path, document: Any) -> list[Episode]:
    """The episodes of an R2R-CE document read from ``source``, validated whole (see :func:`load_episodes`)."""
    if not isinstance(document, dict) or "episodes" not in document:
        raise EpisodeFormatError(
            f"{source}: expected a JSON object with an 'episodes' list at the top level, got {_describe(document)}"
        )
    raw_episodes = document["episodes"]
    if not isinstance(raw_episodes, list):
        raise EpisodeFormatError(f"{source}: field 'episodes': expected a list, got {_describe(raw_episodes)}")

    episodes = [_parse_episode(raw, _Where(source, index, raw)) for index, raw in enumerate(raw_episodes)]
    check_episodes(source, episodes)
    return episodes


def check_episodes(source: Path, episodes: Sequence[Episode]) -> None:
    """Ids unique; goals on every episode or on none (a test split has none; a mix is a broken file)."""
    _check_unique_ids(source, episodes)
    with_goal = [e.has_goal for e in episodes]
    if any(with_goal) and not all(with_goal):
        index = with_goal.index(False)
        raise EpisodeFormatError(
            f"{source}: episode #{index} (episode_id {episodes[index].episode_id!r}): field 'goals': expected goals "
            "on every episode (or on none, for a test split), it is missing"
        )


def default_gt_path(path: PathLike) -> Path:
    """The ground-truth file VLN-CE pairs with an episode file: ``val_unseen.json.gz`` -> ``val_unseen_gt.json.gz``."""
    source = Path(path)
    stem, suffix = _split_json_suffix(source.name)
    return source.with_name(f"{stem}{GT_SUFFIX}{suffix}")


def find_gt_path(path: PathLike) -> Path | None:
    """The ground-truth file beside ``path`` by VLN-CE's naming, if one exists (``.json.gz`` or ``.json``)."""
    source = Path(path)
    stem, _ = _split_json_suffix(source.name)
    candidates = [default_gt_path(source)]
    candidates += [source.with_name(f"{stem}{GT_SUFFIX}{suffix}") for suffix in (".json.gz", ".json")]
    return next((candidate for candidate in candidates if candidate.is_file()), None)


def _split_json_suffix(name: str) -> tuple[str, str]:
    for suffix in (".json.gz", ".json"):
        if name.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)], suffix
    return name, ".json.gz"


def read_document(path: Path) -> Any:
    """The JSON document of an episode or gt file (gzip recognised by content)."""
    return _read_json(path)


def _read_json(path: Path) -> Any:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise EpisodeFormatError(f"{path}: no such file") from None
    except OSError as exc:
        raise EpisodeFormatError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if data.startswith(_GZIP_MAGIC):
        try:
            data = gzip.decompress(data)
        except (EOFError, OSError, zlib.error) as exc:
            raise EpisodeFormatError(
                f"{path}: expected a complete gzip file, it is truncated or corrupt ({exc})"
            ) from None
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise EpisodeFormatError(
            f"{path}: expected UTF-8 JSON text (or gzip of it), got undecodable bytes ({exc})"
        ) from None
    except json.JSONDecodeError as exc:
        raise EpisodeFormatError(
            f"{path}: expected JSON, it is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None


@dataclass(frozen=True)
class _Where:
    """Where a value sits, so that errors can say file, episode index, episode id and field."""

    file: Path
    index: int
    raw: Any

    def fail(
        self, field: str, expected: str, got: Any = None, *, missing: bool = False, detail: str = ""
    ) -> EpisodeFormatError:
        found = "it is missing" if missing else f"got {_describe(got)}{detail}"
        return EpisodeFormatError(
            f"{self.file}: episode #{self.index} ({self._id()}): field '{field}': expected {expected}, {found}"
        )

    def _id(self) -> str:
        raw_id = self.raw.get("episode_id") if isinstance(self.raw, dict) else None
        return "episode_id unknown" if raw_id is None else f"episode_id {raw_id!r}"


def _describe(value: Any) -> str:
    text = json.dumps(value, allow_nan=True) if _json_safe(value) else repr(value)
    text = text if len(text) <= _REPR_CHARS else text[: _REPR_CHARS - 3] + "..."
    return f"{type(value).__name__} {text}"


def _json_safe(value: Any) -> bool:
    try:
        json.dumps(value)
    except (TypeError, ValueError):
        return False
    return True


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _field(raw: Mapping[str, Any], key: str, where: _Where, name: str, expected: str) -> Any:
    if key not in raw:
        raise where.fail(name, expected, missing=True)
    return raw[key]


def _number(value: Any, where: _Where, name: str, *, minimum: float | None = None) -> float:
    expected = "a finite number" if minimum is None else f"a finite number >= {minimum}"
    if not _is_number(value) or not math.isfinite(value) or (minimum is not None and value < minimum):
        raise where.fail(name, expected, value)
    return float(value)


def _point(value: Any, where: _Where, name: str) -> Point:
    if not isinstance(value, list) or len(value) != 3 or not all(_is_number(v) and math.isfinite(v) for v in value):
        raise where.fail(name, "a position [x, y, z] of 3 finite numbers (metres)", value)
    return (float(value[0]), float(value[1]), float(value[2]))


def _points(value: Any, where: _Where, name: str) -> tuple[Point, ...]:
    if not isinstance(value, list):
        raise where.fail(name, "a list of positions [x, y, z]", value)
    return tuple(_point(item, where, f"{name}[{i}]") for i, item in enumerate(value))


def _quaternion(value: Any, where: _Where, name: str) -> Quaternion:
    expected = f"a unit quaternion [x, y, z, w] of 4 finite numbers (norm within {ROTATION_NORM_TOLERANCE} of 1)"
    if not isinstance(value, list) or len(value) != 4 or not all(_is_number(v) and math.isfinite(v) for v in value):
        raise where.fail(name, expected, value)
    norm = math.sqrt(sum(float(v) ** 2 for v in value))
    if abs(norm - 1.0) > ROTATION_NORM_TOLERANCE:
        raise where.fail(name, expected, value, detail=f" (norm {norm:.6g})")
    return (float(value[0]), float(value[1]), float(value[2]), float(value[3]))


def _object(value: Any, where: _Where, name: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise where.fail(name, "a JSON object", value)
    return value


def _parse_episode(raw: Any, where: _Where) -> Episode:
    if not isinstance(raw, dict):
        raise EpisodeFormatError(f"{where.file}: episode #{where.index}: expected a JSON object, got {_describe(raw)}")

    raw_id = _field(raw, "episode_id", where, "episode_id", "an int or a non-empty string")
    if not ((isinstance(raw_id, int) and not isinstance(raw_id, bool)) or (isinstance(raw_id, str) and raw_id)):
        raise where.fail("episode_id", "an int or a non-empty string", raw_id)

    scene_id = _field(raw, "scene_id", where, "scene_id", "a scene path such as 'mp3d/<scan>/<scan>.glb'")
    if not isinstance(scene_id, str) or not scene_id:
        raise where.fail("scene_id", "a non-empty string such as 'mp3d/<scan>/<scan>.glb'", scene_id)

    start_position = _point(
        _field(raw, "start_position", where, "start_position", "[x, y, z]"), where, "start_position"
    )
    start_rotation = _quaternion(
        _field(raw, "start_rotation", where, "start_rotation", "a unit quaternion [x, y, z, w]"),
        where,
        "start_rotation",
    )

    goals = raw.get("goals")
    has_goal = goals is not None  # a test split's episodes carry no goal (key absent or null)
    goal_position, success_distance = start_position, DEFAULT_SUCCESS_DISTANCE
    if has_goal:
        if not isinstance(goals, list) or not goals:
            raise where.fail("goals", "a non-empty list of goals {'position', 'radius'} (or none: a test split)", goals)
        goal = _object(goals[0], where, "goals[0]")
        goal_position = _point(
            _field(goal, "position", where, "goals[0].position", "[x, y, z]"), where, "goals[0].position"
        )
        radius = goal.get("radius")
        success_distance = DEFAULT_SUCCESS_DISTANCE if radius is None else _number(radius, where, "goals[0].radius")
        if success_distance <= 0:
            raise where.fail("goals[0].radius", "a positive number of metres", radius)

    instruction = _object(
        _field(raw, "instruction", where, "instruction", "an object {'instruction_text', ...}"), where, "instruction"
    )
    text = _field(instruction, "instruction_text", where, "instruction.instruction_text", "a string")
    if not isinstance(text, str):
        raise where.fail("instruction.instruction_text", "a string", text)
    tokens = instruction.get("instruction_tokens")
    tokens = [] if tokens is None else tokens
    if not isinstance(tokens, list) or not all(isinstance(t, int) and not isinstance(t, bool) for t in tokens):
        raise where.fail("instruction.instruction_tokens", "a list of ints (word_list indices)", tokens)

    reference = raw.get("reference_path")
    reference_path = () if reference is None else _points(reference, where, "reference_path")

    info = raw.get("info")
    info = {} if info is None else _object(info, where, "info")
    geodesic = info.get("geodesic_distance")
    geodesic_distance = None if geodesic is None else _number(geodesic, where, "info.geodesic_distance", minimum=0.0)

    trajectory_id = raw.get("trajectory_id")
    if trajectory_id is not None and (not isinstance(trajectory_id, int) or isinstance(trajectory_id, bool)):
        raise where.fail("trajectory_id", "an int or null", trajectory_id)

    return Episode(
        episode_id=str(raw_id),
        scene_id=scene_id,
        instruction_text=text,
        start_position=start_position,
        start_rotation=start_rotation,
        goal_position=goal_position,
        success_distance=success_distance,
        reference_path=reference_path,
        geodesic_distance=geodesic_distance,
        trajectory_id=trajectory_id,
        instruction_tokens=tuple(tokens),
        has_goal=has_goal,
    )


def _check_unique_ids(source: Path, episodes: Sequence[Episode]) -> None:
    first_index: dict[str, int] = {}
    for index, episode in enumerate(episodes):
        if episode.episode_id in first_index:
            raise EpisodeFormatError(
                f"{source}: episode #{index} (episode_id {episode.episode_id!r}): field 'episode_id': expected ids "
                f"unique in the file, episode #{first_index[episode.episode_id]} has the same id"
            )
        first_index[episode.episode_id] = index


def attach_gt(source: Path, episodes: list[Episode], gt_path: Path) -> list[Episode]:
    """``episodes`` with the dense ``locations`` of the ground-truth file ``gt_path`` as ``gt_locations``."""
    document = _read_json(gt_path)
    if not isinstance(document, dict):
        raise EpisodeFormatError(
            f"{gt_path}: expected a JSON object mapping episode ids to {{'locations', ...}}, got {_describe(document)}"
        )
    missing = [episode.episode_id for episode in episodes if episode.episode_id not in document]
    if missing:
        shown = ", ".join(repr(i) for i in missing[:5]) + (", ..." if len(missing) > 5 else "")
        raise EpisodeFormatError(
            f"{gt_path}: expected an entry for every episode of {source}; its episode ids do not match: "
            f"{len(missing)} of {len(episodes)} missing ({shown})"
        )
    attached = []
    for index, episode in enumerate(episodes):
        where = _Where(gt_path, index, {"episode_id": episode.episode_id})
        entry = _object(document[episode.episode_id], where, f"[{episode.episode_id!r}]")
        field = f"[{episode.episode_id!r}].locations"
        locations = _points(_field(entry, "locations", where, field, "a list of positions [x, y, z]"), where, field)
        attached.append(replace(episode, gt_locations=locations))
    return attached


# --- writing --------------------------------------------------------------------------------------


def save_episodes(
    episodes: Iterable[Episode],
    path: PathLike,
    *,
    gt_path: PathLike | None = None,
    actions: Mapping[str, Sequence[int]] | None = None,
) -> None:
    """Write episodes as an R2R VLN-CE file (gzip when the name ends ``.gz``), in the given order.

    The file carries ``instruction_vocab`` in VLN-CE's layout (``word_list``: ``<pad>``, ``<unk>``, then the
    sorted lower-case words and punctuation of the instructions; ``word2idx_dict``, ``itos``, ``stoi``,
    ``num_vocab``, ``UNK_INDEX``, ``PAD_INDEX``), so habitat-lab's ``VLNDatasetV1`` and VLN-CE's baselines
    accept it. ``instruction_tokens`` are written as stored: they index the vocabulary of the file they came
    from (:func:`with_tokens` indexes new episodes in this file's vocabulary). ``actions``: the expert's
    integer actions per episode id, for the ground-truth file.
    Numeric-looking ids (``"12"``) are written as ints, as in VLN-CE's files.
    ``gt_locations`` live in the ground-truth file: pass ``gt_path`` (e.g. ``default_gt_path(path)``)
    to write it too; without it they are not saved.

    Raises:
        EpisodeFormatError: two episodes share an id (the file could not be read back).
    """
    episodes = list(episodes)
    target = Path(path)
    _check_unique_ids(target, episodes)
    document = {
        "episodes": [_episode_to_json(episode) for episode in episodes],
        "instruction_vocab": vocab_of(episodes),
    }
    _write_json(document, target)
    if gt_path is not None:
        save_gt(episodes, gt_path, actions=actions)


def save_gt(episodes: Iterable[Episode], path: PathLike, *, actions: Mapping[str, Sequence[int]] | None = None) -> None:
    """Write the ground-truth file VLN-CE pairs with an episode file: one entry per episode.

    ``locations`` are the episode's ``gt_locations`` (possibly empty). ``actions`` are the expert's
    integer actions (Habitat ids: STOP=0, MOVE_FORWARD=1, TURN_LEFT=2, TURN_RIGHT=3) where given, else
    empty (an ``Episode`` does not keep them); ``forward_steps`` counts their MOVE_FORWARD, or without
    actions the consecutive location pairs that differ (one per move; turns leave the position).
    """
    episodes = list(episodes)
    target = Path(path)
    _check_unique_ids(target, episodes)
    known = actions or {}
    document = {
        episode.episode_id: {
            "actions": [int(a) for a in known.get(episode.episode_id, ())],
            "forward_steps": _forward_steps(episode, known.get(episode.episode_id)),
            "locations": [list(p) for p in episode.gt_locations],
        }
        for episode in episodes
    }
    _write_json(document, target)


def _episode_to_json(episode: Episode) -> dict[str, Any]:
    return {
        "episode_id": _file_id(episode.episode_id),
        "trajectory_id": episode.trajectory_id,
        "scene_id": episode.scene_id,
        "start_position": list(episode.start_position),
        "start_rotation": list(episode.start_rotation),
        "info": {} if episode.geodesic_distance is None else {"geodesic_distance": episode.geodesic_distance},
        "goals": [{"position": list(episode.goal_position), "radius": episode.success_distance}]
        if episode.has_goal
        else None,
        "instruction": {
            "instruction_text": episode.instruction_text,
            "instruction_tokens": list(episode.instruction_tokens),
        },
        "reference_path": [list(p) for p in episode.reference_path],
    }


def _file_id(episode_id: str) -> int | str:
    """VLN-CE stores ids as ints; keep any other string (``"007"``, ``"house-3"``) as it is."""
    try:
        number = int(episode_id)
    except ValueError:
        return episode_id
    return number if str(number) == episode_id else episode_id


def _forward_steps(episode: Episode, actions: Sequence[int] | None) -> int:
    """The expert's MOVE_FORWARD count where its actions are known, else the moves between the dense locations."""
    if actions:
        return sum(1 for a in actions if int(a) == 1)
    return sum(1 for a, b in pairwise(episode.gt_locations) if a != b)


def _write_json(document: Any, path: Path) -> None:
    """Write atomically (temp file + rename), gzip when the name ends ``.gz`` (mtime 0: reproducible bytes)."""
    data = json.dumps(document, allow_nan=False).encode("utf-8")
    if path.name.endswith(".gz"):
        data = gzip.compress(data, mtime=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_bytes(data)
    os.replace(partial, path)
