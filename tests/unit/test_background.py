"""The background writer behind frames and videos: order, barriers, and a failed write reported at close."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from plugnav.eval.writers import BackgroundWriter, FrameWriter


def test_items_are_written_in_order_and_a_barrier_waits_for_those_before_it() -> None:
    written: list[int] = []
    gate = threading.Event()

    def write(item: int) -> None:
        gate.wait()
        written.append(item)

    writer: BackgroundWriter[int] = BackgroundWriter("test", write, (OSError,), "writing failed")
    for item in range(5):
        writer.put(item)
    barrier = writer.barrier()
    assert not barrier.is_set()  # held up by the first write
    gate.set()
    assert barrier.wait(10)
    assert written == [0, 1, 2, 3, 4]
    writer.close()
    assert writer.barrier().is_set()  # after close there is nothing to wait for


def test_the_first_failed_write_stops_writing_and_close_raises_it_once() -> None:
    written: list[int] = []

    def write(item: int) -> None:
        if item == 2:
            raise OSError("disk full")
        written.append(item)

    writer: BackgroundWriter[int] = BackgroundWriter("test", write, (OSError,), "writing under X failed")
    for item in range(5):
        writer.put(item)
    writer.barrier().wait(10)
    assert writer.failed and written == [0, 1]
    with pytest.raises(OSError, match=r"^writing under X failed: disk full$"):
        writer.close()
    writer.close()  # reported once


def test_a_frame_that_cannot_be_saved_is_reported_when_the_writer_closes(tmp_path: Path) -> None:
    (tmp_path / "frames").write_text("a file where the frames folder goes")
    writer = FrameWriter(tmp_path)
    writer.put("ep", 0, np.zeros((4, 4, 3), dtype=np.uint8))
    writer.put("ep", 1, np.zeros((4, 4, 3), dtype=np.uint8))
    with pytest.raises(OSError, match=r"saving frames under .*frames failed"):
        writer.close()


def test_a_bug_in_a_write_does_not_hang_the_writer_and_close_raises_it_as_it_is() -> None:
    def write(item: int) -> None:
        raise KeyError(item)

    writer: BackgroundWriter[int] = BackgroundWriter("test", write, (OSError,), "writing failed", max_queued=1)
    for item in range(4):  # a bounded queue: the thread must keep taking items after the bug
        writer.put(item)
    assert writer.barrier().wait(10)
    with pytest.raises(KeyError):
        writer.close()
    with pytest.raises(RuntimeError, match=r"put\(\) after close\(\)"):
        writer.put(5)


def test_a_video_that_cannot_be_written_is_reported_when_the_writer_closes(tmp_path: Path) -> None:
    from PIL import Image

    from plugnav.eval.run_folder import frames_dir
    from plugnav.eval.writers import VideoWriter

    frames_dir(tmp_path, "ep").mkdir(parents=True)
    Image.new("RGB", (8, 8)).save(frames_dir(tmp_path, "ep") / "0.jpg")
    (tmp_path / "videos").write_text("a file where the videos folder goes")
    done = threading.Event()
    done.set()
    writer = VideoWriter(tmp_path)
    writer.put(_record(), done)
    with pytest.raises(OSError, match=r"writing videos under .*videos failed"):
        writer.close()


def _record():
    from plugnav.scoring.records import EpisodeRecord, StepDecision

    return EpisodeRecord(
        index=0,
        episode_id="ep",
        scene_id="house/1",
        instruction="Walk.",
        goal_position=(0.0, 0.0, -1.0),
        end_reason="stopped",
        stop_called=True,
        steps=1,
        positions=((0.0, 0.0, 0.0),),
        headings=(0.0,),
        distances=(1.0,),
        decisions=(StepDecision("stop"),),
        reference_path=((0.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
    )
