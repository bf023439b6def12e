"""An embedded evaluation writes each episode's top-down map into the run folder; the report draws over it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from plugnav.config import build_config
from plugnav.core import TopDownMap
from plugnav.eval.evaluation import evaluate
from plugnav.eval.run_folder import load_episode_map, read_records
from plugnav.report.html import write_report

pytestmark = pytest.mark.miniworld


def test_the_house_maps_are_written_at_eval_time_and_used_by_the_report(tmp_path: Path) -> None:
    overrides = {"run.episodes": "embedded:val_unseen:2", "agent.kind": "oracle", "run.max_steps": "30"}
    evaluate(build_config(overrides=overrides), tmp_path, command=["test"], progress=False)
    write_report(tmp_path)
    for record in read_records(tmp_path):
        saved = load_episode_map(tmp_path, record.episode_id)
        assert isinstance(saved, TopDownMap) and saved.scale > 0
        start_px = saved.to_pixel(record.positions[0])
        assert 0 <= start_px[0] < saved.image.shape[1] and 0 <= start_px[1] < saved.image.shape[0]
        with Image.open(tmp_path / "report_files" / "maps" / f"{record.episode_id}.png") as drawn:
            pixels = np.asarray(drawn.convert("RGB"))
        assert pixels.shape == saved.image.shape
        changed = np.any(pixels != saved.image, axis=-1)
        assert changed.any(), "the agent's path was not drawn over the simulator's map"
        assert np.all(pixels[changed] == saved.path_color)
