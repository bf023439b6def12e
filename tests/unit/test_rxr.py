"""RxR-CE files in VLN-CE's RxR_VLNCE_v0 layout: a hand-written example, the language filter, a round trip."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest
from tests.unit.runner_doubles import make_episode

from plugnav.data.files import load_episode_file
from plugnav.data.r2r import find_gt_path, save_episodes
from plugnav.data.rxr import is_rxr_document, load_rxr_episodes, rxr_paths, save_rxr_episodes
from plugnav.errors import ConfigError, EpisodeFormatError
from plugnav.eval.selection import load_episode_source

EXAMPLE = Path(__file__).parent / "golden" / "rxr"
VAL = EXAMPLE / "val_unseen" / "val_unseen_guide.json"


def test_the_example_file_loads_with_its_rxr_fields_and_dense_paths() -> None:
    gt = find_gt_path(VAL)
    assert gt is not None and gt.name == "val_unseen_guide_gt.json"
    episodes = load_episode_file(VAL, gt_path=gt)
    assert [e.episode_id for e in episodes] == ["1", "2", "3"]
    assert [e.instruction_id for e in episodes] == ["7", "8", "19"]
    assert [e.language for e in episodes] == ["en-US", "hi-IN", "te-IN"]
    first = episodes[0]
    assert first.goal_position == (4.1, 0.12, -1.3) and first.success_distance == 3.0 and first.has_goal
    assert first.trajectory_id == 12 and first.geodesic_distance == 7.42
    assert len(first.reference_path) == 3 and len(first.gt_locations) == 4
    assert episodes[1].instruction_text.startswith("पीछे")


@pytest.mark.parametrize(("language", "ids"), [("all", ["1", "2", "3"]), ("hi-IN", ["2"]), ("en-IN", [])])
def test_language_filter(language: str, ids: list[str]) -> None:
    assert [e.episode_id for e in load_rxr_episodes(VAL, language=language)] == ids


def test_a_source_with_a_language_filter_needs_an_rxr_file(tmp_path) -> None:
    assert [e.language for e in load_episode_source(str(VAL), language="te-IN")] == ["te-IN"]
    r2r = tmp_path / "r2r.json"
    save_episodes([make_episode(0)], r2r)
    with pytest.raises(EpisodeFormatError, match="needs an RxR-CE file"):
        load_episode_source(str(r2r), language="hi-IN")
    with pytest.raises(ConfigError, match=r"run\.language=hi-IN"):
        load_episode_source("embedded:val_unseen:1", language="hi-IN")


def test_test_split_episodes_have_no_goal() -> None:
    (episode,) = load_episode_file(EXAMPLE / "test_challenge" / "test_challenge_guide.json")
    assert not episode.has_goal and episode.instruction_id == "3055" and episode.language == "en-IN"
    assert episode.goal_position == episode.start_position and episode.reference_path == ()


def test_bad_rxr_fields_name_the_file_episode_and_field(tmp_path) -> None:
    document = json.loads(VAL.read_text(encoding="utf-8"))
    document["episodes"][1]["instruction"]["language"] = "fr-FR"
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    with pytest.raises(EpisodeFormatError) as caught:
        load_episode_file(path)
    message = str(caught.value)
    assert all(part in message for part in (str(path), "episode #1", "instruction.language", "fr-FR"))


def test_embedded_episodes_round_trip_through_the_rxr_layout(tmp_path) -> None:
    episodes = [make_episode(i) for i in range(3)]
    path, gt = rxr_paths(tmp_path, "val_unseen", "guide")
    save_rxr_episodes(episodes, path, gt_path=gt, language="en-IN")
    assert path.name == "val_unseen_guide.json.gz" and find_gt_path(path) == gt
    loaded = load_episode_file(path, gt_path=gt)
    assert is_rxr_document(json.loads(gzip.decompress(path.read_bytes())))
    for before, after in zip(episodes, loaded, strict=True):
        assert after.instruction_text == before.instruction_text
        assert after.start_position == before.start_position and after.goal_position == before.goal_position
        assert after.reference_path == before.reference_path
        assert after.language == "en-IN"
    assert [e.instruction_id for e in loaded] == ["0", "1", "2"]
