"""VLN-CE protocol choices around the Habitat backends: episode order, fastdtw, one simulator per process, presets."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.hypothesis_profiles import examples

from plugnav.config import PRESETS, SimConfig, build_config
from plugnav.core import Episode
from plugnav.errors import ConfigError
from plugnav.eval.evaluation import evaluate, load_run_episodes
from plugnav.eval.selection import group_by_scene, order_episodes
from plugnav.scoring.metrics import dtw_distance, episode_metrics, fastdtw_distance, ndtw
from plugnav.sim.process import worker_count


def _episode(episode_id: str, scene_id: str) -> Episode:
    return Episode(episode_id, scene_id, "go", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (1.0, 0.0, 0.0))


# --- run.order --------------------------------------------------------------------------------------


def test_habitat_order_groups_by_first_appearance_and_keeps_each_scene_in_file_order():
    episodes = [_episode(str(i), s) for i, s in enumerate("BABCAB")]
    assert [e.episode_id for e in group_by_scene(episodes)] == ["0", "2", "5", "1", "4", "3"]  # B, A, C
    assert order_episodes(episodes, "file") == episodes
    with pytest.raises(ConfigError, match=r"run\.order"):
        order_episodes(episodes, "shuffled")  # type: ignore[arg-type]


def test_the_limit_takes_the_first_n_after_ordering():
    source = {"run.episodes": "embedded:val_unseen:23", "run.limit": "3"}
    in_file = load_run_episodes(build_config(overrides=source))
    grouped = load_run_episodes(build_config(overrides={**source, "run.order": "habitat"}))
    assert [e.episode_id for e in in_file] == ["0", "1", "2"]
    assert [e.episode_id for e in grouped] == ["0", "11", "22"]  # embedded episode i lives in house i % 11
    with pytest.raises(ConfigError, match=r"'run\.order' must be one of file, habitat"):
        build_config(overrides={"run.order": "scene"})


# --- metrics.dtw ------------------------------------------------------------------------------------

points = st.lists(
    st.tuples(st.floats(-20, 20), st.just(0.0), st.floats(-20, 20)).map(lambda p: (float(p[0]), 0.0, float(p[2]))),
    min_size=1,
    max_size=25,
)


@settings(max_examples=examples(60), deadline=None)
@given(points, points)
def test_fastdtw_is_never_below_exact_dtw(a, b):
    exact, approx = dtw_distance(a, b), fastdtw_distance(a, b)
    assert approx >= exact - 1e-9
    assert ndtw(a, b, dtw="fastdtw") <= ndtw(a, b) + 1e-12


def test_fastdtw_changes_only_ndtw_and_sdtw():
    # A zig-zag on a 1 m grid (found by search) where fastdtw's radius-1 window misses the best warping.
    xz = [(4, 7), (7, 5), (7, 6), (2, 0), (8, 1), (3, 6), (0, 0), (4, 3), (6, 1)]
    path = [(float(x), 0.0, float(z)) for x, z in xz]
    ref_xz = [(0, 0), (0, 8), (6, 8), (0, 7), (1, 6), (0, 5), (5, 6), (6, 6), (3, 3)]
    reference = [(float(x), 0.0, float(z)) for x, z in ref_xz]
    assert fastdtw_distance(path, reference) == pytest.approx(50.4766, abs=1e-4)
    assert dtw_distance(path, reference) == pytest.approx(49.6875, abs=1e-4)
    exact = episode_metrics(path, reference[-1], True, reference)
    approx = episode_metrics(path, reference[-1], True, reference, dtw="fastdtw")
    assert approx["ndtw"] < exact["ndtw"]  # a case where radius 1 misses the optimal warping
    assert {k: v for k, v in approx.items() if k not in ("ndtw", "sdtw")} == {
        k: v for k, v in exact.items() if k not in ("ndtw", "sdtw")
    }
    with pytest.raises(ValueError, match="dtw"):
        ndtw(path, reference, dtw="approximate")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"'metrics\.dtw' must be one of exact, fastdtw"):
        build_config(overrides={"metrics.dtw": "fast"})


@pytest.mark.miniworld
def test_the_summary_uses_and_names_the_configured_dtw(tmp_path):
    base = {"run.episodes": "embedded:val_unseen:2", "agent.kind": "random", "run.max_steps": "30"}
    summaries = {}
    for dtw in ("exact", "fastdtw"):
        cfg = build_config(overrides={**base, "run.save_frames": "off", "metrics.dtw": dtw})
        summaries[dtw] = evaluate(cfg, tmp_path / dtw, command=["test"], progress=False).summary
    assert (summaries["exact"]["protocol"]["dtw"], summaries["fastdtw"]["protocol"]["dtw"]) == ("exact", "fastdtw")
    assert summaries["fastdtw"]["ndtw"] <= summaries["exact"]["ndtw"] and math.isfinite(summaries["fastdtw"]["ndtw"])
    assert summaries["fastdtw"]["success"] == summaries["exact"]["success"]


# --- one habitat-sim simulator per process ----------------------------------------------------------


@pytest.mark.parametrize(
    ("backend", "workers", "batch", "expected"),
    [
        ("house", 0, 4, 0),  # the embedded renderer shares a process happily
        ("house", 2, 4, 2),
        ("habitat", 0, 1, 0),  # one simulator: this process
        ("habitat", 0, 4, 4),  # K simulators: K processes
        ("habitat", 6, 4, 6),
        ("habitat-lab", 0, 1, 0),
    ],
)
def test_worker_count_keeps_one_habitat_simulator_per_process(backend, workers, batch, expected):
    assert worker_count(SimConfig(backend=backend, workers=workers), batch) == expected


def test_worker_count_refuses_what_would_share_a_process():
    with pytest.raises(ConfigError, match=r"sim\.workers = 3 with run\.batch = 4"):
        worker_count(SimConfig(backend="habitat", workers=3), 4)
    with pytest.raises(ConfigError, match=r"run\.batch = 2: --sim habitat-lab"):
        worker_count(SimConfig(backend="habitat-lab"), 2)


# --- the vlnce preset -------------------------------------------------------------------------------


def test_the_vlnce_preset_uses_vlnce_camera_and_episode_order():
    cfg = build_config(preset="vlnce")
    assert (cfg.spec.width, cfg.spec.height, cfg.spec.hfov_deg) == (224, 224, 90.0)  # VLN-CE's RGB sensor
    assert (cfg.run.max_steps, cfg.run.limit, cfg.run.order) == (500, 0, "habitat")
    assert "spec.width" not in PRESETS["paper"] or PRESETS["paper"]["spec.width"] == 256  # the paper keeps 256
