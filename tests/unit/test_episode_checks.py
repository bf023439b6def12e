"""What is checked about the episodes before a run starts and anything is written."""

from __future__ import annotations

import io
from dataclasses import replace

import pytest

from plugnav.config import AgentConfig, Config, RunConfig
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.evaluation import check_episodes
from plugnav.eval.progress import note_nothing_to_do
from plugnav.sim.house.episodes import make_episodes

pytestmark = pytest.mark.miniworld


@pytest.fixture(scope="module")
def episodes() -> list:
    return make_episodes("val_unseen", 3)


def test_embedded_episodes_pass(episodes: list) -> None:
    assert check_episodes(Config(run=RunConfig(episodes="embedded:val_unseen:3")), episodes) == []


def test_no_episodes_is_an_error() -> None:
    with pytest.raises(PlugnavError, match="no episodes to run"):
        check_episodes(Config(), [])


def test_an_mp3d_scene_on_the_house_backend_names_the_episode(episodes: list) -> None:
    mp3d = replace(episodes[1], scene_id="mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb")
    with pytest.raises(ConfigError, match=rf"episode {mp3d.episode_id}: scene_id .* --sim habitat"):
        check_episodes(Config(), [episodes[0], mp3d])


def test_a_goal_off_the_floor_is_an_error_or_with_allow_off_map_a_warning(episodes: list) -> None:
    outside = replace(episodes[0], goal_position=(1000.0, 0.0, 1000.0))
    with pytest.raises(ConfigError, match=rf"episode {outside.episode_id}: its goal .* is off the free floor"):
        check_episodes(Config(), [outside])
    warnings = check_episodes(Config(run=RunConfig(allow_off_map=True, episodes="embedded:x")), [outside])
    assert len(warnings) == 1 and "off the free floor" in warnings[0]


def test_an_instruction_over_the_word_limit_is_an_error(episodes: list) -> None:
    long = replace(episodes[0], instruction_text="walk " * 401)
    with pytest.raises(PlugnavError, match=r"has 401 words, more than agent\.max_instruction_words = 400"):
        check_episodes(Config(), [long])
    assert check_episodes(Config(agent=AgentConfig(max_instruction_words=500)), [long]) == []


def test_a_file_without_dense_paths_warns_that_ndtw_uses_the_reference_path(episodes: list) -> None:
    sparse = [replace(e, gt_locations=()) for e in episodes]
    (warning,) = check_episodes(Config(run=RunConfig(episodes="data/val_unseen.json.gz")), sparse)
    assert "no dense ground-truth paths" in warning and "sparse reference path" in warning


def test_a_finished_folder_says_nothing_to_do() -> None:
    out = io.StringIO()
    note_nothing_to_do(20, "runs/x", out)
    assert out.getvalue() == "plugnav: nothing to do: all 20 episode(s) are already in runs/x\n"
