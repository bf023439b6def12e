"""Episode videos: written in the background during an embedded run, linked from the report, playable in Chromium."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from tests.headless_chromium import CHROMIUM, MISSING, chromium

from plugnav.config import build_config
from plugnav.eval.evaluation import evaluate
from plugnav.eval.run_folder import read_records
from plugnav.eval.writers import FPS, video_path
from plugnav.report.html import write_report

pytestmark = pytest.mark.miniworld
imageio = pytest.importorskip("imageio.v2", reason="the video extra is not installed")

PLAYER = """<!DOCTYPE html><html><head><meta charset="utf-8"></head><body><p id="out">waiting</p>
<video id="v" src="{src}" muted autoplay></video>
<script>
const v = document.getElementById("v"), out = document.getElementById("out");
v.addEventListener("error", () => out.textContent = "error " + (v.error && v.error.code));
v.addEventListener("timeupdate", () => {{ if (v.currentTime > 0.5) out.textContent =
  "played " + v.duration.toFixed(2) + " " + v.videoWidth + "x" + v.videoHeight; }});
</script></body></html>
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("video-run")
    overrides = {
        "run.episodes": "embedded:val_unseen:1",
        "agent.kind": "oracle",
        "run.max_steps": 12,
        "run.video": "on",
    }
    evaluate(build_config(overrides=overrides), out, progress=False)
    return out


def test_one_video_per_episode_with_a_frame_per_observation(run_dir: Path) -> None:
    (record,) = read_records(run_dir)
    path = video_path(run_dir, record.episode_id)
    reader = imageio.get_reader(path)
    try:
        frames = reader.count_frames()
        meta = reader.get_meta_data()
    finally:
        reader.close()
    assert frames == len(record.positions)  # the start and one view after every move
    assert meta["codec"] == "h264" and meta["fps"] == FPS
    assert meta["duration"] == pytest.approx(frames / FPS, abs=1.0 / FPS)
    width, height = meta["size"]
    assert width % 16 == 0 and height % 16 == 0 and width > height


def test_the_report_links_the_video(run_dir: Path) -> None:
    (record,) = read_records(run_dir)
    page = write_report(run_dir).read_text(encoding="utf-8")
    relative = video_path(run_dir, record.episode_id).relative_to(run_dir).as_posix()
    assert f'<video class="episode-video" src="{relative}"' in page and f'href="{relative}"' in page


@pytest.mark.skipif(not CHROMIUM.exists(), reason=MISSING)
def test_the_video_plays_in_headless_chromium(run_dir: Path, tmp_path: Path) -> None:
    (record,) = read_records(run_dir)
    relative = video_path(run_dir, record.episode_id).relative_to(run_dir).as_posix()
    player = run_dir / "player.html"
    player.write_text(PLAYER.format(src=relative), encoding="utf-8")
    flags = chromium(
        tmp_path / "profile",
        "--autoplay-policy=no-user-gesture-required",
        "--virtual-time-budget=8000",
        "--dump-dom",
        player.as_uri(),
    )
    dom = subprocess.run(flags, capture_output=True, text=True, timeout=120, check=True).stdout
    assert '<p id="out">played ' in dom, dom[:2000]
