"""Saving the agent's view as JPEG files off the stepping thread.

The runner hands every observation's RGB array to a ``FrameSink``; :class:`FrameWriter` encodes and
writes them on a background thread, so disk and JPEG time never sit between two model calls.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import Protocol

import numpy as np

from plugnav.eval.run_folder import frames_dir

JPEG_QUALITY = 85  # report frames: small files, artefacts invisible at 256x256
QUEUE_FRAMES = 512  # frames waiting to be written before `put` blocks (~100 MB at 256x256)
AUTO_MAX_EPISODES = 200  # save_frames "auto": on for runs up to this many episodes


class FrameSink(Protocol):
    def put(self, episode_id: str, step: int, rgb: np.ndarray) -> None:
        """Take the (H, W, 3) uint8 frame seen after ``step`` decisions (0 = the start)."""
        ...


def frames_enabled(setting: str, episode_count: int) -> bool:
    """Resolve ``run.save_frames``: ``on``, ``off``, or ``auto`` (on up to AUTO_MAX_EPISODES episodes)."""
    if setting == "auto":
        return episode_count <= AUTO_MAX_EPISODES
    return setting == "on"


class FrameWriter:
    """Writes ``frames/<episode_id>/<step>.jpg`` under a run folder from a background thread.

    Use as a context manager, or call :meth:`close`, which waits for every queued frame and
    re-raises the first write error.
    """

    def __init__(self, run_dir: str | Path, *, quality: int = JPEG_QUALITY, max_queued: int = QUEUE_FRAMES) -> None:
        self.run_dir = Path(run_dir)
        self.quality = quality
        self._queue: queue.Queue[tuple[str, int, np.ndarray] | threading.Event | None] = queue.Queue(maxsize=max_queued)
        self._error: BaseException | None = None
        self._made: set[str] = set()
        self._thread = threading.Thread(target=self._work, name="plugnav-frames", daemon=True)
        self._thread.start()

    def put(self, episode_id: str, step: int, rgb: np.ndarray) -> None:
        if self._error is not None:
            return  # reported by close(); the run itself goes on
        # A copy: simulators may reuse their render buffer for the next observation.
        self._queue.put((episode_id, step, np.array(rgb, dtype=np.uint8, copy=True)))

    def barrier(self) -> threading.Event:
        """An event set once every frame put before this call is written (or failed)."""
        event = threading.Event()
        if self._thread.is_alive():
            self._queue.put(event)
        else:
            event.set()
        return event

    def _work(self) -> None:
        from PIL import Image

        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, threading.Event):
                item.set()
                continue
            episode_id, step, rgb = item
            if self._error is not None:
                continue
            try:
                folder = frames_dir(self.run_dir, episode_id)
                if episode_id not in self._made:
                    folder.mkdir(parents=True, exist_ok=True)
                    self._made.add(episode_id)
                Image.fromarray(rgb).save(folder / f"{step}.jpg", quality=self.quality)
            except (OSError, ValueError) as exc:  # a full disk must not stop the run; close() reports it
                self._error = exc

    def close(self) -> None:
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if self._error is not None:
            error, self._error = self._error, None
            raise OSError(f"saving frames under {self.run_dir / 'frames'} failed: {error}") from error

    def __enter__(self) -> FrameWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
