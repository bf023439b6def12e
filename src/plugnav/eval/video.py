"""One MP4 per episode: the agent's view beside the top-down map, the step's action and reflection as a caption.

Videos are made from what the run folder already holds (``frames/<episode>/<step>.jpg``, the episode's map,
its record), on a background thread that waits until the frame writer has put the episode's frames on disk,
so encoding never sits between two model calls. imageio with its ffmpeg plugin (the ``video`` extra, a
bundled ffmpeg binary: no system ffmpeg needed) writes H.264 in yuv420p, which browsers play.
"""

from __future__ import annotations

import importlib.util
import logging
import textwrap
import threading
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from plugnav.core import TopDownMap
from plugnav.errors import ConfigError
from plugnav.eval.background import BackgroundWriter
from plugnav.eval.records import EpisodeRecord
from plugnav.eval.run_folder import frames_dir, load_episode_map, safe_name

log = logging.getLogger(__name__)

VIDEOS_DIR = "videos"
AUTO_MAX_EPISODES = 20  # run.video "auto": on for runs of up to this many episodes
FPS = 4  # decisions per second of video
PANEL_PX = 256  # height of the view and the map panels
CAPTION_PX = 48  # caption strip below them
MACRO_BLOCK = 16  # H.264 frame sides are padded to multiples of this
CAPTION_CHARS = 110  # per caption line
BACKGROUND = (24, 24, 28)
TEXT = (235, 235, 235)
AGENT_DOT = (30, 200, 90)


FRAMES_ON_DISK = threading.Event()
"""An event that is always set: for records whose frames were written before the record was (Ray actors)."""
FRAMES_ON_DISK.set()


def video_path(run_dir: str | Path, episode_id: str) -> Path:
    return Path(run_dir) / VIDEOS_DIR / f"{safe_name(episode_id)}.mp4"


def video_available() -> bool:
    """imageio and its ffmpeg plugin are installed (the ``video`` extra)."""
    return all(importlib.util.find_spec(name) is not None for name in ("imageio", "imageio_ffmpeg"))


def videos_enabled(setting: str, episode_count: int) -> bool:
    """Resolve ``run.video``: ``on``, ``off``, or ``auto`` (on up to AUTO_MAX_EPISODES episodes, if installed).

    Raises:
        ConfigError: ``on`` without the ``video`` extra.
    """
    if setting == "off":
        return False
    available = video_available()
    if setting == "on" and not available:
        raise ConfigError("run.video=on needs imageio and imageio-ffmpeg: pip install 'plugnav[video]'")
    if setting == "auto" and episode_count <= AUTO_MAX_EPISODES and not available:
        log.warning("no videos: run.video=auto needs the video extra (pip install 'plugnav[video]')")
        return False
    return setting == "on" or episode_count <= AUTO_MAX_EPISODES


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has one bitmap size
        return ImageFont.load_default()


def _fit(image: Image.Image, height: int, max_width: int) -> Image.Image:
    width = max(1, round(image.width * height / image.height))
    if width > max_width:
        width, height = max_width, max(1, round(image.height * max_width / image.width))
    return image.resize((width, height), Image.BILINEAR)


def _map_panel(record: EpisodeRecord, top_down: TopDownMap | None, pose: int) -> Image.Image:
    """The map with the path walked up to ``pose`` and the agent's position; a blank plot of the path if no map."""
    if top_down is not None:
        image = Image.fromarray(np.ascontiguousarray(top_down.image)).convert("RGB")
        points = [top_down.to_pixel(p) for p in record.positions[: pose + 1]]
        color, width = top_down.path_color, max(2, round(0.06 * top_down.scale))
    else:
        xs = [p[0] for p in record.positions] + [record.goal_position[0]]
        zs = [p[2] for p in record.positions] + [record.goal_position[2]]
        span = max(max(xs) - min(xs), max(zs) - min(zs), 1.0) + 1.0
        scale = PANEL_PX / span
        image = Image.new("RGB", (PANEL_PX, PANEL_PX), (245, 245, 245))
        x0, z0 = min(xs) - 0.5, min(zs) - 0.5
        points = [((p[0] - x0) * scale, (p[2] - z0) * scale) for p in record.positions[: pose + 1]]
        color, width = (255, 140, 0), 3
    draw = ImageDraw.Draw(image)
    if len(points) > 1:
        draw.line(points, fill=color, width=width, joint="curve")
    if points:
        x, y = points[-1]
        r = max(4, width + 2)
        draw.ellipse((x - r, y - r, x + r, y + r), fill=AGENT_DOT, outline=(0, 0, 0))
    return image


def _caption(record: EpisodeRecord, step: int) -> str:
    if step < len(record.decisions):
        decision = record.decisions[step]
        text = f"step {step + 1}/{record.steps}: {decision.action}"
        if decision.collided:
            text += " (blocked)"
        return f"{text} | {decision.reflection}" if decision.reflection else text
    return f"end: {record.end_reason} after {record.steps} steps"


def _compose(view: Image.Image, panel: Image.Image, caption: str, size: tuple[int, int]) -> np.ndarray:
    canvas = Image.new("RGB", size, BACKGROUND)
    canvas.paste(view, (0, 0))
    canvas.paste(panel, (view.width, 0))
    lines = textwrap.wrap(caption, CAPTION_CHARS, max_lines=2, placeholder=" ...") or [""]
    draw = ImageDraw.Draw(canvas)
    font = _font(13)
    for i, line in enumerate(lines):
        draw.text((6, PANEL_PX + 6 + 18 * i), line, fill=TEXT, font=font)
    return np.asarray(canvas)


def write_episode_video(run_dir: str | Path, record: EpisodeRecord) -> Path | None:
    """Write ``videos/<episode>.mp4`` from the episode's saved frames, map and record; ``None`` without frames."""
    import imageio.v2 as imageio

    folder = frames_dir(run_dir, record.episode_id)
    frame_files = []
    for step in range(len(record.positions)):
        candidate = folder / f"{step}.jpg"
        if not candidate.exists():
            break
        frame_files.append(candidate)
    if not frame_files:
        return None
    top_down = load_episode_map(run_dir, record.episode_id)
    with Image.open(frame_files[0]) as first:
        view_size = _fit(first, PANEL_PX, 2 * PANEL_PX).size
    panel_width = _fit(_map_panel(record, top_down, 0), PANEL_PX, 2 * PANEL_PX).width
    width = -(-(view_size[0] + panel_width) // MACRO_BLOCK) * MACRO_BLOCK
    height = -(-(PANEL_PX + CAPTION_PX) // MACRO_BLOCK) * MACRO_BLOCK
    target = video_path(run_dir, record.episode_id)
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.stem + ".partial.mp4")
    writer = imageio.get_writer(
        partial, fps=FPS, codec="libx264", macro_block_size=MACRO_BLOCK, ffmpeg_log_level="error"
    )
    try:
        for step, frame_file in enumerate(frame_files):
            with Image.open(frame_file) as frame:
                view = frame.convert("RGB").resize(view_size, Image.BILINEAR)
            panel = _fit(_map_panel(record, top_down, step), PANEL_PX, 2 * PANEL_PX)
            writer.append_data(_compose(view, panel, _caption(record, step), (width, height)))
    finally:
        writer.close()
    partial.replace(target)
    return target


class VideoWriter:
    """Writes each finished episode's MP4 on a background thread, once its frames are on disk.

    :meth:`put` takes the record and an event the frame writer sets when it has written every frame queued
    before it. :meth:`close` waits for every video and re-raises the first error.
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self._writer: BackgroundWriter[tuple[EpisodeRecord, threading.Event]] = BackgroundWriter(
            "plugnav-videos",
            self._encode,
            (OSError, ValueError, RuntimeError),  # a video must not stop the run; close() reports it
            f"writing videos under {self.run_dir / VIDEOS_DIR} failed",
        )

    def put(self, record: EpisodeRecord, frames_written: threading.Event) -> None:
        self._writer.put((record, frames_written))

    def close(self) -> None:
        self._writer.close()

    def _encode(self, item: tuple[EpisodeRecord, threading.Event]) -> None:
        record, frames_written = item
        frames_written.wait()
        write_episode_video(self.run_dir, record)
