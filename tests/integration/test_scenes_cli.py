"""`plugnav scenes show` and `plugnav scenes view` write the pictures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from plugnav.cli import main


def test_scenes_show_draws_a_house(tmp_path: Path) -> None:
    out = tmp_path / "map.png"
    assert main(["scenes", "show", "house/3", "--out", str(out), "--size", "400"]) == 0
    image = np.asarray(Image.open(out))
    assert max(image.shape[:2]) >= 400 and len(np.unique(image.reshape(-1, 3), axis=0)) > 10


def test_scenes_show_draws_an_embedded_episode(tmp_path: Path) -> None:
    out = tmp_path / "map.png"
    assert main(["scenes", "show", "embedded:val_unseen#0", "--out", str(out)]) == 0
    assert out.stat().st_size > 0


def test_unknown_episode_and_non_house_scene_are_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenes", "show", "embedded:val_unseen#nope", "--out", str(tmp_path / "a.png")]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["scenes", "show", "mp3d/x/x.glb", "--out", str(tmp_path / "b.png")]) == 2
    assert "not an embedded house" in capsys.readouterr().err


@pytest.mark.miniworld
def test_scenes_view_saves_the_first_frame(tmp_path: Path) -> None:
    out = tmp_path / "frame.png"
    assert (
        main(["scenes", "view", "embedded:val_unseen#0", "--out", str(out), "--width", "160", "--height", "120"]) == 0
    )
    image = np.asarray(Image.open(out))
    assert image.shape == (120, 160, 3) and image.std() > 5
