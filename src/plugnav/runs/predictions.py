"""Leaderboard predictions from a run folder, in the formats VLN-CE's inference mode writes.

VLN-CE's ``BaseVLNCETrainer.inference`` (``vlnce_baselines/common/base_il_trainer.py``) keeps, per episode,
the agent's state at the start and after every action, as ``VLNCEInferenceEnv.get_info`` returns it:
``{"position": [x, y, z], "heading": yaw, "stop": is_stop_called}``, with ``heading`` the yaw about +y in
``(-pi, pi]`` (0 looks along -Z). Then:

* ``r2r`` (the R2R-CE challenge): one JSON object ``{episode_id: [state, ...]}``;
* ``rxr`` (the RxR-Habitat challenge): JSON lines ``{"instruction_id": int, "path": [position, ...]}`` keeping
  only positions that changed, sorted by instruction id.

A record holds the pose at the start and after every moving action, and one decision per step (stop
included), so the state after each decision is recovered exactly: a turn gives the new heading at the same
position, a stop the last pose with ``stop`` true.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from plugnav.core import Action
from plugnav.errors import PlugnavError
from plugnav.eval.run_folder import EPISODES_FILE, read_records, write_atomic
from plugnav.folders import RUN, check_input, claim_output_file
from plugnav.geometry import wrap_angle
from plugnav.scoring.records import END_ERROR, EpisodeRecord

Format = Literal["r2r", "rxr"]
FORMATS: tuple[str, ...] = ("r2r", "rxr")


def episode_states(record: EpisodeRecord) -> list[dict[str, Any]]:
    """The agent's state at the start and after each decision, as VLN-CE's inference records it."""
    pose = 0
    states = [_state(record, pose, stop=False)]
    for decision in record.decisions:
        if decision.action == Action.STOP.value:
            states.append(_state(record, pose, stop=True))
            continue
        if pose + 1 >= len(record.positions):  # an error cut the episode short after this decision
            break
        pose += 1
        states.append(_state(record, pose, stop=False))
    return states


def _state(record: EpisodeRecord, pose: int, *, stop: bool) -> dict[str, Any]:
    heading = record.headings[pose] if pose < len(record.headings) else 0.0
    return {"position": [float(v) for v in record.positions[pose]], "heading": wrap_angle(heading), "stop": stop}


def r2r_predictions(records: Sequence[EpisodeRecord]) -> dict[str, list[dict[str, Any]]]:
    """``{episode_id: [state, ...]}`` in the run's episode order (VLN-CE's ``FORMAT: r2r``)."""
    ordered = sorted(records, key=lambda r: (r.index, r.episode_id))
    return {r.episode_id: episode_states(r) for r in ordered}


def rxr_predictions(records: Sequence[EpisodeRecord]) -> list[dict[str, Any]]:
    """``[{"instruction_id", "path"}, ...]`` sorted by instruction id (VLN-CE's ``FORMAT: rxr``).

    Raises:
        PlugnavError: a record has no integer instruction id (not an RxR-CE run).
    """
    out = []
    for record in records:
        if record.instruction_id is None or not str(record.instruction_id).lstrip("-").isdigit():
            raise PlugnavError(
                f"episode {record.episode_id}: no integer instruction_id; the rxr format needs an RxR-CE run "
                "(use --format r2r)"
            )
        path: list[list[float]] = []
        for state in episode_states(record):
            if not path or path[-1] != state["position"]:
                path.append(state["position"])
        out.append({"instruction_id": int(record.instruction_id), "path": path})
    return sorted(out, key=lambda p: p["instruction_id"])


@dataclass(frozen=True)
class Export:
    path: Path
    format: str
    episodes: int
    warnings: tuple[str, ...]  # what a submission should know (errors, goals known: not a test split)


def default_format(records: Sequence[EpisodeRecord]) -> str:
    """``rxr`` when the run's episodes carry RxR instruction ids, else ``r2r``."""
    return "rxr" if records and all(r.instruction_id is not None for r in records) else "r2r"


def export_predictions(
    run_dir: str | Path, out: str | Path, *, format: str | None = None, overwrite: bool = False
) -> Export:
    """Write the run's predictions to ``out`` (``r2r``: one JSON object; ``rxr``: JSON lines).

    Raises:
        PlugnavError: the run holds no episodes, the format does not fit it, or ``out`` exists and
            ``overwrite`` is not set.
    """
    check_input(run_dir, (RUN,))
    target = claim_output_file(out, force=overwrite)
    if not (Path(run_dir) / EPISODES_FILE).is_file():
        raise PlugnavError(f"{run_dir}: not a run folder (no {EPISODES_FILE})")
    records = read_records(run_dir)
    if not records:
        raise PlugnavError(f"{run_dir}: no finished episodes to export")
    chosen = format or default_format(records)
    if chosen not in FORMATS:
        raise PlugnavError(f"--format must be one of {', '.join(FORMATS)}; got {chosen!r}")
    if chosen == "r2r":
        text = json.dumps(r2r_predictions(records), indent=2) + "\n"
    else:
        text = "".join(json.dumps(line) + "\n" for line in rxr_predictions(records))
    target.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(target, text)
    warnings = []
    errors = [r.episode_id for r in records if r.end_reason == END_ERROR]
    if errors:
        warnings.append(
            f"{len(errors)} episode(s) ended in an error and are exported as far as they went: "
            f"{', '.join(errors[:10])}; rerun them with `plugnav eval --resume --retry-errors`"
        )
    scored = sum(1 for r in records if r.has_goal)
    if scored:
        warnings.append(f"{scored} episode(s) had goals: this is not a test split, a leaderboard would not take it")
    return Export(target, chosen, len(records), tuple(warnings))
