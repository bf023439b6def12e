import pytest

from plugnav.data.r2r import save_episodes
from plugnav.errors import ConfigError
from plugnav.eval.selection import find_episode, load_episode_source, parse_embedded, scene_or_episode
from plugnav.sim.house.episodes import make_episodes


def test_embedded_names_parse_with_and_without_a_count():
    assert parse_embedded("embedded:val_unseen") == ("val_unseen", None)
    assert parse_embedded("embedded:train:7") == ("train", 7)


@pytest.mark.parametrize(
    ("name", "message"),
    [("embedded:test", "unknown embedded split 'test'"), ("embedded:val_seen:0", "positive integer; got '0'")],
)
def test_bad_embedded_names_say_what_is_known(name, message):
    with pytest.raises(ConfigError, match=message):
        parse_embedded(name)


def test_embedded_count_and_limit_take_a_prefix():
    five = load_episode_source("embedded:val_unseen:5")
    assert [e.episode_id for e in load_episode_source("embedded:val_unseen:5", limit=3)] == [
        e.episode_id for e in five[:3]
    ]
    assert five == make_episodes("val_unseen", 5)


def test_a_file_source_finds_its_gt_file_beside_it(tmp_path):
    episodes = make_episodes("val_unseen", 2)
    path = tmp_path / "val_unseen.json.gz"
    save_episodes(episodes, path, gt_path=tmp_path / "val_unseen_gt.json.gz")
    loaded = load_episode_source(str(path))
    assert [e.gt_locations for e in loaded] == [e.gt_locations for e in episodes]
    assert all(e.gt_locations for e in loaded)


def test_find_episode_by_source_and_id(tmp_path):
    wanted = make_episodes("val_unseen", 3)[2]
    assert find_episode(f"embedded:val_unseen:3#{wanted.episode_id}") == wanted
    assert scene_or_episode("house/12") == "house/12"
    with pytest.raises(ConfigError, match="no episode with episode_id 'nope'"):
        find_episode("embedded:val_unseen:3#nope")
    with pytest.raises(ConfigError, match="expected SOURCE#EPISODE_ID"):
        find_episode("house/12")
