"""Read and write RxR-CE episode files in VLN-CE's ``RxR_VLNCE_v0`` layout.

VLN-CE (``habitat_extensions/task.py``, ``RxRVLNCEDatasetV1``) reads one file per split and annotator role,
``RxR_VLNCE_v0/{split}/{split}_{role}.json.gz`` (roles ``guide`` and ``follower``), and scores nDTW against
``{split}_{role}_gt.json.gz`` (``{episode_id: {"locations", ...}}``). An episode has R2R-CE's fields (its
``goals`` and ``reference_path`` absent or null on the test split) and a richer ``instruction``::

    {"instruction_id": "4", "instruction_text": "...", "language": "hi-IN", "annotator_id": "34",
     "edit_distance": 0.07, "timed_instruction": [{"word": "...", "start_time": 0.4, "end_time": 0.9}, ...]}

There is no ``instruction_vocab`` (RxR models read text features, not a word list). The language filter
keeps what VLN-CE's ``DATASET.LANGUAGES`` would.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from plugnav.core import Episode
from plugnav.data.r2r import (
    PathLike,
    _describe,
    _episode_to_json,
    _parse_episode,
    _Where,
    _write_json,
    attach_gt,
    check_episodes,
    read_document,
    save_gt,
)
from plugnav.errors import EpisodeFormatError

LANGUAGES = ("en-US", "en-IN", "hi-IN", "te-IN")  # RxR-CE's instruction languages (VLN-CE's RxR dataset class)
ALL_LANGUAGES = "all"
ROLES = ("guide", "follower")  # annotator roles, one file each
SYNTHETIC_WORD_S = 0.4  # seconds per word in the timed_instruction written for embedded episodes (no speech)


def is_rxr_document(document: Any) -> bool:
    """A VLN-CE episode document in RxR's layout: its instructions carry a ``language`` and an ``instruction_id``."""
    if not isinstance(document, dict) or not isinstance(document.get("episodes"), list) or not document["episodes"]:
        return False
    first = document["episodes"][0]
    instruction = first.get("instruction") if isinstance(first, dict) else None
    return isinstance(instruction, dict) and "language" in instruction and "instruction_id" in instruction


def rxr_paths(root: PathLike, split: str, role: str = "guide") -> tuple[Path, Path]:
    """VLN-CE's episode and gt paths of a split and role under ``RxR_VLNCE_v0``."""
    if role not in ROLES:
        raise EpisodeFormatError(f"RxR-CE role must be one of {', '.join(ROLES)}; got {role!r}")
    folder = Path(root) / split
    return folder / f"{split}_{role}.json.gz", folder / f"{split}_{role}_gt.json.gz"


def parse_rxr_document(source: Path, document: Any, *, language: str = ALL_LANGUAGES) -> list[Episode]:
    """The episodes of an RxR-CE document in file order, only those in ``language`` unless it is ``"all"``.

    Raises:
        EpisodeFormatError: a field breaks the layout (file, episode and field named).
    """
    if language != ALL_LANGUAGES and language not in LANGUAGES:
        raise EpisodeFormatError(f"RxR-CE language must be all or one of {', '.join(LANGUAGES)}; got {language!r}")
    if not isinstance(document, dict) or not isinstance(document.get("episodes"), list):
        raise EpisodeFormatError(f"{source}: expected a JSON object with an 'episodes' list, got {_describe(document)}")
    episodes = [_parse_rxr_episode(raw, _Where(source, i, raw)) for i, raw in enumerate(document["episodes"])]
    check_episodes(source, episodes)
    return [e for e in episodes if language == ALL_LANGUAGES or e.language == language]


def _parse_rxr_episode(raw: Any, where: _Where) -> Episode:
    if not isinstance(raw, dict):
        raise EpisodeFormatError(f"{where.file}: episode #{where.index}: expected a JSON object, got {_describe(raw)}")
    instruction = raw.get("instruction")
    if not isinstance(instruction, dict):
        raise where.fail(
            "instruction", "an object {'instruction_id', 'instruction_text', 'language', ...}", instruction
        )
    instruction_id = instruction.get("instruction_id")
    if isinstance(instruction_id, bool) or not isinstance(instruction_id, int | str) or instruction_id == "":
        raise where.fail("instruction.instruction_id", "an int or a non-empty string", instruction_id)
    language = instruction.get("language")
    if language not in LANGUAGES:
        raise where.fail("instruction.language", f"one of {', '.join(LANGUAGES)}", language)
    timed = instruction.get("timed_instruction")
    if timed is not None and not (isinstance(timed, list) and all(_timed_word(item) for item in timed)):
        raise where.fail("instruction.timed_instruction", "a list of {'word', 'start_time', 'end_time'}", timed)
    annotator = instruction.get("annotator_id")
    if annotator is not None and (isinstance(annotator, bool) or not isinstance(annotator, int | str)):
        raise where.fail("instruction.annotator_id", "an int or a string", annotator)
    # RxR's instruction_tokens are strings (or absent), not word_list indices: not kept.
    r2r_view = {**raw, "instruction": {"instruction_text": instruction.get("instruction_text")}}
    if r2r_view.get("reference_path") is None:
        r2r_view.pop("reference_path", None)
    trajectory = r2r_view.get("trajectory_id")
    if isinstance(trajectory, str):  # VLN-CE casts ids to strings; only an integer one is kept
        r2r_view["trajectory_id"] = int(trajectory) if trajectory.isdigit() else None
    episode = _parse_episode(r2r_view, where)
    return replace(episode, instruction_id=str(instruction_id), language=language)


def _timed_word(item: Any) -> bool:
    if not isinstance(item, dict) or not isinstance(item.get("word"), str):
        return False
    times = [item.get("start_time"), item.get("end_time")]
    return all(
        t is None or (isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t)) for t in times
    )


def load_rxr_episodes(
    path: PathLike, *, gt_path: PathLike | None = None, language: str = ALL_LANGUAGES, limit: int | None = None
) -> list[Episode]:
    """Read an RxR-CE episode file (``{split}_{role}.json.gz``), filtered by ``language``, in file order."""
    source = Path(path)
    episodes = parse_rxr_document(source, read_document(source), language=language)
    if gt_path is not None:
        episodes = attach_gt(source, episodes, Path(gt_path))
    return episodes if limit is None else episodes[:limit]


def save_rxr_episodes(
    episodes: Iterable[Episode], path: PathLike, *, gt_path: PathLike | None = None, language: str = "en-US"
) -> None:
    """Write episodes in RxR-CE's layout (the embedded houses' episodes, so the loader is tested end to end).

    An episode without ``instruction_id`` gets its position in the list; one without a language gets
    ``language``. ``timed_instruction`` holds the words with synthetic times (``SYNTHETIC_WORD_S`` each): the
    embedded instructions were never spoken.
    """
    episodes = list(episodes)
    if language not in LANGUAGES:
        raise EpisodeFormatError(f"RxR-CE language must be one of {', '.join(LANGUAGES)}; got {language!r}")
    target = Path(path)
    check_episodes(target, episodes)
    document = {"episodes": [_rxr_json(e, i, language) for i, e in enumerate(episodes)]}
    _write_json(document, target)
    if gt_path is not None:
        save_gt(episodes, gt_path)


def _rxr_json(episode: Episode, index: int, language: str) -> dict[str, Any]:
    out = _episode_to_json(episode)
    if not episode.has_goal:
        out.pop("goals")
        out.pop("reference_path")
    words = episode.instruction_text.split()
    out["instruction"] = {
        "instruction_id": episode.instruction_id if episode.instruction_id is not None else str(index),
        "instruction_text": episode.instruction_text,
        "language": episode.language or language,
        "annotator_id": "embedded",
        "edit_distance": 0.0,
        "timed_instruction": [
            {
                "word": word,
                "start_time": round(i * SYNTHETIC_WORD_S, 3),
                "end_time": round((i + 1) * SYNTHETIC_WORD_S, 3),
            }
            for i, word in enumerate(words)
        ],
    }
    return out


def languages_of(episodes: Sequence[Episode]) -> dict[str, int]:
    """Episodes per language (RxR-CE files), sorted by language."""
    counts: dict[str, int] = {}
    for episode in episodes:
        if episode.language is not None:
            counts[episode.language] = counts.get(episode.language, 0) + 1
    return dict(sorted(counts.items()))
