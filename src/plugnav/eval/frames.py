"""Saving the agent's view as JPEG files off the stepping thread.

The runner hands every observation's RGB array to a ``FrameSink``; :class:`FrameWriter` encodes and
writes them on a background thread, so disk and JPEG time never sit between two model calls.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Protocol

import numpy as np

from plugnav.eval.background import BackgroundWriter
from plugnav.eval.run_folder import frames_dir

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
