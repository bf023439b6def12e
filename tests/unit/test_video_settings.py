"""When videos are made, and the frame writer's barrier they wait on."""

from __future__ import annotations

import numpy as np
import pytest

from plugnav.errors import ConfigError
from plugnav.eval import writers as video
from plugnav.eval.run_folder import frames_dir
from plugnav.eval.writers import FrameWriter


def test_auto_is_on_up_to_twenty_episodes(monkeypatch) -> None:
    monkeypatch.setattr(video, "video_available", lambda: True)
    assert video.videos_enabled("auto", 20) and not video.videos_enabled("auto", 21)
    assert video.videos_enabled("on", 500) and not video.videos_enabled("off", 1)


def test_without_the_extra_auto_is_off_and_on_is_an_error(monkeypatch) -> None:
    monkeypatch.setattr(video, "video_available", lambda: False)
    assert not video.videos_enabled("auto", 3)
    with pytest.raises(ConfigError, match=r"plugnav\[video\]"):
        video.videos_enabled("on", 3)


def test_the_barrier_is_set_once_earlier_frames_are_on_disk(tmp_path) -> None:
    writer = FrameWriter(tmp_path)
    for step in range(5):
        writer.put("e", step, np.full((32, 32, 3), step, dtype=np.uint8))
    assert writer.barrier().wait(timeout=30)
    assert sorted(p.name for p in frames_dir(tmp_path, "e").iterdir()) == [f"{i}.jpg" for i in range(5)]
    writer.close()
    assert writer.barrier().is_set()  # after close: nothing is pending
