"""The HTML report: untrusted model text is escaped, the page renders in headless Chromium."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from tests.headless_chromium import CHROMIUM, MISSING, chromium

from plugnav.config import Config, RunConfig
from plugnav.core import CallTrace, TopDownMap
from plugnav.eval.run_folder import RecordWriter, frames_dir, prepare_run_folder, save_episode_map
from plugnav.report.html import write_report
from plugnav.scoring.records import EpisodeRecord, StepDecision, compute_metrics

# Set PLUGNAV_DOCS_SCREENSHOT=1 to keep the screenshot as docs/report.png (otherwise it stays in tmp).
SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "report.png"

SCRIPT_REPLY = '<script>document.title="pwned"</script>{"action": "stop"}'
IMG_REPLY = '"><img src=x onerror=alert(1)>'


def _record(i: int, *, raw: str, reflection: str) -> EpisodeRecord:
    # A walk along -Z toward a goal 4 m ahead: one turn, four moves, then stop.
    positions = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), *((0.0, 0.0, -0.25 * k) for k in range(1, 5))]

    def calls(*parse_errors: str | None) -> tuple[CallTrace, ...]:
        tags = ["decide", *["retry"] * (len(parse_errors) - 1)]
        prompt = f"=== user ===\nGo to the door {raw}\n<video frames 0,1>"
        return tuple(CallTrace(t, prompt, raw, 900, 30, 0.5, e) for t, e in zip(tags, parse_errors, strict=True))

    decisions = [StepDecision("turn_left", reflection=reflection, calls=calls("no JSON object", "no JSON object"))]
    decisions += [StepDecision("move_forward", reflection=f"step {k}", calls=calls(None)) for k in range(4)]
    decisions += [StepDecision("stop", reflection="I am at the door", calls=calls(None))]
    record = EpisodeRecord(
        episode_id=f"ep{i}",
        scene_id="mp3d/test/test.glb",  # not an embedded house: the plain path plot
        instruction=f"Walk ahead to the door <b>{i}</b> & stop.",
        goal_position=(0.0, 0.0, -4.0),
        end_reason="stopped",
        stop_called=True,
        steps=len(decisions),
        positions=tuple(positions),
        headings=tuple(math.radians(15.0) * (k > 0) for k in range(len(positions))),
        distances=tuple(4.0 - abs(p[2]) for p in positions),
        decisions=tuple(decisions),
        shortest_distance=4.0,
        reference_path=((0.0, 0.0, 0.0), (0.0, 0.0, -4.0)),
        index=i,
        started_at=1000.0 + 10 * i,
        wall_time_s=2.0,
    )
    return EpisodeRecord.from_dict({**record.to_dict(), "metrics": compute_metrics(record)})


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    prepare_run_folder(tmp_path, Config(run=RunConfig(max_steps=50)), ["plugnav", "eval", "--out", str(tmp_path)])
    records = [_record(0, raw=SCRIPT_REPLY, reflection=IMG_REPLY), _record(1, raw=IMG_REPLY, reflection=SCRIPT_REPLY)]
    with RecordWriter(tmp_path) as writer:
        for record in records:
            writer.append(record)
    for record in records:
        folder = frames_dir(tmp_path, record.episode_id)
        folder.mkdir(parents=True)
        for step in range(len(record.positions)):
            shade = np.full((64, 64, 3), 40 * step % 256, dtype=np.uint8)
            Image.fromarray(shade).save(folder / f"{step}.jpg")
    return tmp_path


def test_model_text_is_escaped(run_dir: Path) -> None:
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert "<script>document.title" not in page
    assert "&lt;script&gt;document.title=&#34;pwned&#34;&lt;/script&gt;" in page
    assert "<img src=x onerror" not in page
    assert "&#34;&gt;&lt;img src=x onerror=alert(1)&gt;" in page
    assert "door &lt;b&gt;0&lt;/b&gt; &amp; stop" in page
    assert "<script" not in page  # the page has no script at all
    assert (run_dir / "summary.json").exists()
    assert (run_dir / "report_files" / "maps" / "ep0.svg").exists()  # no map saved: the plain path plot
    assert 'src="frames/ep0/0.jpg"' in page
    assert page.count('<span class="tag">retry</span>') == 2  # both episodes' re-asked first step
    assert page.count("<summary>prompt</summary>") == 2 * (2 + 5)  # every call's prompt, one click away
    assert "Go to the door &lt;script&gt;" in page


def test_a_map_the_simulator_drew_is_the_background_of_the_episode_map(run_dir: Path) -> None:
    background = np.full((100, 200, 3), 230, dtype=np.uint8)
    save_episode_map(run_dir, "ep1", TopDownMap(background, scale=20.0, origin_x=-5.0, origin_z=-5.0))
    page = write_report(run_dir).read_text(encoding="utf-8")
    with Image.open(run_dir / "report_files" / "maps" / "ep1.png") as drawn:
        pixels = np.asarray(drawn.convert("RGB"))
    assert pixels.shape == background.shape
    path_pixels = np.all(pixels == TopDownMap.path_color, axis=-1)
    column = round((0.0 + 5.0) * 20.0)  # the walk along -Z from z = 0 to z = -1 at x = 0
    assert path_pixels[round((-0.5 + 5.0) * 20.0), column]
    assert not path_pixels[90, 10] and (pixels[90, 10] == 230).all()  # away from the path: the simulator's map
    assert 'src="report_files/maps/ep1.png"' in page and 'src="report_files/maps/ep0.svg"' in page
    assert not (run_dir / "report_files" / "maps" / "ep0.png").exists()  # no map saved for ep0: the plain plot


@pytest.mark.skipif(not CHROMIUM.exists(), reason=MISSING)
def test_report_renders_in_headless_chromium(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    report = write_report(run_dir)
    profile = tmp_path_factory.mktemp("chromium-profile")
    flags = chromium(profile, "--disable-background-networking", "--disable-component-update", "--disable-sync")
    dom = subprocess.run(
        [*flags, "--dump-dom", report.as_uri()], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    assert dom.count('class="episode-row"') == 2
    assert "pwned" not in dom.split("<title>")[1].split("</title>")[0]  # the injected script did not run
    assert "&lt;script&gt;" in dom and '<img src="x"' not in dom
    shot = tmp_path_factory.mktemp("shot") / "report.png"
    subprocess.run(
        [*flags, f"--screenshot={shot}", "--window-size=1280,1600", "--hide-scrollbars", report.as_uri()],
        capture_output=True,
        timeout=120,
        check=True,
    )
    image = Image.open(shot)
    assert image.size == (1280, 1600)
    assert len(np.unique(np.asarray(image.convert("L")))) > 16  # something was drawn, not a blank page
    if os.environ.get("PLUGNAV_DOCS_SCREENSHOT") == "1":
        SCREENSHOT.parent.mkdir(exist_ok=True)
        shutil.copyfile(shot, SCREENSHOT)


def test_privileged_runs_say_so(tmp_path: Path) -> None:
    prepare_run_folder(tmp_path, Config(run=RunConfig(stop_on_success=True)), ["plugnav", "eval"])
    with RecordWriter(tmp_path) as writer:
        writer.append(_record(0, raw="{}", reflection="ok"))
    page = write_report(tmp_path).read_text(encoding="utf-8")
    assert 'id="privileged"' in page and "stop_on_success" in page


def _long_record(steps: int, reply: str) -> EpisodeRecord:
    """An episode of ``steps`` steps: every third one a decision with a long reply, the others planned."""
    positions = [(0.0, 0.0, -0.05 * k) for k in range(steps + 1)]
    decisions = []
    for k in range(steps):
        if k % 3 == 0:
            call = CallTrace("decide", "=== user ===\n" + "Walk past the desk. " * 40, reply, 1200, 128, 0.4, None)
            decisions.append(StepDecision("move_forward", reflection=reply[:300], calls=(call,)))
        else:
            decisions.append(StepDecision("move_forward", reflection="", extras={"decision": False}))
    record = EpisodeRecord(
        episode_id="long",
        scene_id="mp3d/test/test.glb",
        instruction="Walk ahead " * 30,
        goal_position=(0.0, 0.0, -4.0),
        end_reason="max_steps",
        stop_called=False,
        steps=steps,
        positions=tuple(positions),
        headings=tuple(0.0 for _ in positions),
        distances=tuple(abs(4.0 + p[2]) for p in positions),
        decisions=tuple(decisions),
        shortest_distance=4.0,
        reference_path=((0.0, 0.0, 0.0), (0.0, 0.0, -4.0)),
        index=0,
        started_at=1000.0,
        wall_time_s=30.0,
    )
    return EpisodeRecord.from_dict({**record.to_dict(), "metrics": compute_metrics(record)})


@pytest.mark.skipif(not CHROMIUM.exists(), reason=MISSING)
def test_a_long_episode_reads_without_horizontal_scrolling(tmp_path_factory: pytest.TempPathFactory) -> None:
    run_dir = tmp_path_factory.mktemp("long-run")
    prepare_run_folder(run_dir, Config(run=RunConfig(max_steps=60)), ["plugnav", "eval", "--out", str(run_dir)])
    reply = '{"action": "move_forward", "reflection": "' + "x" * 1900 + " the door is ahead on the left" * 3 + '"}'
    assert len(reply) >= 2000
    with RecordWriter(run_dir) as writer:
        writer.append(_long_record(60, reply))
    folder = frames_dir(run_dir, "long")
    folder.mkdir(parents=True)
    for step in range(61):
        Image.fromarray(np.full((64, 64, 3), 4 * step, dtype=np.uint8)).save(folder / f"{step}.jpg")
    report = write_report(run_dir)
    # Open every reply and prompt, then record the page's width, and how many boxes scroll sideways, in the DOM.
    probe = report.with_name("probe.html")
    probe.write_text(
        report.read_text(encoding="utf-8").replace(
            "</body>",
            "<script>document.querySelectorAll('details').forEach(d => d.open = true);"
            "document.body.dataset.scrollWidth = document.documentElement.scrollWidth;"
            "document.body.dataset.sideways = [...document.querySelectorAll('body *')]"
            ".filter(e => e.scrollWidth > e.clientWidth + 1 && e.clientWidth > 0).length;</script></body>",
        ),
        encoding="utf-8",
    )
    profile = tmp_path_factory.mktemp("chromium-profile-long")
    flags = chromium(profile, "--window-size=1400,1000", "--hide-scrollbars")
    dom = subprocess.run(
        [*flags, "--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    width = int(dom.split('data-scroll-width="')[1].split('"')[0])
    assert width <= 1400, f"the report is {width} px wide at a 1400 px window"
    sideways = int(dom.split('data-sideways="')[1].split('"')[0])
    assert sideways == 0, f"{sideways} element(s) scroll sideways: a reply, prompt or step strip wider than its box"
    assert dom.count('class="step decision"') == 20 and dom.count('class="step planned"') == 40
    assert "planned step, no model call" in dom
    # The docs' picture of a step list: the episode's section alone, its frames loaded at once.
    steps_only = report.with_name("steps.html")
    steps_only.write_text(
        report.read_text(encoding="utf-8")
        .replace(' loading="lazy"', "")
        .replace("</head>", "<style>body > :not(section.episode), .episode .figures { display: none; }</style></head>"),
        encoding="utf-8",
    )
    shot = tmp_path_factory.mktemp("shot-long") / "report-long.png"
    subprocess.run([*flags, f"--screenshot={shot}", steps_only.as_uri()], capture_output=True, timeout=120, check=True)
    image = Image.open(shot)
    assert image.size == (1400, 1000) and len(np.unique(np.asarray(image.convert("L")))) > 16
    if os.environ.get("PLUGNAV_DOCS_SCREENSHOT") == "1":
        shutil.copyfile(shot, SCREENSHOT.with_name("report-steps.png"))
