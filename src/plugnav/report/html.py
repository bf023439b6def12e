"""The HTML report of a run folder: results, configuration, one section per episode.

``write_report(run_dir)`` recomputes ``summary.json`` from ``episodes.jsonl``, draws a map per episode
into ``report_files/`` and renders ``report.html`` next to them. The folder is self-contained: the
page links only to files inside the run folder (maps, ``frames/``). Every piece of text from the run
(instructions, model replies, errors) is escaped by jinja2's autoescape: model text is untrusted.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any

import jinja2
from PIL import Image

from plugnav.config import flatten
from plugnav.core import Episode, yaw_to_quaternion
from plugnav.errors import PlugnavError
from plugnav.eval.records import EpisodeRecord
from plugnav.eval.run_folder import frames_dir, read_config_document, read_records, safe_name
from plugnav.eval.summary import write_summary
from plugnav.report.plots import distance_chart, histogram_chart, path_plot
from plugnav.report.table import COLUMNS, run_row

REPORT_FILE = "report.html"
ASSETS_DIR = "report_files"  # maps drawn for the report, inside the run folder
MAP_PX = 560  # longer side of an episode map (the legend strip needs this width)
HOUSE_PREFIX = "house/"  # embedded scenes have a plan the simulator can draw


@functools.cache
def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("plugnav.report", "templates"),
        autoescape=True,  # model replies can hold <script>: everything from the run is escaped
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def write_report(run_dir: str | Path) -> Path:
    """(Re)write ``summary.json`` and ``report.html`` of a run folder; returns the report's path."""
    run_dir = Path(run_dir)
    summary = write_summary(run_dir)
    document = read_config_document(run_dir)
    records = sorted(read_records(run_dir), key=lambda r: (r.index, r.episode_id))
    maps = run_dir / ASSETS_DIR / "maps"
    maps.mkdir(parents=True, exist_ok=True)
    row = run_row(run_dir)
    page = (
        _environment()
        .get_template("report.html.j2")
        .render(
            title=row.name,
            document=document,
            summary=summary,
            columns=[c.header for c in COLUMNS],
            cells=row.cells(),
            protocol=row.protocol.describe(),
            privileged=bool(summary.get("stop_on_success")),
            end_reasons=sorted(summary.get("end_reasons", {}).items()),
            histogram=histogram_chart([float(r.metrics["distance_to_goal"]) for r in records]),
            config_rows=sorted(flatten(document["config"]).items()),
            episodes=[_episode_view(run_dir, r, maps) for r in records],
        )
    )
    path = run_dir / REPORT_FILE
    path.write_text(page, encoding="utf-8")
    return path


def _episode_view(run_dir: Path, record: EpisodeRecord, maps: Path) -> dict[str, Any]:
    name = safe_name(record.episode_id)
    map_path = maps / f"{name}.png"
    episode_map(record).save(map_path, optimize=True)
    frames = frames_dir(run_dir, record.episode_id)
    strip = []
    for step, decision in enumerate(record.decisions, start=1):
        # The frame the decision was made on: the start (0) or the view after the previous move.
        frame = frames / f"{step - 1}.jpg"
        distance = record.distances[min(step, len(record.distances) - 1)] if record.distances else None
        strip.append(
            {
                "step": step,
                "frame": frame.relative_to(run_dir).as_posix() if frame.exists() else None,
                "action": decision.action,
                "reflection": decision.reflection,
                "parse_error": decision.parse_error,
                "retries": decision.retries,
                "calls": decision.calls,
                "collided": decision.collided,
                "distance": distance,
            }
        )
    return {
        "id": record.episode_id,
        "anchor": f"ep-{name}",
        "scene": record.scene_id,
        "instruction": record.instruction,
        "success": record.metrics.get("success", 0.0) > 0,
        "metrics": record.metrics,
        "dtg": record.metrics.get("distance_to_goal", math.nan),
        "steps": record.steps,
        "end_reason": record.end_reason,
        "error": record.error,
        "wall_time_s": record.wall_time_s,
        "map": map_path.relative_to(run_dir).as_posix(),
        "chart": distance_chart(record.distances, record.success_distance),
        "strip": strip,
    }


def episode_map(record: EpisodeRecord) -> Image.Image:
    """The episode seen from above: the house plan for embedded scenes, a plain path plot otherwise."""
    if record.scene_id.startswith(HOUSE_PREFIX):
        try:
            return _house_map(record)
        except PlugnavError:
            pass  # not a plan plugnav can rebuild: fall back to the plain plot
    reference = record.gt_locations or record.reference_path
    return path_plot(record.positions, reference, record.goal_position, record.success_distance, size=MAP_PX)


def _house_map(record: EpisodeRecord) -> Image.Image:
    from plugnav.sim.house.drawing import MapPath, draw_map

    episode = Episode(
        episode_id=record.episode_id,
        scene_id=record.scene_id,
        instruction_text=record.instruction,
        start_position=record.positions[0],
        start_rotation=yaw_to_quaternion(record.headings[0] if record.headings else 0.0),
        goal_position=record.goal_position,
        success_distance=record.success_distance,
        reference_path=record.reference_path,
    )
    path = MapPath(points=tuple(record.positions), color=(255, 140, 0), label="agent")
    return draw_map(_plan(record.scene_id), episode=episode, paths=[path], size=MAP_PX)


@functools.lru_cache(maxsize=64)
def _plan(scene_id: str) -> Any:
    from plugnav.sim.house.plan import plan_from_scene_id

    return plan_from_scene_id(scene_id)
