"""The HTML report of a run folder: results, configuration, one section per episode.

``write_report(run_dir)`` recomputes ``summary.json`` from ``episodes.jsonl``, draws a map per episode
into ``report_files/`` and renders ``report.html`` next to them. The folder is self-contained: the
page links only to files inside the run folder (maps, ``frames/``). Every piece of text from the run
(instructions, model replies, errors) is escaped by jinja2's autoescape: model text is untrusted.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jinja2
from PIL import Image, ImageDraw

from plugnav.config import flatten
from plugnav.eval.run_folder import frames_dir, load_episode_map, read_config_document, read_records, safe_name
from plugnav.eval.run_summary import write_summary
from plugnav.eval.writers import video_path
from plugnav.folders import RUN, check_input
from plugnav.report.graph_map import draw_remembered_graph, remembered_graph
from plugnav.report.svg import distance_chart, histogram_chart, path_plot
from plugnav.report.table import ablation_flags, columns_for, run_row
from plugnav.scoring.breakdowns import FAILURE_CLASSES, breakdown_rows
from plugnav.scoring.calls import is_decision
from plugnav.scoring.records import EpisodeRecord

REPORT_FILE = "report.html"
ASSETS_DIR = "report_files"  # maps drawn for the report, inside the run folder
MAP_PX = 560  # longer side of an episode map (the legend strip needs this width)
HIST_BIN_M = 1.0  # width of the final-distance histogram's bins in metres


# C0 and C1 control characters other than tab and newline: byte-level tokens of a random or confused model put
# them into replies; HTML escaping leaves them, and browsers show them as boxes or drop the text around them.
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")


def visible_controls(value: Any) -> Any:
    """A string with each control character written out as ``\\xNN`` (other values as they are)."""
    if isinstance(value, str):
        return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", value)
    return value


@functools.cache
def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("plugnav.report", "templates"),
        autoescape=True,  # model replies can hold <script>: everything from the run is escaped
        finalize=visible_controls,  # and no raw control character reaches the page
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def write_page(path: Path, template: str, **context: Any) -> Path:
    """Render one of the package's page templates into ``path``: escaped, no raw control character, no
    undefined name."""
    path.write_text(_environment().get_template(template).render(**context), encoding="utf-8")
    return path


def write_report(run_dir: str | Path) -> Path:
    """(Re)write ``summary.json`` and ``report.html`` of a run folder; returns the report's path."""
    check_input(run_dir, (RUN,))
    run_dir = Path(run_dir)
    summary = write_summary(run_dir)
    document = read_config_document(run_dir)
    records = sorted(read_records(run_dir), key=lambda r: (r.index, r.episode_id))
    maps = run_dir / ASSETS_DIR / "maps"
    maps.mkdir(parents=True, exist_ok=True)
    row = run_row(run_dir)
    columns = columns_for([row])
    scored = [r for r in records if r.metrics]
    histogram = run_dir / ASSETS_DIR / "histogram.svg"
    histogram.write_text(
        histogram_chart([float(r.metrics["distance_to_goal"]) for r in scored], HIST_BIN_M), encoding="utf-8"
    )
    breakdowns = summary.get("breakdowns", {})
    return write_page(
        run_dir / REPORT_FILE,
        "report.html.j2",
        title=row.name,
        document=document,
        summary=summary,
        columns=[c.header for c in columns],
        cells=row.cells(columns),
        protocol=row.protocol.describe(),
        privileged=bool(summary.get("stop_on_success")),
        ablation=ablation_text(summary.get("ablation") or {}),
        end_reasons=sorted(summary.get("end_reasons", {}).items()),
        histogram=histogram.relative_to(run_dir).as_posix() if scored else None,
        unscored=summary.get("unscored"),
        breakdown_tables=[
            (title, breakdown_rows(breakdowns.get(key, {})))
            for key, title in (
                ("language", "Per language"),
                ("scene", "Per scene"),
                ("instruction_words", "Per instruction length"),
                ("path_length", "Per shortest-path length"),
            )
            if breakdowns.get(key)
        ],
        failures=[(name, breakdowns.get("failures", {}).get(name, 0)) for name in FAILURE_CLASSES],
        failure_totals=breakdowns.get("failures", {}),
        config_rows=sorted(flatten(document["config"]).items()),
        episodes=[_episode_view(run_dir, r, maps) for r in records],
    )


def _episode_view(run_dir: Path, record: EpisodeRecord, maps: Path) -> dict[str, Any]:
    name = safe_name(record.episode_id)
    map_path = write_episode_map(run_dir, record, maps)
    frames = frames_dir(run_dir, record.episode_id)
    strip = []
    for step, decision in enumerate(record.decisions, start=1):
        # The frame the decision was made on: the start (0) or the view after the previous move.
        frame = frames / f"{step - 1}.jpg"
        # The picture a strategy drew for this decision (the annotated view the model saw), when it kept one.
        overlay = frames / f"{step - 1}_{decision.extras['overlay']}.jpg" if decision.extras.get("overlay") else None
        overlay = overlay if overlay is not None and overlay.exists() else None
        distance = record.distances[min(step, len(record.distances) - 1)] if record.distances else None
        strip.append(
            {
                "step": step,
                "frame": frame.relative_to(run_dir).as_posix() if frame.exists() else None,
                "overlay": overlay.relative_to(run_dir).as_posix() if overlay is not None else None,
                "vetoed_stop": bool(decision.extras.get("vetoed_stop")),
                "planned": not is_decision(decision),
                "action": decision.action,
                "reflection": decision.reflection,
                "parse_error": decision.parse_error,
                "retries": decision.retries,
                "calls": decision.calls,
                "collided": decision.collided,
                "distance": distance,
            }
        )
    chart = None
    if record.has_goal:
        chart_path = run_dir / ASSETS_DIR / "charts" / f"{name}.svg"
        chart_path.parent.mkdir(parents=True, exist_ok=True)
        chart_path.write_text(distance_chart(record.distances, record.success_distance), encoding="utf-8")
        chart = chart_path.relative_to(run_dir).as_posix()
    video = video_path(run_dir, record.episode_id)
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
        "chart": chart,
        "video": video.relative_to(run_dir).as_posix() if video.exists() else None,
        "has_goal": record.has_goal,
        "language": record.language,
        "strip": strip,
    }


def write_episode_map(run_dir: Path, record: EpisodeRecord, folder: Path) -> Path:
    """The episode seen from above, written into ``folder``: the simulator's map from the run folder with the
    agent's path drawn over it (PNG), or a plain plot of the path, the reference path and the goal where the
    simulator drew none (SVG)."""
    name = safe_name(record.episode_id)
    top_down = load_episode_map(run_dir, record.episode_id)
    if top_down is None:
        reference = record.gt_locations or record.reference_path
        plot = path_plot(record.positions, reference, record.goal_position, record.success_distance, size=MAP_PX)
        path = folder / f"{name}.svg"
        path.write_text(plot, encoding="utf-8")
        return path
    image = Image.fromarray(top_down.image)
    points = [top_down.to_pixel(p) for p in record.positions]
    if len(points) > 1:
        width = max(2, round(0.06 * top_down.scale))
        ImageDraw.Draw(image).line(points, fill=top_down.path_color, width=width, joint="curve")
    graph = remembered_graph(record)  # the graph strategy's memory, over the path
    if graph is not None:
        draw_remembered_graph(image, top_down, graph)
    path = folder / f"{name}.png"
    image.save(path)  # PIL's optimize pass would take four times as long for 3% fewer bytes
    return path


def ablation_text(ablation: Mapping[str, Any]) -> str:
    """The report's line on the run's ablation; ``""`` when nothing was ablated."""
    flags = ablation_flags(ablation)
    if not flags:
        return ""
    if not ablation.get("applies"):
        return f"{flags[0]}. {ablation.get('note', '')}".strip()
    return (
        f"{flags[0]} (seed {ablation.get('seed', 0)}): the model was shown ablated input; the simulator, the "
        "metrics and the saved frames are the real ones (each step's shown view is frames/EPISODE/STEP_shown.jpg)."
    )
