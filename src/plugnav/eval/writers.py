"""The background writers of a run: one daemon thread per writer, so disk and encoding time stay off the
stepping loop; JPEG frames of the agent's view, and one MP4 per episode.
"""

from __future__ import annotations

import importlib.util
import logging
import queue
import textwrap
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Generic, Protocol, TypeVar

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from plugnav.core import TopDownMap
from plugnav.errors import ConfigError
from plugnav.eval.run_folder import frames_dir, load_episode_map, safe_name
from plugnav.scoring.records import EpisodeRecord

# --- background ------------------------------------------------------------------------------------------------------

T = TypeVar("T")


class BackgroundWriter(Generic[T]):
    """Calls ``write(item)`` for each :meth:`put` item on a thread named ``name``.

    Args:
        name: the thread's name.
        write: writes one item.
        errors: what a failed write may raise (a full disk, a bad frame); ``close`` raises it as an ``OSError``
            with ``failure``. Anything else is a bug: ``close`` re-raises it as it is.
        failure: the ``close`` error's message before the first error's, e.g. ``"saving frames under X failed"``.
        max_queued: items waiting before ``put`` blocks; 0 = no bound.
    """

    def __init__(
        self,
        name: str,
        write: Callable[[T], None],
        errors: tuple[type[BaseException], ...],
        failure: str,
        *,
        max_queued: int = 0,
    ) -> None:
        self._write = write
        self._errors = errors
        self._failure = failure
        self._queue: queue.Queue[T | threading.Event | None] = queue.Queue(maxsize=max_queued)
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    @property
    def failed(self) -> bool:
        return self._error is not None

    def put(self, item: T) -> None:
        """Queue ``item``; dropped once a write has failed (``close`` reports it).

        Raises:
            RuntimeError: the writer is closed.
        """
        if self._closed:
            raise RuntimeError(f"{self._thread.name}: put() after close()")
        if self._error is None:
            self._queue.put(item)

    def barrier(self) -> threading.Event:
        """An event set once every item put before this call is written (or failed)."""
        event = threading.Event()
        if self._thread.is_alive():
            self._queue.put(event)
        else:
            event.set()
        return event

    def close(self) -> None:
        """Wait for every queued item, then raise the first failed write, if any (once)."""
        self._closed = True
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if self._error is not None:
            error, self._error = self._error, None
            if not isinstance(error, self._errors):
                raise error
            raise OSError(f"{self._failure}: {error}") from error

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, threading.Event):
                item.set()
                continue
            if self._error is not None:
                continue
            try:
                self._write(item)
            except BaseException as exc:  # kept for close(); the thread goes on draining
                self._error = exc


# --- frames ----------------------------------------------------------------------------------------------------------

JPEG_QUALITY = 85  # report frames: small files, artefacts invisible at 256x256
QUEUE_FRAMES = 512  # frames waiting to be written before `put` blocks (~100 MB at 256x256)
AUTO_MAX_EPISODES = 200  # save_frames "auto": on for runs up to this many episodes


class FrameSink(Protocol):
    def put(self, episode_id: str, step: int | str, rgb: np.ndarray) -> None:
        """Take the (H, W, 3) uint8 frame seen after ``step`` decisions (0 = the start), saved as ``<step>.jpg``;
        a name such as ``"3_overlay"`` is a picture a strategy drew for the decision made on frame 3."""
        ...


def frames_enabled(setting: str, episode_count: int) -> bool:
    """Resolve ``run.save_frames``: ``on``, ``off``, or ``auto`` (on up to AUTO_MAX_EPISODES episodes)."""
    if setting == "auto":
        return episode_count <= AUTO_MAX_EPISODES
    return setting == "on"


def frame_outputs(save_frames: str, video: str, episode_count: int) -> tuple[bool, bool]:
    """Resolve ``run.save_frames`` and ``run.video`` together: ``(keep frames, make videos)``.

    Videos are made from the saved frames: ``video`` ``auto`` follows ``save_frames``, ``on`` keeps frames
    whatever ``save_frames`` says.

    Raises:
        ConfigError: ``video = on`` without the ``video`` extra.
    """
    frames = frames_enabled(save_frames, episode_count)
    videos = videos_enabled(video, episode_count) and (frames or video == "on")
    return frames or videos, videos


class FrameWriter:
    """Writes ``frames/<episode_id>/<step>.jpg`` under a run folder from a background thread.

    Use as a context manager, or call :meth:`close`, which waits for every queued frame and
    re-raises the first write error.
    """

    def __init__(self, run_dir: str | Path, *, quality: int = JPEG_QUALITY, max_queued: int = QUEUE_FRAMES) -> None:
        self.run_dir = Path(run_dir)
        self.quality = quality
        self._made: set[str] = set()
        self._writer: BackgroundWriter[tuple[str, int | str, np.ndarray]] = BackgroundWriter(
            "plugnav-frames",
            self._save,
            (OSError, ValueError),  # a full disk must not stop the run; close() reports it
            f"saving frames under {self.run_dir / 'frames'} failed",
            max_queued=max_queued,
        )

    def put(self, episode_id: str, step: int | str, rgb: np.ndarray) -> None:
        if self._writer.failed:
            return  # reported by close(); the run itself goes on
        # A copy: simulators may reuse their render buffer for the next observation.
        self._writer.put((episode_id, step, np.array(rgb, dtype=np.uint8, copy=True)))

    def barrier(self) -> threading.Event:
        """An event set once every frame put before this call is written (or failed)."""
        return self._writer.barrier()

    def close(self) -> None:
        self._writer.close()

    def _save(self, item: tuple[str, int | str, np.ndarray]) -> None:
        from PIL import Image

        episode_id, step, rgb = item
        folder = frames_dir(self.run_dir, episode_id)
        if episode_id not in self._made:
            folder.mkdir(parents=True, exist_ok=True)
            self._made.add(episode_id)
        Image.fromarray(rgb).save(folder / f"{step}.jpg", quality=self.quality)

    def __enter__(self) -> FrameWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- video -----------------------------------------------------------------------------------------------------------

log = logging.getLogger(__name__)

VIDEOS_DIR = "videos"
AUTO_MAX_EPISODES = 20  # run.video "auto": on for runs of up to this many episodes
FPS = 4  # decisions per second of video
PANEL_PX = 256  # height of the view and the map panels
CAPTION_PX = 48  # caption strip below them
MACRO_BLOCK = 16  # H.264 frame sides are padded to multiples of this
X264_PRESET = "veryfast"  # half the encoding time of x264's default (medium); 61 steps: 384 KB, 395 KB at medium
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
        partial,
        fps=FPS,
        codec="libx264",
        macro_block_size=MACRO_BLOCK,
        ffmpeg_log_level="error",
        output_params=["-preset", X264_PRESET],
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
