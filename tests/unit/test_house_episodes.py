"""Embedded episode sets: deterministic, prefix-stable, split-disjoint, and geometrically valid."""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import replace
from itertools import pairwise
from pathlib import Path

import pytest

from plugnav.cli import main
from plugnav.data.r2r import default_gt_path, load_episodes
from plugnav.errors import ConfigError
from plugnav.geometry import quaternion_to_yaw
from plugnav.sim.house.episodes import (
    DEFAULT_COUNTS,
    GT_SPACING_M,
    HOUSES,
    make_episodes,
    resample,
)
from plugnav.sim.house.layout import plan_from_scene_id
from plugnav.sim.house.navgrid import NavGrid


@pytest.fixture(scope="module")
def val_unseen() -> list:
    return make_episodes("val_unseen", 30)


def test_same_arguments_same_episodes_and_prefix_property(val_unseen: list) -> None:
    assert make_episodes("val_unseen", 30) == val_unseen
    assert make_episodes("val_unseen", 12) == val_unseen[:12]
    assert make_episodes("val_unseen", 0) == []
    assert make_episodes("val_unseen", 12, seed=1) != val_unseen[:12]


def test_splits_use_disjoint_houses() -> None:
    assert set(HOUSES["train"]).isdisjoint(HOUSES["val_unseen"])
    assert set(HOUSES["val_seen"]) <= set(HOUSES["train"])
    train = {e.scene_id for e in make_episodes("train", 20)}
    seen = {e.scene_id for e in make_episodes("val_seen", 20)}
    unseen = {e.scene_id for e in make_episodes("val_unseen", 20)}
    assert unseen.isdisjoint(train | seen)
    assert seen & train
    assert set(DEFAULT_COUNTS) == {"train", "val_seen", "val_unseen"}


def test_unknown_split_and_negative_count() -> None:
    with pytest.raises(ConfigError, match="val_unseen"):
        make_episodes("test", 3)
    with pytest.raises(ConfigError, match="count"):
        make_episodes("train", -1)


def test_episodes_are_valid(val_unseen: list) -> None:
    grids: dict[str, NavGrid] = {}
    for e in val_unseen:
        grid = grids.setdefault(e.scene_id, NavGrid(plan_from_scene_id(e.scene_id)))
        plan = grid.plan
        assert e.success_distance == 3.0
        assert 5.0 <= e.geodesic_distance <= 20.0
        assert grid.geodesic_distance(e.start_position, e.goal_position) == pytest.approx(e.geodesic_distance)
        assert math.dist(e.start_position, e.goal_position) > e.success_distance
        assert grid.is_free(e.start_position[0], e.start_position[2])
        assert grid.is_free(e.goal_position[0], e.goal_position[2])
        assert e.start_position[1] == 0.0 and e.goal_position[1] == 0.0
        assert math.isclose(sum(v * v for v in e.start_rotation), 1.0)
        assert -math.pi <= quaternion_to_yaw(e.start_rotation) <= math.pi
        # The goal stands next to a landmark of a room other than the start's.
        goal_room = plan.room_at(e.goal_position[0], e.goal_position[2])
        assert goal_room != plan.room_at(e.start_position[0], e.start_position[2])
        near = [
            m
            for m in plan.landmarks
            if m.room == goal_room
            and 0.3 - 1e-6
            <= math.hypot(
                max(abs(e.goal_position[0] - m.x) - m.half_extent, 0),
                max(abs(e.goal_position[2] - m.z) - m.half_extent, 0),
            )
            <= 0.6 + 1e-6
        ]
        assert any(m.description in e.instruction_text for m in near)
        assert 15 <= len(e.instruction_text.split()) <= 60
        for path in (e.reference_path, e.gt_locations):
            assert path[0] == e.start_position and path[-1] == e.goal_position
            assert all(grid.is_free(p[0], p[2]) for p in path)
        # Straight legs between turning points are walkable (dense points may cut a corner's chord).
        for p, q in pairwise(e.reference_path):
            assert grid.segment_free(p[0], p[2], q[0], q[2])
        length = sum(math.dist(p, q) for p, q in pairwise(e.reference_path))
        assert length == pytest.approx(e.geodesic_distance)
        steps = [math.dist(p, q) for p, q in pairwise(e.gt_locations)]
        assert all(s <= GT_SPACING_M + 1e-9 for s in steps) and all(s > 0 for s in steps)
        assert sum(steps) <= e.geodesic_distance + 1e-9
        assert sum(steps) >= e.geodesic_distance - 0.02 * len(e.reference_path)  # chords shorten each bend a little
    assert len({e.episode_id for e in val_unseen}) == len(val_unseen)
    assert len({e.scene_id for e in val_unseen}) == len(HOUSES["val_unseen"])


def test_resample_spacing_and_ends() -> None:
    path = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.6)]
    dense = resample(path, 0.25)
    assert dense[0] == path[0] and dense[-1] == path[-1]
    assert len(dense) == 8  # stations 0, .25, ..., 1.5 and the end at 1.6
    assert dense[4] == (1.0, 0.0, 0.0)
    assert resample([(0.0, 0.0, 0.0), (0.5, 0.0, 0.0)], 0.25) == ((0.0, 0.0, 0.0), (0.25, 0.0, 0.0), (0.5, 0.0, 0.0))


def test_cli_build_writes_a_file_that_loads_back_identically(tmp_path: Path, val_unseen: list) -> None:
    out = tmp_path / "val_unseen.json.gz"
    assert main(["episodes", "build", "--split", "val_unseen", "--count", "8", "--out", str(out)]) == 0
    loaded = load_episodes(out, gt_path=default_gt_path(out))
    assert [replace(e, instruction_tokens=()) for e in loaded] == val_unseen[:8]
    document = json.loads(gzip.decompress(out.read_bytes()))
    vocab = document["instruction_vocab"]
    assert set(vocab) == {"word_list", "word2idx_dict", "itos", "stoi", "num_vocab", "UNK_INDEX", "PAD_INDEX"}
    assert (vocab["PAD_INDEX"], vocab["UNK_INDEX"], vocab["num_vocab"]) == (0, 1, len(vocab["word_list"]))
    for episode in loaded:  # VLN-CE's layout: the instruction's words indexed, padded to 200 with PAD_INDEX
        words = [vocab["itos"][i] for i in episode.instruction_tokens if i != vocab["PAD_INDEX"]]
        assert len(episode.instruction_tokens) == 200 and " ".join(words).startswith(
            episode.instruction_text.split()[0].lower()
        )
    gt = json.loads(gzip.decompress(default_gt_path(out).read_bytes()))
    for episode in loaded:  # the expert's actions, as Habitat's ids, ending with STOP
        actions = gt[episode.episode_id]["actions"]
        assert actions[-1] == 0 and set(actions) <= {0, 1, 2, 3} and 0 not in actions[:-1]
        assert gt[episode.episode_id]["forward_steps"] == actions.count(1)
    without_gt = load_episodes(out)
    assert [e.gt_locations for e in without_gt] == [()] * 8
    assert main(["episodes", "build", "--split", "val_unseen", "--count", "-1", "--out", str(out)]) == 2
